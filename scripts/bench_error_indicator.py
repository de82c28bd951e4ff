"""Online cost of the error indicator (issue 12, item 4: at most 10 % of a step).

The C session (the native FMU's engine) is stepped over the same run twice, from models exported with and without
the indicator's section (``gbrom_session_get_outputs`` evaluates the indicator only with it), with the outputs read
at every communication point as an FMU host does. Prints µs per communication step with and without, the
difference, the internal integrator steps per communication step, and the cost of one indicator evaluation against
one right-hand side of the C core (the sessions take ψ̇ from the integrator's dense derivative, so they need no
right-hand side for it); the NumPy reference (``HyperReducedModel.error_indicator`` against an
``OnlineSession`` step) for comparison.

    python scripts/bench_error_indicator.py [--model models/default-40x40.npz] [--steps 2000] [--repeat 5]
        [--json docs/figures/error_indicator_bench.json]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from gbrom.fmu.variables import DEFAULT_EXPERIMENT
from gbrom.online.native.binding import NativeSession
from gbrom.online.native.export import export_session, single_model
from gbrom.online.session import OnlineSession
from gbrom.parameters import OperatingPoint, krpm
from gbrom.parametric.modelfile import load_model
from gbrom.rom.native.binding import NativeModel

SPEED, LAM = krpm(87), 38.0  # the paper's test point 4
Q0 = (0.3, -0.1, 0.0, 0.0)


def _session_run(files, steps: int, h: float) -> tuple[float, int, float]:
    """Wall time [s] of ``steps`` communication steps of length h (outputs read after each), internal steps, and
    the process's CPU time [s] over the same steps (less sensitive to other processes on a shared machine)."""
    s = NativeSession(*files)
    s.start(speed=SPEED, compressibility_number=LAM, initial_position=Q0)
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(1, steps + 1):
        s.advance(k * h)
        s.outputs()
    return time.perf_counter() - t0, int(s.stats["n_steps"]), time.process_time() - c0


def _per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--steps", type=int, default=2000, help="communication steps per run")
    ap.add_argument("--step", type=float, default=DEFAULT_EXPERIMENT[2], help="communication step [s]")
    ap.add_argument("--repeat", type=int, default=5, help="runs per variant (the fastest counts)")
    ap.add_argument("--json", default="docs/figures/error_indicator_bench.json")
    args = ap.parse_args(argv)

    pm = load_model(args.model)
    rom = single_model(pm)
    bare = rom.with_parameters(rom.params)
    bare.set_error_indicator(None)
    box = (tuple(pm.training_box["speed"]), tuple(pm.training_box["compressibility_number"]))
    with tempfile.TemporaryDirectory() as tmp:
        with_files = export_session(rom, Path(tmp) / "with", box=box)
        without_files = export_session(bare, Path(tmp) / "without", box=box)
        runs = {"with": [], "without": []}
        for _ in range(args.repeat):  # interleaved, so that load changes of the machine hit both alike
            for name, files in (("with", with_files), ("without", without_files)):
                runs[name].append(_session_run(files, args.steps, args.step))
    n_internal = runs["with"][0][1]
    assert all(r[1] == n_internal for v in runs.values() for r in v), "both variants must take the same steps"
    best = {k: min(r[0] for r in v) for k, v in runs.items()}
    us = {k: 1e6 * v / args.steps for k, v in best.items()}
    extra = us["with"] - us["without"]
    cpu = {k: 1e6 * min(r[2] for r in v) / args.steps for k, v in runs.items()}

    # the kernels: one indicator against one right-hand side of the C core, at a state of the run
    native = NativeModel(rom)
    op = OperatingPoint(SPEED, LAM)
    rotor = rom.rotor_model(op)
    native.set_rotor(rotor, 0.0)
    y = OnlineSession(pm, engine="numpy")
    y.start(speed=SPEED, compressibility_number=LAM, initial_position=Q0)
    y.advance(20 * args.step)
    state = y.state
    n = 2000
    ydot = y.integ.dense_derivative(y.tau_now)
    c_eta = _per_call(lambda: native.error_indicator(state), n)
    c_rate = _per_call(lambda: native.error_indicator(state, ydot), n)
    c_rhs = _per_call(lambda: native.rhs(state), n)
    np_eta = _per_call(lambda: rom.error_indicator(y.tau_now, state, rotor), 200)
    np_rhs = _per_call(lambda: rom.rhs(y.tau_now, state, rotor), 200)

    payload = {
        "model": args.model,
        "point": {"speed_rad_s": SPEED, "compressibility_number": LAM, "initial_position": Q0},
        "communication_step_s": args.step,
        "communication_steps": args.steps,
        "internal_steps_per_communication_step": n_internal / args.steps,
        "us_per_communication_step": us,
        "indicator_us_per_communication_step": extra,
        "indicator_fraction_of_step": extra / us["without"],
        "cpu_us_per_communication_step": cpu,
        "indicator_cpu_fraction_of_step": (cpu["with"] - cpu["without"]) / cpu["without"],
        "c_us_per_call": {
            "error_indicator_from_derivative": 1e6 * c_rate,
            "error_indicator_from_rhs": 1e6 * c_eta,
            "rhs": 1e6 * c_rhs,
        },
        "numpy_us_per_call": {"error_indicator": 1e6 * np_eta, "rhs": 1e6 * np_rhs},
        "repeat": args.repeat,
    }
    print(
        f"C session, {args.steps} communication steps of {args.step:g} s "
        f"({n_internal / args.steps:.2f} internal steps each), fastest of {args.repeat}:"
    )
    print(f"  without the indicator {us['without']:8.2f} us/step")
    print(f"  with the indicator    {us['with']:8.2f} us/step  (+{extra:.2f} us = {100 * extra / us['without']:.1f} %)")
    dc = cpu["with"] - cpu["without"]
    print(f"  CPU time without / with {cpu['without']:.2f} / {cpu['with']:.2f} us/step")
    print(f"    (+{dc:.2f} us = {100 * dc / cpu['without']:.1f} %)")
    print(
        f"  C core per call: indicator from the dense derivative {1e6 * c_rate:.2f} us (the sessions' way), from a "
        f"right-hand side {1e6 * c_eta:.2f} us; one right-hand side {1e6 * c_rhs:.2f} us"
    )
    print(f"  NumPy per call:  indicator {1e6 * np_eta:.1f} us, right-hand side {1e6 * np_rhs:.1f} us")
    if math.isfinite(extra):
        Path(args.json).write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
