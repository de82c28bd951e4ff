"""Reproduce the paper's Table 1: h-ROM vs FOM on set #1 for three grids (mesh sensitivity, paper §5.4).

Set #1: 100 krpm, Λ = 25, ε₀ = 0, no imbalance, 20 revolutions, 50 outputs per revolution. The h-ROM is trained
on that same FOM run. For each grid it prints the paper's error per bearing (relative Frobenius norm of the
orbits), the time-integration speed-up over the FOM measured side by side in this process, and the offline
assembly time, for the paper's configuration (one joint basis, ranks 26/16, DEIM 6/16/30) and for gbrom's
default (per-bearing bases, recommended ranks).

    python scripts/reproduce_table1.py [--grids 20 40 60] [--json out/table1.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gbrom.analysis.metrics import orbit_error
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import Grid, OperatingPoint, krpm
from gbrom.rom.bases import ReductionRanks
from gbrom.rom.reductor import build_hrom
from gbrom.rom.snapshots import FilmSnapshots

PAPER = {20: ((0.0576, 0.0473), 4.0), 40: ((0.429, 0.391), 50.0), 60: ((0.273, 0.271), 391.0)}
CONFIGS = {
    "paper (joint, 26/16/6/16/30)": ("joint", ReductionRanks()),
    "gbrom (per-bearing, recommended)": ("per-bearing", ReductionRanks.recommended()),
}


def run(grids, revolutions=20.0, outputs_per_revolution=50, repeat=1) -> list[dict]:
    op = OperatingPoint(krpm(100), 25.0)
    rows = []
    for n in grids:
        fom = FullOrderModel(grid=Grid(n, n))
        t0 = time.perf_counter()
        ref = fom.simulate(op, revolutions=revolutions, outputs_per_revolution=outputs_per_revolution, imbalance=False)
        fom_total = time.perf_counter() - t0
        snaps = FilmSnapshots.from_result(fom, ref, fom.params)
        for name, (coupling, ranks) in CONFIGS.items():
            rom = build_hrom(fom.ops, fom.params, snaps, ranks=ranks, coupling=coupling, operating_point=op)
            best = None
            for _ in range(repeat):
                t0 = time.perf_counter()
                # the FOM's tolerance: Table 1 measures the reduction error at the training point (0.005-0.03 %),
                # which the h-ROM's default rtol 1e-5 (time-stepping error ≈ 0.03 %, sized for off-grid points) hides
                res = rom.simulate(
                    op,
                    revolutions=revolutions,
                    outputs_per_revolution=outputs_per_revolution,
                    imbalance=False,
                    rtol=1e-6,
                    atol=1e-8,
                )
                total = time.perf_counter() - t0
                if best is None or res.stats["wall_time"] < best[0].stats["wall_time"]:
                    best = (res, total)
            res, total = best
            err = orbit_error(res, ref)
            rows.append(
                {
                    "grid": f"{n}x{n}",
                    "config": name,
                    "error_percent": [100 * e for e in err],
                    "speedup_integration": ref.stats["wall_time"] / res.stats["wall_time"],
                    "speedup_total": fom_total / total,
                    "fom_integration_s": ref.stats["wall_time"],
                    "rom_integration_s": res.stats["wall_time"],
                    "fom_steps": ref.stats["n_steps"],
                    "rom_steps": res.stats["n_steps"],
                    "assembly_s": rom.info["assembly_time"],
                    "basis_s": rom.info["basis_time"],
                    "paper_error_percent": PAPER.get(n, (None, None))[0],
                    "paper_speedup": PAPER.get(n, (None, None))[1],
                }
            )
            r = rows[-1]
            print(
                f"{r['grid']:>6}  {name:34s} error {r['error_percent'][0]:.3f} % / {r['error_percent'][1]:.3f} % "
                f"(paper {r['paper_error_percent']})  speed-up ×{r['speedup_integration']:.1f} integration, "
                f"×{r['speedup_total']:.1f} total (paper ×{r['paper_speedup']})  FOM {r['fom_integration_s']:.2f} s "
                f"/ {r['fom_steps']} steps, h-ROM {r['rom_integration_s']:.3f} s / {r['rom_steps']} steps, "
                f"assembly {r['assembly_s']:.2f} s",
                flush=True,
            )
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[20, 40, 60])
    ap.add_argument("--revolutions", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=2, help="h-ROM runs per case (the fastest is reported)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = run(args.grids, args.revolutions, repeat=args.repeat)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
