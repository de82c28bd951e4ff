"""What a trained parametric model is made of, as plain data: the training plan and the bases kept per point.

These classes are what a model file stores and what the online runtime (the parametric model, the FMU) reads; they
depend on nothing offline (no FOM, no training, no executors), so loading a model file imports no training code.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from ..parameters import ExternalLoad, Grid, OperatingPoint, PiecewiseLinear, krpm, to_rpm

__all__ = ["RUN_KINDS", "OfflineModel", "PointBases", "SnapshotRun", "TrainingPlan"]

#: Kinds of snapshot run (labels of what a run exercises; the parameters of :class:`SnapshotRun` say how).
RUN_KINDS = ("centred", "start", "step", "shock", "ramp", "candidate")

#: Rise and fall time of a step or shock load [revolutions at the run's start speed]: the load is piecewise linear,
#: so the integrator sees a continuous input and cannot step over a short shock.
LOAD_RISE_REVOLUTIONS = 0.05


def _opt_float(name: str, value) -> float | None:
    if value is None:
        return None
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a positive finite number or None, got {value!r}")
    return v


def run_operating_point(
    speed: float,
    compressibility_number: float,
    speed_end: float,
    compressibility_number_end: float,
    load_force: tuple[float, float],
    load_start: float,
    load_duration: float | None,
    revolutions: float,
) -> OperatingPoint:
    """Operating point of a snapshot run: ω and Λ linear from their start [rad/s, -] to their end values over
    ``revolutions`` (at the start speed), and a force (F_x, F_y) [N] rising at ``load_start`` [revolutions] within
    :data:`LOAD_RISE_REVOLUTIONS`, held to the end (``load_duration`` None) or for ``load_duration`` revolutions."""
    t_rev = 2.0 * math.pi / speed
    t_end = revolutions * t_rev

    def ramp(a: float, b: float):
        return a if b == a else PiecewiseLinear((0.0, t_end), (a, b))

    load = ExternalLoad()
    if tuple(load_force) != (0.0, 0.0):
        rise = LOAD_RISE_REVOLUTIONS * t_rev
        t0 = load_start * t_rev
        if load_duration is None:
            times, shape = (t0, t0 + rise), (0.0, 1.0)
        else:
            t1 = t0 + max(load_duration * t_rev, 2 * rise)
            times, shape = (t0, t0 + rise, t1 - rise, t1), (0.0, 1.0, 1.0, 0.0)
        comps = [PiecewiseLinear(times, tuple(f * v for v in shape)).value if f else 0.0 for f in load_force]
        load = ExternalLoad(force_x=comps[0], force_y=comps[1])
    return OperatingPoint(ramp(speed, speed_end), ramp(compressibility_number, compressibility_number_end), load)


@dataclass(frozen=True)
class SnapshotRun:
    """One FOM snapshot run of a training plan, as data (SI units; times in revolutions at the start speed).

    Attributes
    ----------
    point : int
        Index (in :attr:`TrainingPlan.points`) of the training point whose bases the run's snapshots feed. A run
        starts at that point (or at ``speed``/``compressibility_number`` when given) and its ramp stays within half a
        grid spacing of it, so every state of the run lies nearer to that point than to any other in (ω, Λ); for a
        global basis all snapshots feed one basis anyway.
    kind : str
        One of :data:`RUN_KINDS` (a label: "centred" the paper's run, "start" off-centre/tilted start, "step" and
        "shock" loads, "ramp" speed and Λ ramps, "candidate" a run added by greedy enrichment).
    initial_position : 4-tuple
        ε₀ = (ε_x, ε_y, ζ̄, φ̄), nondimensional.
    imbalance : bool
        Imbalance forces on.
    load_force : (float, float)
        External force (F_x, F_y) [N] (x downward, the gravity direction) applied from ``load_start``.
    load_start : float
        Time the load rises [revolutions], rise time :data:`LOAD_RISE_REVOLUTIONS`.
    load_duration : float or None
        Duration of a shock [revolutions]; None: a step held to the end of the run.
    speed, compressibility_number : float or None
        Start (ω [rad/s], Λ) when not the training point's own.
    speed_end, compressibility_number_end : float or None
        Values reached linearly at the end of the run (a ramp); None: constant.
    seed : int or None
        Seed of the random draw that produced the run (None: not drawn).
    """

    point: int
    kind: str = "centred"
    initial_position: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    imbalance: bool = True
    load_force: tuple[float, float] = (0.0, 0.0)
    load_start: float = 0.0
    load_duration: float | None = None
    speed: float | None = None
    compressibility_number: float | None = None
    speed_end: float | None = None
    compressibility_number_end: float | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.point, int) and self.point >= 0):
            raise ParameterError(f"point must be a training point index >= 0, got {self.point!r}")
        if self.kind not in RUN_KINDS:
            raise ParameterError(f"kind must be one of {RUN_KINDS}, got {self.kind!r}")
        ip = tuple(float(v) for v in self.initial_position)
        if len(ip) != 4 or not all(math.isfinite(v) for v in ip):
            raise ParameterError("initial_position must be 4 finite numbers (ε_x, ε_y, ζ̄, φ̄)")
        object.__setattr__(self, "initial_position", ip)
        f = tuple(float(v) for v in self.load_force)
        if len(f) != 2 or not all(math.isfinite(v) for v in f):
            raise ParameterError("load_force must be 2 finite numbers (F_x, F_y) [N]")
        object.__setattr__(self, "load_force", f)
        if not (math.isfinite(float(self.load_start)) and float(self.load_start) >= 0):
            raise ParameterError(f"load_start must be >= 0 revolutions, got {self.load_start!r}")
        object.__setattr__(self, "load_start", float(self.load_start))
        object.__setattr__(self, "imbalance", bool(self.imbalance))
        for name in ("load_duration", "speed", "compressibility_number", "speed_end", "compressibility_number_end"):
            object.__setattr__(self, name, _opt_float(name, getattr(self, name)))
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))

    def start(self, plan: TrainingPlan) -> tuple[float, float]:
        """(ω [rad/s], Λ) at t = 0."""
        w, lam = plan.points[self.point]
        return (
            w if self.speed is None else self.speed,
            lam if self.compressibility_number is None else self.compressibility_number,
        )

    def end(self, plan: TrainingPlan) -> tuple[float, float]:
        """(ω [rad/s], Λ) at the end of the run."""
        w, lam = self.start(plan)
        return (
            w if self.speed_end is None else self.speed_end,
            lam if self.compressibility_number_end is None else self.compressibility_number_end,
        )

    def operating_point(self, plan: TrainingPlan) -> OperatingPoint:
        """The run's operating point (ramps and load as piecewise-linear schedules) over ``plan.revolutions``."""
        (w0, l0), (w1, l1) = self.start(plan), self.end(plan)
        return run_operating_point(
            w0, l0, w1, l1, self.load_force, self.load_start, self.load_duration, plan.revolutions
        )

    @property
    def has_load(self) -> bool:
        return self.load_force != (0.0, 0.0)

    def describe(self, plan: TrainingPlan) -> str:
        """One line: kind, point, start, ramp, ε₀, load, imbalance, seed."""
        w, lam = self.start(plan)
        parts = [f"{self.kind:<9} p{self.point} {to_rpm(w) / 1e3:.4g} krpm Λ={lam:.4g}"]
        if self.speed_end is not None or self.compressibility_number_end is not None:
            w1, l1 = self.end(plan)
            parts.append(f"-> {to_rpm(w1) / 1e3:.4g} krpm Λ={l1:.4g}")
        if any(self.initial_position):
            parts.append("ε₀=(" + ", ".join(f"{v:.3g}" for v in self.initial_position) + ")")
        if self.has_load:
            what = "step" if self.load_duration is None else f"shock {self.load_duration:.3g} rev"
            parts.append(
                f"{what} F=({self.load_force[0]:.3g}, {self.load_force[1]:.3g}) N at {self.load_start:.3g} rev"
            )
        parts.append("imbalance " + ("on" if self.imbalance else "off"))
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        return ", ".join(parts)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SnapshotRun:
        d = dict(d)
        d["initial_position"] = tuple(d["initial_position"])
        d["load_force"] = tuple(d.get("load_force", (0.0, 0.0)))
        return cls(**d)


@dataclass(frozen=True)
class TrainingPlan:
    """What to train: the (ω, Λ) tensor grid and the FOM runs that provide the snapshots.

    Attributes
    ----------
    speeds : tuple of float
        Training rotor speeds [rad/s], strictly increasing (default the paper's 50, 100, 150 krpm).
    compressibility_numbers : tuple of float
        Training Λ values, strictly increasing (default 10, 25, 50).
    grid : Grid
        FOM grid of each half bearing.
    revolutions : float
        Duration of each snapshot run [revolutions].
    outputs_per_revolution : int
        Snapshots per revolution.
    imbalance : bool
        Imbalance on during the snapshot runs.
    initial_positions : tuple of 4-tuples
        ε₀ of the snapshot runs (nondimensional); one FOM run per entry and training point, their snapshots
        concatenated. Default: the paper's single run from ε₀ = 0.
    rtol, atol : float
        FOM integrator tolerances.
    stored_rank : int
        Number of POD modes kept per training point in the model file (>= the online ranks; the extra modes
        serve the union-of-neighbours basis).
    extra_runs : tuple of SnapshotRun
        Further snapshot runs beyond the grid runs (off-centre starts, loads, ramps, enrichment), each tied to the
        training point whose bases its snapshots feed. :meth:`runs` lists every run of the plan.
    """

    speeds: tuple[float, ...] = (krpm(50), krpm(100), krpm(150))
    compressibility_numbers: tuple[float, ...] = (10.0, 25.0, 50.0)
    grid: Grid = field(default_factory=Grid)
    revolutions: float = 20.0
    outputs_per_revolution: int = 50
    imbalance: bool = True
    initial_positions: tuple[tuple[float, float, float, float], ...] = ((0.0, 0.0, 0.0, 0.0),)
    rtol: float = 1e-6
    atol: float = 1e-8
    stored_rank: int = 40
    extra_runs: tuple[SnapshotRun, ...] = ()

    def __post_init__(self) -> None:
        for name in ("speeds", "compressibility_numbers"):
            vals = tuple(float(v) for v in getattr(self, name))
            if len(vals) < 1 or any(not (math.isfinite(v) and v > 0) for v in vals):
                raise ParameterError(f"{name} must be positive finite numbers, got {vals}")
            if any(b <= a for a, b in itertools.pairwise(vals)):
                raise ParameterError(f"{name} must be strictly increasing, got {vals}")
            object.__setattr__(self, name, vals)
        ips = tuple(tuple(float(v) for v in ip) for ip in self.initial_positions)
        if len(ips) < 1 or any(len(ip) != 4 for ip in ips):
            raise ParameterError("initial_positions must be a non-empty sequence of 4-tuples (ε_x, ε_y, ζ̄, φ̄)")
        object.__setattr__(self, "initial_positions", ips)
        if not (isinstance(self.stored_rank, int) and self.stored_rank >= 1):
            raise ParameterError(f"stored_rank must be an integer >= 1, got {self.stored_rank!r}")
        extra = tuple(r if isinstance(r, SnapshotRun) else SnapshotRun.from_dict(r) for r in self.extra_runs)
        n = len(self.speeds) * len(self.compressibility_numbers)
        for r in extra:
            if r.point >= n:
                raise ParameterError(f"extra run of point {r.point}: the plan has {n} training points (0..{n - 1})")
        object.__setattr__(self, "extra_runs", extra)

    @property
    def points(self) -> list[tuple[float, float]]:
        """Training points (ω [rad/s], Λ), speed-major."""
        return [(w, lam) for w in self.speeds for lam in self.compressibility_numbers]

    def grid_runs(self) -> list[SnapshotRun]:
        """The runs at every training point from each of :attr:`initial_positions` (the paper's: one centred)."""
        return [
            SnapshotRun(i, "centred" if not any(ip) else "start", ip, self.imbalance)
            for i in range(len(self.points))
            for ip in self.initial_positions
        ]

    def runs(self) -> list[SnapshotRun]:
        """Every snapshot run of the plan: the grid runs, then the extra runs."""
        return self.grid_runs() + list(self.extra_runs)

    def with_runs(self, runs) -> TrainingPlan:
        """This plan with ``runs`` appended to its extra runs."""
        return replace(self, extra_runs=self.extra_runs + tuple(runs))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["grid"] = {"n_theta": self.grid.n_theta, "n_z": self.grid.n_z}
        d["extra_runs"] = [r.to_dict() for r in self.extra_runs]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainingPlan:
        d = dict(d)
        d["grid"] = Grid(int(d["grid"]["n_theta"]), int(d["grid"]["n_z"]))
        d["speeds"] = tuple(d["speeds"])
        d["compressibility_numbers"] = tuple(d["compressibility_numbers"])
        d["initial_positions"] = tuple(tuple(ip) for ip in d["initial_positions"])
        d["extra_runs"] = tuple(SnapshotRun.from_dict(r) for r in d.get("extra_runs", ()))
        return cls(**d)


@dataclass
class PointBases:
    """What the parametric model keeps of one training point.

    Attributes
    ----------
    speed, compressibility_number : float
        The training point (ω [rad/s], Λ).
    film, gamma : list of (basis, singular values) per group
        POD bases with ``stored_rank`` modes (or fewer) and their singular values.
    deim : list of dict family -> (basis, singular values) per group
    psi_scale : list of float
        RMS nodal ψ per group (integrator tolerance scale).
    """

    speed: float
    compressibility_number: float
    film: list[tuple[np.ndarray, np.ndarray]]
    gamma: list[tuple[np.ndarray, np.ndarray]]
    deim: list[dict[str, tuple[np.ndarray, np.ndarray]]]
    psi_scale: list[float]
    stats: dict = field(default_factory=dict)


@dataclass
class OfflineModel:
    """One reduced model assembled offline: the online operators of a fixed basis and the domain it serves.

    The reduced operators do not depend on (ω, Λ) (these enter the online model only as scalars: Λ, c_s, σ, p_a and
    the radial growth), so a fixed basis can be assembled once, offline, and stored in the model file; online, a
    point only selects its model.

    Attributes
    ----------
    kind : {"cell", "global"}
        "cell": the union of the bases of the four corners of one training cell, serving the points of that cell;
        "global": the union of every training point's bases, serving the whole box.
    speed_range : (float, float)
        Speeds the model serves [rad/s] (its cell, or the training box).
    compressibility_range : (float, float)
        Λ values it serves.
    corners : tuple of int
        Indices (in ``TrainingPlan.points``) of the training points whose bases were combined.
    groups : list of ReducedGroup
        The online operators, one per bearing group.
    film, gamma : list of ndarray
        The POD bases of each group (to project full-order states and carry states between models).
    concentric_state : ndarray
        Reduced image of the concentric state at the domain's centre (seeds the reduced steady-state Newton).
    """

    kind: str
    speed_range: tuple[float, float]
    compressibility_range: tuple[float, float]
    corners: tuple[int, ...]
    groups: list
    film: list[np.ndarray]
    gamma: list[np.ndarray]
    concentric_state: np.ndarray

    def __post_init__(self) -> None:
        if self.kind not in ("cell", "global"):
            raise ParameterError(f"kind must be 'cell' or 'global', got {self.kind!r}")
        if not (len(self.groups) == len(self.film) == len(self.gamma) >= 1):
            raise ParameterError("one film and one mid-plane basis per reduced group are needed")

    @property
    def centre(self) -> tuple[float, float]:
        """Centre (ω [rad/s], Λ) of the domain the model serves."""
        return (0.5 * sum(self.speed_range), 0.5 * sum(self.compressibility_range))
