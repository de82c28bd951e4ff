"""Evaluate a parametric model on the validation set against the FOM (issue 12, item 2).

Every case of ``models/validation-set.json`` (scripts/make_validation_set.py) is run by the FOM (tuned solver
settings, cached in ``--cache``) and by the model as the product runs it (gbrom.parametric.validation), and the
paper's orbit error is taken per bearing. Prints the distribution (median, 95th percentile, maximum per bearing,
inside and outside the training box separately) and the per-case table, writes the figure
``docs/figures/validation_errors.png`` (per-case bars and the CDF per bearing, with the 1 % and 2 % lines) and the
rows and summary as JSON next to it.

    python scripts/validate_model.py --model models/default-40x40.npz [--workers 2] [--json out.json]
        [--set models/validation-set.json] [--figure docs/figures/validation_errors.png] [--markdown table.md]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from gbrom import __version__
from gbrom.parametric.validation import evaluate, load_validation_set, summarize

#: The issue's goals: every case ≤ 2 % per bearing, the 95th percentile ≤ 1 %.
GOAL_MAX, GOAL_P95 = 0.02, 0.01
_KIND_COLOURS = {"start": "C0", "step": "C1", "shock": "C3", "ramp": "C2", "outside": "C7"}


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{100 * x:.2f} %"


def summary_table(summary: dict) -> str:
    """Markdown: per group and bearing the median, 95th percentile and maximum."""
    lines = [
        "| cases | finished | bearing | median | 95th percentile | maximum (case) |",
        "|---|---|---|---|---|---|",
    ]
    for group in ("all", "inside", "outside"):
        g = summary[group]
        for key, label in (("e1", "1"), ("e2", "2"), ("max", "max of both")):
            s = g[key]
            lines.append(
                f"| {group} ({g['cases']}) | {g['finished']} | {label} | {_pct(s['median'])} | {_pct(s['p95'])} | "
                f"{_pct(s['max'])} ({s['worst']}) |"
            )
    return "\n".join(lines)


def case_table(rows: list[dict]) -> str:
    """Markdown: one line per case."""
    lines = [
        "| case | kind | distance | ε₀ max | imbalance | load [N] | rev | e₁ | e₂ | FOM [s] | h-ROM [s] | outcome |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        outcome = (
            "ok"
            if r["fom_outcome"] == r["rom_outcome"] == "ok"
            else f"FOM {r['fom_outcome']}, h-ROM {r['rom_outcome']}"
        )
        lines.append(
            f"| {r['name']} | {r['kind']} | {r['distance']:.3f} | {r['max_start_eccentricity']:.2f} | "
            f"{'on' if r['imbalance'] else 'off'} | {r['load_N']:.2f} | {r['revolutions']:g} | {_pct(r['e1'])} | "
            f"{_pct(r['e2'])} | {r['fom_wall_s']:.2f} | {r['rom_wall_s']:.2f} | {outcome} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, title: str) -> Path:
    """Per-case bars of the two bearings' errors (log scale) and the CDF per bearing, with the 1 % and 2 % lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=(13.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax, cdf = fig.subplots(1, 2, width_ratios=[3.2, 1.0])
    x = np.arange(len(rows))
    floor = 1e-4
    for b, (key, shift, alpha) in enumerate((("e1", -0.2, 1.0), ("e2", 0.2, 0.55))):
        vals = np.array([r[key] for r in rows], dtype=float)
        colours = [_KIND_COLOURS[r["kind"]] for r in rows]
        ax.bar(x + shift, np.where(np.isfinite(vals), 100 * vals, np.nan), 0.4, color=colours, alpha=alpha,
               hatch=None if b == 0 else "//", edgecolor="k", linewidth=0.3)  # fmt: skip
    for i, r in enumerate(rows):
        if not (math.isfinite(r["e1"]) and math.isfinite(r["e2"])):
            ax.text(i, 100 * floor * 1.5, "contact" if "contact" in (r["fom_outcome"], r["rom_outcome"]) else "failed",
                    rotation=90, ha="center", va="bottom", fontsize=7)  # fmt: skip
    for level, style in ((100 * GOAL_MAX, "--"), (100 * GOAL_P95, ":")):
        ax.axhline(level, color="k", linestyle=style, linewidth=0.9)
        cdf.axvline(level, color="k", linestyle=style, linewidth=0.9)
    ax.set_yscale("log")
    ax.set_ylim(bottom=100 * floor)
    ax.set_xticks(x, [r["name"] + ("*" if not r["inside"] else "") for r in rows], rotation=90, fontsize=7)
    ax.set_ylabel("orbit error [%] (left bar bearing 1, hatched bearing 2)")
    ax.set_title(title, fontsize=10)
    handles = [Patch(color=c, label=k) for k, c in _KIND_COLOURS.items()]
    ax.legend(handles=handles, fontsize=8, ncols=5, loc="upper left", title="* outside the box", title_fontsize=8)
    for key, label in (("e1", "bearing 1"), ("e2", "bearing 2")):
        vals = np.sort([100 * r[key] for r in rows if math.isfinite(r[key])])
        if vals.size:
            cdf.step(vals, np.arange(1, vals.size + 1) / len(rows), where="post", label=label)
    cdf.set_xscale("log")
    cdf.set_xlabel("orbit error [%]")
    cdf.set_ylabel("fraction of cases ≤ error")
    cdf.set_ylim(0, 1.02)
    cdf.axhline(0.95, color="0.5", linewidth=0.6)
    cdf.legend(fontsize=8, loc="upper left")
    cdf.set_title("CDF (-- 2 %, : 1 %)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--set", default="models/validation-set.json", help="validation-set file")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: serial)")
    ap.add_argument("--cache", default=".cache/validation", help="cache of the FOM references ('' for none)")
    ap.add_argument("--engine", default="auto", choices=("auto", "native", "numpy"))
    ap.add_argument("--figure", type=Path, default=Path("docs/figures/validation_errors.png"))
    ap.add_argument("--json", type=Path, default=None, help="also write rows and summary here")
    ap.add_argument("--markdown", type=Path, default=None, help="write the summary and case tables here")
    ap.add_argument("--cases", nargs="*", default=None, help="only these case names")
    args = ap.parse_args(argv)
    cases = load_validation_set(args.set)
    if args.cases:
        cases = [c for c in cases if c.name in set(args.cases)]
    t0 = time.perf_counter()
    rows = evaluate(
        args.model,
        cases,
        executor="process" if args.workers and args.workers > 1 else "serial",
        workers=args.workers,
        progress=True,
        cache_dir=args.cache or None,
        engine=args.engine,
    )
    wall = time.perf_counter() - t0
    summary = summarize(rows)
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    command = "python scripts/validate_model.py " + " ".join(argv if argv is not None else sys.argv[1:])
    title = f"{Path(args.model).name} on {Path(args.set).name} ({len(rows)} cases), {date}"
    plot(rows, args.figure, title)
    payload = {
        "model": str(args.model),
        "set": str(args.set),
        "date": date,
        "command": command,
        "gbrom": __version__,
        "wall_time_s": wall,
        "goals": {"max": GOAL_MAX, "p95": GOAL_P95},
        "summary": summary,
        "rows": rows,
    }
    text = json.dumps(payload, indent=1, default=float, allow_nan=True)
    args.figure.with_suffix(".json").write_text(text + "\n", encoding="utf-8")
    if args.json:
        args.json.write_text(text + "\n", encoding="utf-8")
    md = f"{summary_table(summary)}\n\n{case_table(rows)}\n"
    if args.markdown:
        args.markdown.write_text(md, encoding="utf-8")
    print(md)
    inside = summary["inside"]["max"]
    met = inside["max"] <= GOAL_MAX and inside["p95"] <= GOAL_P95
    print(
        f"inside the box: max {_pct(inside['max'])} ({inside['worst']}), 95th percentile {_pct(inside['p95'])}: "
        f"goals (≤ 2 %, ≤ 1 %) {'met' if met else 'not met'}; {wall:.1f} s; figure {args.figure}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
