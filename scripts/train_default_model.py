"""Regenerate the shipped default model ``models/default-40x40.npz``.

The paper's training grid (§5.2): FOM runs at {50, 100, 150} krpm × Λ ∈ {10, 25, 50} on a 40 × 40 grid, 20
revolutions, 50 snapshots per revolution; at every point the paper's centred run with imbalance plus (issue 12) one
drawn run of each kind — an off-centre and tilted start (a bearing at eccentricity up to 0.6), a step load and a
shock load (0.5–3 and 1–3 × m g/2 in a random direction), a slow ω and Λ ramp within half a grid spacing —
with imbalance on or off (seed ``--run-seed``); then greedy enrichment (gbrom.parametric.enrichment) adds the runs of
a seeded candidate pool the model reproduces worst until the pool's worst error is ``--target-error`` or
``--budget`` runs were added. gbrom's defaults: per-bearing bases with the recommended ranks, and offline operators
of one global basis at the ranks ``GLOBAL_RANKS`` below (chosen by scripts/study_training.py: errors at the paper's
four points and on the candidate pool against the online cost), so that online a model is selected, never
assembled. ``--paper`` trains the paper's plan alone (centred runs; the model shipped before issue 12).

    python scripts/train_default_model.py [--workers 2] [--cache .cache/snapshots] [--output models/default-40x40.npz]
        [--budget 6] [--target-error 0.01] [--paper]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from gbrom.parameters import Grid, RotorBearingParameters
from gbrom.parametric.enrichment import DEFAULT_POOL_SEED, candidate_pool, enrich
from gbrom.parametric.modelfile import save_model
from gbrom.parametric.training import TrainingPlan, draw_runs, global_ranks, train_parametric_model
from gbrom.rom.bases import ReductionRanks

#: Global-basis ranks of the shipped model with the richer training (film, quadratic DEIM s_v); the other ranks as
#: gbrom.parametric.training.global_ranks. None: global_ranks unchanged.
GLOBAL_FILM_RANK, GLOBAL_V_RANK = None, None


def shipped_offline_ranks() -> ReductionRanks:
    ranks = global_ranks(ReductionRanks.recommended())
    if GLOBAL_FILM_RANK is not None:
        ranks = replace(ranks, film=GLOBAL_FILM_RANK, v=GLOBAL_V_RANK)
    return ranks


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (1: serial)")
    ap.add_argument("--cache", default=".cache/snapshots", help="snapshot cache directory")
    ap.add_argument("--output", default="models/default-40x40.npz")
    ap.add_argument("--grid", type=int, default=40)
    ap.add_argument("--paper", action="store_true", help="the paper's plan only (centred runs, no enrichment)")
    ap.add_argument("--run-seed", type=int, default=1, help="seed of the drawn runs at the training points")
    ap.add_argument("--budget", type=int, default=6, help="greedy enrichment: at most this many added runs")
    ap.add_argument("--target-error", type=float, default=0.01, help="greedy enrichment target (fraction)")
    ap.add_argument("--pool-size", type=int, default=24, help="candidate runs of the enrichment")
    ap.add_argument("--pool-seed", type=int, default=DEFAULT_POOL_SEED)
    args = ap.parse_args(argv)
    params = RotorBearingParameters()
    plan = TrainingPlan(grid=Grid(args.grid, args.grid), stored_rank=40)
    seam = {
        "executor": "process" if args.workers > 1 else "serial",
        "workers": args.workers if args.workers > 1 else None,
    }
    t0 = time.perf_counter()
    if args.paper:
        model = train_parametric_model(plan, cache_dir=args.cache, **seam)
    else:
        plan = plan.with_runs(draw_runs(plan, params, seed=args.run_seed))
        pool = candidate_pool(plan, params, size=args.pool_size, seed=args.pool_seed)
        model = enrich(
            plan,
            params,
            pool=pool,
            target_error=args.target_error,
            budget=args.budget,
            cache_dir=args.cache,
            progress=True,
            offline_ranks=shipped_offline_ranks(),
            **seam,
        ).model
    path = save_model(model, args.output)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
