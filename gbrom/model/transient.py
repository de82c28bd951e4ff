"""The transient driver shared by the full-order and reduced models.

:class:`TransientModel` adds :meth:`~TransientModel.simulate` to the dynamical-system contract
(:class:`~gbrom.model.contract.RotorBearingSystem`); :func:`run_transient` integrates any model of that contract,
so both models are timed, sampled and checked for contact by the same code.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, SolverError
from ..numerics.blas import single_threaded_blas
from ..numerics.integrate import IntegrationError, StiffIntegrator
from ..numerics.newton import damped_newton
from ..parameters import ExternalLoad, OperatingPoint
from ..physics.rotor import RotorModel
from ..state import StateLayout
from .contract import RotorBearingSystem
from .results import SimulationResult

__all__ = [
    "JACOBIAN_MEAN_REVOLUTIONS",
    "JACOBIAN_MEAN_TIME",
    "TransientModel",
    "check_duration",
    "damped_newton",
    "jacobian_mean_options",
    "run_transient",
]

#: Time constant of the running mean at which the stiff integrator first evaluates a refreshed Jacobian
#: (``StiffIntegrator(jac_average_time=...)``), in revolutions at the reference speed. The rotor whirls about a
#: slowly moving centre: a Jacobian taken at a point of the orbit serves the far side of it badly (simplified Newton
#: fails there), one at the centre serves the whole orbit. Measured on the h-ROM and the tuned FOM at #1–#4, the
#: run-up and the load step (docs/integrator.md, "The Jacobian at the running mean"): 0.75–1.0 keeps the fewest
#: Jacobians over a ±10 % band of rtol; 0.25 and 1.5 are worse.
JACOBIAN_MEAN_REVOLUTIONS = 1.0
#: The same in nondimensional time τ (2π per revolution at the reference speed).
JACOBIAN_MEAN_TIME = 2.0 * math.pi * JACOBIAN_MEAN_REVOLUTIONS


def jacobian_mean_options(size: int) -> dict:
    """``StiffIntegrator`` options for a Jacobian at the running mean of the rotor's positions and velocities
    (:data:`JACOBIAN_MEAN_TIME`); the rotation angle and the film unknowns are taken from the state (averaging the
    film too made no difference, and the angle grows without bound). ``size`` is the state size."""
    mask = np.zeros(size, dtype=bool)
    mask[StateLayout.position] = True
    mask[StateLayout.velocity] = True
    return {"jac_average_time": JACOBIAN_MEAN_TIME, "jac_average_mask": mask}


class TransientModel(RotorBearingSystem):
    """The dynamical-system contract plus the transient simulation, base of
    :class:`~gbrom.model.fom.FullOrderModel` and :class:`~gbrom.rom.reduced_model.HyperReducedModel`."""

    def default_tolerances(self) -> tuple[float, float]:
        """(rtol, atol) of :meth:`simulate` when none are given (the FOM takes them from its solver settings)."""
        return 1e-6, 1e-8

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
        rtol: float | None = None,
        atol: float | None = None,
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
        rtol, atol : float, optional
            Integrator tolerances (on the nondimensional state); default :meth:`default_tolerances`.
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
        run = prepare_run(
            self, operating_point, revolutions, outputs_per_revolution, initial_position, imbalance, load,
            rtol, atol, initial_state,
        )  # fmt: skip
        return run_transient(
            self,
            run.rotor,
            run.y0,
            revolutions,
            outputs_per_revolution,
            store_pressure,
            run.rtol,
            run.atol,
            max_step,
            setup_time=run.setup_time,
        )


@dataclass(frozen=True)
class PreparedRun:
    """What a transient run starts from: the rotor model, the initial state and the tolerances in force."""

    rotor: RotorModel
    y0: np.ndarray
    rtol: float
    atol: float
    setup_time: float  # [s] wall time of the initial condition (the steady-state Newton)


def prepare_run(
    model: TransientModel,
    operating_point: OperatingPoint,
    revolutions: float,
    outputs_per_revolution: int,
    initial_position,
    imbalance: bool,
    load: ExternalLoad | None,
    rtol: float | None,
    atol: float | None,
    initial_state: np.ndarray | None,
) -> PreparedRun:
    """Check a run's arguments and build its start (shared by every engine that runs :meth:`TransientModel.simulate`).

    ``load`` replaces the operating point's external load; ``rtol``/``atol`` of None take the model's defaults;
    ``initial_state`` (full state) replaces the paper's initial condition from ``initial_position``.
    """
    if load is not None:
        operating_point = OperatingPoint(
            operating_point.speed,
            operating_point.compressibility_number,
            load,
            operating_point.reference_speed,
            operating_point.reference_pressure,
        )
    check_duration(revolutions, outputs_per_revolution)
    default_rtol, default_atol = model.default_tolerances()
    rotor = model.rotor_model(operating_point, imbalance=imbalance)
    t_start = _time.perf_counter()
    if initial_state is None:
        y0 = model.initial_state(operating_point, initial_position)
    else:
        y0 = np.array(initial_state, dtype=float)
        if y0.shape != (model.layout.size,):
            raise ParameterError(f"initial_state must have length {model.layout.size}")
    return PreparedRun(
        rotor,
        y0,
        default_rtol if rtol is None else rtol,
        default_atol if atol is None else atol,
        _time.perf_counter() - t_start,
    )


def check_duration(revolutions, outputs_per_revolution) -> None:
    """Raise :class:`ParameterError` unless the duration [revolutions] and the sampling are in range."""
    if not (isinstance(revolutions, (int, float, np.floating)) and math.isfinite(revolutions) and revolutions > 0):
        raise ParameterError(f"revolutions must be a finite number > 0, got {revolutions!r}")
    if revolutions > 1e5:
        raise ParameterError(f"revolutions must be <= 1e5, got {revolutions!r}")
    if not (isinstance(outputs_per_revolution, (int, np.integer)) and 1 <= outputs_per_revolution <= 10000):
        raise ParameterError(f"outputs_per_revolution must be an integer in [1, 10000], got {outputs_per_revolution!r}")


def run_transient(
    model: RotorBearingSystem,
    rotor: RotorModel,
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
    # the dense derivative at the outputs for a model with an error indicator (no right-hand side there; NaN at the
    # start, before any interpolation polynomial)
    rates = np.full((t_eval.size, y0.size), np.nan) if getattr(model, "indicator", None) is not None else None
    k = 1
    try:
        while k < t_eval.size:
            integ.step()
            model.check_contact(integ.t, integ.y, rotor)
            j = k
            while j < t_eval.size and t_eval[j] <= integ.t:
                j += 1
            if j > k:
                states[k:j] = integ.dense(t_eval[k:j])
                if rates is not None:
                    rates[k:j] = [integ.dense_derivative(t) for t in t_eval[k:j]]
                k = j
    except IntegrationError as exc:
        h, _, _ = model.min_film_ratio(integ.t, integ.y, rotor)
        if np.min(h) < 0.05:
            raise model.contact_error(integ.t, integ.y, rotor) from exc
        raise SolverError(
            str(exc.reason) if hasattr(exc, "reason") else str(exc), time=integ.t * rotor.groups.time_scale
        ) from exc
    wall = _time.perf_counter() - t0
    st = integ.stats
    counts = {k: getattr(st, k) for k in RUN_COUNTERS}
    return finish_run(
        model, rotor, t_eval, states, integ.t, counts, wall, setup_time, revolutions, store_pressure, rates=rates
    )


#: Integrator counters every engine reports in ``SimulationResult.stats``.
RUN_COUNTERS = ("n_steps", "n_rejected", "n_fev", "n_jev", "n_lu")


def finish_run(
    model: TransientModel,
    rotor: RotorModel,
    t_eval: np.ndarray,
    states: np.ndarray,
    tau_reached: float,
    counts: dict,
    wall: float,
    setup_time: float,
    revolutions: float,
    store_pressure: bool,
    extra_stats: dict | None = None,
    rates: np.ndarray | None = None,
    outputs_batch=None,
) -> SimulationResult:
    """Check the sampled states, evaluate the outputs and package a run (shared by every engine).

    ``t_eval`` are the nondimensional sample times, ``tau_reached`` the integrator's last time (for the error
    message), ``counts`` the integrator counters of :data:`RUN_COUNTERS`, ``wall`` and ``setup_time`` [s];
    ``rates`` the dense derivatives dy/dτ at the samples (NaN rows where there are none) for the error indicator;
    ``outputs_batch`` the engine's outputs (default ``model.outputs_batch``, same arguments).
    """
    if not np.all(np.isfinite(states)):
        raise SolverError("non-finite state in the solution", time=tau_reached * rotor.groups.time_scale)
    t1 = _time.perf_counter()
    outs = (outputs_batch or model.outputs_batch)(t_eval, states, rotor, store_pressure, rates=rates)
    output_time = _time.perf_counter() - t1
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
            **counts,
            "revolutions": revolutions,
            **(extra_stats or {}),
        },
        describe=model.describe(),
        store_pressure=store_pressure,
    )
