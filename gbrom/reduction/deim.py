"""Empirical interpolation: selection of sampling indices and (gappy) interpolation in a basis.

Given a basis ``U`` of shape ``(n, m)`` of a space in which a vector ``f`` of length ``n`` is well
approximated, empirical interpolation picks a small set of ``m + p`` indices (rows) ``P`` and
approximates

    f  ~  U c,      c = (P^T U)^+ P^T f,

so that only the entries ``f[indices]`` are needed.  For ``p = 0`` this is interpolation (DEIM); for
``p > 0`` it is the least-squares fit of gappy POD.  For orthonormal ``U`` the error obeys

    ||f - U c||_2  <=  ||(P^T U)^+||_2  ||(I - U U^T) f||_2,

and ``||(P^T U)^+||_2 = 1 / sigma_min(P^T U)`` is reported as ``info["condition"]``.

Selection methods (all with the signature ``method(basis, oversampling=0) -> (indices, basis, info)``):

* :func:`deim` -- greedy DEIM of Chaturantabut & Sorensen, "Nonlinear model reduction via discrete
  empirical interpolation", SIAM J. Sci. Comput. 32(5):2737-2764, 2010 (Algorithm 1).
* :func:`qdeim` -- Q-DEIM of Drmač & Gugercin, "A new selection operator for the discrete empirical
  interpolation method -- improved a priori error bound and extensions", SIAM J. Sci. Comput.
  38(2):A631-A648, 2016: the first ``m`` pivots of a column-pivoted QR factorisation of ``U^T``.

Oversampling (``p > 0`` extra indices) uses the greedy "GappyPOD+E" (eigenvector-based) selection of
Peherstorfer, Drmač & Gugercin, "Stability of discrete empirical interpolation and gappy proper orthogonal
decomposition with randomized and deterministic sampling points", SIAM J. Sci. Comput. 42(5):A2837-A2864,
2020: each new index maximises a lower bound of the increase of ``sigma_min(P^T U)^2`` obtained from the
eigenvalue perturbation of a rank-one update, see :func:`oversample_gpode`.  Adding rows never decreases
``sigma_min``, so oversampling never worsens the error constant.

Nothing in this module knows about the physics the vectors come from.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from .pod import thin_svd

__all__ = [
    "SELECTION_METHODS",
    "EmpiricalInterpolation",
    "SelectionMethod",
    "deim",
    "oversample_gpode",
    "qdeim",
    "sampled_pseudoinverse",
]

SelectionMethod = Callable[..., tuple[np.ndarray, np.ndarray, dict[str, Any]]]

_EPS = np.finfo(float).eps


# ----------------------------------------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------------------------------------
def _check_basis(basis: np.ndarray) -> np.ndarray:
    U = np.asarray(basis, dtype=float)
    if U.ndim != 2:
        raise ValueError(f"basis must be a 2-D array of shape (n, m), got ndim={U.ndim}")
    n, m = U.shape
    if m < 1 or n < 1:
        raise ValueError(f"basis must have n >= 1 rows and m >= 1 columns, got shape {U.shape}")
    if m > n:
        raise ValueError(f"basis must have at most n = {n} columns, got m = {m}")
    if not np.all(np.isfinite(U)):
        raise ValueError("basis must contain only finite values")
    return U


def _check_oversampling(oversampling: int, n: int, m: int) -> int:
    if isinstance(oversampling, bool) or not isinstance(oversampling, int | np.integer):
        raise ValueError(f"oversampling must be an integer in [0, {n - m}], got {oversampling!r}")
    if not 0 <= oversampling <= n - m:
        raise ValueError(f"oversampling must be in [0, {n - m}], got {oversampling}")
    return int(oversampling)


def _check_indices(indices: np.ndarray, n: int, name: str = "indices") -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 1:
        raise ValueError(f"{name} must be a 1-D integer array, got ndim={idx.ndim}")
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"{name} must have an integer dtype, got {idx.dtype}")
    idx = idx.astype(np.intp)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{name} must be in [0, {n - 1}], got values in [{idx.min()}, {idx.max()}]")
    if np.unique(idx).size != idx.size:
        raise ValueError(f"{name} must be distinct")
    return idx


def _smallest_singular_value(A: np.ndarray) -> float:
    s = scipy.linalg.svdvals(A, check_finite=False)
    return float(s[-1]) if s.size else 0.0


def _condition(U: np.ndarray, idx: np.ndarray) -> float:
    """``||(P^T U)^+||_2 = 1 / sigma_min(U[idx])`` (``inf`` when singular)."""
    smin = _smallest_singular_value(U[idx])
    return float(np.inf) if smin == 0.0 else 1.0 / smin


# ----------------------------------------------------------------------------------------------------------
# oversampling
# ----------------------------------------------------------------------------------------------------------
def oversample_gpode(basis: np.ndarray, indices: np.ndarray, oversampling: int) -> np.ndarray:
    """Append ``oversampling`` indices with the greedy GappyPOD+E selection.

    Reference: Peherstorfer, Drmač & Gugercin, SIAM J. Sci. Comput. 42(5):A2837-A2864, 2020 (the
    "GappyPOD+E" greedy, the authors' ``gpode.m``).  With the current sampled basis
    ``U[idx] = Z S W^T`` (thin SVD, ``s_1 >= ... >= s_m``), adding row ``z = U[i]`` turns the Gram
    matrix ``W S^2 W^T`` into ``W (S^2 + zb zb^T) W^T`` with ``zb = W^T z``.  A lower bound on the
    increase of the smallest eigenvalue is

        r_i = ((g + |zb|^2) - sqrt((g + |zb|^2)^2 - 4 g zb_m^2)) / 2,   g = s_{m-1}^2 - s_m^2,

    evaluated here in the cancellation-free form ``2 g zb_m^2 / ((g + |zb|^2) + sqrt(...))``; the
    unselected row with the largest ``r_i`` is appended.  For ``m = 1`` (no gap, ``g -> inf``) the bound
    is the exact increase ``zb_1^2``; when the gap vanishes numerically (``g <= 8 eps s_1^2``) the bound
    is uninformative and ``zb_m^2`` (the ODEIM criterion of the same paper) is maximised instead.

    Parameters
    ----------
    basis : ndarray, shape (n, m)
    indices : ndarray of int, shape (q,)
        Already selected distinct indices, ``q >= m`` (e.g. from DEIM or Q-DEIM).
    oversampling : int
        Number of indices to add, in ``[0, n - q]``.

    Returns
    -------
    ndarray of int, shape (q + oversampling,)
        ``indices`` followed by the new ones.
    """
    U = _check_basis(basis)
    n, m = U.shape
    idx = _check_indices(indices, n)
    if idx.size < m:
        raise ValueError(f"indices must contain at least m = {m} entries, got {idx.size}")
    if isinstance(oversampling, bool) or not isinstance(oversampling, int | np.integer):
        raise ValueError(f"oversampling must be an integer in [0, {n - idx.size}], got {oversampling!r}")
    if not 0 <= oversampling <= n - idx.size:
        raise ValueError(f"oversampling must be in [0, {n - idx.size}], got {oversampling}")
    selected = np.zeros(n, dtype=bool)
    selected[idx] = True
    out = list(idx)
    row_norm2 = np.einsum("ij,ij->i", U, U)  # |zb|^2 = |z|^2 since W is orthogonal
    for _ in range(int(oversampling)):
        _, s, Wt = thin_svd(U[np.asarray(out)])
        zb_last2 = (U @ Wt[-1]) ** 2
        if m == 1:
            score = zb_last2
        else:
            g = s[-2] ** 2 - s[-1] ** 2
            if g <= 8.0 * _EPS * s[0] ** 2:
                score = zb_last2
            else:
                a = g + row_norm2
                score = 2.0 * g * zb_last2 / (a + np.sqrt(np.maximum(a * a - 4.0 * g * zb_last2, 0.0)))
        score = np.where(selected, -np.inf, score)
        new = int(np.argmax(score))
        selected[new] = True
        out.append(new)
    return np.asarray(out, dtype=np.intp)


def _finish(
    U: np.ndarray, idx: np.ndarray, oversampling: int, info: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    if oversampling:
        info["condition_without_oversampling"] = _condition(U, idx)
        idx = oversample_gpode(U, idx, oversampling)
        info["oversampling_method"] = "gpode (Peherstorfer, Drmac & Gugercin 2020)"
    info["oversampling"] = oversampling
    info["condition"] = _condition(U, idx)
    return idx, U, info


# ----------------------------------------------------------------------------------------------------------
# selection methods
# ----------------------------------------------------------------------------------------------------------
def deim(basis: np.ndarray, oversampling: int = 0) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Greedy DEIM index selection (Chaturantabut & Sorensen 2010, Algorithm 1).

    ``idx_1 = argmax |u_1|``; for ``l = 2..m`` the residual ``r = u_l - U_{l-1} (P^T U_{l-1})^{-1} P^T u_l``
    of interpolating column ``l`` at the current indices is formed (vectorised over ``n``) and
    ``idx_l = argmax |r|``.  Ties are broken by the smallest index.  Oversampling indices, if any, are
    appended with :func:`oversample_gpode`.

    Parameters
    ----------
    basis : ndarray, shape (n, m)
        Basis with linearly independent columns (typically orthonormal POD modes); the column order
        matters.
    oversampling : int, default 0
        Number ``p`` of extra indices, in ``[0, n - m]``.

    Returns
    -------
    indices : ndarray of int, shape (m + p,)
        Distinct indices in ``[0, n)``.
    basis : ndarray, shape (n, m)
        The input basis (as a float array).
    info : dict
        ``"method"`` (``"deim"``), ``"residual_max"`` (ndarray (m,), ``max |r|`` at each step; the first
        entry is ``max |u_1|``), ``"condition"`` (``||(P^T U)^+||_2``), ``"oversampling"`` and, when
        ``p > 0``, ``"condition_without_oversampling"`` and ``"oversampling_method"``.

    Raises
    ------
    ValueError
        Bad shape, non-finite entries, numerically dependent columns, or ``oversampling`` out of range.
    """
    U = _check_basis(basis)
    n, m = U.shape
    p = _check_oversampling(oversampling, n, m)
    scale = float(np.max(np.abs(U)))
    if scale == 0.0:
        raise ValueError("basis must have linearly independent columns, got a zero column")
    idx = np.empty(m, dtype=np.intp)
    res_max = np.empty(m)
    r = np.abs(U[:, 0])
    idx[0] = int(np.argmax(r))
    res_max[0] = r[idx[0]]
    tol = 100.0 * n * _EPS * scale
    if res_max[0] <= tol:
        raise ValueError("basis must have linearly independent columns: column 0 is numerically zero")
    for l in range(1, m):
        sel = idx[:l]
        c = scipy.linalg.solve(U[sel, :l], U[sel, l], check_finite=False)
        r = U[:, l] - U[:, :l] @ c
        r[sel] = 0.0  # exactly zero in exact arithmetic; never re-select an index
        j = int(np.argmax(np.abs(r)))
        res_max[l] = abs(r[j])
        if res_max[l] <= tol:
            raise ValueError(
                f"basis must have linearly independent columns: DEIM residual of column {l} is "
                f"numerically zero ({res_max[l]:.3e})"
            )
        idx[l] = j
    info: dict[str, Any] = {"method": "deim", "residual_max": res_max}
    return _finish(U, idx, p, info)


def qdeim(basis: np.ndarray, oversampling: int = 0) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Q-DEIM index selection (Drmač & Gugercin 2016).

    The indices are the first ``m`` column pivots of the column-pivoted (Businger--Golub) QR
    factorisation ``U^T Pi = Q R`` computed by LAPACK ``geqp3``.  The resulting error constant satisfies
    ``||(P^T U)^{-1}||_2 <= sqrt(n - m + 1) O(2^m)`` for orthonormal ``U`` and is usually much smaller.
    Oversampling indices, if any, are appended with :func:`oversample_gpode`.

    The selection depends only on the subspace ``range(U)``, not on the orthonormal representative: with
    ``U -> U Q`` (``Q`` orthogonal) the pivoted column norms of ``(U Q)^T = Q^T U^T`` are unchanged, so
    in exact arithmetic the pivot sequence is identical (apart from ties).

    Parameters
    ----------
    basis : ndarray, shape (n, m)
        Basis with linearly independent columns (typically orthonormal).
    oversampling : int, default 0
        Number ``p`` of extra indices, in ``[0, n - m]``.

    Returns
    -------
    indices : ndarray of int, shape (m + p,)
    basis : ndarray, shape (n, m)
        The input basis (as a float array).
    info : dict
        ``"method"`` (``"qdeim"``), ``"r_diagonal"`` (ndarray (m,), ``|R_ii|``), ``"condition"``,
        ``"oversampling"`` and, when ``p > 0``, ``"condition_without_oversampling"`` and
        ``"oversampling_method"``.
    """
    U = _check_basis(basis)
    n, m = U.shape
    p = _check_oversampling(oversampling, n, m)
    R, piv = scipy.linalg.qr(U.T, mode="r", pivoting=True, check_finite=False)
    rdiag = np.abs(np.diag(R[:, :m]))
    if rdiag[0] == 0.0 or rdiag[-1] <= 100.0 * n * _EPS * rdiag[0]:
        raise ValueError(
            "basis must have linearly independent columns: pivoted QR of basis.T is numerically "
            f"rank deficient (|R_mm| / |R_11| = {rdiag[-1] / max(rdiag[0], np.finfo(float).tiny):.3e})"
        )
    idx = np.asarray(piv[:m], dtype=np.intp)
    info: dict[str, Any] = {"method": "qdeim", "r_diagonal": rdiag}
    return _finish(U, idx, p, info)


SELECTION_METHODS: dict[str, SelectionMethod] = {"deim": deim, "qdeim": qdeim}


# ----------------------------------------------------------------------------------------------------------
# interpolation operator
# ----------------------------------------------------------------------------------------------------------
def sampled_pseudoinverse(basis: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Pseudo-inverse ``(P^T U)^+`` of the sampled basis ``U[indices]``.

    Parameters
    ----------
    basis : ndarray, shape (n, m)
    indices : ndarray of int, shape (q,), q >= m
        Distinct indices in ``[0, n)``.

    Returns
    -------
    ndarray, shape (m, q)

    Raises
    ------
    ValueError
        If ``U[indices]`` is numerically rank deficient (``sigma_min <= q * eps * sigma_max``).
    """
    U = _check_basis(basis)
    n, m = U.shape
    idx = _check_indices(indices, n)
    if idx.size < m:
        raise ValueError(f"indices must contain at least m = {m} entries, got {idx.size}")
    W, s, Vt = thin_svd(U[idx])
    if s[0] == 0.0 or s[-1] <= max(idx.size, m) * _EPS * s[0]:
        raise ValueError(
            "sampled basis U[indices] is numerically rank deficient "
            f"(sigma_min / sigma_max = {s[-1] / s[0] if s[0] else 0.0:.3e}); choose other indices"
        )
    return (Vt.T / s) @ W.T


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class EmpiricalInterpolation:
    """Empirical (DEIM / gappy POD) interpolation operator ``f -> U (P^T U)^+ f[indices]``.

    Build it with :meth:`from_basis` (selects the indices) or :meth:`from_indices`.

    Attributes
    ----------
    indices : ndarray of int, shape (q,)
        Sampling indices, ``q = m + p``.
    basis : ndarray, shape (n, m)
    sampled_pinv : ndarray, shape (m, q)
        ``(P^T U)^+``; for ``q = m`` this is ``(P^T U)^{-1}``.
    info : dict
        Diagnostics of the selection method (at least ``"method"`` and ``"condition"``).
    """

    indices: np.ndarray
    basis: np.ndarray
    sampled_pinv: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_basis(
        cls,
        basis: np.ndarray,
        method: str | SelectionMethod = "qdeim",
        oversampling: int = 0,
    ) -> EmpiricalInterpolation:
        """Select indices with ``method`` and build the interpolation operator.

        Parameters
        ----------
        basis : ndarray, shape (n, m)
        method : str or callable, default "qdeim"
            A key of :data:`SELECTION_METHODS` (``"deim"``, ``"qdeim"``) or a callable with the signature
            ``method(basis, oversampling=0) -> (indices, basis, info)``.
        oversampling : int, default 0
            Extra indices ``p`` in ``[0, n - m]`` (least-squares / gappy POD when ``p > 0``).
        """
        if isinstance(method, str):
            if method not in SELECTION_METHODS:
                raise ValueError(f"method must be one of {sorted(SELECTION_METHODS)}, got {method!r}")
            func = SELECTION_METHODS[method]
        elif callable(method):
            func = method
        else:
            raise ValueError(f"method must be one of {sorted(SELECTION_METHODS)} or a callable, got {method!r}")
        idx, U, info = func(basis, oversampling=oversampling)
        return cls.from_indices(U, idx, info=info)

    @classmethod
    def from_indices(
        cls, basis: np.ndarray, indices: np.ndarray, info: dict[str, Any] | None = None
    ) -> EmpiricalInterpolation:
        """Build the operator for given distinct ``indices`` (at least ``m`` of them).

        Parameters
        ----------
        basis : ndarray, shape (n, m)
        indices : ndarray of int, shape (q,), q >= m
        info : dict, optional
            Diagnostics to keep; ``"method"`` defaults to ``"given"`` and ``"condition"`` is (re)computed.
        """
        U = _check_basis(basis)
        idx = _check_indices(indices, U.shape[0])
        pinv = sampled_pseudoinverse(U, idx)
        meta = dict(info or {})
        meta.setdefault("method", "given")
        meta["condition"] = float(np.linalg.norm(pinv, 2))
        return cls(indices=_frozen(idx), basis=_frozen(U), sampled_pinv=_frozen(pinv), info=meta)

    # --- sizes ---------------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Full vector length ``n``."""
        return int(self.basis.shape[0])

    @property
    def m(self) -> int:
        """Basis dimension ``m``."""
        return int(self.basis.shape[1])

    @property
    def n_samples(self) -> int:
        """Number of sampling indices ``q = m + p``."""
        return int(self.indices.size)

    # --- evaluation ----------------------------------------------------------------------------------
    def coefficients(self, sampled_values: np.ndarray) -> np.ndarray:
        """Coefficients ``c = (P^T U)^+ f[indices]``.

        Parameters
        ----------
        sampled_values : ndarray, shape (q,) or (q, k)
            Values at :attr:`indices` (columns for several vectors).

        Returns
        -------
        ndarray, shape (m,) or (m, k)
        """
        f = np.asarray(sampled_values, dtype=float)
        if f.ndim not in (1, 2) or f.shape[0] != self.n_samples:
            raise ValueError(
                f"sampled_values must have shape ({self.n_samples},) or ({self.n_samples}, k), got {f.shape}"
            )
        return self.sampled_pinv @ f

    def reconstruct(self, sampled_values: np.ndarray) -> np.ndarray:
        """Approximation ``U (P^T U)^+ f[indices]`` of the full vector(s).

        Parameters
        ----------
        sampled_values : ndarray, shape (q,) or (q, k)

        Returns
        -------
        ndarray, shape (n,) or (n, k)
        """
        return self.basis @ self.coefficients(sampled_values)

    def approximate(self, full_vector: np.ndarray) -> np.ndarray:
        """Sample ``full_vector`` at :attr:`indices` and reconstruct.

        Parameters
        ----------
        full_vector : ndarray, shape (n,) or (n, k)

        Returns
        -------
        ndarray, shape (n,) or (n, k)
        """
        f = np.asarray(full_vector, dtype=float)
        if f.ndim not in (1, 2) or f.shape[0] != self.n:
            raise ValueError(f"full_vector must have shape ({self.n},) or ({self.n}, k), got {f.shape}")
        return self.reconstruct(f[self.indices])

    def error_bound_constant(self) -> float:
        """Constant ``C`` of ``||f - approximate(f)||_2 <= C min_c ||f - U c||_2``.

        ``C = ||U (P^T U)^+||_2`` (the norm of the oblique projector ``U (P^T U)^+ P^T``), which equals
        ``||(P^T U)^+||_2 = info["condition"]`` for an orthonormal basis.

        Returns
        -------
        float
        """
        Rfac = scipy.linalg.qr(self.basis, mode="r", check_finite=False)[0][: self.m]
        return float(np.linalg.norm(Rfac @ self.sampled_pinv, 2))
