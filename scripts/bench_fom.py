"""Benchmark of the full-order model on the paper's set #1 (100 krpm, Λ = 25, imbalance on).

Prints, per grid and solver setting (:class:`~gbrom.model.fom.SolverSettings`: ``legacy`` = before issue 10,
``default``, ``tuned``; docs/fom_baseline.md), the wall time of 20 revolutions with 50 outputs per revolution, the
time per revolution, the integrator's steps, right-hand-side and Jacobian evaluations and LU factorisations.

    python scripts/bench_fom.py [--grids 20 40 60] [--revolutions 20] [--settings legacy default tuned]
"""

from __future__ import annotations

import argparse
import time

from gbrom.model.fom import FullOrderModel, SolverSettings
from gbrom.parameters import Grid, OperatingPoint, krpm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[20, 40, 60], help="n for n × n grids")
    ap.add_argument("--revolutions", type=float, default=20.0)
    ap.add_argument("--outputs-per-revolution", type=int, default=50)
    ap.add_argument(
        "--settings", nargs="+", default=["legacy", "tuned"], choices=["legacy", "default", "tuned"],
        help="named SolverSettings to compare side by side",
    )  # fmt: skip
    args = ap.parse_args(argv)
    op = OperatingPoint(krpm(100), 25.0)
    print(
        f"FOM benchmark, set #1 ({op.describe()}), imbalance on, {args.revolutions:g} revolutions, "
        f"{args.outputs_per_revolution} outputs/rev"
    )
    header = (
        f"{'grid':>7} {'settings':>8} {'unknowns':>8} {'wall [s]':>9} {'s/rev':>8} {'steps':>6} "
        f"{'f evals':>8} {'J evals':>8} {'LUs':>5} {'setup [s]':>9}"
    )
    print(header)
    print("-" * len(header))
    for n in args.grids:
        for name in args.settings:
            fom = FullOrderModel(grid=Grid(n, n), solver=getattr(SolverSettings, name)())
            t0 = time.perf_counter()
            res = fom.simulate(
                op, revolutions=args.revolutions, outputs_per_revolution=args.outputs_per_revolution, imbalance=True
            )
            wall = time.perf_counter() - t0
            s = res.stats
            print(
                f"{n}x{n:<4} {name:>8} {fom.layout.size:>8} {wall:>9.2f} {wall / args.revolutions:>8.3f} "
                f"{s['n_steps']:>6} {s['n_fev']:>8} {s['n_jev']:>8} {s['n_lu']:>5} {s['setup_time']:>9.2f}"
            )


if __name__ == "__main__":
    main()
