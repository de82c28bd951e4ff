"""The paper's error metric: relative Frobenius norm of the orbits in each bearing."""

from __future__ import annotations

import numpy as np

__all__ = ["orbit_error", "speedup"]


def orbit_error(approximation, reference) -> np.ndarray:
    """Relative error of the orbits [ε_x^i(t), ε_y^i(t)] of each bearing over a run (paper §5.2).

    ``e_i = ||X_i − X_i^ref||_F / ||X_i^ref||_F`` with X_i the (k × 2) matrix of the bearing's eccentricity ratios
    at the output times.

    Parameters
    ----------
    approximation, reference : SimulationResult or ndarray (k, 2, 2)
        Results sampled at the same times (or their ``eccentricity`` arrays).

    Returns
    -------
    ndarray (2,)
        Relative errors of bearings 1 and 2 (fractions, not per cent).
    """
    a = getattr(approximation, "eccentricity", approximation)
    b = getattr(reference, "eccentricity", reference)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (2, 2):
        raise ValueError(f"orbits must both have shape (k, 2, 2), got {a.shape} and {b.shape}")
    if hasattr(approximation, "time") and hasattr(reference, "time"):
        if not np.allclose(approximation.time, reference.time, rtol=1e-9, atol=1e-12):
            raise ValueError("the two results are not sampled at the same times")
    return np.array([np.linalg.norm(a[:, i] - b[:, i]) / np.linalg.norm(b[:, i]) for i in (0, 1)])


def speedup(reference_seconds: float, model_seconds: float) -> float:
    """Ratio of wall times (reference / model)."""
    return float(reference_seconds) / float(model_seconds)
