"""Benchmark the compiled online core against the NumPy h-ROM (single-threaded BLAS on the NumPy side).

Measures, on the shipped model adapted to the paper's test point #4 (87 krpm, Λ = 38):

* µs per right-hand side and per Jacobian, C (through ctypes) and NumPy, best of several repetitions;
* 20 revolutions at test point #4 (imbalance, ε₀ = (0.2, 0.2, 3°, −3°)): wall time of the C core vs
  ``HyperReducedModel.simulate``, steps, evaluations, and the real-time factor (physics time / wall time).

Usage::

    PYTHONPATH=$PWD python scripts/bench_native_core.py [--repeats 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from gbrom.numerics.blas import single_threaded_blas
from gbrom.parameters import OperatingPoint, krpm
from gbrom.parametric.modelfile import load_model
from gbrom.rom.native.binding import (
    NativeIntegrator,
    NativeModel,
    compile_flags,
    native_available,
    native_unavailable_reason,
)

POINT_4 = (87.0, 38.0, (0.2, 0.2, math.radians(3.0), -math.radians(3.0)))
COUNTERS = ("n_steps", "n_rejected", "n_fev", "n_jev", "n_lu")


def best_time(fn, calls: int, repeats: int) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn`` over ``calls`` calls (the machine may be shared)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="repetitions; the best is reported")
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    if not native_available():
        raise SystemExit(f"the compiled core is not available: {native_unavailable_reason()}")

    w, lam, e0 = POINT_4
    op = OperatingPoint(krpm(w), lam)
    hrom = load_model(args.model).adapt(krpm(w), lam)
    rotor = hrom.rotor_model(op, imbalance=True)
    y = hrom.initial_state(op, e0)
    native = NativeModel(hrom)
    native.set_rotor(rotor)
    out: dict = {"load_average": os.getloadavg(), "state_size": hrom.layout.size, "compile_flags": compile_flags()}

    # per call: NumPy through the model's methods, C through ctypes with preallocated buffers
    lib, handle = native.lib, native.handle
    yc, f, J = np.ascontiguousarray(y), np.empty(y.size), np.empty((y.size, y.size))
    py, pf, pJ = yc.ctypes.data, f.ctypes.data, J.ctypes.data
    with single_threaded_blas():
        out["numpy_rhs_us"] = 1e6 * best_time(lambda: hrom.rhs(0.0, y, rotor), 200, args.repeats)
        out["numpy_jacobian_us"] = 1e6 * best_time(lambda: hrom.jacobian(0.0, y, rotor), 40, args.repeats)
    out["c_rhs_us"] = 1e6 * best_time(lambda: lib.gbrom_rhs(handle, py, pf), 500, args.repeats)
    out["c_jacobian_us"] = 1e6 * best_time(lambda: lib.gbrom_jacobian(handle, py, pJ), 100, args.repeats)
    out["ctypes_call_us"] = 1e6 * best_time(lambda: lib.gbrom_state_size(handle), 5000, args.repeats)

    # 20 revolutions at test point #4
    revolutions = 20
    t_eval = np.linspace(0.0, 2 * math.pi * revolutions, revolutions * 50 + 1)
    physics_time = t_eval[-1] * rotor.groups.time_scale
    best_py, best_c, best_c_total = math.inf, math.inf, math.inf
    for _ in range(max(1, args.repeats // 2)):
        with single_threaded_blas():  # the NumPy engine explicitly: the default ("auto") would run the C core
            res = hrom.simulate(op, revolutions=revolutions, initial_position=e0, imbalance=True, engine="numpy")
        best_py = min(best_py, res.stats["wall_time"])
        t0 = time.perf_counter()
        nat = NativeModel(hrom)  # export + load, as a fresh run would
        nat.set_rotor(rotor)
        t1 = time.perf_counter()
        integ = NativeIntegrator(nat, y)
        states, contact = integ.solve(t_eval)
        t2 = time.perf_counter()
        best_c, best_c_total = min(best_c, t2 - t1), min(best_c_total, t2 - t0)
    err = np.max(np.abs(states[:, :4] - res.states[:, :4])) / np.max(np.abs(res.states[:, :4]))
    out["run"] = {
        "physics_time_s": physics_time,
        "numpy": {"wall_s": best_py, **{k: res.stats[k] for k in COUNTERS}},
        "c": {"wall_s": best_c, "wall_with_export_s": best_c_total, **{k: integ.stats[k] for k in COUNTERS}},
        "orbit_difference": float(err),
        "contact": bool(contact),
    }
    print(f"load average {out['load_average'][0]:.2f} (2 cores shared: figures are best of {args.repeats})")
    flags = " ".join(out["compile_flags"])
    print(f"state size {y.size}; ctypes call overhead {out['ctypes_call_us']:.2f} µs; C flags {flags}")
    print(
        f"rhs      : NumPy {out['numpy_rhs_us']:8.1f} µs   C {out['c_rhs_us']:8.1f} µs   "
        f"×{out['numpy_rhs_us'] / out['c_rhs_us']:.1f}"
    )
    print(
        f"Jacobian : NumPy {out['numpy_jacobian_us']:8.1f} µs   C {out['c_jacobian_us']:8.1f} µs   "
        f"×{out['numpy_jacobian_us'] / out['c_jacobian_us']:.1f}"
    )
    r = out["run"]
    print(f"20 revolutions at #4 ({1e3 * physics_time:.2f} ms of physics):")
    for name in ("numpy", "c"):
        s = r[name]
        print(
            f"  {name:5s}: {1e3 * s['wall_s']:8.1f} ms wall, real-time factor {physics_time / s['wall_s']:.4f}, "
            f"{s['n_steps']} steps ({s['n_rejected']} rejected), {s['n_fev']} f, {s['n_jev']} J, {s['n_lu']} LU, "
            f"{1e6 * s['wall_s'] / s['n_steps']:.0f} µs/step"
        )
    print(f"  C with export + load: {1e3 * r['c']['wall_with_export_s']:.1f} ms; speed-up ×{best_py / best_c:.1f}")
    print(f"  orbit difference C vs NumPy: {err:.2e} (relative to the largest orbit coordinate)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
