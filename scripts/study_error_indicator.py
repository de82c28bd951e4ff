"""How well the h-ROM's error indicator tracks the true error on the validation set (issue 12, item 4).

Every case of ``models/validation-set.json`` is run by the model as the product runs it and by the FOM (cached
references, gbrom.parametric.validation); ``evaluate(..., extra=indicator_columns)`` adds statistics of the run's
indicator η(t) (:mod:`gbrom.rom.indicator`). The Spearman rank correlation (``scipy.stats.spearmanr``) of each
statistic with the true error (the worse bearing, whole run) is printed and written as JSON; the scatter plot of the
chosen statistic goes to ``docs/figures/error_indicator.png``.

    python scripts/study_error_indicator.py --model models/default-40x40.npz [--workers 2]
        [--cache .cache/validation] [--json docs/figures/error_indicator.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from gbrom.parametric.validation import TAIL_REVOLUTIONS, evaluate, load_validation_set

#: Markers of this study's section in docs/results.md (scripts/reproduce_paper.py keeps it).
SECTION_BEGIN, SECTION_END = "<!-- error-indicator: begin -->", "<!-- error-indicator: end -->"
#: The statistic of η(t) reported as the run's indicator (chosen on the measured correlations, see the docs).
CHOSEN = "eta_mean"


def indicator_columns(case, rom_run, ref_run) -> dict:
    """Statistics of the run's indicator η(t): mean, RMS, maximum, 90th percentile, mean over the last revolutions."""
    res = rom_run.result
    eta = None if res is None else res.error_indicator
    if eta is None or np.size(eta) == 0:
        return {k: math.nan for k in ("eta_mean", "eta_rms", "eta_max", "eta_p90", "eta_tail")}
    eta = np.asarray(eta, dtype=float)
    tail = eta[-(TAIL_REVOLUTIONS * case.outputs_per_revolution + 1) :]
    return {
        "eta_mean": float(np.mean(eta)),
        "eta_rms": float(np.sqrt(np.mean(eta**2))),
        "eta_max": float(np.max(eta)),
        "eta_p90": float(np.percentile(eta, 90)),
        "eta_tail": float(np.mean(tail)),
    }


def correlations(rows: list[dict]) -> dict:
    """Spearman ρ (and p-value) of every indicator statistic with the worse bearing's error (whole run, tail)."""
    ok = [r for r in rows if all(math.isfinite(r[k]) for k in ("e1", "e2", "eta_mean"))]
    err = np.array([max(r["e1"], r["e2"]) for r in ok])
    err_tail = np.array([max(r["e1_tail"], r["e2_tail"]) for r in ok])
    out = {"cases": len(ok)}
    for key in ("eta_mean", "eta_rms", "eta_max", "eta_p90", "eta_tail"):
        x = np.array([r[key] for r in ok])
        rho, p = spearmanr(x, err)
        rho_t, p_t = spearmanr(x, err_tail)
        out[key] = {"rho": float(rho), "p": float(p), "rho_tail": float(rho_t), "p_tail": float(p_t)}
    # the chosen statistic: a bootstrap interval over the cases, the cases inside the box, the scale by error band
    x = np.array([r[CHOSEN] for r in ok])
    rng = np.random.default_rng(0)
    boot = []
    for _ in range(2000):
        i = rng.integers(0, len(ok), len(ok))
        boot.append(spearmanr(x[i], err[i])[0])
    inside = np.array([bool(r["inside"]) for r in ok])
    out["chosen"] = {
        "statistic": CHOSEN,
        "bootstrap_95": [float(np.nanpercentile(boot, 2.5)), float(np.nanpercentile(boot, 97.5))],
        "rho_inside": float(spearmanr(x[inside], err[inside])[0]),
        "cases_inside": int(inside.sum()),
        "bands": {
            label: [float(np.min(x[sel])), float(np.median(x[sel])), float(np.max(x[sel])), int(sel.sum())]
            for label, sel in (
                ("error < 0.5 %", err < 0.005),
                ("0.5 % to 1 %", (err >= 0.005) & (err < 0.01)),
                ("1 % to 2 %", (err >= 0.01) & (err < 0.02)),
                ("error >= 2 %", err >= 0.02),
            )
            if sel.any()
        },
    }
    return out


def plot(rows: list[dict], key: str, corr: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"start": "C0", "step": "C1", "shock": "C3", "ramp": "C2", "outside": "C7"}
    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    for kind, c in colours.items():
        sel = [r for r in rows if r["kind"] == kind and math.isfinite(r[key]) and math.isfinite(r["e1"])]
        if sel:
            ax.scatter(
                [r[key] for r in sel], [100 * max(r["e1"], r["e2"]) for r in sel], c=c, label=kind, s=28, alpha=0.85
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"error indicator η, {key.replace('eta_', '')} over the run [-]")
    ax.set_ylabel("orbit error, worse bearing [%]")
    ax.set_title(f"validation set: Spearman ρ = {corr[key]['rho']:.2f} ({corr['cases']} cases)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--set", default="models/validation-set.json")
    ap.add_argument("--cache", default=".cache/validation")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--figure", default="docs/figures/error_indicator.png")
    ap.add_argument("--json", default="docs/figures/error_indicator.json")
    args = ap.parse_args(argv)
    cases = load_validation_set(args.set)
    t0 = time.perf_counter()
    rows = evaluate(
        args.model,
        cases,
        executor="process" if args.workers > 1 else "serial",
        workers=args.workers,
        cache_dir=args.cache or None,
        extra=indicator_columns,
    )
    corr = correlations(rows)
    print(f"{corr['cases']} cases, {time.perf_counter() - t0:.1f} s")
    for key, v in corr.items():
        if key not in ("cases", "chosen"):
            print(f"  {key:9s} Spearman rho = {v['rho']:+.3f} (p {v['p']:.1e}); vs tail error {v['rho_tail']:+.3f}")
    ch = corr["chosen"]
    lo, hi = ch["bootstrap_95"]
    print(f"  chosen {CHOSEN}: bootstrap 95 % interval [{lo:.2f}, {hi:.2f}]")
    print(f"    inside the box ({ch['cases_inside']} cases) rho {ch['rho_inside']:+.3f}")
    print(f"    {CHOSEN} by error band (min / median / max, cases):")
    for label, (a, med, b, n) in ch["bands"].items():
        print(f"    {label:14s} {a:.3f} / {med:.3f} / {b:.3f} ({n})")
    for r in rows:
        print(f"  {r['name']:5s} {r['kind']:8s} err {100 * max(r['e1'], r['e2']):6.2f} %  eta_mean {r['eta_mean']:.2e}")
    plot(rows, CHOSEN, corr, Path(args.figure))
    keep = ("name", "kind", "inside", "e1", "e2", "e1_tail", "e2_tail", "eta_mean", "eta_rms", "eta_max", "eta_p90")
    payload = {
        "model": args.model,
        "set": args.set,
        "chosen": CHOSEN,
        "correlation": corr,
        "rows": [{k: r[k] for k in (*keep, "eta_tail")} for r in rows],
    }
    Path(args.json).write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
