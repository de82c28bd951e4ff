"""Grassmann manifold tools for interpolating reduced bases between parameter points.

A point of the Grassmann manifold ``G(n, r)`` (the set of ``r``-dimensional subspaces of ``R^n``) is
represented by any matrix ``U`` of shape ``(n, r)`` with orthonormal columns; ``U`` and ``U Q`` (``Q``
orthogonal) represent the same point.  The tangent space at ``U`` is ``{Gamma : U^T Gamma = 0}``.

References
----------
* P.-A. Absil, R. Mahony, R. Sepulchre, "Riemannian geometry of Grassmann manifolds with a view on
  algorithmic computation", Acta Appl. Math. 80:199-220, 2004.
* D. Amsallem, C. Farhat, "Interpolation method for adapting reduced-order models and application to
  aeroelasticity", AIAA J. 46(7):1803-1813, 2008 (interpolation in the tangent space, ITSGM).
* R. Zimmermann, "Manifold interpolation", in Model Order Reduction, Vol. 1, De Gruyter, 2021
  (arXiv:1912.10573).
* T. Bendokat, R. Zimmermann, P.-A. Absil, "A Grassmann manifold handbook: basic geometry and
  computational aspects", Adv. Comput. Math. 50:6, 2024 (arXiv:2011.13699), Algorithm 5.3
  (Grassmann logarithm with Procrustes preprocessing).

Nothing in this module knows about the physics the bases come from.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg

from .pod import thin_svd

__all__ = [
    "DEFAULT_WARN_ANGLE",
    "GrassmannWarning",
    "grassmann_distance",
    "grassmann_exp",
    "grassmann_geodesic",
    "grassmann_log",
    "interpolate_subspace",
    "principal_angles",
    "procrustes_align",
    "procrustes_rotation",
]

#: Default angle (radians) above which :func:`interpolate_subspace` warns: ``0.9 * pi / 2``.
DEFAULT_WARN_ANGLE = 0.9 * np.pi / 2

#: Tolerance on ``||U^T U - I||_F`` for a matrix to count as having orthonormal columns.
ORTHONORMALITY_TOL = 1e-8


class GrassmannWarning(UserWarning):
    """Emitted when a Grassmann operation is ill-conditioned (principal angles close to pi/2)."""


# ----------------------------------------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------------------------------------
def _as_matrix(a: np.ndarray, name: str) -> np.ndarray:
    A = np.asarray(a, dtype=float)
    if A.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, r), got ndim={A.ndim}")
    if A.shape[0] < 1 or A.shape[1] < 1:
        raise ValueError(f"{name} must have n >= 1 rows and r >= 1 columns, got shape {A.shape}")
    if A.shape[1] > A.shape[0]:
        raise ValueError(f"{name} must have r <= n = {A.shape[0]} columns, got r = {A.shape[1]}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} must contain only finite values")
    return A


def _as_stiefel(a: np.ndarray, name: str) -> np.ndarray:
    U = _as_matrix(a, name)
    err = float(np.linalg.norm(U.T @ U - np.eye(U.shape[1])))
    if err > ORTHONORMALITY_TOL:
        raise ValueError(
            f"{name} must have orthonormal columns: ||{name}^T {name} - I||_F = {err:.3e} exceeds "
            f"{ORTHONORMALITY_TOL:.0e}"
        )
    return U


def _same_shape(A: np.ndarray, B: np.ndarray, a: str, b: str) -> None:
    if A.shape != B.shape:
        raise ValueError(f"{a} and {b} must have the same shape, got {A.shape} and {B.shape}")


def _project_out(U: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``(I - U U^T) X`` by classical Gram--Schmidt applied twice ("twice is enough")."""
    X = X - U @ (U.T @ X)
    return X - U @ (U.T @ X)


def _orthonormalize_close(A: np.ndarray) -> np.ndarray:
    """Q factor of ``A = Q R`` with ``diag(R) >= 0`` (so ``Q ~ A`` when ``A`` is nearly orthonormal)."""
    Q, R = scipy.linalg.qr(A, mode="economic", check_finite=False)
    sign = np.where(np.diag(R) < 0.0, -1.0, 1.0)
    return Q * sign


# ----------------------------------------------------------------------------------------------------------
# angles, Procrustes
# ----------------------------------------------------------------------------------------------------------
def principal_angles(U: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Principal angles between ``range(U)`` and ``range(W)``, ascending, in radians.

    The columns are first orthonormalised (QR).  With ``M = Q_U^T Q_W`` the cosines are the singular
    values of ``M`` and the sines those of ``Q_W - Q_U M`` (Björck & Golub 1973); each angle is
    ``arctan2(sin, cos)``, which is accurate both for small angles (where ``arccos`` is not) and for
    angles near pi/2 (where ``arcsin`` is not).

    Parameters
    ----------
    U : ndarray, shape (n, r1)
    W : ndarray, shape (n, r2)
        Full column rank.

    Returns
    -------
    ndarray, shape (min(r1, r2),)
        Angles in [0, pi/2], ascending.
    """
    A = _as_matrix(U, "U")
    B = _as_matrix(W, "W")
    if A.shape[0] != B.shape[0]:
        raise ValueError(f"U and W must have the same number of rows, got {A.shape[0]} and {B.shape[0]}")
    QA, RA = scipy.linalg.qr(A, mode="economic", check_finite=False)
    QB, RB = scipy.linalg.qr(B, mode="economic", check_finite=False)
    for R, name in ((RA, "U"), (RB, "W")):
        d = np.abs(np.diag(R))
        if d.max() == 0.0 or d.min() <= max(R.shape) * 100.0 * np.finfo(float).eps * d.max():
            raise ValueError(f"{name} must have full column rank")
    if QA.shape[1] < QB.shape[1]:
        QA, QB = QB, QA
    M = QA.T @ QB
    cos = np.clip(scipy.linalg.svdvals(M, check_finite=False), 0.0, 1.0)  # descending
    sin = np.clip(scipy.linalg.svdvals(QB - QA @ M, check_finite=False), 0.0, 1.0)  # descending
    q = QB.shape[1]
    sin_ascending = np.zeros(q)
    sin_ascending[q - sin.size :] = sin[::-1]
    return np.arctan2(sin_ascending, cos[:q])


def grassmann_distance(U: np.ndarray, W: np.ndarray) -> float:
    """Riemannian (arc-length) distance ``||theta||_2`` of the principal angles.

    Parameters
    ----------
    U, W : ndarray, shape (n, r)

    Returns
    -------
    float
    """
    return float(np.linalg.norm(principal_angles(U, W)))


def procrustes_rotation(reference: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Orthogonal ``Q = argmin_{Q^T Q = I} ||U Q - reference||_F`` (orthogonal Procrustes problem).

    With the SVD ``U^T reference = A S B^T`` the minimiser is ``Q = A B^T`` (Schönemann 1966).

    Parameters
    ----------
    reference : ndarray, shape (n, r)
    U : ndarray, shape (n, r)

    Returns
    -------
    ndarray, shape (r, r)
        Orthogonal matrix.
    """
    ref = _as_matrix(reference, "reference")
    A = _as_matrix(U, "U")
    _same_shape(ref, A, "reference", "U")
    L, _, Rt = thin_svd(A.T @ ref)
    return L @ Rt


def procrustes_align(reference: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Representative ``U Q`` of ``range(U)`` closest to ``reference`` (see :func:`procrustes_rotation`).

    Parameters
    ----------
    reference : ndarray, shape (n, r)
    U : ndarray, shape (n, r)

    Returns
    -------
    ndarray, shape (n, r)
        ``U @ Q``; orthonormal if ``U`` is.
    """
    return np.asarray(U, dtype=float) @ procrustes_rotation(reference, U)


# ----------------------------------------------------------------------------------------------------------
# exponential and logarithm
# ----------------------------------------------------------------------------------------------------------
def _theta_over_sin(c: np.ndarray) -> np.ndarray:
    """``theta / sin(theta)`` as a function of ``c = cos(theta)`` in [0, 1] (Lipschitz, in [1, pi/2])."""
    c = np.clip(c, 0.0, 1.0)
    theta = np.arccos(c)
    s = np.sqrt((1.0 - c) * (1.0 + c))
    return np.divide(theta, s, out=np.ones_like(c), where=s > 0.0)


def _log_and_angles(U0: np.ndarray, U1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grassmann logarithm and the principal angles (descending) between U0 and U1 (validated)."""
    # Procrustes preprocessing: U1^T U0 = Psi S R^T, U1* = U1 Psi R^T, so that C = U0^T U1* = R S R^T
    # is symmetric positive semi-definite (S = cos(theta)).
    Psi, S, Rt = thin_svd(U1.T @ U0)
    U1s = U1 @ (Psi @ Rt)
    H = _project_out(U0, U1s)  # = Q sin(theta) R^T
    HR = H @ Rt.T
    # Gamma = Q theta R^T = H R diag(theta / sin(theta)) R^T; no inverse, no arcsin of values near 1.
    Gamma = (HR * _theta_over_sin(S)) @ Rt
    Gamma = _project_out(U0, Gamma)
    angles = np.arctan2(np.linalg.norm(HR, axis=0), np.clip(S, 0.0, 1.0))
    return Gamma, angles


def grassmann_log(U0: np.ndarray, U1: np.ndarray) -> np.ndarray:
    """Riemannian logarithm ``Log_{U0}(U1)`` on the Grassmann manifold.

    Algorithm: the Procrustes-preprocessed logarithm of Zimmermann (2021) / Bendokat, Zimmermann & Absil
    (2024, Algorithm 5.3), which avoids the inverse ``(U0^T U1)^{-1}`` of the textbook formula
    ``(I - U0 U0^T) U1 (U0^T U1)^{-1} = Q tan(Theta) R^T``, ``Gamma = Q Theta R^T``:

    1. SVD ``U1^T U0 = Psi S R^T`` and Procrustes alignment ``U1* = U1 Psi R^T``; then
       ``U0^T U1* = R cos(Theta) R^T`` (``S = cos Theta``) and ``(I - U0 U0^T) U1* = Q sin(Theta) R^T``.
    2. ``Gamma = (I - U0 U0^T) U1* R diag(theta_i / sin theta_i) R^T = Q Theta R^T``.

    Step 2 replaces the second SVD and the ``arcsin`` of Algorithm 5.3 by the function
    ``theta / sin(theta)`` of ``cos(theta)``, which is Lipschitz on [0, 1]; hence the result is accurate
    for small angles and remains defined (one of the minimal geodesics) on the cut locus, where a
    principal angle equals pi/2 and the logarithm is not unique.  The logarithm is ill-conditioned as
    angles approach pi/2.  The result does not depend on the representative of ``U1``; with
    ``U0 -> U0 Q`` it transforms as ``Gamma -> Gamma Q``.

    Parameters
    ----------
    U0 : ndarray, shape (n, r)
        Base point, orthonormal columns.
    U1 : ndarray, shape (n, r)
        Target point, orthonormal columns.

    Returns
    -------
    ndarray, shape (n, r)
        Tangent vector ``Gamma`` at ``U0`` (``U0^T Gamma = 0``) with ``Exp_{U0}(Gamma) = range(U1)``;
        its singular values are the principal angles between ``U0`` and ``U1``.
    """
    A = _as_stiefel(U0, "U0")
    B = _as_stiefel(U1, "U1")
    _same_shape(A, B, "U0", "U1")
    return _log_and_angles(A, B)[0]


def grassmann_exp(U0: np.ndarray, Gamma: np.ndarray) -> np.ndarray:
    """Riemannian exponential ``Exp_{U0}(Gamma)`` on the Grassmann manifold.

    With the thin SVD ``Gamma = Q S V^T``: ``U = U0 V cos(S) V^T + Q sin(S) V^T``, followed by a QR
    re-orthonormalisation (with ``diag(R) >= 0``, so the representative is kept up to round-off).

    Parameters
    ----------
    U0 : ndarray, shape (n, r)
        Base point, orthonormal columns.
    Gamma : ndarray, shape (n, r)
        Tangent vector at ``U0``: ``||U0^T Gamma||_F <= 1e-8 * max(1, ||Gamma||_F)``.

    Returns
    -------
    ndarray, shape (n, r)
        Orthonormal basis of the end point of the geodesic ``t -> Exp_{U0}(t Gamma)`` at ``t = 1``.
    """
    A = _as_stiefel(U0, "U0")
    G = np.asarray(Gamma, dtype=float)
    if G.shape != A.shape:
        raise ValueError(f"Gamma must have the shape of U0 {A.shape}, got {G.shape}")
    if not np.all(np.isfinite(G)):
        raise ValueError("Gamma must contain only finite values")
    gnorm = float(np.linalg.norm(G))
    off = float(np.linalg.norm(A.T @ G))
    if off > ORTHONORMALITY_TOL * max(1.0, gnorm):
        raise ValueError(f"Gamma must be tangent at U0 (U0^T Gamma = 0), got ||U0^T Gamma||_F = {off:.3e}")
    if gnorm == 0.0:
        return A.copy()
    Q, s, Vt = thin_svd(G)
    U = ((A @ Vt.T) * np.cos(s) + Q * np.sin(s)) @ Vt
    return _orthonormalize_close(U)


def grassmann_geodesic(U0: np.ndarray, U1: np.ndarray, t: float) -> np.ndarray:
    """Point ``Exp_{U0}(t Log_{U0}(U1))`` of the geodesic from ``U0`` (t=0) to ``U1`` (t=1).

    Parameters
    ----------
    U0, U1 : ndarray, shape (n, r)
        Orthonormal columns.
    t : float
        Curve parameter (any finite real).

    Returns
    -------
    ndarray, shape (n, r)
    """
    t = float(t)
    if not np.isfinite(t):
        raise ValueError(f"t must be finite, got {t}")
    return grassmann_exp(U0, t * grassmann_log(U0, U1))


# ----------------------------------------------------------------------------------------------------------
# interpolation in the tangent space
# ----------------------------------------------------------------------------------------------------------
def interpolate_subspace(
    bases: Sequence[np.ndarray] | np.ndarray,
    weights: Sequence[float] | np.ndarray,
    reference: int = 0,
    warn_angle: float = DEFAULT_WARN_ANGLE,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Interpolate subspaces in the tangent space at a reference point (ITSGM, Amsallem & Farhat 2008).

    ``U = Exp_{U_ref}( sum_i w_i Log_{U_ref}(U_i) )``.  The result depends only on the subspaces, not on
    the orthonormal representatives ``U_i``.  Bases with zero weight are not mapped (they do not affect
    the result) and do not trigger the warning.

    Parameters
    ----------
    bases : sequence of ndarray, each shape (n, r), or ndarray, shape (q, n, r)
        Orthonormal bases at the interpolation nodes.
    weights : array_like, shape (q,)
        Interpolation weights (e.g. from :func:`~gbrom.reduction.parameter_grid.tensor_grid_weights`), summing to 1
        within ``1e-8 * max(1, sum |w|)``; they may be negative (Lagrange weights, extrapolation).
    reference : int, default 0
        Index in ``[0, q)`` of the basis whose tangent space is used.
    warn_angle : float, default ``0.9 * pi / 2``
        In (0, pi/2].  A :class:`GrassmannWarning` is emitted when the largest principal angle between
        the reference and a basis with non-zero weight exceeds it (the logarithm is ill-conditioned near
        pi/2, and undefined at pi/2).
    return_info : bool, default False
        Also return a diagnostics dict.

    Returns
    -------
    U : ndarray, shape (n, r)
        Orthonormal basis of the interpolated subspace.
    info : dict, only if ``return_info``
        ``"max_angles"`` (ndarray (q,), largest principal angle between the reference and each basis),
        ``"reference"`` (int), ``"tangent_norm"`` (Frobenius norm of the combined tangent vector).
    """
    if isinstance(bases, np.ndarray) and bases.ndim != 3:
        raise ValueError(f"bases must be a sequence of (n, r) arrays or a (q, n, r) array, got ndim={bases.ndim}")
    mats = [_as_stiefel(b, f"bases[{i}]") for i, b in enumerate(bases)]
    q = len(mats)
    if q == 0:
        raise ValueError("bases must contain at least one basis, got none")
    for i, M in enumerate(mats[1:], start=1):
        _same_shape(mats[0], M, "bases[0]", f"bases[{i}]")
    w = np.asarray(weights, dtype=float)
    if w.shape != (q,):
        raise ValueError(f"weights must have shape ({q},) (one per basis), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must contain only finite values")
    tol = 1e-8 * max(1.0, float(np.sum(np.abs(w))))
    if abs(float(np.sum(w)) - 1.0) > tol:
        raise ValueError(f"weights must sum to 1 (within {tol:.1e}), got sum {float(np.sum(w))!r}")
    if isinstance(reference, bool) or not isinstance(reference, int | np.integer):
        raise ValueError(f"reference must be an integer in [0, {q - 1}], got {reference!r}")
    if not 0 <= reference < q:
        raise ValueError(f"reference must be in [0, {q - 1}], got {reference}")
    warn_angle = float(warn_angle)
    if not (0.0 < warn_angle <= np.pi / 2):
        raise ValueError(f"warn_angle must be in (0, {np.pi / 2:.6f}], got {warn_angle}")

    U0 = mats[reference]
    Gamma = np.zeros_like(U0)
    max_angles = np.zeros(q)
    for i, Ui in enumerate(mats):
        if i == reference:
            continue
        if w[i] == 0.0:
            max_angles[i] = float(principal_angles(U0, Ui)[-1])
            continue
        Gi, ang = _log_and_angles(U0, Ui)
        max_angles[i] = float(ang.max())
        Gamma += w[i] * Gi
    bad = [i for i in range(q) if w[i] != 0.0 and max_angles[i] > warn_angle]
    if bad:
        worst = max(bad, key=lambda i: max_angles[i])
        warnings.warn(
            f"largest principal angle between the reference basis {reference} and basis {worst} is "
            f"{max_angles[worst]:.4f} rad > warn_angle = {warn_angle:.4f} rad (bases {bad}); the Grassmann "
            "logarithm is ill-conditioned near pi/2: refine the parameter grid or change the reference",
            GrassmannWarning,
            stacklevel=2,
        )
    U = grassmann_exp(U0, _project_out(U0, Gamma))
    if return_info:
        info = {
            "max_angles": max_angles,
            "reference": int(reference),
            "tangent_norm": float(np.linalg.norm(Gamma)),
        }
        return U, info
    return U
