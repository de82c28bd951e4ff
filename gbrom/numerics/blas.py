"""Limit BLAS threads in the hot loops.

The models' linear algebra works on small or memory-bound operands, where several BLAS threads on a busy 2-core
machine were measured to be several times slower than one (h-ROM online: 5.7 s vs 0.97 s for 20 revolutions;
offline assembly: 6.7 s vs 1.4 s). ``threadpoolctl`` is used when installed (one cached controller: entering a
limit then costs about 15 µs instead of about 400 µs for ``threadpool_limits``); the FMU runtime, which may only
have NumPy and SciPy, falls back to a no-op.
"""

from __future__ import annotations

import contextlib

__all__ = ["single_threaded_blas"]

try:  # pragma: no cover - depends on the environment
    from threadpoolctl import ThreadpoolController as _Controller
except ImportError:  # pragma: no cover
    _Controller = None

_controller = None


@contextlib.contextmanager
def single_threaded_blas():
    """Context manager running its body with one BLAS thread (no-op without threadpoolctl)."""
    global _controller
    if _Controller is None:
        yield
        return
    if _controller is None:
        _controller = _Controller()
    with _controller.limit(limits=1, user_api="blas"):
        yield
