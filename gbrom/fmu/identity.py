"""What names an FMU build: a GUID derived from its content and the ``generationTool`` text (both FMUs use these).

Only the standard library is used (the pythonfmu runtime bundles this module).
"""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Iterable

__all__ = ["GBROM_NAMESPACE", "content_guid", "generation_tool"]

#: Fixed namespace of gbrom's content GUIDs (uuid5 of the project's name in the URL namespace).
GBROM_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://github.com/gbrom/gbrom/fmu")


def content_guid(parts: Iterable[bytes]) -> str:
    """A GUID ``{xxxxxxxx-...}`` that depends only on ``parts`` (equal content, equal GUID).

    Parameters
    ----------
    parts : iterable of bytes
        Everything that defines the FMU's behaviour (model data, sources, variable table), in a fixed order.
        Each part is length-prefixed, so ``[b"ab", b"c"]`` and ``[b"a", b"bc"]`` differ.
    """
    h = hashlib.sha256()
    for part in parts:
        data = bytes(part)
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return "{" + str(uuid.uuid5(GBROM_NAMESPACE, h.hexdigest())) + "}"


def generation_tool(version: str, runtime: str) -> str:
    """``generationTool`` of the model description: gbrom, its version and the FMU runtime."""
    return f"gbrom {version} ({runtime} runtime)"
