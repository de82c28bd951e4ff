"""Test helper: the shipped model file, loaded once per test process, and the skip marker of the tests that need
the compiled core (shared by the tests of the C core's features on the shipped model)."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from gbrom.rom.native.binding import native_available, native_unavailable_reason

#: The shipped model file.
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "default-40x40.npz"

#: Skip a test when the compiled core cannot be built on this machine (the reason says why).
needs_native = pytest.mark.skipif(
    not native_available(), reason=f"no compiled core on this machine: {native_unavailable_reason()}"
)


@functools.cache
def shipped_model():
    """The shipped ParametricModel (do not modify it: it is shared)."""
    from gbrom.parametric.modelfile import load_model

    return load_model(SHIPPED_MODEL)
