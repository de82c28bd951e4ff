"""Benchmark of the FMU on the paper's set #1 (100 krpm, Λ = 25, imbalance on, 20 revolutions, 50 outputs/rev).

Side by side in one run:
* the FMU through ``fmpy.simulate_fmu`` (in a fresh subprocess, timed inside it; communication step = output
  interval T/50);
* the library's backend driven with the same communication steps (the same numerics without the FMI layer);
* the bare library h-ROM (``ParametricModel.adapt`` + ``HyperReducedModel.simulate``);
* the FOM on the model's training grid.

It prints the wall times and the ratios: FMU overhead over the bare h-ROM and over the backend loop, and the FMU's
speed-up over the FOM.

    python scripts/bench_fmu.py [--model models/default-40x40.npz] [--revolutions 20]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = r"""
import json, os, sys, time
import fmpy
fmu, stop, h, speed, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
t0 = time.perf_counter()
res = fmpy.simulate_fmu(fmu, start_time=0.0, stop_time=stop, output_interval=h,
                        start_values={"rotor.speed": speed, "bearing.Lambda": 25.0},
                        output=["bearing1.eps_x", "bearing1.eps_y", "bearing2.eps_x", "bearing2.eps_y"])
wall = time.perf_counter() - t0
json.dump({"wall": wall, "t_end": float(res["time"][-1]), "n": len(res)}, open(out, "w"))
sys.stdout.flush()
os._exit(0)
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default-40x40.npz")
    ap.add_argument("--revolutions", type=float, default=20.0)
    args = ap.parse_args(argv)

    from gbrom.fmu.backend import Backend
    from gbrom.fmu.build import build_fmu
    from gbrom.model.fom import FullOrderModel
    from gbrom.parameters import OperatingPoint, krpm
    from gbrom.parametric.modelfile import load_model

    speed = krpm(100)
    period = 2 * math.pi / speed
    h = period / 50
    stop = args.revolutions * period
    n_steps = round(args.revolutions * 50)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_fmu(args.model, Path(tmp) / "GasBearingRotor.fmu")
        out = Path(tmp) / "fmu.json"
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        subprocess.run(
            [sys.executable, "-c", SCRIPT, str(fmu), repr(stop), repr(h), repr(speed), str(out)], check=True, env=env
        )
        r_fmu = json.loads(out.read_text())
    if not math.isclose(r_fmu["t_end"], stop, rel_tol=1e-9):
        raise SystemExit(f"the FMU run stopped at {r_fmu['t_end']} s instead of {stop} s")

    t0 = time.perf_counter()
    model = load_model(args.model)
    b = Backend(model, args.model)
    b.start(
        time=0.0,
        speed=speed,
        compressibility_number=25.0,
        initial_position=(0.0, 0.0, 0.0, 0.0),
        imbalance=((3e-8, 0.0), (3e-8, 0.0)),
        max_step=1e-3,
        strict=False,
    )
    for k in range(n_steps):
        b.get_state()
        b.advance((k + 1) * h, speed=speed, compressibility_number=25.0, load=(0.0, 0.0, 0.0, 0.0))
        b.outputs()
    t_backend = time.perf_counter() - t0

    op = OperatingPoint(speed, 25.0)
    t0 = time.perf_counter()
    model = load_model(args.model)  # the FMU loads its model too: equal work on both sides
    rom = model.adapt(speed, 25.0)
    rom.simulate(op, revolutions=args.revolutions, imbalance=True)
    t_rom = time.perf_counter() - t0

    fom = FullOrderModel(model.params, model.plan.grid)
    t0 = time.perf_counter()
    fom.simulate(op, revolutions=args.revolutions, imbalance=True)
    t_fom = time.perf_counter() - t0

    print(
        f"set #1, {args.revolutions:g} revolutions, {n_steps} communication steps of T/50 = {h * 1e6:.2f} µs, "
        f"grid {model.plan.grid.label()}"
    )
    print(f"  FMU through fmpy      {r_fmu['wall']:8.3f} s")
    print(f"  library backend loop  {t_backend:8.3f} s   (load + same communication steps, no FMI layer)")
    print(f"  bare h-ROM            {t_rom:8.3f} s   (load + adapt + simulate)")
    print(f"  FOM                   {t_fom:8.3f} s")
    print(f"  FMU overhead over the bare h-ROM:     {100 * (r_fmu['wall'] / t_rom - 1):+.1f} %")
    print(f"  FMU overhead over the backend loop:   {100 * (r_fmu['wall'] / t_backend - 1):+.1f} %")
    print(f"  FMU speed-up over the FOM:            ×{t_fom / r_fmu['wall']:.2f}")
    print(f"  bare h-ROM speed-up over the FOM:     ×{t_fom / t_rom:.2f}")


if __name__ == "__main__":
    main()
