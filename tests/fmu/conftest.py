"""Fixtures of the FMU tests: one fake-backend FMU built per session into a temporary folder."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

if str(Path(__file__).parent) not in sys.path:  # the helpers also import under --import-mode=importlib
    sys.path.insert(0, str(Path(__file__).parent))

from fmu_helpers import FAKE_BACKEND, load_fake_backend, run_fmu_script


@pytest.fixture(scope="session")
def fake_backend_module():
    return load_fake_backend()


@pytest.fixture(scope="session")
def fake_model(tmp_path_factory, fake_backend_module) -> Path:
    return fake_backend_module.write_model(tmp_path_factory.mktemp("model") / "fake_model.json")


@pytest.fixture(scope="session")
def fake_fmu(tmp_path_factory, fake_model) -> Path:
    from gbrom.fmu.build import build_fmu

    out = tmp_path_factory.mktemp("fmu") / "GasBearingRotor.fmu"
    return build_fmu(fake_model, out, backend_module=FAKE_BACKEND)


@pytest.fixture
def fmu_run(fake_fmu, tmp_path):
    """Run a script body (after the helpers' PRELUDE) on the fake FMU in a fresh isolated process."""

    def run(body: str, **kwargs):
        return run_fmu_script(body, fake_fmu, tmp_path, **kwargs)

    return run
