"""Energy-conserving sampling and weighting (ECSW, Farhat et al.): sparse non-negative weights of a sum of columns.

A reduced quantity that is a sum over many mesh entities, b = Σ_n c_n (c_n ∈ ℝ^M one column per entity, stacked
over training states), is replaced by a weighted sum over a small subset S, Σ_{n∈S} ξ_n c_n with ξ_n > 0. The
weights solve the non-negative least-squares problem

    min_ξ ‖C ξ − b‖₂   subject to ξ >= 0,     stopped as soon as ‖C ξ − b‖₂ <= rtol ‖b‖₂,

by the Lawson–Hanson active-set method, adding one entity per outer iteration (the one with the largest gradient),
so that the support |S| grows only as far as the tolerance needs. Physics-free: the caller forms the columns.

The training matrix C has (states × M) rows and N columns; it is never stored. Only its Gram matrix CᵀC (N × N),
Cᵀb and bᵀb are accumulated block by block (:class:`GramAccumulator`), and the active-set method works on them
(the least-squares problems on the support are solved from the normal equations; the residual norm comes from
‖Cξ − b‖² = bᵀb − 2 ξᵀCᵀb + ξᵀ(CᵀC)ξ). The squared condition number of the normal equations is harmless at the
tolerances of interest (rtol >= 1e-6 relative).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..errors import ParameterError

__all__ = ["GramAccumulator", "NNLSResult", "sparse_nnls", "sparse_nnls_gram"]


class GramAccumulator:
    """Accumulates CᵀC, Cᵀb and bᵀb over row blocks of C and b.

    Parameters
    ----------
    n_columns : int
        Number of columns N of C (candidate entities).
    """

    def __init__(self, n_columns: int):
        if not isinstance(n_columns, (int, np.integer)) or n_columns < 1:
            raise ParameterError(f"n_columns must be an integer >= 1, got {n_columns!r}")
        self.gram = np.zeros((n_columns, n_columns))
        self.rhs = np.zeros(n_columns)
        self.target_norm2 = 0.0
        self.rows = 0

    def add(self, C: np.ndarray, b: np.ndarray) -> None:
        """Add a row block: C (rows, N), b (rows,)."""
        C = np.asarray(C, dtype=float)
        b = np.asarray(b, dtype=float)
        if C.ndim != 2 or C.shape[1] != self.rhs.size or b.shape != (C.shape[0],):
            raise ParameterError(f"C must be (rows, {self.rhs.size}) and b (rows,), got {C.shape} and {b.shape}")
        self.gram += C.T @ C
        self.rhs += C.T @ b
        self.target_norm2 += float(b @ b)
        self.rows += C.shape[0]


@dataclass
class NNLSResult:
    """Sparse non-negative weights.

    Attributes
    ----------
    indices : ndarray of int
        The support S (sorted).
    weights : ndarray
        ξ_n > 0 on the support.
    residual : float
        ‖Cξ − b‖₂ / ‖b‖₂ reached.
    converged : bool
        True when the residual reached the tolerance.
    history : list of (int, float)
        (support size, relative residual) after each outer iteration.
    """

    indices: np.ndarray
    weights: np.ndarray
    residual: float
    converged: bool
    history: list = field(default_factory=list)


def _solve_support(G: np.ndarray, h: np.ndarray, P: list[int]) -> np.ndarray:
    A = G[np.ix_(P, P)]
    try:
        return sla.cho_solve(sla.cho_factor(A, lower=False, check_finite=False), h[P], check_finite=False)
    except (np.linalg.LinAlgError, sla.LinAlgError):
        return np.linalg.lstsq(A, h[P], rcond=None)[0]


def sparse_nnls_gram(
    gram: np.ndarray,
    rhs: np.ndarray,
    target_norm2: float,
    *,
    rtol: float,
    max_support: int | None = None,
) -> NNLSResult:
    """Lawson–Hanson NNLS on the normal equations, stopped at a relative residual ``rtol``.

    Parameters
    ----------
    gram : ndarray (N, N)
        CᵀC.
    rhs : ndarray (N,)
        Cᵀb.
    target_norm2 : float
        bᵀb (> 0).
    rtol : float
        Relative residual ‖Cξ − b‖/‖b‖ to reach, in (0, 1).
    max_support : int, optional
        Largest support (default N).

    Returns
    -------
    NNLSResult
    """
    G = np.asarray(gram, dtype=float)
    h = np.asarray(rhs, dtype=float)
    N = h.size
    if G.shape != (N, N):
        raise ParameterError(f"gram must be ({N}, {N}), got {G.shape}")
    if not (0.0 < rtol < 1.0):
        raise ParameterError(f"rtol must be in (0, 1), got {rtol!r}")
    if not target_norm2 > 0.0:
        raise ParameterError(f"target_norm2 must be > 0, got {target_norm2!r}")
    max_support = N if max_support is None else int(max_support)
    if not 1 <= max_support <= N:
        raise ParameterError(f"max_support must be in [1, {N}], got {max_support}")
    bb = float(target_norm2)
    x = np.zeros(N)
    P: list[int] = []
    history = []

    def residual(x):
        return float(np.sqrt(max(bb - 2.0 * x @ h + x @ (G @ x), 0.0) / bb))

    res = 1.0
    for _ in range(4 * N):
        if res <= rtol or len(P) >= max_support:
            break
        w = h - G @ x
        if P:
            w[P] = -np.inf
        j = int(np.argmax(w))
        if not w[j] > 0.0:
            break
        P.append(j)
        for _inner in range(len(P) + 1):
            z = _solve_support(G, h, P)
            if np.all(z > 0.0):
                x[:] = 0.0
                x[P] = z
                break
            xp = x[P]
            neg = z <= 0.0
            alpha = np.min(xp[neg] / (xp[neg] - z[neg]))
            xp = xp + alpha * (z - xp)
            keep = xp > 1e-14 * max(np.max(np.abs(xp)), 1e-300)
            x[:] = 0.0
            P = [p for p, k in zip(P, keep, strict=True) if k]
            x[P] = xp[keep]
            if not P:
                break
        res = residual(x)
        history.append((len(P), res))
    idx = np.array(sorted(P), dtype=np.int64)
    return NNLSResult(idx, x[idx].copy(), res, res <= rtol, history)


def sparse_nnls(C: np.ndarray, b: np.ndarray, *, rtol: float, max_support: int | None = None) -> NNLSResult:
    """:func:`sparse_nnls_gram` for an explicit matrix C (rows, N) and target b (rows,)."""
    acc = GramAccumulator(np.asarray(C).shape[1] if np.ndim(C) == 2 else 0)
    acc.add(C, b)
    return sparse_nnls_gram(acc.gram, acc.rhs, acc.target_norm2, rtol=rtol, max_support=max_support)
