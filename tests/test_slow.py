"""Slow checks on the paper's grid (40 × 40) and the Table 1 pipeline on the coarsest paper grid; run by .ci/run."""

import math

import numpy as np
import pytest

from gbrom.analysis.metrics import orbit_error
from gbrom.analysis.stability import linear_stability
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import Grid, OperatingPoint, krpm
from gbrom.rom.bases import ReductionRanks
from gbrom.rom.reductor import build_hrom
from gbrom.rom.snapshots import FilmSnapshots

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fom40():
    return FullOrderModel(grid=Grid(40, 40))


def test_stability_extremes_on_the_paper_grid(fom40):
    assert linear_stability(fom40, OperatingPoint(krpm(50), 10)).stable
    r = linear_stability(fom40, OperatingPoint(krpm(150), 50))
    assert not r.stable and 0.25 < r.whirl_ratio < 0.35


def test_steady_state_on_the_paper_grid(fom40, params):
    ss = fom40.steady_state(OperatingPoint(krpm(100), 25))
    weight = params.rotor_mass * params.gravity
    assert abs(ss.bearing_force[:, 0].sum() + weight) < 1e-8 * weight
    assert abs(ss.bearing_force[:, 1].sum()) < 1e-8 * weight


def test_fom_40x40_imbalance_run_is_synchronous(fom40):
    r = fom40.simulate(OperatingPoint(krpm(100), 25), revolutions=20)
    e = r.orbit(2)
    assert np.max(np.abs(e[-50:] - e[-100:-50])) < 0.01 * np.ptp(e[-50:], axis=0).max()


@pytest.mark.parametrize(("coupling", "ranks"), [("joint", ReductionRanks()), ("per-bearing", None)])
def test_table1_pipeline_on_20x20(coupling, ranks):
    """Set #1 without imbalance, h-ROM trained on the same run: below 0.5 % on the paper's coarsest grid."""
    fom = FullOrderModel(grid=Grid(20, 20))
    op = OperatingPoint(krpm(100), 25)
    ref = fom.simulate(op, revolutions=20, imbalance=False)
    rom = build_hrom(
        fom.ops,
        fom.params,
        FilmSnapshots.from_result(fom, ref, fom.params),
        ranks=ranks,
        coupling=coupling,
        operating_point=op,
    )
    res = rom.simulate(op, revolutions=20, imbalance=False)
    assert np.all(orbit_error(res, ref) < 0.005)


def test_shipped_model_at_test_points_3_and_4(fom40):
    """The shipped 40 × 40 model beats the paper's weak spot (11-12 %) at test points #3 and #4."""
    from pathlib import Path

    from gbrom.parametric.modelfile import load_model

    model = load_model(Path(__file__).parents[1] / "models" / "default-40x40.npz", grid=Grid(40, 40))
    op = OperatingPoint(krpm(87), 38.0)
    rom = model.adapt(krpm(87), 38.0)
    for e0 in ((0.0, 0.0, 0.0, 0.0), (0.2, 0.2, math.radians(3), -math.radians(3))):
        ref = fom40.simulate(op, revolutions=20, initial_position=e0)
        res = rom.simulate(op, revolutions=20, initial_position=e0)
        assert np.all(orbit_error(res, ref) < 0.02)
