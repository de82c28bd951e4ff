"""Choose the run statistic of the error indicator on the enrichment candidate pool, not on the validation set.

The candidate pool of :func:`gbrom.parametric.enrichment.candidate_pool` (seeded random runs: starts, steps, shocks,
ramps; ``--inside`` runs in the training box with seed 9176 and ``--outside`` runs just outside it, seed 4242,
margin 0.07, as the training helper drew them) is run by the FOM (through the snapshot cache of
scripts/train_default_model.py, ``.cache/snapshots``) and by the shipped model as :func:`candidate_errors` runs it,
keeping the model's indicator η(t). The Spearman ρ of every candidate statistic of η (and of the combinations with
the normalised (ω, Λ) distance to the training box) with the worse bearing's whole-run orbit error is printed and
written as JSON; docs/error_indicator.md records the choice made from it.

    python scripts/study_indicator_pool.py --model models/default-40x40.npz [--workers 2]
        [--inside 24] [--outside 24] [--cache .cache/snapshots] [--json docs/figures/error_indicator_pool.json]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr
from study_error_indicator import STATISTICS, run_statistics

from gbrom.analysis.metrics import orbit_error
from gbrom.errors import GbromError
from gbrom.parametric.enrichment import DEFAULT_POOL_SEED, candidate_pool, fom_orbits
from gbrom.parametric.modelfile import load_model

#: The outside pool of the training helper (seed, margin as a fraction of the box span).
OUTSIDE_SEED, OUTSIDE_MARGIN = 4242, 0.07


def rom_run(model, plan, run, orbit) -> dict:
    """The model's run as :func:`gbrom.parametric.enrichment.candidate_errors` runs it: the worse bearing's orbit
    error (whole run), η(t) and the largest normalised (ω, Λ) distance to the training box along the run."""
    op = run.operating_point(plan)
    kw = {
        "revolutions": plan.revolutions,
        "outputs_per_revolution": plan.outputs_per_revolution,
        "initial_position": run.initial_position,
        "imbalance": run.imbalance,
    }
    if op.is_constant:
        res = model.adapt(op.speed_at(0.0), op.compressibility_number_at(0.0)).simulate(op, **kw)
    else:
        from gbrom.online.session import simulate_varying

        res = simulate_varying(model, op, **kw)
    if res.eccentricity.shape != orbit[1].shape:
        return {}
    e = orbit_error(res.eccentricity, orbit[1])
    dist = max(model.distance(op.speed_at(t), op.compressibility_number_at(t)) for t in np.asarray(res.time)[::10])
    return {"error": float(max(e)), "eta": np.asarray(res.error_indicator, dtype=float), "distance": float(dist)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--inside", type=int, default=24)
    ap.add_argument("--outside", type=int, default=24)
    ap.add_argument("--cache", default=".cache/snapshots")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default="docs/figures/error_indicator_pool.json")
    ap.add_argument("--series", default=None, help="also save every run's η(t) to this .npz (arr_0, arr_1, ...)")
    ap.add_argument("--fom-only", action="store_true", help="only fill the FOM cache")
    args = ap.parse_args(argv)
    model = load_model(args.model)
    plan, params = model.plan, model.params
    pool = []
    if args.inside:
        pool += [("inside", r) for r in candidate_pool(plan, params, size=args.inside, seed=DEFAULT_POOL_SEED)]
    if args.outside:
        pool += [
            ("outside", r)
            for r in candidate_pool(plan, params, size=args.outside, seed=OUTSIDE_SEED, margin=OUTSIDE_MARGIN)
        ]
    runs = [r for _, r in pool]
    t0 = time.perf_counter()
    executor = "process" if args.workers > 1 else "serial"
    orbits = fom_orbits(
        plan, params, runs, cache_dir=args.cache, executor=executor, workers=args.workers, progress=True
    )
    print(f"FOM of {len(runs)} candidates: {time.perf_counter() - t0:.0f} s", flush=True)
    if args.fom_only:
        return 0
    rows, series = [], []
    for (group, run), (_, orbit) in zip(pool, orbits, strict=True):
        if orbit is None:
            continue  # FOM contact: not a usable candidate (as candidate_errors)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                r = rom_run(model, plan, run, orbit)
            except GbromError:
                r = {}
        if not r:
            print(f"  {run.label() if hasattr(run, 'label') else run}: h-ROM failed, left out", flush=True)
            continue
        st = run_statistics(r["eta"], plan.outputs_per_revolution, r["distance"])
        series.append(r["eta"])
        rows.append({"group": group, "kind": run.kind, "error": r["error"], "distance": r["distance"], **st})
        print(
            f"  {group:7s} {run.kind:6s} err {100 * r['error']:.3f} % d {r['distance']:.3f} "
            + " ".join(f"{k} {v:.3g}" for k, v in st.items()),
            flush=True,
        )
    out = {"model": args.model, "cases": len(rows), "correlation": {}, "rows": rows}
    for sel_name, pick in (("all", None), ("inside", "inside"), ("outside", "outside")):
        sel = [r for r in rows if pick is None or r["group"] == pick]
        err = np.array([r["error"] for r in sel])
        out["correlation"][sel_name] = {"cases": len(sel)}
        for key in STATISTICS:
            rho = float(spearmanr([r[key] for r in sel], err)[0])
            out["correlation"][sel_name][key] = rho
    for key in STATISTICS:
        c = out["correlation"]
        print(
            f"  {key:16s} rho all {c['all'][key]:+.3f} | inside {c['inside'][key]:+.3f} "
            f"| outside {c['outside'][key]:+.3f}"
        )
    if args.series:
        np.savez(args.series, *series)
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
