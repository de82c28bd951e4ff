"""Linear stability of the steady state (spec §10; the paper's §5.3).

The system M y' = f(y) is linearised at the static equilibrium (no imbalance): J v = λ M v. The algebraic
mid-plane rows (M = 0) carry infinite eigenvalues; they are eliminated by the Schur complement
J_red = J_dd − J_dΓ J_ΓΓ⁻¹ J_Γd (exact: the mid-plane rows are linear in ψ_Γ) and the finite spectrum is that of
M_d⁻¹ J_red. The rotor angle Θ is a neutral coordinate (Θ' = ω/ω_ref does not depend on the state) and is left
out. With τ = ω_ref t, λ is measured per radian of reference rotation: the dimensional rate is λ ω_ref and
Im λ · ω_ref/ω is the whirl frequency ratio.

Two eigen-solvers: dense (all eigenvalues; default for up to 2500 unknowns and for reduced models) and
shift-invert Arnoldi (a few eigenvalues near shifts on the imaginary axis, for fine grids), where
(J − sM)⁻¹M maps the infinite eigenvalues to 0 so that no elimination is needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ParameterError
from ..numerics.blas import single_threaded_blas
from ..parameters import OperatingPoint, to_rpm
from ..state import StateLayout

__all__ = ["StabilityMap", "StabilityResult", "linear_stability", "stability_map"]


@dataclass(frozen=True)
class StabilityResult:
    """Eigen-analysis at one operating point.

    Attributes
    ----------
    eigenvalues : ndarray (complex)
        Computed finite eigenvalues λ (per radian of reference rotation), sorted by decreasing real part.
    speed : float
        Rotor speed ω [rad/s].
    compressibility_number : float
        Λ [-].
    reference_speed : float
        ω_ref [rad/s] of the time scale.
    method : str
        "dense" or "arnoldi".
    """

    eigenvalues: np.ndarray
    speed: float
    compressibility_number: float
    reference_speed: float
    method: str

    @property
    def leading_eigenvalue(self) -> complex:
        """Eigenvalue with the largest real part (nondimensional); of a conjugate pair, the one with Im λ >= 0."""
        lam = complex(self.eigenvalues[0])
        return lam.conjugate() if lam.imag < 0 else lam

    @property
    def growth_rate(self) -> float:
        """Dimensional real part of the leading eigenvalue, Re λ ω_ref [1/s] (> 0: unstable)."""
        return self.leading_eigenvalue.real * self.reference_speed

    @property
    def whirl_ratio(self) -> float:
        """Whirl frequency ratio |Im λ| ω_ref/ω of the leading eigenvalue [-]."""
        return abs(self.leading_eigenvalue.imag) * self.reference_speed / self.speed

    @property
    def stable(self) -> bool:
        """Linearly stable iff every eigenvalue has a negative real part."""
        return self.leading_eigenvalue.real < 0.0

    def summary(self) -> str:
        lam = self.leading_eigenvalue
        return (
            f"{to_rpm(self.speed) / 1e3:.4g} krpm, Λ = {self.compressibility_number:.4g}: leading eigenvalue "
            f"{lam.real:+.5f} {lam.imag:+.5f}i (growth rate {self.growth_rate:+.4g} 1/s, whirl ratio "
            f"{self.whirl_ratio:.4f}) -> {'stable' if self.stable else 'UNSTABLE'}"
        )


def _reduced_system(J, M, layout: StateLayout):
    """Drop the angle; split differential (d) and algebraic (a) indices."""
    keep = np.ones(layout.size, dtype=bool)
    keep[StateLayout.angle] = False
    diff = keep & (M != 0)
    alg = keep & (M == 0)
    return np.flatnonzero(diff), np.flatnonzero(alg)


def _dense_eigenvalues(J, M, layout):
    d, a = _reduced_system(J, M, layout)
    if sp.issparse(J):
        J = J.tocsr()
        Jdd = J[d][:, d].toarray()
        Jda = J[d][:, a].tocsc()
        Jad = J[a][:, d].tocsc()
        Jaa = J[a][:, a].tocsc()
        X = spla.splu(Jaa).solve(Jad.toarray()) if a.size else np.zeros((0, d.size))
        Jred = Jdd - Jda @ X
    else:
        J = np.asarray(J)
        Jdd, Jda, Jad, Jaa = J[np.ix_(d, d)], J[np.ix_(d, a)], J[np.ix_(a, d)], J[np.ix_(a, a)]
        Jred = Jdd - Jda @ np.linalg.solve(Jaa, Jad) if a.size else Jdd
    A = Jred / M[d][:, None]
    return sla.eigvals(A, check_finite=True)


def _arnoldi_eigenvalues(J, M, layout, shifts, k):
    keep = np.ones(layout.size, dtype=bool)
    keep[StateLayout.angle] = False
    idx = np.flatnonzero(keep)
    J = sp.csc_matrix(J)[idx][:, idx]
    Md = sp.diags(M[idx])
    found = []
    for s in shifts:
        lu = spla.splu((J - s * Md).tocsc().astype(complex))
        op = spla.LinearOperator(J.shape, matvec=lambda x, lu=lu: lu.solve(Md @ x), dtype=complex)
        mu = spla.eigs(op, k=k, which="LM", return_eigenvectors=False, tol=1e-10, maxiter=5000)
        mu = mu[np.abs(mu) > 1e-12]
        found.append(s + 1.0 / mu)
    lam = np.concatenate(found)
    # merge duplicates found from several shifts
    lam = lam[np.argsort(-lam.real)]
    unique = []
    for z in lam:
        if all(abs(z - u) > 1e-7 * max(1.0, abs(z)) for u in unique):
            unique.append(z)
    return np.array(unique)


def linear_stability(
    model,
    operating_point: OperatingPoint,
    *,
    method: str = "auto",
    shifts=(0.0, 0.25j, 0.5j, 1.0j),
    n_eigenvalues: int = 8,
    steady=None,
) -> StabilityResult:
    """Eigenvalues of the model linearised at its steady state.

    Parameters
    ----------
    model : RotorBearingSystem
        A full-order or reduced model (:class:`~gbrom.model.contract.RotorBearingSystem`).
    operating_point : OperatingPoint
        Constant speed and compressibility number.
    method : {"auto", "dense", "arnoldi"}
        "auto": dense for reduced models and up to 2500 unknowns, Arnoldi above.
    shifts : sequence of complex
        Shift-invert centres for "arnoldi" (nondimensional, per radian).
    n_eigenvalues : int
        Eigenvalues per shift for "arnoldi".
    steady : SteadyState, optional
        Precomputed steady state.
    """
    if method not in ("auto", "dense", "arnoldi"):
        raise ParameterError(f"method must be 'auto', 'dense' or 'arnoldi', got {method!r}")
    if not operating_point.is_constant:
        raise ParameterError("linear stability needs a constant operating point")
    with single_threaded_blas():  # small or memory-bound operands: one BLAS thread is fastest (numerics.blas)
        if steady is None:
            steady = model.steady_state(operating_point)
        rotor = model.rotor_model(operating_point, imbalance=False)
        J = model.jacobian(0.0, steady.state, rotor)
        M = model.mass_diagonal(rotor)
        if method == "auto":
            method = "dense" if (not sp.issparse(J) or J.shape[0] <= 2500) else "arnoldi"
        if method == "dense":
            lam = _dense_eigenvalues(J, M, model.layout)
        else:
            lam = _arnoldi_eigenvalues(J, M, model.layout, shifts, n_eigenvalues)
    lam = lam[np.isfinite(lam)]
    lam = lam[np.argsort(-lam.real)]
    return StabilityResult(
        eigenvalues=lam,
        speed=operating_point.speed_at(0.0),
        compressibility_number=operating_point.compressibility_number_at(0.0),
        reference_speed=rotor.groups.reference_speed,
        method=method,
    )


@dataclass(frozen=True)
class StabilityMap:
    """Leading eigenvalues over a grid of (speed, compressibility number).

    Attributes
    ----------
    speeds : ndarray (a,)
        Rotor speeds [rad/s].
    compressibility_numbers : ndarray (b,)
        Λ values [-].
    leading : ndarray (a, b) complex
        Leading eigenvalue at each point (nondimensional).
    growth_rate : ndarray (a, b)
        Re λ ω_ref [1/s].
    whirl_ratio : ndarray (a, b)
    """

    speeds: np.ndarray
    compressibility_numbers: np.ndarray
    leading: np.ndarray
    growth_rate: np.ndarray
    whirl_ratio: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        return self.leading.real < 0

    def onset_speed(self, compressibility_number: float) -> float:
        """Onset speed of instability at one Λ of the map, by linear interpolation of Re λ [rad/s] (nan if none)."""
        j = int(np.argmin(np.abs(self.compressibility_numbers - compressibility_number)))
        re = self.leading[:, j].real
        for i in range(1, re.size):
            if re[i - 1] < 0 <= re[i]:
                w0, w1 = self.speeds[i - 1], self.speeds[i]
                return float(w0 + (w1 - w0) * (-re[i - 1]) / (re[i] - re[i - 1]))
        return math.nan


def _stability_task(args):
    model, w, lam, method = args
    r = linear_stability(model, OperatingPoint(w, lam), method=method)
    return r.leading_eigenvalue, r.growth_rate, r.whirl_ratio


def stability_map(
    model,
    speeds,
    compressibility_numbers,
    *,
    method: str = "auto",
    executor="serial",
    workers=None,
    progress=False,
) -> StabilityMap:
    """Leading eigenvalue over the tensor grid speeds × compressibility_numbers.

    Parameters
    ----------
    model : FullOrderModel or a callable (speed, Λ) -> model
        The model, or a factory returning the model to use at a point (for parametric reduced models).
    speeds : array_like
        Rotor speeds [rad/s].
    compressibility_numbers : array_like
        Λ values.
    executor, workers : see :func:`gbrom.execution.executors.map_tasks`.
    """
    from ..execution.executors import map_tasks

    speeds = np.asarray(speeds, dtype=float)
    lams = np.asarray(compressibility_numbers, dtype=float)
    items = []
    for w in speeds:
        for lam in lams:
            m = model(w, lam) if callable(model) and not hasattr(model, "jacobian") else model
            items.append((m, float(w), float(lam), method))
    out = map_tasks(
        _stability_task,
        items,
        executor=executor,
        workers=workers,
        progress=progress,
        description="stability map",
        label=lambda it: f"{to_rpm(it[1]) / 1e3:.0f} krpm, Λ={it[2]:.3g}",
    )
    lead = np.array([o[0] for o in out]).reshape(speeds.size, lams.size)
    gr = np.array([o[1] for o in out]).reshape(speeds.size, lams.size)
    wr = np.array([o[2] for o in out]).reshape(speeds.size, lams.size)
    return StabilityMap(speeds, lams, lead, gr, wr)
