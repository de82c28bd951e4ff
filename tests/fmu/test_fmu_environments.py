"""Slow checks: the FMU in a fresh virtual environment (NumPy, SciPy, fmpy only), and the real backend's FMU."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy
from fmu_helpers import REPO, run_fmu_script, subprocess_env

pytestmark = pytest.mark.slow

SMOKE = """
    import importlib.util
    pythonfmu_installed = importlib.util.find_spec("pythonfmu") is not None
    res = simulate_fmu(FMU, stop_time={stop}, output_interval={step}, debug_logging=True, logger=logger)
    unzipdir = extract(FMU)
    a = Instance(unzipdir, "a")
    a.init()
    a.run(0.0, {step}, 3)
    s = a.fmu.getFMUstate()
    data = a.fmu.serializeFMUstate(s)
    first, _, _ = a.run(3 * {step}, {step}, 3)
    a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(data))
    second, _, _ = a.run(3 * {step}, {step}, 3)
    done({{"result": result_to_json(res), "pythonfmu_installed": pythonfmu_installed,
           "python": sys.executable, "first": first, "second": second}})
"""


def _check_smoke(r: dict, stop: float) -> None:
    res = r["result"]
    assert math.isclose(res["time"][-1], stop), [m for _, s, _, m in r["log"] if s >= 2]
    for name, values in res.items():
        assert all(math.isfinite(float(v)) for v in values), name
    assert r["first"] == r["second"]
    assert not [m for _, s, _, m in r["log"] if s >= 2]


@pytest.fixture(scope="module")
def real_coarse_fmu(coarse_model_file, tmp_path_factory):
    from gbrom.fmu.build import build_fmu

    return build_fmu(coarse_model_file, tmp_path_factory.mktemp("real-venv-fmu") / "GasBearingRotor.fmu")


@pytest.mark.parametrize("which", ["fake", "real"])
def test_fmu_runs_in_a_fresh_venv_with_numpy_scipy_fmpy_only(which, request, tmp_path):
    fmu = request.getfixturevalue("fake_fmu" if which == "fake" else "real_coarse_fmu")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    subprocess.run(
        [
            str(python),
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            f"numpy=={np.__version__}",
            f"scipy=={scipy.__version__}",
            "fmpy==0.3.32",
        ],
        check=True,
        timeout=1500,
        env=subprocess_env(),
    )
    r = run_fmu_script(SMOKE.format(stop=0.002, step=2e-5), fmu, tmp_path / "run", python=str(python), timeout=900)
    assert r["python"].startswith(str(venv))
    assert r["gbrom_hidden"] and not r["pythonfmu_installed"]  # the FMU brings pythonfmu and its runtime
    _check_smoke(r, 0.002)


def _real_model() -> Path | None:
    env = os.environ.get("GBROM_FMU_MODEL")
    if env:
        return Path(env)
    for pattern in ("*.npz", "*.gbrom", "*.json"):
        found = sorted((REPO / "models").glob(pattern))
        if found:
            return found[0]
    return None


@pytest.mark.skipif(_real_model() is None, reason="needs a trained model (models/ or GBROM_FMU_MODEL)")
def test_fmu_with_the_real_backend(tmp_path):
    from fmpy.validation import validate_fmu

    from gbrom.fmu.build import build_fmu

    fmu = build_fmu(_real_model(), tmp_path / "GasBearingRotor.fmu")
    assert validate_fmu(str(fmu)) == []
    r = run_fmu_script(SMOKE.format(stop=1e-3, step=2e-5), fmu, tmp_path / "run", timeout=900)
    assert r["gbrom_hidden"]
    _check_smoke(r, 1e-3)
