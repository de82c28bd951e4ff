"""The transient driver and the damped Newton solver shared by the full-order and reduced models.

A model class only needs ``layout``, ``rotor_model``, ``initial_state``, ``mass_diagonal``, ``rhs``, ``jacobian``,
``tolerances``, ``integrator_options``, ``outputs_batch``, ``describe``, ``params`` and ``kind`` to be simulated
by :class:`TransientModel`: both models are timed, sampled and checked for contact by the same code.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, RotorContactError, SolverError
from ..numerics.blas import single_threaded_blas
from ..numerics.integrate import IntegrationError, StepRejected, StiffIntegrator
from ..parameters import ExternalLoad, OperatingPoint
from ..physics.clearance import bearing_eccentricities
from ..physics.rotor import RotorModel
from ..state import StateLayout
from .results import SimulationResult

__all__ = ["TransientModel", "damped_newton", "run_transient"]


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


class TransientModel:
    """Mixin with the transient simulation shared by :class:`~gbrom.model.fom.FullOrderModel` and
    :class:`~gbrom.rom.hrom.HyperReducedModel`."""

    def mass_diagonal(self, rotor: RotorModel) -> np.ndarray:
        """Diagonal of the mass matrix M (zeros on the algebraic mid-plane rows); same layout in both models."""
        L = self.layout
        M = np.zeros(L.size)
        M[StateLayout.position] = 1.0
        M[StateLayout.velocity] = rotor.mass_diagonal
        M[StateLayout.angle] = 1.0
        M[L.films] = rotor.groups.squeeze_number
        return M

    def simulate(
        self,
        operating_point: OperatingPoint,
        *,
        revolutions: float = 20.0,
        outputs_per_revolution: int = 50,
        initial_position=(0.0, 0.0, 0.0, 0.0),
        imbalance: bool = True,
        load: ExternalLoad | None = None,
        store_pressure: bool = False,
        rtol: float = 1e-6,
        atol: float = 1e-8,
        max_step: float | None = None,
        initial_state: np.ndarray | None = None,
    ) -> SimulationResult:
        """Transient simulation from the paper's initial condition.

        Parameters
        ----------
        operating_point : OperatingPoint
            Speed and compressibility number (constant or time-varying), and external load.
        revolutions : float
            Duration in revolutions at the reference speed (τ_end = 2π × revolutions).
        outputs_per_revolution : int
            Output samples per revolution (the paper: 50).
        initial_position : sequence of 4 floats
            ε₀ = (ε_x, ε_y, ζ̄, φ̄), nondimensional.
        imbalance : bool
            Include the imbalance forces and moments.
        load : ExternalLoad, optional
            Replaces the operating point's external load.
        store_pressure : bool
            Keep the pressure fields at the output times (memory: 2 n_z (n_θ−1) per sample).
        rtol, atol : float
            Integrator tolerances (on the nondimensional state).
        max_step : float, optional
            Largest integrator step in revolutions.
        initial_state : ndarray, optional
            Start from this full state instead of the paper's initial condition.

        Raises
        ------
        RotorContactError
            The rotor touched the bush (film thickness vanished) in a bearing.
        SolverError
            The integrator failed.
        """
        if load is not None:
            operating_point = OperatingPoint(
                operating_point.speed,
                operating_point.compressibility_number,
                load,
                operating_point.reference_speed,
                operating_point.reference_pressure,
            )
        _check_duration(revolutions, outputs_per_revolution)
        rotor = self.rotor_model(operating_point, imbalance=imbalance)
        t_start = _time.perf_counter()
        if initial_state is None:
            y0 = self.initial_state(operating_point, initial_position)
        else:
            y0 = np.array(initial_state, dtype=float)
            if y0.shape != (self.layout.size,):
                raise ParameterError(f"initial_state must have length {self.layout.size}")
        t_setup = _time.perf_counter() - t_start
        return run_transient(
            self,
            rotor,
            y0,
            revolutions,
            outputs_per_revolution,
            store_pressure,
            rtol,
            atol,
            max_step,
            setup_time=t_setup,
        )


def _check_duration(revolutions, outputs_per_revolution):
    if not (isinstance(revolutions, (int, float, np.floating)) and math.isfinite(revolutions) and revolutions > 0):
        raise ParameterError(f"revolutions must be a finite number > 0, got {revolutions!r}")
    if revolutions > 1e5:
        raise ParameterError(f"revolutions must be <= 1e5, got {revolutions!r}")
    if not (isinstance(outputs_per_revolution, (int, np.integer)) and 1 <= outputs_per_revolution <= 10000):
        raise ParameterError(f"outputs_per_revolution must be an integer in [1, 10000], got {outputs_per_revolution!r}")


@dataclass
class _ContactMonitor:
    model: object
    rotor: RotorModel
    threshold: float = 0.0
    last: dict = field(default_factory=dict)

    def min_film_ratio(self, tau, y):
        cond = self.rotor.conditions(tau)
        ecc = bearing_eccentricities(y[StateLayout.position], *self.model._arms)
        e = np.hypot(ecc[:, 0], ecc[:, 1])
        return 1.0 - cond.growth_ratio - e, ecc, cond

    def contact_error(self, tau, y):
        h, ecc, cond = self.min_film_ratio(tau, y)
        b = int(np.argmin(h))
        angle = math.atan2(ecc[b, 1], ecc[b, 0]) % (2 * math.pi)
        c = self.model.params.ridge_clearance
        return RotorContactError(cond.time, b + 1, angle, h[b] * c, float(np.hypot(*ecc[b])))

    def __call__(self, tau, y):
        h, _, _ = self.min_film_ratio(tau, y)
        if np.min(h) <= self.threshold:
            raise self.contact_error(tau, y)


def run_transient(
    model,
    rotor,
    y0,
    revolutions,
    outputs_per_revolution,
    store_pressure,
    rtol,
    atol,
    max_step,
    setup_time: float = 0.0,
) -> SimulationResult:
    """Integrate a model (FOM or h-ROM: anything with rhs/jacobian/mass_diagonal/outputs) and sample outputs.

    Shared by the full-order and reduced models so that both are timed and sampled identically.
    """
    tau_end = 2.0 * math.pi * revolutions
    n_out = round(revolutions * outputs_per_revolution)
    t_eval = np.linspace(0.0, tau_end, n_out + 1)
    with single_threaded_blas():
        return _run_transient(model, rotor, y0, t_eval, revolutions, store_pressure, rtol, atol, max_step, setup_time)


def _run_transient(model, rotor, y0, t_eval, revolutions, store_pressure, rtol, atol, max_step, setup_time):
    M = model.mass_diagonal(rotor)
    mask = model.layout.differential_mask()
    rtol, atol = model.tolerances(rtol, atol)
    monitor = _ContactMonitor(model, rotor)
    max_h = np.inf if max_step is None else 2.0 * math.pi * float(max_step)
    t0 = _time.perf_counter()
    integ = StiffIntegrator(
        lambda t, y: model.rhs(t, y, rotor),
        lambda t, y: model.jacobian(t, y, rotor),
        0.0,
        y0,
        mass=M,
        rtol=rtol,
        atol=atol,
        max_step=max_h,
        error_mask=mask,
        **model.integrator_options(),
    )
    states = np.empty((t_eval.size, y0.size))
    states[0] = y0
    k = 1
    try:
        while k < t_eval.size:
            integ.step()
            monitor(integ.t, integ.y)
            j = k
            while j < t_eval.size and t_eval[j] <= integ.t:
                j += 1
            if j > k:
                states[k:j] = integ.dense(t_eval[k:j])
                k = j
    except IntegrationError as exc:
        h, _, _ = monitor.min_film_ratio(integ.t, integ.y)
        if np.min(h) < 0.05:
            raise monitor.contact_error(integ.t, integ.y) from exc
        raise SolverError(
            str(exc.reason) if hasattr(exc, "reason") else str(exc), time=integ.t * rotor.groups.time_scale
        ) from exc
    wall = _time.perf_counter() - t0
    if not np.all(np.isfinite(states)):
        raise SolverError("non-finite state in the solution", time=integ.t * rotor.groups.time_scale)
    t1 = _time.perf_counter()
    outs = model.outputs_batch(t_eval, states, rotor, store_pressure)
    output_time = _time.perf_counter() - t1
    st = integ.stats
    g = rotor.groups
    return SimulationResult.from_outputs(
        kind=model.kind,
        time=t_eval * g.time_scale,
        states=states,
        outputs=outs,
        params=model.params,
        groups=g,
        operating_point=rotor.operating_point,
        stats={
            "wall_time": wall,
            "setup_time": setup_time,
            "output_time": output_time,
            "n_steps": st.n_steps,
            "n_rejected": st.n_rejected,
            "n_fev": st.n_fev,
            "n_jev": st.n_jev,
            "n_lu": st.n_lu,
            "revolutions": revolutions,
        },
        describe=model.describe(),
        store_pressure=store_pressure,
    )
