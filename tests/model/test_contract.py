"""The dynamical-system contract shared by the FOM and the h-ROM: rotor block, contact, positions, index sets."""

import numpy as np
import pytest

from gbrom.errors import ParameterError, RotorContactError
from gbrom.model.contract import RotorBearingSystem
from gbrom.parameters import OperatingPoint, krpm
from gbrom.physics.clearance import rotor_position_from_bearings
from gbrom.rom.bases import ReductionRanks
from gbrom.rom.reductor import build_hrom
from gbrom.rom.snapshots import FilmSnapshots
from gbrom.state import ROTOR_SIZE, StateLayout

OP = OperatingPoint(krpm(100), 25)


@pytest.fixture(scope="module")
def models(request):
    fom = request.getfixturevalue("coarse_fom")
    res = fom.simulate(OP, revolutions=4, imbalance=True)
    ranks = ReductionRanks(film=10, gamma=6, f_v=3, u=6, v=10, w=6, g=4)
    rom = build_hrom(
        fom.ops,
        fom.params,
        FilmSnapshots.from_result(fom, res, fom.params),
        ranks=ranks,
        coupling="per-bearing",
        operating_point=OP,
    )
    return fom, rom


def test_both_models_implement_the_contract(models):
    for model in models:
        assert isinstance(model, RotorBearingSystem)
        assert model.layout.rotor == slice(0, ROTOR_SIZE)


def test_contact_and_position_checks_agree_between_the_models(models):
    fom, rom = models
    y_f, y_r = np.zeros(fom.layout.size), np.zeros(rom.layout.size)
    q = np.array([0.3, -0.2, 0.1, 0.05])
    y_f[StateLayout.position] = y_r[StateLayout.position] = q
    rotor = fom.rotor_model(OP)
    h_f, ecc_f, _ = fom.min_film_ratio(0.0, y_f, rotor)
    h_r, ecc_r, _ = rom.min_film_ratio(0.0, y_r, rotor)
    np.testing.assert_array_equal(h_f, h_r)
    np.testing.assert_array_equal(ecc_f, ecc_r)
    expected = 1.0 - rotor.conditions(0.0).growth_ratio - np.hypot(*(fom.bearing_eccentricities(q).T))
    np.testing.assert_allclose(h_f, expected, rtol=1e-14)
    for model in models:
        with pytest.raises(ParameterError, match=r"start_position puts the rotor in contact in bearing 1"):
            model.check_position(
                rotor_position_from_bearings((0.99, 0.0), (0.1, 0.0), *model.arms), rotor, "start_position"
            )
        with pytest.raises(ParameterError, match="start_position must be 4 finite numbers"):
            model.check_position((0.0, np.nan, 0.0, 0.0), rotor, "start_position")
        y = np.zeros(model.layout.size)
        y[StateLayout.position] = rotor_position_from_bearings((0.2, 0.0), (0.0, -1.2), *model.arms)  # bearing 2 beyond
        with pytest.raises(RotorContactError) as info:
            model.check_contact(3.0, y, rotor, time_offset=0.25)
        assert info.value.bearing == 2
        assert info.value.time == pytest.approx(0.25 + 3.0 / krpm(100), rel=1e-12)


def test_steady_index_sets(models):
    for model in models:
        L = model.layout
        unk, eqs = L.steady_unknowns(), L.steady_equations()
        assert unk.size == eqs.size == L.size - ROTOR_SIZE + 4
        assert not np.isin(StateLayout.indices(StateLayout.velocity), unk).any()
        assert not np.isin(StateLayout.indices(StateLayout.position), eqs).any()
        ss = model.steady_state(OP)
        rotor = model.rotor_model(OP, imbalance=False)
        assert np.max(np.abs(model.rhs(0.0, ss.state, rotor)[eqs])) < 1e-9


def test_reduced_state_transfer_and_parameters(models):
    _, rom = models
    y = rom.initial_state(OP, (0.1, 0.05, 0.0, 0.0))
    np.testing.assert_allclose(rom.transfer_state(y, rom), y, rtol=0, atol=1e-12 * np.max(np.abs(y)))
    other = rom.with_parameters(rom.params.replace(imbalance2=1e-6))
    assert other.params.imbalance2 == 1e-6 and rom.params.imbalance2 != 1e-6  # the original is not changed
    assert other.groups is rom.groups
