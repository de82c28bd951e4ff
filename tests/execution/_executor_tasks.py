"""Top-level task functions for ``tests/test_executors.py``.

They live in their own module so that spawned worker processes and Dask
workers can import them by name (functions defined inside a test module or a
test function are not reliably importable from a fresh interpreter).
"""

from __future__ import annotations

import os
import time
from typing import Any

__all__ = ["BLAS_VARS", "blas_env", "fail_on_flag", "fail_on_three", "pid_of_worker", "shuffled_square"]

BLAS_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def shuffled_square(x: int) -> tuple[int, int]:
    """Return ``(x, x*x)``; small items sleep longer so completion order differs from item order."""
    time.sleep(0.01 * max(0, 6 - x))
    return (x, x * x)


def fail_on_three(x: int) -> int:
    """Square ``x`` but raise ``ValueError`` for ``x == 3``."""
    if x == 3:
        raise ValueError(f"cannot simulate point {x}")
    return x * x


def fail_on_flag(point: dict[str, Any]) -> float:
    """Raise ``ValueError`` when ``point["fail"]`` is true, else return the speed."""
    if point.get("fail"):
        raise ValueError("bearing solver diverged")
    return float(point["speed_krpm"])


def blas_env(_: Any) -> dict[str, str | None]:
    """Return the BLAS thread variables as seen inside the worker."""
    return {name: os.environ.get(name) for name in BLAS_VARS}


def pid_of_worker(_: Any) -> int:
    """Return the id of the process running the task."""
    return os.getpid()
