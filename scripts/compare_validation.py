"""Compare validation-set results of several models (JSON files of scripts/validate_model.py --json).

Writes a figure with the distribution (CDF) of the error per bearing of each model over the cases inside the
training box, with the issue's 1 % and 2 % lines, and prints a markdown table per model and bearing (median, 95th
percentile, maximum inside the box and over all cases, finished runs).

    python scripts/compare_validation.py old.json:"paper training" new.json:"shipped" \\
        --figure docs/figures/validation_training_comparison.png
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{100 * x:.2f} %"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="JSON:label")
    ap.add_argument("--figure", type=Path, default=Path("docs/figures/validation_training_comparison.png"))
    args = ap.parse_args(argv)
    runs = []
    for item in args.results:
        path, _, label = item.partition(":")
        runs.append((label or path, json.loads(Path(path).read_text(encoding="utf-8"))))
    lines = [
        "| model | bearing | inside: median | 95th percentile | maximum | all: maximum (case) | finished |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, d in runs:
        s = d["summary"]
        for key, name in (("e1", "1"), ("e2", "2"), ("max", "worse of both")):
            i, a = s["inside"][key], s["all"][key]
            nf = s["all"]["not_finished"]
            lines.append(
                f"| {label} | {name} | {_pct(i['median'])} | {_pct(i['p95'])} | {_pct(i['max'])} | "
                f"{_pct(a['max'])} ({a['worst']}) | {s['all']['finished']}/{s['all']['cases']}"
                + (f" (not: {', '.join(nf)})" if nf else "")
                + " |"
            )
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for b, ax in enumerate(axes):
        for label, d in runs:
            v = np.sort([r[f"e{b + 1}"] for r in d["rows"] if r["inside"] and math.isfinite(r[f"e{b + 1}"])])
            ax.step(100 * v, np.arange(1, v.size + 1) / v.size, where="post", label=label)
        for x, ls in ((1.0, "--"), (2.0, ":")):
            ax.axvline(x, color="k", ls=ls, lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(f"orbit error bearing {b + 1} [%]")
        ax.set_title(f"bearing {b + 1}, cases inside the box")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of cases")
    axes[0].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"figure {args.figure}")


if __name__ == "__main__":
    main()
