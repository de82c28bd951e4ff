"""FOM transient simulation: sampling, imbalance response, time-varying inputs, contact and solver errors."""

import math

import numpy as np
import pytest

from gbrom.errors import RotorContactError, SolverError
from gbrom.model.fom import FullOrderModel
from gbrom.numerics.integrate import StepRejected
from gbrom.parameters import ExternalLoad, Grid, OperatingPoint, PiecewiseLinear, krpm

OP = OperatingPoint(krpm(100), 25)


@pytest.fixture(scope="module")
def imbalance_run(request):
    fom = request.getfixturevalue("coarse_fom")
    return fom.simulate(OP, revolutions=12, outputs_per_revolution=50, imbalance=True)


def test_sampling_and_units(imbalance_run, params):
    r = imbalance_run
    assert len(r) == 12 * 50 + 1
    np.testing.assert_allclose(np.diff(r.time), 2 * math.pi / krpm(100) / 50, rtol=1e-12)
    np.testing.assert_allclose(r.displacement, r.eccentricity * params.ridge_clearance)
    assert np.all(np.isfinite(r.bearing_force)) and np.all(np.isfinite(r.eccentricity))
    np.testing.assert_allclose(r.rotor_angle, krpm(100) * r.time, rtol=1e-9, atol=1e-9)


def test_imbalance_orbit_is_synchronous(imbalance_run):
    """After the transient, the orbit repeats every revolution (1× response to the rotating imbalance)."""
    e = imbalance_run.orbit(1)
    last, previous = e[-50:], e[-100:-50]
    radius = np.ptp(last, axis=0).max()
    assert radius > 0.05
    assert np.max(np.abs(last - previous)) < 0.02 * radius


def test_without_imbalance_rotor_settles_at_steady_state(coarse_fom):
    ss = coarse_fom.steady_state(OP)
    r = coarse_fom.simulate(OP, revolutions=30, outputs_per_revolution=10, imbalance=False)
    np.testing.assert_allclose(r.eccentricity[-1], ss.eccentricity, atol=2e-3)
    np.testing.assert_allclose(r.bearing_force[-1], ss.bearing_force, rtol=0.05, atol=0.02)


def test_speed_ramp_integrates_rotor_angle(coarse_fom):
    op = OperatingPoint(PiecewiseLinear((0.0, 0.01), (krpm(60), krpm(140))), 25.0)
    r = coarse_fom.simulate(op, revolutions=12, outputs_per_revolution=10)
    t_end = r.time[-1]
    w0, w1, T = krpm(60), krpm(140), 0.01
    exact = w0 * T + 0.5 * (w1 - w0) * T + w1 * (t_end - T) if t_end > T else None
    assert exact is not None
    assert r.rotor_angle[-1] == pytest.approx(exact, rel=1e-6)
    assert r.speed[-1] == pytest.approx(w1)


def test_static_side_load_moves_the_rotor(coarse_fom):
    base = coarse_fom.steady_state(OP)
    pushed = coarse_fom.steady_state(OperatingPoint(krpm(100), 25, ExternalLoad(force_y=3.0)))
    assert pushed.position[1] > base.position[1] + 0.01  # +y force pushes the rotor towards +y


def test_contact_raises_with_time_and_bearing(coarse_fom):
    op = OperatingPoint(krpm(100), 25, ExternalLoad(force_x=lambda t: 400.0 * min(t / 1e-3, 1.0)))
    with pytest.raises(RotorContactError) as info:
        coarse_fom.simulate(op, revolutions=5)
    err = info.value
    assert err.bearing in (1, 2)
    assert 0 < err.time < 5 * 2 * math.pi / krpm(100)
    assert "bearing" in str(err) and "t =" in str(err)


def test_solver_failure_raises_solver_error_with_time(coarse_fom, monkeypatch):
    real = coarse_fom.rhs

    def failing(tau, y, rotor):
        if tau > 3.0:
            raise StepRejected("forced failure")
        return real(tau, y, rotor)

    monkeypatch.setattr(coarse_fom, "rhs", failing)
    with pytest.raises(SolverError) as info:
        coarse_fom.simulate(OP, revolutions=2)
    assert info.value.time == pytest.approx(3.0 / krpm(100), rel=0.05)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"revolutions": 0}, "revolutions"),
        ({"revolutions": math.nan}, "revolutions"),
        ({"outputs_per_revolution": 0}, "outputs_per_revolution"),
    ],
)
def test_bad_simulation_arguments(coarse_fom, kw, name):
    with pytest.raises(ValueError, match=name):
        coarse_fom.simulate(OP, **kw)


def test_pressure_fields_on_request(coarse_fom):
    r = coarse_fom.simulate(OP, revolutions=1, outputs_per_revolution=4, store_pressure=True)
    g = OP.groups(coarse_fom.params)
    assert r.pressure.shape == (5, 2, coarse_fom.grid.n_z, coarse_fom.grid.n_circumferential)
    np.testing.assert_allclose(r.pressure[:, :, 0, :], g.reference_pressure, rtol=1e-12)  # ambient at the edge
    assert np.all(r.pressure[:, :, -1, :] > 2 * g.reference_pressure)  # pumped up at the mid-plane


def test_contact_on_a_constant_operating_point_reports_the_real_time_and_bearing(params):
    """A large imbalance in bearing 2's plane throws the rotor into bearing 2 at a constant operating point; the
    reported time is that of the contact state (the conditions of a constant point are computed once, at τ = 0).
    Oracle: the same run with a negligible external load, whose conditions are recomputed at every time."""
    fom = FullOrderModel(params.replace(imbalance2=2e-5), Grid(21, 11))
    errors = []
    for load in (ExternalLoad(), ExternalLoad(force_y=1e-9)):
        with pytest.raises(RotorContactError) as info:
            fom.simulate(OperatingPoint(krpm(100), 25, load), revolutions=1)
        errors.append(info.value)
    constant, varying = errors
    assert constant.bearing == varying.bearing == 2
    assert varying.time > 0
    assert constant.time == pytest.approx(varying.time, rel=1e-6)
    assert f"t = {constant.time:.6g} s" in str(constant)
