"""Simulating the built FMU with fmpy (fresh isolated subprocess, gbrom not importable there)."""

from __future__ import annotations

import math

import numpy as np
from fmu_helpers import messages

SPEED = 100_000.0 * 2 * math.pi / 60
MU, R, C = 1.95e-5, 7.0e-3, 4.5e-6  # fake model values

INPUT_STEP = [  # time, rotor.speed, bearing.Lambda, load.Fx, load.Fy, load.Mx, load.My
    (0.0, 9000.0, 25.0, 0.0, 0.0, 0.0, 0.0),
    (0.0037, 9500.0, 25.0, 0.0, 0.0, 0.0, 0.0),
    (0.0037, 9500.0, 30.0, 1.0, 0.0, 0.02, 0.0),  # event off the output grid: fmpy shortens the step
    (0.01, 11000.0, 30.0, 1.0, 0.0, 0.02, 0.0),
]
INPUT_NAMES = ["rotor.speed", "bearing.Lambda", "load.Fx", "load.Fy", "load.Mx", "load.My"]


def test_default_experiment_reaches_stop_time_without_gbrom(fmu_run):
    r = fmu_run("""
        res = simulate_fmu(FMU, debug_logging=True, logger=logger)
        done({"result": result_to_json(res), "spec_hidden": importlib.util.find_spec("gbrom") is None,
              "modules": sorted(m for m in sys.modules if m.startswith("gbrom"))})
    """)
    assert r["gbrom_hidden"] and r["spec_hidden"]
    assert not [m for m in r["modules"] if m == "gbrom" or m.startswith("gbrom.")]  # only the bundled runtime
    assert any(m.startswith("gbrom_rt_") for m in r["modules"])
    res = r["result"]
    t = np.array(res["time"])
    assert t[0] == 0.0 and math.isclose(t[-1], 0.02, rel_tol=1e-12)
    assert len(t) == 1001
    for name, values in res.items():
        if name != "time":
            assert np.all(np.isfinite(np.asarray(values, dtype=float))), name
    assert all(res["rom.in_domain"]) and max(res["rom.distance"]) == 0.0
    p_a = 6 * MU * SPEED * R**2 / (25.0 * C**2)
    assert np.allclose(res["ambient.pressure"], p_a, rtol=1e-14)
    assert abs(res["rotor.angle"][-1] - SPEED * 0.02) < 1e-9 * SPEED * 0.02
    assert 0.1 < res["bearing1.eps_x"][-1] < 0.5  # the rotor sank under gravity
    assert any("loaded model" in m for m in messages(r["log"]))
    assert not messages(r["log"], status=2) and not messages(r["log"], status=4)


def test_input_changes_match_the_backend_driven_directly(fmu_run, fake_backend_module, fake_model):
    """An input step (load.Fx, Lambda, Mx) and a speed ramp, via fmpy's structured input array: the FMU gives
    bit for bit what the fake backend gives when driven directly in Python with the same steps and inputs."""
    r = fmu_run(f"""
        rows = {INPUT_STEP!r}
        names = {INPUT_NAMES!r}
        signals = np.array(rows, dtype=[("time", np.float64)] + [(n, np.float64) for n in names])
        common = dict(stop_time=0.01, output_interval=1e-4, debug_logging=True, logger=logger,
                      start_values={{"init.eps_x": 0.1, "init.zeta": 0.02, "imbalance.phase2": 1.0}})
        res = simulate_fmu(FMU, input=signals, **common)
        flat = signals.copy()
        flat["load.Fx"] = 0.0
        base = simulate_fmu(FMU, input=flat, **common)
        done({{"result": result_to_json(res), "base": result_to_json(base)}})
    """)
    res = r["result"]
    t = res["time"]
    assert 0.0037 in t and math.isclose(t[-1], 0.01)  # the event time is a communication point

    from fmpy.simulation import Input

    signals = np.array(INPUT_STEP, dtype=[("time", np.float64)] + [(n, np.float64) for n in INPUT_NAMES])
    table = np.stack([signals[n] for n in INPUT_NAMES])

    def inputs(time, after_event):
        return [float(v) for v in Input.interpolate(time, signals["time"], table, after_event=after_event)[0]]

    b = fake_backend_module.Backend.load(str(fake_model))
    speed, lam, *_ = inputs(0.0, False)
    b.start(
        time=0.0,
        speed=speed,
        compressibility_number=lam,
        initial_position=(0.1, 0.0, 0.02, 0.0),
        imbalance=((3e-8, 0.0), (3e-8, 1.0)),
        max_step=1e-5,
        strict=False,
    )
    direct = [b.outputs()]
    for k in range(len(t) - 1):
        speed, lam, fx, fy, mx, my = inputs(t[k], True)
        b.advance(t[k] + (t[k + 1] - t[k]), speed=speed, compressibility_number=lam, load=(fx, fy, mx, my))
        direct.append(b.outputs())
    for name in direct[0]:
        assert res[name] == [row[name] for row in direct], name  # bit-identical
    i = t.index(0.0037)
    base = r["base"]
    assert base["time"] == t
    assert base["bearing1.eps_x"][: i + 1] == res["bearing1.eps_x"][: i + 1]  # before the step: identical
    assert abs(res["rotor.x"][-1] - base["rotor.x"][-1]) > 0.1 * C  # after it the 1 N push shows


def test_out_of_domain_non_strict_extrapolates_with_a_warning(fmu_run):
    r = fmu_run("""
        rows = [(0.0, 14000.0), (0.004, 17000.0), (0.006, 14000.0)]
        sig = np.array(rows, dtype=[("time", np.float64), ("rotor.speed", np.float64)])
        res = simulate_fmu(FMU, stop_time=0.006, output_interval=1e-4, input=sig, debug_logging=True,
                           logger=logger)
        done({"result": result_to_json(res)})
    """)
    res = r["result"]
    assert math.isclose(res["time"][-1], 0.006)
    inside = np.array(res["rom.in_domain"])
    assert inside[0] and not inside.all() and inside[-1]
    assert max(res["rom.distance"]) > 0.0 and res["rom.distance"][-1] == 0.0
    warnings = messages(r["log"], status=1)
    assert len([m for m in warnings if "moved outside the training box" in m]) == 1  # once per excursion
    assert len([m for m in warnings if "ExtrapolationWarning" in m]) == 1  # backend warning forwarded once
    assert any("back inside the training box" in m for m in messages(r["log"], status=0))
    assert not messages(r["log"], status=2)


def test_out_of_domain_strict_discards(fmu_run):
    r = fmu_run("""
        rows = [(0.0, 14000.0), (0.004, 17000.0), (0.006, 14000.0)]
        sig = np.array(rows, dtype=[("time", np.float64), ("rotor.speed", np.float64)])
        res = simulate_fmu(FMU, stop_time=0.006, output_interval=1e-4, input=sig, debug_logging=True,
                           logger=logger, start_values={"rom.strict": True})
        done({"result": result_to_json(res)})
    """)
    res = r["result"]
    t_last = res["time"][-1]
    assert 0.001 < t_last < 0.004  # ended early, silently for fmpy, at the last successful time
    assert all(res["rom.in_domain"])
    discards = messages(r["log"], status=2)
    assert len(discards) == 1 and "OutOfDomainError" in discards[0] and "discarded" in discards[0]
