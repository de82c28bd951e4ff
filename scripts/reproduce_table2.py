"""Reproduce the paper's Table 2: the parametric h-ROM at the four test points (paper §5.5), then beat it.

Test points at 40 × 40 with imbalance, 20 revolutions, 50 outputs per revolution:
#1 (100 krpm, Λ = 25, ε₀ = 0), #2 (100, 25, ε₀ = [0.2, 0.2, 3°, −3°]), #3 (87, 38, 0), #4 (87, 38, ε₀ as #2).
For each adaptation scheme it prints the error per bearing (paper metric) and the speed-up over the FOM measured
side by side in this process, with the adaptation time counted in.

    python scripts/reproduce_table2.py [--model models/default-40x40.npz] [--methods offline union grassmann]
           [--json out/table2.json]

The model must have been trained on the paper's grid {50, 100, 150} krpm × {10, 25, 50} (the default model is).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

from gbrom.analysis.metrics import orbit_error
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import OperatingPoint, krpm
from gbrom.parametric.modelfile import load_model
from gbrom.rom.bases import ReductionRanks

D3 = math.radians(3.0)
TEST_POINTS = {
    "#1": (100.0, 25.0, (0.0, 0.0, 0.0, 0.0)),
    "#2": (100.0, 25.0, (0.2, 0.2, D3, -D3)),
    "#3": (87.0, 38.0, (0.0, 0.0, 0.0, 0.0)),
    "#4": (87.0, 38.0, (0.2, 0.2, D3, -D3)),
}
PAPER = {
    "#1": ((0.0638, 0.0640), 40.0),
    "#2": ((1.25, 1.10), 66.0),
    "#3": ((11.1, 11.6), 86.0),
    "#4": ((11.5, 12.0), 101.0),
}


def run(
    model, methods, revolutions=20.0, outputs_per_revolution=50, ranks: ReductionRanks | None = None, fom_results=None
) -> list[dict]:
    fom = FullOrderModel(model.params, model.plan.grid)
    refs = fom_results if fom_results is not None else {}
    rows = []
    for key, (w, lam, e0) in TEST_POINTS.items():
        op = OperatingPoint(krpm(w), lam)
        if key not in refs:
            t0 = time.perf_counter()
            res = fom.simulate(
                op,
                revolutions=revolutions,
                outputs_per_revolution=outputs_per_revolution,
                initial_position=e0,
                imbalance=True,
            )
            refs[key] = (res, time.perf_counter() - t0)
        ref, fom_time = refs[key]
        for method in methods:
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                rom = model.adapt(krpm(w), lam, method=method, ranks=None if method == "offline" else ranks)
            t_adapt = time.perf_counter() - t0
            res = rom.simulate(
                op,
                revolutions=revolutions,
                outputs_per_revolution=outputs_per_revolution,
                initial_position=e0,
                imbalance=True,
            )
            total = time.perf_counter() - t0
            err = orbit_error(res, ref)
            row = {
                "point": key,
                "method": method,
                "error_percent": [100 * e for e in err],
                "speedup": fom_time / total,
                "speedup_integration": ref.stats["wall_time"] / res.stats["wall_time"],
                "fom_s": fom_time,
                "rom_total_s": total,
                "adapt_s": t_adapt,
                "rom_steps": res.stats["n_steps"],
                "fom_steps": ref.stats["n_steps"],
                "warnings": len(caught),
                "paper_error_percent": PAPER[key][0],
                "paper_speedup": PAPER[key][1],
            }
            rows.append(row)
            print(
                f"{key} {method:10s} error {row['error_percent'][0]:6.3f} % / {row['error_percent'][1]:6.3f} % "
                f"(paper {PAPER[key][0][0]} / {PAPER[key][0][1]} %)  speed-up ×{row['speedup']:.1f} with "
                f"adaptation {t_adapt:.2f} s (paper ×{PAPER[key][1]:g})  FOM {fom_time:.2f} s, h-ROM "
                f"{total:.2f} s, {len(caught)} warnings",
                flush=True,
            )
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument(
        "--methods",
        nargs="+",
        default=["offline", "union", "grassmann"],
        choices=["offline", "union", "grassmann", "nearest"],
        help="offline: the model file's offline operators (selection, no assembly; fixed ranks); the others adapt "
        "the bases and assemble online (the paper's ITSGM is 'grassmann')",
    )
    ap.add_argument("--revolutions", type=float, default=20.0)
    ap.add_argument("--paper-ranks", action="store_true", help="use half the paper's ranks per bearing")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    model = load_model(args.model)
    ranks = ReductionRanks.per_bearing_default() if args.paper_ranks else None
    rows = run(model, args.methods, args.revolutions, ranks=ranks)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
