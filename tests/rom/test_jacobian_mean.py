"""The Jacobian at the running mean on the shipped h-ROM (StiffIntegrator's jac_average_time, used by the h-ROM and
the tuned FOM): at the off-centre start #4 it replaces most Jacobian refreshes and Newton failures, the C core and
NumPy take its decisions alike, and the orbit stays within the time-stepping error."""

import math

import numpy as np
import pytest
from shipped import needs_native, shipped_model

from gbrom.analysis.metrics import orbit_error
from gbrom.model.transient import JACOBIAN_MEAN_TIME, jacobian_mean_options
from gbrom.parameters import OperatingPoint, krpm
from gbrom.rom.native.binding import NativeIntegrator, NativeModel

POINT_4 = OperatingPoint(krpm(87), 38.0)  # scripts/reproduce_table2.py TEST_POINTS["#4"]
E0_4 = (0.2, 0.2, math.radians(3.0), -math.radians(3.0))

pytestmark = needs_native


@pytest.fixture(scope="module")
def shipped():
    return shipped_model().adapt(krpm(87), 38.0)


def _run(model, **options):
    native = NativeModel(model)
    native.set_rotor(model.rotor_model(POINT_4, imbalance=True))
    y0 = model.initial_state(POINT_4, E0_4)
    integ = NativeIntegrator(native, y0, tolerances=model.tolerances(*model.default_tolerances()), **options)
    states, contact = integ.solve(np.linspace(0.0, 2 * math.pi * 20, 20 * 50 + 1))
    assert not contact
    return states, integ.stats


def test_the_h_rom_uses_the_mean_of_the_rotor_states(shipped):
    opts = shipped.integrator_options()
    assert opts["jac_average_time"] == JACOBIAN_MEAN_TIME == 2 * math.pi
    assert np.array_equal(opts["jac_average_mask"], jacobian_mean_options(shipped.layout.size)["jac_average_mask"])


def test_at_point_4_the_mean_replaces_most_refreshes_and_keeps_the_orbit(shipped):
    at_state, plain = _run(shipped, jac_average_time=None)  # every Jacobian at the state
    at_mean, mean = _run(shipped)  # the default: the h-ROM's
    # measured (rtol 1e-5): 60-64 Jacobians and as many Newton failures per run at the state, 8-40 at the mean
    assert plain["n_jev"] >= 40 and mean["n_jev"] <= plain["n_jev"] / 2
    assert mean["n_newton_failures"] <= plain["n_newton_failures"] / 2
    assert mean["n_fev"] < plain["n_fev"]
    # the two runs differ by their time-stepping errors only (each about 2e-4 of the orbit against rtol 1e-9)
    orbits = [shipped.bearing_eccentricities(states[:, :4].T).transpose(2, 0, 1) for states in (at_mean, at_state)]
    err = orbit_error(*orbits)
    assert np.max(err) < 1e-3


def test_a_mask_the_core_does_not_have_is_refused(shipped):
    mask = jacobian_mean_options(shipped.layout.size)["jac_average_mask"].copy()
    mask[8] = True  # the angle
    with pytest.raises(Exception, match="jac_average_mask"):
        _run(shipped, jac_average_mask=mask)
    with pytest.raises(Exception, match="jac_average_time"):
        _run(shipped, jac_average_time=-1.0)
