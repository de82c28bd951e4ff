"""Full-order model: Jacobian, steady state, load split, initial conditions and input validation."""

import math

import numpy as np
import pytest

from gbrom.errors import ParameterError
from gbrom.parameters import ExternalLoad, Grid, OperatingPoint, PiecewiseLinear, RotorBearingParameters, krpm
from gbrom.state import StateLayout


def _perturbed_state(fom, op, seed=0):
    rotor = fom.rotor_model(op)
    y = fom.steady_state(op).state.copy()
    rng = np.random.default_rng(seed)
    y[StateLayout.position] += np.array([0.1, -0.05, 0.01, -0.02])
    y[StateLayout.velocity] = rng.normal(0, 0.02, 4)
    y[StateLayout.angle] = 1.234
    L = fom.layout
    y[L.films] *= 1 + 0.05 * rng.standard_normal(L.films.stop - L.films.start)
    y[L.gammas] *= 1 + 0.05 * rng.standard_normal(L.gammas.stop - L.gammas.start)
    return y, rotor


@pytest.mark.parametrize(
    "op",
    [
        OperatingPoint(krpm(100), 25),
        OperatingPoint(
            PiecewiseLinear((0.0, 1e-3), (krpm(90), krpm(120))),
            30,
            ExternalLoad(force_x=lambda t: 1.0 + t, moment_y=0.01),
        ),
    ],
    ids=["constant", "time-varying"],
)
def test_jacobian_matches_finite_differences(tiny_fom, op):
    fom = tiny_fom
    y, rotor = _perturbed_state(fom, op)
    tau = 0.37
    J = fom.jacobian(tau, y, rotor).toarray()
    Jfd = np.empty_like(J)
    for i in range(y.size):
        h = 1e-6 * max(1.0, abs(y[i]))
        e = np.zeros_like(y)
        e[i] = h
        Jfd[:, i] = (fom.rhs(tau, y + e, rotor) - fom.rhs(tau, y - e, rotor)) / (2 * h)
    err = np.max(np.abs(J - Jfd)) / np.max(np.abs(J))
    assert err < 1e-5
    # the coupling blocks alone, so that a wrong small block cannot hide behind the large film entries
    for rows, cols in [
        (slice(4, 8), slice(0, 9)),
        (fom.layout.films, slice(0, 4)),
        (fom.layout.gammas, slice(0, 4)),
        (slice(4, 8), fom.layout.films),
    ]:
        a, b = J[rows, cols], Jfd[rows, cols]
        assert np.max(np.abs(a - b)) <= 1e-5 * max(np.max(np.abs(b)), 1e-12)


def test_jacobian_is_sparse(coarse_fom):
    fom = coarse_fom
    op = OperatingPoint(krpm(100), 25)
    J = fom.jacobian(0.0, fom.steady_state(op).state, fom.rotor_model(op))
    n = J.shape[0]
    assert J.nnz < 40 * n


@pytest.mark.parametrize(("speed", "lam"), [(50, 10), (100, 25), (150, 50), (87, 38)])
def test_steady_state_balances_weight_and_moments(coarse_fom, params, speed, lam):
    op = OperatingPoint(krpm(speed), lam)
    ss = coarse_fom.steady_state(op)
    F = ss.bearing_force  # N
    weight = params.rotor_mass * params.gravity
    l1, l2 = params.bearing1_distance, params.bearing2_distance
    assert abs(F[0, 0] + F[1, 0] + weight) < 1e-8 * weight
    assert abs(F[0, 1] + F[1, 1]) < 1e-8 * weight
    assert abs(l1 * F[0, 1] - l2 * F[1, 1]) < 1e-8 * weight * l1  # moment about x
    assert abs(-l1 * F[0, 0] + l2 * F[1, 0]) < 1e-8 * weight * l1  # moment about y
    # spec §9: W1 = mg l2/(l1+l2), W2 = mg l1/(l1+l2), along -x
    assert F[0, 0] == pytest.approx(-weight * l2 / (l1 + l2), rel=1e-8)
    assert F[1, 0] == pytest.approx(-weight * l1 / (l1 + l2), rel=1e-8)
    # the rotor sinks along +x (gravity) with a positive attitude angle, in the loaded half
    assert np.all(ss.eccentricity[:, 0] > 0)
    assert ss.residual < 1e-9


def test_steady_state_equals_two_single_bearing_problems(coarse_fom, params):
    """Spec §9: each bearing alone at its steady eccentricity carries its static share."""
    op = OperatingPoint(krpm(100), 25)
    ss = coarse_fom.steady_state(op)
    g = op.groups(params)
    rg = params.radial_growth_at(krpm(100)) / params.ridge_clearance
    for b, W in zip((0, 1), g.static_load_shares(), strict=True):
        sol = coarse_fom.steady_bearing(25.0, *ss.eccentricity[b], growth_ratio=rg)
        np.testing.assert_allclose(sol.force, [-W, 0.0], atol=1e-9)


def test_steady_state_with_external_load(coarse_fom, params):
    op = OperatingPoint(krpm(100), 25, ExternalLoad(force_y=2.0))
    ss = coarse_fom.steady_state(op)
    assert ss.bearing_force[:, 1].sum() == pytest.approx(-2.0, rel=1e-8)


def test_initial_state_is_consistent(coarse_fom):
    op = OperatingPoint(krpm(100), 25)
    q0 = (0.2, 0.2, math.radians(3), -math.radians(3))
    y0 = coarse_fom.initial_state(op, q0)
    np.testing.assert_allclose(y0[StateLayout.position], q0)
    f = coarse_fom.rhs(0.0, y0, coarse_fom.rotor_model(op))
    assert np.max(np.abs(f[coarse_fom.layout.gammas])) < 1e-10  # algebraic rows satisfied
    ecc1 = y0[0] - (0.0248 / 0.007) * y0[3]
    assert ecc1 == pytest.approx(0.3855, abs=1e-4)  # spec §6.2


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"rotor_mass": 0.0}, "rotor_mass"),
        ({"rotor_mass": -1.0}, "rotor_mass"),
        ({"ridge_clearance": 0.0}, "ridge_clearance"),
        ({"groove_fraction": 1.0}, "groove_fraction"),
        ({"groove_fraction": 0.0}, "groove_fraction"),
        ({"groove_angle": 2.0}, "groove_angle"),
        ({"viscosity": float("nan")}, "viscosity"),
    ],
)
def test_bad_parameters_raise_value_error_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        RotorBearingParameters(**kwargs)


@pytest.mark.parametrize(("n_theta", "n_z"), [(4, 20), (20, 3), (20.5, 20)])
def test_too_coarse_grid(n_theta, n_z):
    with pytest.raises(ParameterError, match=r"n_theta|n_z"):
        Grid(n_theta, n_z)


@pytest.mark.parametrize(
    ("speed", "lam", "name"),
    [
        (0.0, 25, "speed"),
        (-5.0, 25, "speed"),
        (krpm(100), 0.0, "compressibility_number"),
        (krpm(100), float("inf"), "compressibility_number"),
    ],
)
def test_bad_operating_point(speed, lam, name):
    with pytest.raises(ValueError, match=name):
        OperatingPoint(speed, lam)


def test_initial_position_in_contact_is_rejected(coarse_fom):
    with pytest.raises(ParameterError, match="contact"):
        coarse_fom.initial_state(OperatingPoint(krpm(100), 25), (0.99, 0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="initial_position"):
        coarse_fom.initial_state(OperatingPoint(krpm(100), 25), (0.1, 0.0, 0.0))


def test_parameters_round_trip(params):
    assert RotorBearingParameters.from_dict(params.to_dict()) == params
    with pytest.raises(ParameterError, match="unknown"):
        RotorBearingParameters.from_dict({**params.to_dict(), "colour": 1})


def test_imbalance_force_is_the_inertia_of_the_imbalance_mass(params):
    """During a speed ramp the imbalance force equals −U d²/dt²(cos Θ, sin Θ), computed here by finite
    differences of the imbalance position with Θ(t) = ∫ω dt (independent of the code's closed form)."""
    from gbrom.physics.rotor import RotorModel

    w0, a = krpm(80), 2.0e6  # rad/s, rad/s²
    op = OperatingPoint(PiecewiseLinear((0.0, 1.0), (w0, w0 + a)), 25.0)
    rotor = RotorModel(params, op, imbalance=True)
    g = rotor.groups
    t = 3e-4
    theta = w0 * t + 0.5 * a * t**2
    cond = rotor.conditions(t * g.reference_speed)
    f = rotor.imbalance_forces(theta, cond) * g.force_scale  # N

    def position(tt):
        th = w0 * tt + 0.5 * a * tt**2
        return np.array([np.cos(th), np.sin(th)])

    h = 1e-7
    accel = (position(t + h) - 2 * position(t) + position(t - h)) / h**2
    expected = -params.imbalance1 * accel
    np.testing.assert_allclose(f[:2], expected, rtol=1e-5)
    np.testing.assert_allclose(f[2:], -params.imbalance2 * accel, rtol=1e-5)
