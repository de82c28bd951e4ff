"""Damped Newton's method with backtracking, shared by the steady states and the consistent initial values."""

from __future__ import annotations

import numpy as np

from ..errors import SolverError
from .integrate import StepRejected

__all__ = ["damped_newton"]


def damped_newton(residual, solve, y, unknowns, *, tol: float, max_iterations: int, what: str):
    """Newton's method with backtracking on the max-norm of the residual.

    Parameters
    ----------
    residual : callable y -> ndarray
        Residual of the equations (may raise ``StepRejected`` for non-physical states).
    solve : callable (y, r) -> dx
        Solution of J(y) dx = r for the unknowns.
    y : ndarray
        Full state; only ``y[unknowns]`` is changed.
    tol : float
        Convergence tolerance on max|residual|; Newton also stops when its update reaches round-off.

    Returns
    -------
    y, residual_norm, iterations
    """
    y = np.array(y, dtype=float)
    res = residual(y)
    rn = float(np.max(np.abs(res)))
    it = 0
    step = np.inf
    while rn > tol and step > 1e-13 * max(1.0, float(np.max(np.abs(y)))):
        if it >= max_iterations:
            raise SolverError(f"{what} did not converge in {max_iterations} iterations (residual {rn:.3e})")
        dx = solve(y, -res)
        lam = 1.0
        while True:
            y_new = y.copy()
            y_new[unknowns] += lam * dx
            try:
                r_new = residual(y_new)
                rn_new = float(np.max(np.abs(r_new)))
            except StepRejected:
                rn_new = np.inf
            if rn_new < (1.0 - 1e-4 * lam) * rn or lam < 1e-3:
                break
            lam *= 0.5
        if not np.isfinite(rn_new):
            raise SolverError(f"{what} left the physical domain (rotor contact)")
        step = lam * float(np.max(np.abs(dx)))
        y, res, rn = y_new, r_new, rn_new
        it += 1
    return y, rn, it
