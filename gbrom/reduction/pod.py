"""Proper orthogonal decomposition (POD) of a snapshot matrix.

The POD basis of a snapshot matrix ``X`` of shape ``(n, k)`` (``n`` degrees of freedom, ``k`` snapshots)
is the matrix of the leading left singular vectors of ``X`` (or of ``X - mean`` when centring).  The
rank is chosen either explicitly or as the smallest rank whose captured energy, the fraction
``sum(s[:r]**2) / sum(s**2)`` of the squared singular values ``s``, reaches a requested level.

Nothing in this module knows about the physics the snapshots come from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["PODResult", "pod", "thin_svd"]


def thin_svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin singular value decomposition ``a = u @ diag(s) @ vt``.

    LAPACK ``gesdd`` (divide and conquer) is tried first; if it fails to converge
    (:class:`numpy.linalg.LinAlgError`), the slower but more robust ``gesvd`` is used.

    Parameters
    ----------
    a : ndarray, shape (n, k)
        Finite matrix.

    Returns
    -------
    u : ndarray, shape (n, min(n, k))
        Left singular vectors (orthonormal columns).
    s : ndarray, shape (min(n, k),)
        Singular values, descending.
    vt : ndarray, shape (min(n, k), k)
        Right singular vectors (orthonormal rows).
    """
    try:
        return scipy.linalg.svd(a, full_matrices=False, lapack_driver="gesdd", check_finite=False)
    except np.linalg.LinAlgError:
        return scipy.linalg.svd(a, full_matrices=False, lapack_driver="gesvd", check_finite=False)


@dataclass(frozen=True, eq=False)
class PODResult:
    """Result of :func:`pod`.

    Attributes
    ----------
    basis : ndarray, shape (n, r)
        POD modes, orthonormal columns, ordered by decreasing singular value.
    singular_values : ndarray, shape (min(n, k),)
        All singular values of the (possibly centred) snapshot matrix, descending.
    rank : int
        Number of retained modes ``r``.
    energy : float
        Captured energy fraction ``sum(s[:r]**2) / sum(s**2)`` in (0, 1].
    mean : ndarray, shape (n,)
        Snapshot mean that was subtracted before the SVD (zeros when ``center=False``).
    """

    basis: np.ndarray
    singular_values: np.ndarray
    rank: int
    energy: float
    mean: np.ndarray

    @property
    def n(self) -> int:
        """Length ``n`` of the snapshot vectors."""
        return int(self.basis.shape[0])

    def _as_data(self, X: np.ndarray, name: str) -> tuple[np.ndarray, bool]:
        arr = np.asarray(X, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[0] != self.n:
            raise ValueError(f"{name} must have shape ({self.n},) or ({self.n}, k), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must contain only finite values")
        is_vector = arr.ndim == 1
        return (arr[:, None] if is_vector else arr), is_vector

    def project(self, X: np.ndarray) -> np.ndarray:
        """Coefficients of ``X`` in the POD basis, ``basis.T @ (X - mean)``.

        Parameters
        ----------
        X : ndarray, shape (n,) or (n, k)

        Returns
        -------
        ndarray, shape (r,) or (r, k)
        """
        arr, is_vector = self._as_data(X, "X")
        coef = self.basis.T @ (arr - self.mean[:, None])
        return coef[:, 0] if is_vector else coef

    def reconstruct(self, coefficients: np.ndarray) -> np.ndarray:
        """Vector(s) ``mean + basis @ coefficients``.

        Parameters
        ----------
        coefficients : ndarray, shape (r,) or (r, k)

        Returns
        -------
        ndarray, shape (n,) or (n, k)
        """
        coef = np.asarray(coefficients, dtype=float)
        if coef.ndim not in (1, 2) or coef.shape[0] != self.rank:
            raise ValueError(f"coefficients must have shape ({self.rank},) or ({self.rank}, k), got {coef.shape}")
        out = self.basis @ coef
        return out + (self.mean if coef.ndim == 1 else self.mean[:, None])

    def projection_error(self, X: np.ndarray) -> float:
        """Relative Frobenius error of the orthogonal projection of ``X`` onto the POD space.

        ``||Y - basis @ basis.T @ Y||_F / ||Y||_F`` with ``Y = X - mean`` (``mean`` is zero unless the
        POD was centred), so that ``projection_error(snapshots)**2 == 1 - energy`` up to round-off.
        Returns 0 when ``Y`` is zero.

        Parameters
        ----------
        X : ndarray, shape (n,) or (n, k)

        Returns
        -------
        float
            Relative error in [0, 1].
        """
        arr, _ = self._as_data(X, "X")
        Y = arr - self.mean[:, None]
        denom = float(np.linalg.norm(Y))
        if denom == 0.0:
            return 0.0
        R = Y - self.basis @ (self.basis.T @ Y)
        return float(np.linalg.norm(R)) / denom


def _numerical_rank(s: np.ndarray, shape: tuple[int, int]) -> int:
    """Rank with the ``numpy.linalg.matrix_rank`` tolerance ``max(shape) * eps * s[0]``."""
    tol = max(shape) * np.finfo(float).eps * s[0]
    return int(np.count_nonzero(s > tol))


def pod(
    snapshots: np.ndarray,
    rank: int | None = None,
    energy: float | None = None,
    center: bool = False,
) -> PODResult:
    """Proper orthogonal decomposition of a snapshot matrix.

    Parameters
    ----------
    snapshots : ndarray, shape (n, k)
        Snapshot matrix, one snapshot per column; finite and not identically zero (after centring).
    rank : int, optional
        Number of modes, in ``[1, min(n, k)]``.  Modes beyond the numerical rank are allowed; they are
        orthonormal but carry (numerically) zero energy.
    energy : float, optional
        Energy fraction in (0, 1]: the smallest rank ``r`` with
        ``sum(s[:r]**2) >= energy * sum(s**2)`` is taken (a slack of ``k * eps`` absorbs the round-off
        of the cumulative sum, so ``energy=1`` gives the numerical rank).
    center : bool, default False
        Subtract the snapshot mean (row mean) before the decomposition.

    When neither ``rank`` nor ``energy`` is given, the numerical rank is used
    (tolerance ``max(n, k) * eps * s[0]`` as in :func:`numpy.linalg.matrix_rank`).

    Returns
    -------
    PODResult

    Raises
    ------
    ValueError
        Bad shape, non-finite entries, zero snapshot matrix, both ``rank`` and ``energy`` given, or either
        out of range.
    """
    X = np.asarray(snapshots, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"snapshots must be a 2-D array of shape (n, k), got ndim={X.ndim}")
    n, k = X.shape
    if n == 0 or k == 0:
        raise ValueError(f"snapshots must have n >= 1 rows and k >= 1 columns, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("snapshots must contain only finite values")
    if rank is not None and energy is not None:
        raise ValueError("give at most one of rank and energy, got both")
    kmax = min(n, k)
    if rank is not None:
        if isinstance(rank, bool) or not isinstance(rank, int | np.integer):
            raise ValueError(f"rank must be an integer in [1, {kmax}], got {rank!r}")
        if not 1 <= rank <= kmax:
            raise ValueError(f"rank must be in [1, {kmax}], got {rank}")
    if energy is not None:
        energy = float(energy)
        if not (0.0 < energy <= 1.0):
            raise ValueError(f"energy must be in (0, 1], got {energy}")

    mean = X.mean(axis=1) if center else np.zeros(n)
    Y = X - mean[:, None] if center else X
    if not np.any(Y):
        what = "centred snapshots (all snapshots equal)" if center else "snapshots"
        raise ValueError(f"{what} are identically zero: no POD basis exists")

    U, s, _ = thin_svd(Y)
    s2 = s**2
    total = float(np.sum(s2))
    if total == 0.0:  # possible only for subnormal data whose squares underflow
        raise ValueError("snapshots are too small in magnitude: sum of squared singular values is zero")
    ratio = np.cumsum(s2) / total

    if rank is not None:
        r = int(rank)
    elif energy is not None:
        slack = k * np.finfo(float).eps
        r = int(np.searchsorted(ratio, energy - slack, side="left")) + 1
        r = min(r, kmax)
    else:
        r = max(_numerical_rank(s, (n, k)), 1)

    basis = np.ascontiguousarray(U[:, :r])
    for arr in (basis, s, mean):
        arr.setflags(write=False)
    return PODResult(basis=basis, singular_values=s, rank=r, energy=float(ratio[r - 1]), mean=mean)
