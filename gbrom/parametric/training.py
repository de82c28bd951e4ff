"""Offline training over a tensor grid of (rotor speed, compressibility number) points.

For each training point a FOM run (the paper's §5.2: ε₀ = 0, 20 revolutions, 50 snapshots per revolution,
imbalance on) gives snapshots, from which the POD bases (films, mid-planes) and the DEIM bases of the coefficient
families are computed. Snapshot runs go through the executor seam (:func:`gbrom.execution.executors.map_tasks`: serial,
local processes or Dask) and are cached on disk under a key of their parameters and of the code version, so an
interrupted training resumes where it stopped. :func:`train_parametric_model` assembles the
:class:`~gbrom.parametric.parametric_model.ParametricModel`.

Offline only: the online runtime (model files, the parametric model, the FMU) never imports this module; what it
needs of a training (the plan, the bases per point) is plain data in :mod:`gbrom.parametric.pointdata`.
"""

from __future__ import annotations

import hashlib
import json
import math
import time as _time
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .. import __version__
from ..model.fom import FullOrderModel
from ..parameters import Grid, OperatingPoint, RotorBearingParameters, to_rpm
from ..reduction import pod
from ..rom.bases import FAMILIES, ReductionRanks
from ..rom.snapshots import FilmSnapshots
from .parametric_model import ParametricModel
from .pointdata import PointBases, TrainingPlan

__all__ = [
    "SNAPSHOT_MODULES",
    "PointBases",
    "SnapshotTask",
    "TrainingPlan",
    "code_version",
    "compute_point",
    "run_snapshot_task",
    "snapshot_sources",
    "train_parametric_model",
    "train_points",
]

#: The modules that compute a snapshot (the FOM run and the snapshot arrays); the cache key hashes their whole import
#: closure, so that any change of the model, the integrator or the physics invalidates cached snapshots.
SNAPSHOT_MODULES = ("model.fom", "model.transient", "rom.snapshots")

#: Ranks of a global offline basis relative to the one-point ranks (it serves the whole training box): film × 1.1,
#: quadratic DEIM rank s_v × 0.8, the others unchanged (raising the mid-plane rank 10 -> 11 changed nothing).
#: Measured by scripts/study_global_ranks.py (docs/global_basis.md): the film rank sets the error, s_v hardly matters
#: (20 -> 16 changes it by < 0.1 percentage point); at 40 × 40 this gives 22/10/3/10/16/10/6, ≤ 0.63 % at the
#: paper's four points and ≤ 1.56 % at the validation points V1-V5, with a 3.55 MB (float64) quadratic operator
#: instead of 17.6 MB at the former 1.5 × all ranks.
GLOBAL_FILM_RANK_FACTOR = 1.1
GLOBAL_QUADRATIC_DEIM_RANK_FACTOR = 0.8


def global_ranks(ranks: ReductionRanks) -> ReductionRanks:
    """Ranks of the global offline basis of a training with one-point ranks ``ranks`` (see
    :data:`GLOBAL_FILM_RANK_FACTOR`); every rank at least 1."""
    return replace(
        ranks,
        film=max(1, math.floor(GLOBAL_FILM_RANK_FACTOR * ranks.film)),
        v=max(1, math.floor(GLOBAL_QUADRATIC_DEIM_RANK_FACTOR * ranks.v)),
    )


#: Ranks of the shipped model's global basis (from the recommended per-bearing ranks).
GLOBAL_RANKS = global_ranks(ReductionRanks.recommended())


def snapshot_sources(package_dir: str | Path | None = None) -> dict[str, Path]:
    """Source files the cached snapshots depend on: the import closure of :data:`SNAPSHOT_MODULES`.

    Parameters
    ----------
    package_dir : str or Path, optional
        Folder of the gbrom package (default: this installation's).

    Returns
    -------
    dict
        Dotted module name relative to the package -> source file, sorted by name.
    """
    from ..execution.sources import import_closure

    root = Path(__file__).resolve().parents[1] if package_dir is None else Path(package_dir)
    return import_closure(root, SNAPSHOT_MODULES)


def code_version(package_dir: str | Path | None = None) -> str:
    """gbrom version plus a hash of the sources the snapshots depend on (cache key component).

    The hash covers every module of :func:`snapshot_sources` (its name and its bytes), not where the package lies.
    """
    h = hashlib.sha256(__version__.encode())
    for name, path in snapshot_sources(package_dir).items():
        h.update(f"\0{name}\0".encode())
        h.update(path.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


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


def train_parametric_model(
    plan: TrainingPlan,
    params: RotorBearingParameters | None = None,
    *,
    ranks: ReductionRanks | None = None,
    coupling: str = "per-bearing",
    method: str = "offline",
    weights: str = "linear",
    offline: str | None = "global",
    offline_ranks: ReductionRanks | None = None,
    executor="serial",
    workers=None,
    scheduler=None,
    cache_dir=None,
    progress: bool = True,
) -> ParametricModel:
    """Train a parametric model over the plan's tensor grid (FOM snapshots, POD and DEIM bases per point), then
    assemble its offline operators.

    Parameters
    ----------
    method : str
        Default of :meth:`ParametricModel.adapt` ("offline": select the offline operators, no online assembly).
    offline : {"global", "cells"} or None
        Offline operators to assemble (:meth:`ParametricModel.build_offline`); None: none (then ``method`` must be
        an online one). Default "global": one basis for the whole box, the most accurate at the paper's and at
        validation points (scripts/compare_offline_operators.py; ranks from scripts/study_global_ranks.py).
    offline_ranks : ReductionRanks, optional
        Ranks of the offline bases (default ``ranks``; :func:`global_ranks` of them for a global basis).
    """
    params = params or RotorBearingParameters()
    if ranks is None:
        ranks = ReductionRanks() if coupling == "joint" else ReductionRanks.recommended()
    t0 = _time.perf_counter()
    pts = train_points(
        plan,
        params,
        ranks=ranks,
        coupling=coupling,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        cache_dir=cache_dir,
        progress=progress,
    )
    info = {
        "training_time": _time.perf_counter() - t0,
        "code_version": code_version(),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "point_stats": [p.stats for p in pts],
    }
    model = ParametricModel(params, plan, ranks, coupling, pts, method="union", weights=weights, info=info)
    if offline is not None:
        t1 = _time.perf_counter()
        if offline_ranks is None:
            offline_ranks = global_ranks(ranks) if offline == "global" else ranks
        model.build_offline(offline, offline_ranks)
        info["offline_assembly_time"] = _time.perf_counter() - t1
    model.method = method
    model.check_offline()  # a default "offline" method needs the operators
    return model
