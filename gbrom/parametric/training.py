"""Offline training over a tensor grid of (rotor speed, compressibility number) points.

For each training point a FOM run (the paper's §5.2: ε₀ = 0, 20 revolutions, 50 snapshots per revolution,
imbalance on) gives snapshots, from which the POD bases (films, mid-planes) and the DEIM bases of the coefficient
families are computed. Snapshot runs go through the executor seam (:func:`gbrom.execution.executors.map_tasks`: serial,
local processes or Dask) and are cached on disk under a key of their parameters and of the code version, so an
interrupted training resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import ParameterError
from ..model.fom import FullOrderModel
from ..parameters import Grid, OperatingPoint, RotorBearingParameters, krpm, to_rpm
from ..reduction import pod
from ..rom.bases import FAMILIES, ReductionRanks
from ..rom.snapshots import FilmSnapshots

__all__ = [
    "PointBases",
    "SnapshotTask",
    "TrainingPlan",
    "code_version",
    "compute_point",
    "run_snapshot_task",
    "train_points",
]

_SOURCE_FILES = (
    "model/fom.py",
    "parameters.py",
    "numerics/integrate.py",
    "state.py",
    "physics/ngt.py",
    "physics/film_coefficients.py",
    "physics/clearance.py",
    "physics/rotor.py",
    "discretization/film.py",
)


def code_version() -> str:
    """gbrom version plus a hash of the sources the snapshots depend on (cache key component)."""
    h = hashlib.sha256(__version__.encode())
    root = Path(__file__).resolve().parents[1]
    for name in _SOURCE_FILES:
        p = root / name
        if p.exists():
            h.update(p.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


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

    @property
    def points(self) -> list[tuple[float, float]]:
        """Training points (ω [rad/s], Λ), speed-major."""
        return [(w, lam) for w in self.speeds for lam in self.compressibility_numbers]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["grid"] = {"n_theta": self.grid.n_theta, "n_z": self.grid.n_z}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainingPlan:
        d = dict(d)
        d["grid"] = Grid(int(d["grid"]["n_theta"]), int(d["grid"]["n_z"]))
        d["speeds"] = tuple(d["speeds"])
        d["compressibility_numbers"] = tuple(d["compressibility_numbers"])
        d["initial_positions"] = tuple(tuple(ip) for ip in d["initial_positions"])
        return cls(**d)


@dataclass(frozen=True)
class SnapshotTask:
    """One FOM snapshot run (picklable, for the executors)."""

    params: dict
    n_theta: int
    n_z: int
    speed: float
    compressibility_number: float
    revolutions: float
    outputs_per_revolution: int
    imbalance: bool
    initial_position: tuple[float, float, float, float]
    rtol: float
    atol: float
    cache_dir: str | None = None

    def key(self) -> str:
        d = asdict(self)
        d.pop("cache_dir")
        d["code_version"] = code_version()
        blob = json.dumps(d, sort_keys=True, default=float).encode()
        return hashlib.sha256(blob).hexdigest()[:24]

    def label(self) -> str:
        return f"{to_rpm(self.speed) / 1e3:.4g} krpm, Λ={self.compressibility_number:.4g}"


def _snapshot_arrays(s: FilmSnapshots) -> dict[str, np.ndarray]:
    out = {"film": s.film, "gamma": s.gamma}
    out.update({f"coef_{k}": v for k, v in s.coefficients.items()})
    return out


def _snapshots_from_arrays(a) -> FilmSnapshots:
    return FilmSnapshots(
        np.asarray(a["film"]), np.asarray(a["gamma"]), {k: np.asarray(a[f"coef_{k}"]) for k in FAMILIES}
    )


def run_snapshot_task(task: SnapshotTask) -> tuple[FilmSnapshots, dict]:
    """Run (or load from the cache) one snapshot simulation; returns the snapshots and run statistics."""
    path = None
    if task.cache_dir is not None:
        path = Path(task.cache_dir) / f"snapshots-{task.key()}.npz"
        if path.exists():
            try:
                with np.load(path, allow_pickle=False) as data:
                    snaps = _snapshots_from_arrays(data)
                    stats = json.loads(str(data["stats_json"]))
                stats["cached"] = True
                return snaps, stats
            except (OSError, ValueError, KeyError):
                path.unlink(missing_ok=True)  # corrupted cache entry: recompute
    params = RotorBearingParameters.from_dict(task.params)
    fom = FullOrderModel(params, Grid(task.n_theta, task.n_z))
    op = OperatingPoint(task.speed, task.compressibility_number)
    t0 = _time.perf_counter()
    res = fom.simulate(
        op,
        revolutions=task.revolutions,
        outputs_per_revolution=task.outputs_per_revolution,
        initial_position=task.initial_position,
        imbalance=task.imbalance,
        rtol=task.rtol,
        atol=task.atol,
    )
    snaps = FilmSnapshots.from_result(fom, res, params)
    stats = {k: v for k, v in res.stats.items()}
    stats["total_time"] = _time.perf_counter() - t0
    stats["cached"] = False
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **_snapshot_arrays(snaps), stats_json=np.array(json.dumps(stats)))
        tmp.replace(path)  # atomic: an interrupted write never leaves a half file under the final name
    return snaps, stats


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


def _pod_keep(X: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    res = pod(X, rank=min(rank, min(X.shape)))
    return res.basis, res.singular_values[: res.rank]


def compute_point(
    snapshots: FilmSnapshots,
    speed: float,
    lam: float,
    groups: list[tuple[int, ...]],
    ranks: ReductionRanks,
    stored_rank: int,
) -> PointBases:
    """POD and DEIM bases of one training point, keeping ``stored_rank`` modes of each."""
    film, gamma, deim, scale = [], [], [], []
    for gb in groups:
        mats = snapshots.stacked(gb)
        film.append(_pod_keep(mats["film"], max(stored_rank, ranks.film)))
        gamma.append(_pod_keep(mats["gamma"], max(stored_rank, ranks.gamma)))
        deim.append({k: _pod_keep(mats[k], max(stored_rank, ranks.deim_rank(k))) for k in FAMILIES})
        scale.append(float(np.sqrt(np.mean(mats["film"] ** 2))))
    return PointBases(float(speed), float(lam), film, gamma, deim, scale)


def _train_task(args):
    tasks, groups, ranks, stored_rank = args
    snaps, stats = None, []
    for task in tasks:
        s, st = run_snapshot_task(task)
        snaps = s if snaps is None else snaps.concatenate(s)
        stats.append(st)
    pb = compute_point(snaps, tasks[0].speed, tasks[0].compressibility_number, groups, ranks, stored_rank)
    pb.stats = {"runs": stats}
    return pb


def train_points(
    plan: TrainingPlan,
    params: RotorBearingParameters,
    *,
    ranks: ReductionRanks,
    coupling: str,
    executor="serial",
    workers=None,
    scheduler=None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> list[PointBases]:
    """Snapshot runs and bases at every training point, through the executor seam.

    Returns
    -------
    list of PointBases
        In the order of :attr:`TrainingPlan.points`.
    """
    from ..execution.executors import map_tasks

    groups = [(1, 2)] if coupling == "joint" else [(1,), (2,)]
    items = []
    for w, lam in plan.points:
        tasks = [
            SnapshotTask(
                params.to_dict(),
                plan.grid.n_theta,
                plan.grid.n_z,
                w,
                lam,
                plan.revolutions,
                plan.outputs_per_revolution,
                plan.imbalance,
                ip,
                plan.rtol,
                plan.atol,
                None if cache_dir is None else str(cache_dir),
            )
            for ip in plan.initial_positions
        ]
        items.append((tasks, groups, ranks, plan.stored_rank))
    return map_tasks(
        _train_task,
        items,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        description="training points",
        label=lambda it: it[0][0].label(),
    )
