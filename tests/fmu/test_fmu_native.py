"""The FMU brings the compiled core: its bundle holds the C sources, its runtime builds and loads the core in a fresh
process (no gbrom installed), and without a compiler the fallback's warning reaches the FMU log."""

from __future__ import annotations

import math
import zipfile

import pytest
from fmu_helpers import messages, run_fmu_script

from gbrom.parameters import krpm
from gbrom.rom.native.binding import LIBRARY_NAME, native_available

SPEED = krpm(100)
PERIOD = 2 * math.pi / SPEED

#: Three communication steps, then report whether the runtime's binding holds a loaded library.
SCRIPT = f"""
unzipdir = extract(FMU)
inst = Instance(unzipdir)
inst.init({{"rotor.speed": {SPEED!r}, "bearing.Lambda": 25.0}})
for k in range(3):
    assert inst.step(k * {PERIOD / 50!r}, {PERIOD / 50!r}) == 0
bindings = [m for name, m in sys.modules.items() if name.endswith(".rom.native.binding")]
done({{"bindings": [m.__name__ for m in bindings], "loaded": [m.CORE_LIBRARY.lib is not None for m in bindings],
       "eps": inst.reals(["bearing1.eps_x"])}})
"""


@pytest.fixture(scope="module")
def fmu(coarse_model_file, tmp_path_factory):
    from gbrom.fmu.build import build_fmu

    return build_fmu(coarse_model_file, tmp_path_factory.mktemp("native-fmu") / "GasBearingRotor.fmu")


def test_the_bundle_holds_the_c_sources(fmu):
    names = zipfile.ZipFile(fmu).namelist()
    for source in ("gbrom_core.c", "gbrom_core.h", "binding.py", "export.py"):
        assert any(n.startswith("resources/") and n.endswith(f"/rom/native/{source}") for n in names), source


@pytest.mark.skipif(not native_available(), reason="no C compiler on this machine")
def test_the_runtime_builds_and_loads_the_core_in_a_fresh_process(fmu, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("GBROM_NATIVE_CACHE", str(cache))  # an empty cache: the FMU's runtime must compile
    monkeypatch.delenv("GBROM_NATIVE", raising=False)
    r = run_fmu_script(SCRIPT, fmu, tmp_path, timeout=600)
    assert r["bindings"] and all(name.startswith("gbrom_rt_") for name in r["bindings"])  # the bundled copy
    assert r["loaded"] == [True]
    assert list(cache.rglob(LIBRARY_NAME)), "no library was built at run time"
    assert not [m for m in messages(r["log"]) if "compiled online core is not available" in m]


def test_without_the_core_the_warning_reaches_the_fmu_log(fmu, tmp_path, monkeypatch):
    monkeypatch.setenv("GBROM_NATIVE", "0")
    r = run_fmu_script(SCRIPT, fmu, tmp_path, timeout=600)
    assert r["loaded"] == [False]
    warned = [m for m in messages(r["log"], status=1) if "compiled online core is not available" in m]
    assert len(warned) == 1 and "NumPy" in warned[0], messages(r["log"])
    assert math.isfinite(r["eps"][0])
