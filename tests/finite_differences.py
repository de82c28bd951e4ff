"""Test helper: the central-difference Jacobian that the analytic Jacobians are checked against."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def central_difference_jacobian(f: Callable[[np.ndarray], np.ndarray], y: np.ndarray, rel_step: float = 1e-6):
    """∂f/∂y at ``y`` by central differences, column by column, with step ``rel_step`` · max(1, |y_i|)."""
    y = np.asarray(y, dtype=float)
    columns = []
    for i in range(y.size):
        h = rel_step * max(1.0, abs(y[i]))
        e = np.zeros_like(y)
        e[i] = h
        columns.append((f(y + e) - f(y - e)) / (2 * h))
    return np.stack(columns, axis=1)
