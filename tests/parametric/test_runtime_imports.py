"""The FMU runtime (loading a model file, adapting, stepping) imports neither the offline training nor the FOM.

Two views: the static import closure of the runtime entry points, the one the FMU build bundles and checks (every
relative import, also inside functions), and the modules a fresh interpreter has really imported after loading a
model file and stepping an online session.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import gbrom
from gbrom.execution.sources import import_closure
from gbrom.fmu.build import BACKEND_MODULE, PROTOCOL_MODULE

PACKAGE = Path(gbrom.__file__).parent
RUNTIME_ENTRY_MODULES = ("", PROTOCOL_MODULE, BACKEND_MODULE)  # as gbrom.fmu.build checks the bundle
OFFLINE_MODULES = ("parametric.training", "execution.executors")
FOM_MODULES = ("model.fom",)

_RUN = """
import json, sys
from gbrom.fmu.backend import Backend  # noqa: F401  (the FMU's entry point)
from gbrom.online.session import OnlineSession
from gbrom.parameters import krpm
from gbrom.parametric.modelfile import load_model

model = load_model(sys.argv[1])
session = OnlineSession(model)
session.start(speed=krpm(95), compressibility_number=30.0, initial_position=(0.1, 0.0, 0.0, 0.0))
session.advance(2e-4)
session.outputs()
model.distance(krpm(95), 30.0)
print(json.dumps(sorted(m for m in sys.modules if m == "gbrom" or m.startswith("gbrom."))))
"""


@pytest.fixture(scope="module")
def modules_after_a_run(coarse_model_file) -> set[str]:
    """gbrom modules imported by a fresh interpreter that loads a model file and steps a session."""
    out = subprocess.run(
        [sys.executable, "-c", _RUN, str(coarse_model_file)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": str(PACKAGE.parent), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
    ).stdout
    return {m.removeprefix("gbrom").removeprefix(".") for m in json.loads(out.splitlines()[-1])}


def test_runtime_closure_contains_no_training():
    closure = import_closure(PACKAGE, RUNTIME_ENTRY_MODULES)
    assert "parametric.modelfile" in closure and "online.session" in closure  # the closure does reach the runtime
    assert [m for m in OFFLINE_MODULES if m in closure] == []


def test_loading_and_stepping_a_model_imports_no_training(modules_after_a_run):
    assert "parametric.modelfile" in modules_after_a_run and "rom.reduced_model" in modules_after_a_run
    assert [m for m in OFFLINE_MODULES if m in modules_after_a_run] == []


def test_parametric_does_not_import_online():
    """Layering: the parametric stage sits below the online one (no call back into it, even inside a function)."""
    closure = import_closure(PACKAGE, ["parametric.parametric_model", "parametric.modelfile", "parametric.training"])
    assert "parametric.parametric_model" in closure
    assert [m for m in closure if m == "online" or m.startswith("online.")] == []


# The FOM half: the reduced model must not hold the FOM (rom/hrom.py) nor ParametricModel build one per adaptation.
def test_runtime_closure_contains_no_fom():
    closure = import_closure(PACKAGE, RUNTIME_ENTRY_MODULES)
    assert [m for m in FOM_MODULES if m in closure] == []


def test_loading_and_stepping_a_model_imports_no_fom(modules_after_a_run):
    assert [m for m in FOM_MODULES if m in modules_after_a_run] == []
