"""Online session of a parametric h-ROM: stepping with inputs that change, re-adaptation, complete state.

:class:`OnlineSession` is what a co-simulation step or a time-varying run needs on top of a
:class:`~gbrom.rom.reduced_model.HyperReducedModel`: fixed reference scales (ω_ref, p_ref) chosen at start,
inputs (ω, Λ, external load) that may change between steps, re-adaptation of the reduced bases when (ω, Λ) has
moved by more than ``adapt_tolerance`` (normalised distance on the training grid; for a model with offline
operators, when the point has crossed into another training cell) with the reduced state carried
across by projection (a_new = V_newᵀ V_old a_old, mid-plane coordinates re-solved), and a complete, plain-data numerical
state (:meth:`get_state`/:meth:`set_state`) for rollback: adaptation is deterministic, so restoring the adapted
point and the integrator history reproduces a run bit for bit.

The FMU backend (:mod:`gbrom.fmu.backend`) is a thin wrapper of this class; :func:`simulate_varying` drives it
along prescribed schedules ω(t), Λ(t).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import ParameterError, SolverError
from ..numerics.blas import single_threaded_blas
from ..numerics.integrate import IntegrationError, StiffIntegrator
from ..parameters import ExternalLoad, OperatingPoint, ambient_pressure
from ..state import StateLayout

__all__ = ["OnlineSession", "simulate_varying"]


class _Readapt(Exception):
    """Raised from the step hook when the operating point has left the adapted neighbourhood."""


class OnlineSession:
    """Stepping a parametric reduced model with changing inputs.

    Parameters
    ----------
    model : ParametricModel
    adapt_tolerance : float
        Re-adapt when the operating point has moved by more than this normalised distance (in units of the
        training box's spans) from the point the bases were adapted at.
    strict : bool
        Raise :class:`~gbrom.errors.OutOfDomainError` outside the training box.
    allow_extrapolation : bool
        Accept points beyond the model's ``max_extrapolation`` (with a warning).
    rtol, atol : float
        Integrator tolerances.
    max_step : float, optional
        Largest internal step [s].
    imbalance : ((U1 [kg m], phase1 [rad]), (U2, phase2)), optional
        Imbalances (default those of the model's parameters).
    """

    def __init__(
        self,
        model,
        *,
        adapt_tolerance: float = 0.05,
        strict: bool = False,
        allow_extrapolation: bool = False,
        rtol: float = 1e-6,
        atol: float = 1e-8,
        max_step: float | None = None,
        imbalance=None,
    ):
        self.model = model
        if not (adapt_tolerance > 0 and math.isfinite(adapt_tolerance)):
            raise ParameterError(f"adapt_tolerance must be > 0, got {adapt_tolerance!r}")
        self.adapt_tolerance = float(adapt_tolerance)
        self.strict = bool(strict)
        self.allow_extrapolation = bool(allow_extrapolation)
        self.rtol, self.atol = float(rtol), float(atol)
        if max_step is not None and not (max_step > 0):
            raise ParameterError(f"max_step must be > 0 s, got {max_step!r}")
        self.max_step = max_step
        p = model.params
        if imbalance is not None:
            (u1, ph1), (u2, ph2) = imbalance
            p = p.replace(
                imbalance1=float(u1), imbalance1_phase=float(ph1), imbalance2=float(u2), imbalance2_phase=float(ph2)
            )
        self.params = p
        self.started = False
        self.n_adaptations = 0
        self.adapt_time = 0.0

    # ------------------------------------------------------------------------------------------------
    def _norm_distance(self, a, b) -> float:
        return self.model.point_distance(a, b)

    def _moved_away(self, point) -> bool:
        """Whether ``point`` needs another reduced model than the adapted one.

        Hook for models with offline operators: a model whose :meth:`adaptation_key` is not None (the training cell)
        serves every point of its cell unchanged, so it is replaced only when the key changes (a cell boundary is
        crossed); otherwise (online adaptation) when the point has moved by more than ``adapt_tolerance``.
        """
        key = getattr(self.model, "adaptation_key", None)
        if key is not None:
            k = key(*point)
            if k is not None:
                return k != key(*self.adapted_point)
        return self._norm_distance(point, self.adapted_point) > self.adapt_tolerance

    def _adapt(self, speed, lam):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the domain check below reports extrapolation once
            rom = self.model.adapt(speed, lam, allow_extrapolation=True)
        rom = rom.with_parameters(self.params)  # same films; the imbalance only enters the rotor equations
        self.adapt_time += rom.info.get("adapt_time", 0.0)
        self.n_adaptations += 1
        return rom

    def _with_reference(self, op: OperatingPoint) -> OperatingPoint:
        """``op`` on the session's fixed reference scales."""
        return OperatingPoint(
            op.speed, op.compressibility_number, op.load, self.reference_speed, self.reference_pressure
        )

    def _rotor(self, op: OperatingPoint, imbalance=True):
        return self.rom.rotor_model(self._with_reference(op), imbalance)

    def _new_integrator(self, tau, y):
        M = self.rom.mass_diagonal(self.rotor)
        max_h = np.inf if self.max_step is None else self.max_step * self.reference_speed
        rtol, atol = self.rom.tolerances(self.rtol, self.atol)
        self.integ = StiffIntegrator(
            lambda t, yy: self.rom.rhs(t, yy, self.rotor),
            lambda t, yy: self.rom.jacobian(t, yy, self.rotor),
            tau,
            y,
            mass=M,
            rtol=rtol,
            atol=atol,
            max_step=max_h,
            error_mask=self.rom.layout.differential_mask(),
        )

    # ------------------------------------------------------------------------------------------------
    def start(
        self,
        *,
        time: float = 0.0,
        speed: float,
        compressibility_number: float,
        initial_position=(0.0, 0.0, 0.0, 0.0),
        imbalance: bool = True,
        load: ExternalLoad | None = None,
        reference=None,
    ) -> None:
        """Initial state at ``time`` [s]: the reduced steady state at (ω, Λ), rotor position set to ε₀.

        Parameters
        ----------
        reference : (ω_ref [rad/s], p_ref [Pa]), optional
            Fixed scales of the nondimensionalisation; default (ω, p_a(ω, Λ)) at start.
        """
        speed, lam = float(speed), float(compressibility_number)
        self.model.check_domain(speed, lam, allow_extrapolation=self.allow_extrapolation, strict=self.strict)
        if reference is None:
            reference = (speed, ambient_pressure(self.params, speed, lam))
        self.reference_speed, self.reference_pressure = float(reference[0]), float(reference[1])
        self.time0 = float(time)
        self.imbalance = bool(imbalance)
        self.adapted_point = (speed, lam)
        with single_threaded_blas():
            self.rom = self._adapt(speed, lam)
            op = OperatingPoint(speed, lam, load or ExternalLoad())
            self.rotor = self._rotor(op, imbalance)
            y = self.rom.initial_state(self._with_reference(OperatingPoint(speed, lam)), initial_position)
            self._new_integrator(0.0, y)
        self.tau_now = 0.0
        self.op = op
        self.started = True

    @property
    def time(self) -> float:
        """Current physical time [s] (the integrator may already be ahead of it: outputs are interpolated)."""
        return self.time0 + self.tau_now / self.reference_speed

    @property
    def state(self) -> np.ndarray:
        """Reduced state at the current time."""
        return self.integ.y if self.integ.t == self.tau_now else self.integ.dense(self.tau_now)

    def _tau(self, t):
        return (t - self.time0) * self.reference_speed

    def _readapt(self):
        """Adapt at the current operating point and carry the reduced state across by projection."""
        tau, y_old = self.integ.t, self.integ.y.copy()
        t = self.time0 + tau / self.reference_speed
        w, lam = self.op.speed_at(t), self.op.compressibility_number_at(t)
        self.model.check_domain(w, lam, allow_extrapolation=self.allow_extrapolation, strict=self.strict)
        old = self.rom
        new = self._adapt(w, lam)
        y = new.transfer_state(y_old, old)
        self.rom = new
        self.adapted_point = (w, lam)
        y = new.consistent_gamma(tau, y, self.rotor)
        self._new_integrator(tau, y)

    def _hook(self, tau, y):
        self.rom.check_contact(tau, y, self.rotor, time_offset=self.time0)
        if not self.op.is_constant:
            t = self.time0 + tau / self.reference_speed
            p = (self.op.speed_at(t), self.op.compressibility_number_at(t))
            if self._moved_away(p):
                raise _Readapt

    def set_inputs(self, operating_point: OperatingPoint) -> None:
        """New inputs (schedules or constants) from the current time on; re-adapts if they moved far.

        If the integrator has already stepped past the current time (co-simulation coasting), it restarts from
        the interpolated state at the current time with the new inputs.
        """
        if not self.started:
            raise ParameterError("start() the session first")
        self.op = operating_point
        self.rotor = self._rotor(operating_point, self.imbalance)
        if self.integ.t > self.tau_now:
            with single_threaded_blas():
                y = self.rom.consistent_gamma(self.tau_now, self.integ.dense(self.tau_now), self.rotor)
                self._new_integrator(self.tau_now, y)
        else:
            self.integ.reset_jacobian()
        t = self.time
        p = (operating_point.speed_at(t), operating_point.compressibility_number_at(t))
        self.model.check_domain(*p, allow_extrapolation=self.allow_extrapolation, strict=self.strict)
        if self._moved_away(p):
            with single_threaded_blas():
                self._readapt()

    def step(self) -> None:
        """One accepted integrator step (re-adapting when the operating point has moved far)."""
        with single_threaded_blas():
            self._guarded(self.integ.step)
        self.tau_now = self.integ.t

    def advance(self, t_end: float) -> None:
        """Move the current time to ``t_end`` [s].

        The integrator keeps its own steps (it does not shorten them to land on ``t_end``: a co-simulation step
        may be much shorter than a natural step) and the state at ``t_end`` is its dense output; inputs that
        change at ``t_end`` restart it there (:meth:`set_inputs`).
        """
        if not self.started:
            raise ParameterError("start() the session first")
        if not (math.isfinite(t_end) and t_end >= self.time - 1e-15 * max(1.0, abs(t_end))):
            raise ParameterError(f"t_end must be >= the current time {self.time!r} s, got {t_end!r}")
        tau_end = max(self._tau(t_end), self.tau_now)
        with single_threaded_blas():
            while self.integ.t < tau_end:
                self._guarded(self.integ.step)
        self.tau_now = tau_end

    def _guarded(self, fn):
        self.integ.on_step = self._hook
        try:
            fn()
        except _Readapt:
            self._readapt()
        except IntegrationError as exc:
            raise SolverError(getattr(exc, "reason", str(exc)), time=self.time) from exc

    # ------------------------------------------------------------------------------------------------
    def outputs(self, y: np.ndarray | None = None, tau: float | None = None, rom=None) -> dict:
        """Physical outputs at the current state (or at (τ, y)): forces [N], orbits, films [m], pressure [Pa]."""
        if y is None:
            y, tau = self.state, self.tau_now
        out = (rom or self.rom).outputs(tau, y, self.rotor)
        t = self.time0 + tau / self.reference_speed
        out["rotor_position"] = y[StateLayout.position].copy()
        out["rotor_angle"] = float(y[StateLayout.angle])
        out["speed"] = self.op.speed_at(t)
        out["compressibility_number"] = self.op.compressibility_number_at(t)
        out["ambient_pressure"] = ambient_pressure(self.params, out["speed"], out["compressibility_number"])
        return out

    def distance(self) -> float:
        t = self.time
        return self.model.distance(self.op.speed_at(t), self.op.compressibility_number_at(t))

    def get_state(self) -> dict:
        """Complete numerical state as plain data (for rollback and serialisation)."""
        if not self.started:
            return {"started": False}
        return {
            "started": True,
            "time0": self.time0,
            "reference": [self.reference_speed, self.reference_pressure],
            "adapted_point": list(self.adapted_point),
            "imbalance": self.imbalance,
            "integrator": self.integ.get_state(),
            "tau_now": self.tau_now,
            "n_adaptations": self.n_adaptations,
        }

    def set_state(self, state: dict, operating_point: OperatingPoint | None = None) -> None:
        """Restore :meth:`get_state` output (re-adapting deterministically if the adapted point differs)."""
        if not state.get("started", False):
            self.started = False
            return
        self.time0 = float(state["time0"])
        self.reference_speed, self.reference_pressure = (float(x) for x in state["reference"])
        self.imbalance = bool(state["imbalance"])
        point = tuple(float(x) for x in state["adapted_point"])
        with single_threaded_blas():
            if not self.started or tuple(self.adapted_point) != point:
                self.rom = self._adapt(*point)
                self.adapted_point = point
            op = operating_point if operating_point is not None else OperatingPoint(*point)
            self.op = op
            self.rotor = self._rotor(op, self.imbalance)
            istate = state["integrator"]
            self._new_integrator(float(istate["t"]), np.asarray(istate["y"], dtype=float))
            self.integ.set_state(istate)
        self.tau_now = float(state["tau_now"])
        self.n_adaptations = int(state.get("n_adaptations", 0))
        self.started = True


def simulate_varying(
    model,
    operating_point: OperatingPoint,
    *,
    revolutions: float = 20.0,
    outputs_per_revolution: int = 50,
    initial_position=(0.0, 0.0, 0.0, 0.0),
    imbalance: bool = True,
    adapt_tolerance: float = 0.05,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    allow_extrapolation: bool = False,
    **unused,
):
    """Simulate a parametric model along time-varying ω(t), Λ(t) with re-adaptation of the bases.

    The duration counts revolutions at the operating point's reference speed (default ω(0)), and the reference
    scales are the operating point's, as for the full-order model. Returns a
    :class:`~gbrom.model.results.SimulationResult` with the number of adaptations in ``stats``.
    """
    import time as _time

    from ..model.results import SimulationResult
    from ..model.transient import check_duration

    if unused.get("store_pressure"):
        raise ParameterError("store_pressure is not available for time-varying parametric runs")
    check_duration(revolutions, outputs_per_revolution)
    w0, l0 = operating_point.speed_at(0.0), operating_point.compressibility_number_at(0.0)
    sess = OnlineSession(
        model, adapt_tolerance=adapt_tolerance, rtol=rtol, atol=atol, allow_extrapolation=allow_extrapolation
    )
    t0 = _time.perf_counter()
    ref = operating_point.groups(sess.params)  # the same reference scales (and so the same τ_end) as the FOM's
    sess.start(
        time=0.0,
        speed=w0,
        compressibility_number=l0,
        initial_position=initial_position,
        imbalance=imbalance,
        load=operating_point.load,
        reference=(ref.reference_speed, ref.reference_pressure),
    )
    sess.set_inputs(operating_point)
    tau_end = 2.0 * math.pi * revolutions
    n_out = round(revolutions * outputs_per_revolution)
    t_eval = np.linspace(0.0, tau_end, n_out + 1)
    outs = [sess.outputs()]
    k = 1
    while k < t_eval.size:
        integ, rom = sess.integ, sess.rom  # a re-adaptation replaces both; the old ones still hold the step
        sess.step()
        j = k
        while j < t_eval.size and t_eval[j] <= integ.t:
            j += 1
        for tau in t_eval[k:j]:
            outs.append(sess.outputs(integ.dense(tau), tau, rom))
        k = j
    wall = _time.perf_counter() - t0
    g = sess.rotor.groups
    states = np.array([StateLayout.rotor_state(o["rotor_position"], 0.0, o["rotor_angle"]) for o in outs])
    return SimulationResult.from_outputs(
        kind="h-ROM",
        time=t_eval / g.reference_speed,
        states=states,
        outputs=outs,
        params=sess.params,
        groups=g,
        operating_point=operating_point,
        stats={
            "wall_time": wall,
            "n_adaptations": sess.n_adaptations,
            "adapt_time": sess.adapt_time,
            "revolutions": revolutions,
            "n_steps": sess.integ.stats.n_steps,
        },
        describe={"kind": "h-ROM", "parametric": True, "adapt_tolerance": adapt_tolerance},
    )
