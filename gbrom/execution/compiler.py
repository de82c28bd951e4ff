"""The system C compiler: the one rule by which gbrom finds it (the core's library, the native FMU, the python FMU's
shim). Standard library only.
"""

from __future__ import annotations

import os
import shlex
import shutil

__all__ = ["CANDIDATES", "CompilerNotFoundError", "find_c_compiler"]

#: Compilers tried on the PATH when neither a command nor ``$CC`` is given.
CANDIDATES = ("cc", "gcc", "clang")


class CompilerNotFoundError(RuntimeError):
    """No usable C compiler; the message names what was tried."""


def find_c_compiler(compiler: str | None = None) -> list[str]:
    """The C compiler command as argv: ``compiler``, else ``$CC``, else the first of :data:`CANDIDATES` on the PATH.

    Raises
    ------
    CompilerNotFoundError
        The given command (or ``$CC``) is not on the PATH, or none of the candidates is.
    """
    given = (compiler or os.environ.get("CC", "")).strip()
    if given:
        cmd = shlex.split(given)
        if shutil.which(cmd[0]) is None:
            raise CompilerNotFoundError(f"the C compiler {given!r} was not found")
        return cmd
    for name in CANDIDATES:
        if shutil.which(name):
            return [name]
    raise CompilerNotFoundError(f"no C compiler found (tried $CC, {', '.join(CANDIDATES)} on the PATH)")
