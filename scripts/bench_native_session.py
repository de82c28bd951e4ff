"""The C session alone against OnlineSession (engine "native" and "numpy") on the shipped model.

Two scenarios at the paper's test point #4 (87 krpm, Λ = 38, imbalance, tilted start), each over ``--revolutions``
(default 20) at T/50 communication steps, as an FMU host drives a session:

* ``held``   : constant inputs (the host sets the same values every step: no landing, free steps, dense output);
* ``run-up`` : the speed ramped by 10 % (and Λ by −5 %) over the run, fed sample by sample at each interval's
  start (linear hold: no restarts).

Per session kind: steps, f and Jacobian evaluations, LU factorisations, restarts, wall time (best of
``--repeats``; start included, export/opening excluded), µs per communication step, and the ratio of each Python
session's wall time to the C session's; the last column is the largest orbit deviation (rotor positions, relative
to the largest position) of each session against the C session. With held inputs the orbits part after about nine
revolutions: the start states differ in round-off (the steady Newton's LU), which the dynamics at #4 amplify about
tenfold per revolution until one step-size decision differs (``docs/native_core.md``, "The C session").

Usage::

    PYTHONPATH=$PWD python scripts/bench_native_session.py [--revolutions 20] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from gbrom.online.native.binding import NativeSession, session_available, session_unavailable_reason
from gbrom.online.native.export import export_session
from gbrom.online.session import OnlineSession
from gbrom.parameters import ExternalLoad, OperatingPoint, krpm
from gbrom.parametric.modelfile import load_model

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "models" / "default-40x40.npz"
W, LAM = krpm(87), 38.0
Q0 = (0.2, 0.2, math.radians(3.0), -math.radians(3.0))
KINDS = ("C session", "OnlineSession native", "OnlineSession numpy")


def _samples(scenario: str, n: int):
    if scenario == "held":
        return [(W, LAM)] * n
    return [(W * (1 + 0.10 * k / n), LAM * (1 - 0.05 * k / n)) for k in range(n)]


def _run(kind: str, model, files, scenario: str, revolutions: float):
    period = 2 * math.pi / W
    n = round(50 * revolutions)
    samples = _samples(scenario, n)
    if kind == "C session":
        s = NativeSession(*files)
        t0 = time.perf_counter()
        s.start(speed=W, compressibility_number=LAM, initial_position=Q0)
        feed = s.set_inputs
    else:
        s = OnlineSession(model, engine=kind.split()[-1], allow_extrapolation=True)
        t0 = time.perf_counter()
        s.start(speed=W, compressibility_number=LAM, initial_position=Q0)

        def feed(w, lam):
            s.set_inputs(OperatingPoint(w, lam, ExternalLoad()))

    orbit = np.empty((n, 4))
    for k, (w, lam) in enumerate(samples):
        feed(w, lam)
        s.advance((k + 1) * period / 50)
        orbit[k] = s.outputs()["rotor_position"]
    wall = time.perf_counter() - t0
    return wall, dict(s.stats), orbit, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--revolutions", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if not session_available():
        raise SystemExit(f"the C session is not available: {session_unavailable_reason()}")
    warnings.simplefilter("ignore")
    model = load_model(SHIPPED)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        files = export_session(model, Path(tmp) / "shipped")
        for scenario in ("held", "run-up"):
            rows = {}
            for kind in KINDS:
                runs = [_run(kind, model, files, scenario, args.revolutions) for _ in range(max(1, args.repeats))]
                wall = min(r[0] for r in runs)
                _, stats, orbit, n = runs[0]
                rows[kind] = (wall, stats, orbit, n)
            c_wall, _, c_orbit, _ = rows["C session"]
            print(f"\n{scenario}: {args.revolutions:g} revolutions at 87 krpm, Λ = 38, T/50 communication steps")
            print(f"{'session':22s} {'steps':>6s} {'f':>6s} {'J':>4s} {'LU':>5s} {'restarts':>8s} {'wall [ms]':>10s} "
                  f"{'µs/comm':>8s} {'× C':>6s} {'orbit dev':>10s}")  # fmt: skip
            for kind, (wall, st, orbit, n) in rows.items():
                dev = float(np.max(np.abs(orbit - c_orbit)) / np.max(np.abs(c_orbit)))
                print(f"{kind:22s} {st['n_steps']:6d} {st['n_fev']:6d} {st['n_jev']:4d} {st['n_lu']:5d} "
                      f"{st['n_restarts']:8d} {wall * 1e3:10.1f} {wall / n * 1e6:8.1f} {wall / c_wall:6.2f} "
                      f"{dev:10.2e}")  # fmt: skip
                results.append(
                    {"scenario": scenario, "session": kind, "wall_s": wall, "ratio_to_c": wall / c_wall,
                     "orbit_deviation": dev, **{k: int(v) for k, v in st.items()}}
                )  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
