"""Limit BLAS threads in the hot loops.

The models' linear algebra works on small or memory-bound operands, where several BLAS threads on a busy 2-core
machine were measured to be several times slower than one (h-ROM online: 5.7 s vs 0.97 s for 20 revolutions;
offline assembly: 6.7 s vs 1.4 s). ``threadpoolctl`` is used when installed; the FMU runtime, which may only have
NumPy and SciPy, falls back to a no-op.
"""

from __future__ import annotations

import contextlib

__all__ = ["single_threaded_blas"]

try:  # pragma: no cover - depends on the environment
    from threadpoolctl import threadpool_limits as _limits
except ImportError:  # pragma: no cover
    _limits = None


@contextlib.contextmanager
def single_threaded_blas():
    """Context manager running its body with one BLAS thread (no-op without threadpoolctl)."""
    if _limits is None:
        yield
        return
    with _limits(limits=1, user_api="blas"):
        yield
