"""Regenerate the shipped default model ``models/default-40x40.npz``.

The paper's training protocol (§5.2): FOM runs at {50, 100, 150} krpm × Λ ∈ {10, 25, 50} on a 40 × 40 grid,
ε₀ = 0, 20 revolutions, 50 snapshots per revolution, imbalance on. gbrom's defaults: per-bearing bases with the
recommended ranks, and offline operators of one global basis (the union of the nine training points' bases at the
ranks of ``gbrom.parametric.training.global_ranks``, chosen by scripts/study_global_ranks.py;
scripts/compare_offline_operators.py compares it with per-cell bases and online adaptation), so that
online a model is selected, never assembled.

    python scripts/train_default_model.py [--workers 2] [--cache .cache/snapshots] [--output models/default-40x40.npz]
"""

from __future__ import annotations

import argparse
import time

from gbrom.parameters import Grid
from gbrom.parametric.modelfile import save_model
from gbrom.parametric.training import TrainingPlan, train_parametric_model


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (1: serial)")
    ap.add_argument("--cache", default=".cache/snapshots", help="snapshot cache directory")
    ap.add_argument("--output", default="models/default-40x40.npz")
    ap.add_argument("--grid", type=int, default=40)
    args = ap.parse_args(argv)
    plan = TrainingPlan(grid=Grid(args.grid, args.grid), stored_rank=40)
    t0 = time.perf_counter()
    model = train_parametric_model(
        plan,
        executor="process" if args.workers > 1 else "serial",
        workers=args.workers if args.workers > 1 else None,
        cache_dir=args.cache,
    )
    path = save_model(model, args.output)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
