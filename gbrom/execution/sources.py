"""The source files a computation depends on: the import closure of modules inside one package, found statically.

Used for cache keys (a snapshot cached on disk is valid only while every source that computed it is unchanged) and to
check what a runtime entry point drags along (the FMU runtime must not reach the offline training or the FOM).
"""

from __future__ import annotations

import ast
import threading
from collections.abc import Iterable
from pathlib import Path

__all__ = ["import_closure"]

#: CPython 3.11's ``ast.parse`` is not thread-safe ("AST constructor recursion depth mismatch" when two threads parse
#: at once, e.g. snapshot tasks on a threaded Dask worker computing their cache keys): parse one file at a time.
_PARSE_LOCK = threading.Lock()


def _parse(path: Path) -> ast.AST:
    source = path.read_text(encoding="utf-8")
    with _PARSE_LOCK:
        return ast.parse(source, filename=str(path))


def _module_file(root: Path, name: str) -> Path | None:
    parts = [p for p in name.split(".") if p]
    base = root.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if parts and base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def import_closure(package_dir: str | Path, entry_modules: Iterable[str]) -> dict[str, Path]:
    """Modules of a package reachable from ``entry_modules`` through its own imports.

    Followed: relative imports and absolute imports of the package by its folder name, at module level and inside
    functions (a function may run, so what it imports counts), and the parent packages of every module reached
    (importing ``a.b`` runs ``a/__init__.py`` first). Not followed: imports built at run time
    (``importlib.import_module``), which is how a package keeps a name lazy on purpose; third-party modules.

    Parameters
    ----------
    package_dir : str or Path
        Folder of the package (containing its ``__init__.py``).
    entry_modules : iterable of str
        Dotted module names relative to the package ("" is the package's ``__init__``), e.g. ``"model.fom"``.

    Returns
    -------
    dict
        Dotted name relative to the package ("" for the ``__init__``) -> source file, sorted by name.

    Raises
    ------
    ValueError
        An entry module, or a module imported by the closure, does not exist in the package.
    """
    root = Path(package_dir)
    found: dict[str, Path] = {}
    queue = list(entry_modules)
    while queue:
        name = queue.pop()
        if name in found:
            continue
        path = _module_file(root, name)
        if path is None:
            raise ValueError(f"module {name or '__init__'!r} not found in package {root}")
        found[name] = path
        parts = [p for p in name.split(".") if p]
        queue.extend(".".join(parts[:i]) for i in range(len(parts)))
        package_parts = parts if path.name == "__init__.py" else parts[:-1]
        for node in ast.walk(_parse(path)):
            if isinstance(node, ast.ImportFrom):
                if node.level > 0:
                    if node.level - 1 > len(package_parts):
                        raise ValueError(f"{path}:{node.lineno}: relative import beyond the top of the package")
                    target = package_parts[: len(package_parts) - (node.level - 1)]
                    target = target + (node.module.split(".") if node.module else [])
                elif node.module and node.module.split(".")[0] == root.name:
                    target = node.module.split(".")[1:]
                else:
                    continue
                queue.append(".".join(target))
                # ``from . import x``: x may be a submodule rather than a name defined in the package
                queue.extend(
                    ".".join([*target, a.name])
                    for a in node.names
                    if a.name != "*" and _module_file(root, ".".join([*target, a.name])) is not None
                )
            elif isinstance(node, ast.Import):
                queue.extend(".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0] == root.name)
    return dict(sorted(found.items()))
