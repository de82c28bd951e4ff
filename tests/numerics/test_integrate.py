"""Tests of the BDF/NDF integrator :mod:`gbrom.numerics.integrate`."""

from __future__ import annotations

import io
import itertools
import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from gbrom.numerics.integrate import (
    IntegrationError,
    IntegratorStats,
    StepRejected,
    StiffIntegrator,
)

# ----------------------------------------------------------------------------- test problems


def vdp_problem(mu: float = 1000.0):
    def f(t, y):
        return np.array([y[1], mu * (1.0 - y[0] ** 2) * y[1] - y[0]])

    def jac(t, y):
        return np.array([[0.0, 1.0], [-2.0 * mu * y[0] * y[1] - 1.0, mu * (1.0 - y[0] ** 2)]])

    return f, jac, np.array([2.0, 0.0])


def rober_ode(t, y):
    return np.array(
        [
            -0.04 * y[0] + 1e4 * y[1] * y[2],
            0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
            3e7 * y[1] ** 2,
        ]
    )


def rober_ode_jac(t, y):
    return np.array(
        [
            [-0.04, 1e4 * y[2], 1e4 * y[1]],
            [0.04, -1e4 * y[2] - 6e7 * y[1], -1e4 * y[1]],
            [0.0, 6e7 * y[1], 0.0],
        ]
    )


def rober_dae(t, y):
    return np.array(
        [
            -0.04 * y[0] + 1e4 * y[1] * y[2],
            0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
            y[0] + y[1] + y[2] - 1.0,
        ]
    )


def rober_dae_jac(t, y):
    return np.array(
        [
            [-0.04, 1e4 * y[2], 1e4 * y[1]],
            [0.04, -1e4 * y[2] - 6e7 * y[1], -1e4 * y[1]],
            [1.0, 1.0, 1.0],
        ]
    )


ROBER_T = np.concatenate(([0.0], np.logspace(-5, 5, 31)))
ROBER_SCALE = np.array([1.0, 3.7e-5, 1.0])  # typical magnitudes (max of y2 is 3.65e-5)


def heat_problem(n: int = 200, *, sparse: bool):
    """u_t = u_xx on (0, 1): node 0 algebraic (0 = u_0 - sin(2 pi t)), u(1) = 0 eliminated."""
    dx = 1.0 / n
    L = sp.diags([np.ones(n - 1), -2.0 * np.ones(n), np.ones(n - 1)], [-1, 0, 1], format="lil") / dx**2
    L[0, :] = 0.0
    L[0, 0] = 1.0  # algebraic boundary row
    L = L.tocsc()
    Ld = L.toarray()
    mass = np.ones(n)
    mass[0] = 0.0

    def f(t, u):
        r = L @ u
        r[0] -= np.sin(2.0 * np.pi * t)
        return r

    def jac(t, u):
        return L if sparse else Ld

    x = np.arange(n) * dx
    u0 = np.sin(np.pi * x) * 0.5  # u0(0) = 0 = sin(0): consistent
    return f, jac, u0, mass


class Recorder:
    """Wrap fun/jac, count calls and record the largest time argument."""

    def __init__(self, fn):
        self.fn = fn
        self.calls = 0
        self.t_max = -np.inf
        self.times: list[float] = []

    def __call__(self, t, y):
        self.calls += 1
        self.t_max = max(self.t_max, t)
        self.times.append(t)
        return self.fn(t, y)


@pytest.fixture(scope="module")
def rober_ref():
    sol = solve_ivp(
        rober_ode,
        (0.0, ROBER_T[-1]),
        [1.0, 0.0, 0.0],
        method="Radau",
        jac=rober_ode_jac,
        rtol=1e-11,
        atol=[1e-14, 1e-18, 1e-14],
        t_eval=ROBER_T,
    )
    assert sol.success
    return sol.y.T


@pytest.fixture(scope="module")
def vdp_ref():
    f, jac, y0 = vdp_problem()
    ts = np.linspace(0.0, 1000.0, 201)
    sol = solve_ivp(f, (0.0, 1000.0), y0, method="Radau", jac=jac, rtol=1e-11, atol=1e-11, t_eval=ts)
    assert sol.success
    return ts, sol.y.T


# ----------------------------------------------------------------------------- validation


def _decay():
    return (lambda t, y: -y), (lambda t, y: -np.eye(y.size))


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"rtol": 0.0}, "rtol"),
        ({"rtol": -1e-6}, "rtol"),
        ({"atol": -1.0}, "atol"),
        ({"atol": np.ones(3)}, "atol"),
        ({"mass": np.ones(3)}, "mass"),
        ({"mass": np.ones((2, 2))}, "mass"),
        ({"error_mask": np.array([True])}, "error_mask"),
        ({"error_mask": np.array([False, False])}, "error_mask"),
        ({"method": "rk45"}, "method"),
        ({"max_order": 6}, "max_order"),
        ({"max_order": 0}, "max_order"),
        ({"first_step": -1.0}, "first_step"),
        ({"fixed_step": True}, "first_step"),
        ({"max_step": 0.0}, "max_step"),
        ({"min_step": -1.0}, "min_step"),
    ],
)
def test_invalid_options_raise_value_error_naming_parameter(kwargs, word):
    f, j = _decay()
    with pytest.raises(ValueError, match=word):
        StiffIntegrator(f, j, 0.0, np.ones(2), **kwargs)


def test_invalid_initial_values_and_targets():
    f, j = _decay()
    with pytest.raises(ValueError, match="y0"):
        StiffIntegrator(f, j, 0.0, [1.0, np.nan])
    with pytest.raises(ValueError, match="y0"):
        StiffIntegrator(f, j, 0.0, np.ones((2, 2)))
    integ = StiffIntegrator(f, j, 1.0, np.ones(2))
    with pytest.raises(ValueError, match="t_end"):
        integ.advance(0.5)
    with pytest.raises(ValueError, match="t_eval"):
        integ.solve([2.0, 1.5])
    with pytest.raises(ValueError, match="t_eval"):
        integ.solve([0.5, 2.0])
    bad = StiffIntegrator(f, lambda t, y: np.eye(3), 0.0, np.ones(2))
    with pytest.raises(ValueError, match="jac"):
        bad.step()


# ----------------------------------------------------------------------------- accuracy and order


@pytest.mark.parametrize("method", ["ndf", "bdf"])
def test_error_decreases_with_rtol_linear(method):
    lam = np.array([-1.0, -10.0, -0.1])

    def f(t, y):
        return lam * y

    def jac(t, y):
        return np.diag(lam)

    y0 = np.array([1.0, 2.0, -1.0])
    ts = np.linspace(0.0, 5.0, 11)
    exact = y0 * np.exp(np.outer(ts, lam))
    errors = []
    for rtol in [1e-3, 1e-5, 1e-7, 1e-9]:
        integ = StiffIntegrator(f, jac, 0.0, y0, rtol=rtol, atol=1e-3 * rtol, method=method)
        y = integ.solve(ts)
        err = np.max(np.abs(y - exact))
        errors.append(err)
        assert err < 50 * rtol
    assert all(b < a for a, b in itertools.pairwise(errors)), errors


@pytest.mark.parametrize("method", ["ndf", "bdf"])
def test_error_decreases_with_rtol_nonlinear(method):
    # y0' = y0 (1 - y0) (logistic), y1' = -y1^3, y2' = cos(t) y2
    def f(t, y):
        return np.array([y[0] * (1.0 - y[0]), -(y[1] ** 3), np.cos(t) * y[2]])

    def jac(t, y):
        return np.diag([1.0 - 2.0 * y[0], -3.0 * y[1] ** 2, np.cos(t)])

    def exact(t):
        return np.stack([1.0 / (1.0 + 9.0 * np.exp(-t)), 1.0 / np.sqrt(1.0 + 2.0 * t), np.exp(np.sin(t))], -1)

    ts = np.linspace(0.0, 6.0, 13)
    errors = []
    for rtol in [1e-3, 1e-5, 1e-7, 1e-9]:
        integ = StiffIntegrator(f, jac, 0.0, exact(0.0), rtol=rtol, atol=1e-3 * rtol, method=method)
        err = np.max(np.abs(integ.solve(ts) - exact(ts)))
        errors.append(err)
        assert err < 50 * rtol
    assert all(b < a for a, b in itertools.pairwise(errors)), errors


def _fixed_step_error(order: int, method: str, n_steps: int) -> float:
    def f(t, y):
        return np.array([y[0] * (1.0 - y[0]), np.cos(t) * y[1]])

    def jac(t, y):
        return np.diag([1.0 - 2.0 * y[0], np.cos(t)])

    T = 2.0
    integ = StiffIntegrator(
        f,
        jac,
        0.0,
        [0.1, 1.0],
        rtol=1e-12,
        atol=1e-14,
        first_step=T / n_steps,
        fixed_step=True,
        max_order=order,
        method=method,
    )
    y = integ.advance(T)
    assert integ.stats.n_steps == n_steps
    assert integ.stats.n_rejected == 0
    exact = np.array([1.0 / (1.0 + 9.0 * np.exp(-T)), np.exp(np.sin(T))])
    return float(np.max(np.abs(y - exact)))


@pytest.mark.parametrize("method", ["ndf", "bdf"])
@pytest.mark.parametrize("order", [1, 2])
def test_fixed_step_convergence_order(order, method):
    errs = [_fixed_step_error(order, method, n) for n in (40, 80, 160, 320)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.15), rates


def test_bdf1_fixed_step_is_backward_euler():
    lam, h, n = -3.0, 0.05, 40
    integ = StiffIntegrator(
        lambda t, y: lam * y,
        lambda t, y: np.array([[lam]]),
        0.0,
        [1.0],
        rtol=1e-12,
        first_step=h,
        fixed_step=True,
        max_order=1,
        method="bdf",
    )
    y = integ.advance(n * h)
    assert y[0] == pytest.approx((1.0 / (1.0 - h * lam)) ** n, rel=1e-12)


# ----------------------------------------------------------------------------- stiff problems


@pytest.mark.parametrize("method", ["ndf", "bdf"])
def test_van_der_pol_mu1000_matches_radau(vdp_ref, method):
    ts, ref = vdp_ref
    f, jac, y0 = vdp_problem()
    integ = StiffIntegrator(f, jac, 0.0, y0, rtol=1e-7, atol=1e-10, method=method)
    y = integ.solve(ts)
    assert np.all(np.isfinite(y))
    assert np.max(np.abs(y[:, 0] - ref[:, 0])) < 2e-3
    assert integ.stats.n_steps < 3000


def test_robertson_ode_matches_radau(rober_ref):
    integ = StiffIntegrator(rober_ode, rober_ode_jac, 0.0, [1.0, 0.0, 0.0], rtol=1e-7, atol=[1e-9, 1e-13, 1e-9])
    y = integ.solve(ROBER_T)
    assert np.max(np.abs(y - rober_ref) / ROBER_SCALE) < 2e-5
    assert np.max(np.abs(y.sum(axis=1) - 1.0)) < 1e-9


@pytest.mark.parametrize("mask_algebraic", [False, True])
def test_robertson_dae_matches_ode_reference(rober_ref, mask_algebraic):
    mask = np.array([True, True, not mask_algebraic])
    integ = StiffIntegrator(
        rober_dae,
        rober_dae_jac,
        0.0,
        [1.0, 0.0, 0.0],
        mass=np.array([1.0, 1.0, 0.0]),
        rtol=1e-7,
        atol=[1e-9, 1e-13, 1e-9],
        error_mask=mask,
    )
    y = integ.solve(ROBER_T)
    assert np.max(np.abs(y - rober_ref) / ROBER_SCALE) < 2e-5
    # algebraic constraint holds at every output (also interpolated ones)
    assert np.max(np.abs(y.sum(axis=1) - 1.0)) < 1e-12


def test_sparse_and_dense_jacobian_paths_agree():
    ts = np.linspace(0.0, 0.5, 6)
    out = {}
    stats = {}
    for sparse in (True, False):
        f, jac, u0, mass = heat_problem(200, sparse=sparse)
        integ = StiffIntegrator(f, jac, 0.0, u0, mass=mass, rtol=1e-7, atol=1e-10)
        out[sparse] = integ.solve(ts)
        stats[sparse] = integ.stats
        assert integ._jac_kind == (2 if sparse else 1)
        # algebraic boundary row satisfied
        np.testing.assert_allclose(out[sparse][:, 0], np.sin(2 * np.pi * ts), atol=1e-10)
    scale = 1e-10 + 1e-7 * np.abs(out[False])
    assert np.max(np.abs(out[True] - out[False]) / scale) < 5.0
    # linear problem, constant Jacobian: never re-evaluated
    assert stats[True].n_jev == 1 and stats[False].n_jev == 1


def test_heat_sparse_matches_solve_ivp_reference():
    f, jac, u0, mass = heat_problem(100, sparse=True)
    # reference: eliminate the algebraic node (u_0 = sin(2 pi t)) and use Radau on the ODE part
    n = u0.size
    dx = 1.0 / n
    L = sp.diags([np.ones(n - 2), -2.0 * np.ones(n - 1), np.ones(n - 2)], [-1, 0, 1], format="csr") / dx**2

    def f_ode(t, v):
        r = L @ v
        r[0] += np.sin(2 * np.pi * t) / dx**2
        return r

    ts = np.linspace(0.0, 0.3, 4)
    ref = solve_ivp(f_ode, (0, 0.3), u0[1:], method="Radau", jac=L, rtol=1e-11, atol=1e-13, t_eval=ts).y.T
    integ = StiffIntegrator(f, jac, 0.0, u0, mass=mass, rtol=1e-7, atol=1e-10)
    y = integ.solve(ts)
    assert np.max(np.abs(y[:, 1:] - ref)) < 1e-5


def test_sparse_pattern_without_diagonal_and_pattern_reuse(monkeypatch):
    # rotation + weak damping: the Jacobian pattern lacks diagonal entries in some rows
    A = sp.csc_matrix(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -2.0]]))
    A.eliminate_zeros()
    built = {"n": 0}
    original = StiffIntegrator._build_pattern

    def counting(self):
        built["n"] += 1
        original(self)

    monkeypatch.setattr(StiffIntegrator, "_build_pattern", counting)
    calls = {"n": 0}

    def jac(t, y):
        calls["n"] += 1
        return A.copy()  # same pattern, new object every call

    def f(t, y):
        return A @ y

    y0 = np.array([1.0, 0.0, 1.0])
    sparse = StiffIntegrator(f, jac, 0.0, y0, rtol=1e-8, atol=1e-11)
    dense = StiffIntegrator(f, lambda t, y: A.toarray(), 0.0, y0, rtol=1e-8, atol=1e-11)
    sparse.reset_jacobian()
    ts = np.linspace(0.0, 3.0, 7)
    ys = np.empty((ts.size, 3))
    ys[0] = y0
    for i, t in enumerate(ts[1:], start=1):
        ys[i] = sparse.advance(t)
        sparse.reset_jacobian()  # force re-evaluation: the pattern must be reused
    yd = dense.solve(ts)
    exact = np.stack([np.cos(ts), -np.sin(ts), np.exp(-2 * ts)], -1)
    assert np.max(np.abs(ys - exact)) < 1e-6
    assert np.max(np.abs(ys - yd)) < 1e-6
    assert calls["n"] >= 6
    assert built["n"] == 1


# ----------------------------------------------------------------------------- stop_at / co-simulation


def test_advance_stop_at_lands_exactly_and_never_evaluates_beyond():
    f, jac, y0 = vdp_problem(100.0)
    rf, rj = Recorder(f), Recorder(jac)
    integ = StiffIntegrator(rf, rj, 0.0, y0, rtol=1e-6, atol=1e-9)
    t = 0.0
    for dt in [1e-3, 0.37, 5.0, 0.001, 13.3, 2.2, 40.0]:
        t_end = t + dt
        y = integ.advance(t_end)
        assert integ.t == t_end
        assert rf.t_max <= t_end
        assert rj.t_max <= t_end
        assert np.array_equal(y, integ.y)
        t = t_end


def test_advance_stop_at_with_finite_difference_jacobian_and_tiny_first_interval():
    rf = Recorder(lambda t, y: np.array([-50.0 * (y[0] - np.cos(t))]))
    integ = StiffIntegrator(rf, None, 0.0, [0.0])  # FD Jacobian, estimated first step
    integ.advance(1e-7)
    assert integ.t == 1e-7
    assert rf.t_max <= 1e-7
    integ.advance(2.0)
    assert integ.t == 2.0 and rf.t_max <= 2.0


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(min_value=1e-4, max_value=3.0), st.floats(min_value=1e-13, max_value=1e-8)),
        min_size=1,
        max_size=8,
    )
)
def test_property_stop_at_sequence(increments):
    rf = Recorder(rober_ode)
    integ = StiffIntegrator(rf, rober_ode_jac, 0.0, [1.0, 0.0, 0.0], rtol=1e-5, atol=[1e-8, 1e-12, 1e-8])
    t = 0.0
    for dt in increments:
        t_end = t + dt
        y = integ.advance(t_end)
        assert integ.t == t_end
        assert rf.t_max <= t_end
        assert np.all(np.isfinite(y))
        t = t_end
    assert abs(integ.y.sum() - 1.0) < 1e-8


def test_advance_without_stop_at_may_overshoot_and_interpolates():
    f = Recorder(lambda t, y: -y)
    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0], rtol=1e-8, atol=1e-12)
    y = integ.advance(1.0, stop_at=False)
    assert integ.t >= 1.0
    assert y[0] == pytest.approx(np.exp(-1.0), rel=1e-6)


# ----------------------------------------------------------------------------- state save / restore


def _run(integ, t_targets):
    for t in t_targets:
        integ.advance(t)
    return integ.y.copy()


def _check_restore(make, t1, targets, *, transform=lambda s: s):
    integ = make()
    integ.advance(t1)
    saved = integ.get_state()
    stats_saved = IntegratorStats(**vars(integ.stats))
    y_a = _run(integ, targets)
    stats_a = IntegratorStats(**vars(integ.stats))
    # restore into the same instance
    integ.set_state(transform(saved))
    assert integ.stats == stats_saved
    y_b = _run(integ, targets)
    assert np.array_equal(y_a, y_b)
    assert integ.stats == stats_a
    # restore into a fresh instance
    fresh = make()
    fresh.set_state(transform(saved))
    y_c = _run(fresh, targets)
    assert np.array_equal(y_a, y_c)
    assert fresh.stats == stats_a
    return saved


def _savez_roundtrip(state):
    buf = io.BytesIO()
    np.savez(buf, **state)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("transform", [None, _savez_roundtrip], ids=["dict", "savez"])
def test_state_restore_bit_identical_dense_dae(transform):
    def make():
        return StiffIntegrator(
            rober_dae,
            rober_dae_jac,
            0.0,
            [1.0, 0.0, 0.0],
            mass=np.array([1.0, 1.0, 0.0]),
            rtol=1e-6,
            atol=[1e-8, 1e-12, 1e-8],
        )

    saved = _check_restore(make, 0.3, [1.0, 40.0, 1e3], transform=transform or (lambda s: s))
    for value in saved.values():
        assert isinstance(value, int | float | bool | np.ndarray)
        if isinstance(value, np.ndarray):
            assert value.dtype != object


@pytest.mark.parametrize("transform", [None, _savez_roundtrip], ids=["dict", "savez"])
def test_state_restore_bit_identical_sparse(transform):
    def make():
        f, jac, u0, mass = heat_problem(120, sparse=True)
        return StiffIntegrator(f, jac, 0.0, u0, mass=mass, rtol=1e-6, atol=1e-9)

    saved = _check_restore(make, 0.05, [0.1, 0.33], transform=transform or (lambda s: s))
    assert saved["jac_kind"] == 2
    assert saved["jac_data"].size > 0


def test_state_restore_bit_identical_nonlinear_with_jacobian_refreshes():
    f, jac, y0 = vdp_problem(1000.0)

    def make():
        return StiffIntegrator(f, jac, 0.0, y0, rtol=1e-5, atol=1e-8)

    # restore in the middle of the first relaxation jump
    _check_restore(make, 806.0, [807.0, 900.0, 1700.0])
    _check_restore(make, 10.0, [20.0], transform=_savez_roundtrip)


def test_state_before_first_step_and_fd_jacobian():
    def make():
        return StiffIntegrator(lambda t, y: np.array([y[1], -y[0] - 0.5 * y[1] ** 3]), None, 0.0, [1.0, 0.0])

    integ = make()
    saved = integ.get_state()
    y_a = _run(integ, [1.0, 5.0])
    fresh = make()
    fresh.set_state(_savez_roundtrip(saved))
    assert np.array_equal(y_a, _run(fresh, [1.0, 5.0]))
    _check_restore(make, 2.0, [4.0, 6.0])


def test_get_state_returns_copies_and_set_state_validates():
    f, j = _decay()
    integ = StiffIntegrator(f, j, 0.0, np.ones(2))
    integ.advance(1.0)
    state = integ.get_state()
    y_before = integ.y.copy()
    state["y"][:] = 99.0
    state["D"][:] = 99.0
    assert np.array_equal(integ.y, y_before)
    other = StiffIntegrator(f, j, 0.0, np.ones(3))
    with pytest.raises(ValueError, match="size"):
        other.set_state(integ.get_state())
    bdf = StiffIntegrator(f, j, 0.0, np.ones(2), method="bdf")
    with pytest.raises(ValueError, match="method"):
        bdf.set_state(integ.get_state())


# ----------------------------------------------------------------------------- failures


def test_step_rejected_is_recovered_from():
    rejected = {"n": 0}

    def f(t, y):
        if np.any(y < 0.0):
            rejected["n"] += 1
            raise StepRejected("negative concentration")
        return -y

    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0], first_step=5.0, rtol=1e-6, atol=1e-10)
    ts = np.linspace(0.0, 20.0, 11)
    y = integ.solve(ts)
    assert rejected["n"] > 0
    assert integ.stats.n_newton_failures >= rejected["n"]
    assert integ.stats.n_rejected > 0
    np.testing.assert_allclose(y[:, 0], np.exp(-ts), atol=1e-6)


def test_non_finite_rhs_is_recovered_from():
    def f(t, y):
        if y[0] < 0.0:
            return np.array([np.nan])
        return -y

    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0], first_step=5.0)
    y = integ.advance(10.0)
    assert np.isfinite(y).all()
    assert y[0] == pytest.approx(np.exp(-10.0), abs=1e-6)


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_persistent_failure_raises_integration_error(mode):
    def f(t, y):
        if t > 1.0:
            if mode == "raise":
                raise StepRejected("model invalid beyond t=1")
            return np.full_like(y, np.inf)
        return -y

    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0])
    with pytest.raises(IntegrationError) as excinfo:
        integ.advance(5.0)
    err = excinfo.value
    assert isinstance(err, RuntimeError)
    assert err.t == pytest.approx(1.0, abs=1e-6)
    assert err.t <= 1.0
    assert "t=" in str(err) and err.reason in str(err)
    assert "StepRejected" in err.reason if mode == "raise" else "non-finite" in err.reason
    # the state is left at the last accepted step
    assert integ.t == err.t
    assert np.isfinite(integ.y).all()
    assert integ.y[0] == pytest.approx(np.exp(-integ.t), rel=1e-4)


def test_jacobian_failure_at_initial_state_raises():
    def jac(t, y):
        raise StepRejected("bad")

    integ = StiffIntegrator(lambda t, y: -y, jac, 0.0, [1.0])
    with pytest.raises(IntegrationError, match="Jacobian"):
        integ.step()


def test_max_failures_limit():
    def f(t, y):
        if t > 0.5:
            raise StepRejected("never")
        return -y

    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0], max_failures=3, min_step=0.0)
    with pytest.raises(IntegrationError, match="consecutive"):
        integ.advance(2.0)


def test_fixed_step_newton_failure_raises():
    def f(t, y):
        if t > 0.3:
            raise StepRejected("x")
        return -y

    integ = StiffIntegrator(f, lambda t, y: -np.eye(1), 0.0, [1.0], first_step=0.1, fixed_step=True)
    with pytest.raises(IntegrationError, match="fixed-step"):
        integ.advance(1.0)


# ----------------------------------------------------------------------------- dense output


def test_dense_output_accuracy_and_exact_at_step_end():
    def f(t, y):
        return np.array([y[1], -y[0]])

    integ = StiffIntegrator(f, lambda t, y: np.array([[0.0, 1.0], [-1.0, 0.0]]), 0.0, [1.0, 0.0], rtol=1e-8, atol=1e-11)
    worst = 0.0
    while integ.t < 6.0:
        integ.step()
        tt = np.linspace(integ.t_old, integ.t, 7)
        yy = integ.dense(tt)
        assert yy.shape == (7, 2)
        assert np.array_equal(integ.dense(integ.t), integ.y)
        assert np.array_equal(yy[-1], integ.y)
        exact = np.stack([np.cos(tt), -np.sin(tt)], -1)
        worst = max(worst, float(np.max(np.abs(yy - exact))))
        assert integ.dense(tt[3]).shape == (2,)
    assert worst < 1e-6
    with pytest.raises(ValueError):
        integ.dense(integ.t + 1.0)
    with pytest.raises(ValueError):
        integ.dense(integ.t_old - 1.0)


def test_solve_returns_initial_and_final_values_exactly():
    f, j = _decay()
    integ = StiffIntegrator(f, j, 0.0, np.array([1.0, 2.0]), rtol=1e-8, atol=1e-12)
    ts = np.array([0.0, 0.0, 0.1, 0.7, 0.7, 3.0])
    y = integ.solve(ts)
    assert y.shape == (6, 2)
    assert np.array_equal(y[0], [1.0, 2.0]) and np.array_equal(y[1], [1.0, 2.0])
    assert np.array_equal(y[-1], integ.y) and integ.t == 3.0
    np.testing.assert_allclose(y, np.outer(np.exp(-ts), [1.0, 2.0]), rtol=1e-6)


# ----------------------------------------------------------------------------- counters, hooks, jacobian


def test_counters_are_consistent():
    f, jac, y0 = vdp_problem(1000.0)
    rf, rj = Recorder(f), Recorder(jac)
    integ = StiffIntegrator(rf, rj, 0.0, y0, rtol=1e-6, atol=1e-9)
    integ.advance(1000.0)
    s = integ.stats
    assert s.n_fev == rf.calls
    assert s.n_jev == rj.calls
    assert s.n_fev >= s.n_steps
    assert 1 <= s.n_jev <= s.n_newton_failures + 1
    assert 1 <= s.n_lu <= s.n_steps + s.n_rejected + s.n_jev + 1
    assert s.n_lu < s.n_steps  # the LU is re-used over many steps
    assert s.n_jev < s.n_steps / 10  # the Jacobian is kept over many steps
    before = IntegratorStats(**vars(s))
    integ.step()
    assert integ.stats.n_steps == before.n_steps + 1
    assert integ.stats.n_fev > before.n_fev


def test_constant_jacobian_is_never_re_evaluated():
    A = np.array([[-1000.0, 1.0], [0.0, -1.0]])
    rf = Recorder(lambda t, y: A @ y)
    integ = StiffIntegrator(rf, A, 0.0, [1.0, 1.0], rtol=1e-6, atol=1e-9)
    integ.reset_jacobian()
    integ.advance(10.0)
    assert integ.stats.n_jev == 1
    assert integ.stats.n_fev == rf.calls
    assert integ.y[1] == pytest.approx(np.exp(-10.0), rel=1e-4)


def test_reset_jacobian_triggers_one_evaluation_at_current_state():
    f, jac, y0 = vdp_problem(10.0)
    rj = Recorder(jac)
    integ = StiffIntegrator(f, rj, 0.0, y0, rtol=1e-6, atol=1e-9)
    integ.advance(1.0)
    n = rj.calls
    integ.reset_jacobian()
    integ.step()
    assert rj.calls == n + 1
    assert rj.times[-1] == integ.t_old


def test_on_step_hook_called_and_can_stop():
    f, j = _decay()
    seen = []

    def hook(t, y):
        seen.append((t, y.copy()))
        with pytest.raises(ValueError):
            y[0] = 1.0  # read-only view
        if t > 1.0:
            raise KeyboardInterrupt("stop")

    integ = StiffIntegrator(f, j, 0.0, np.ones(2), on_step=hook)
    with pytest.raises(KeyboardInterrupt):
        integ.advance(10.0)
    assert seen[-1][0] == integ.t > 1.0
    assert len(seen) == integ.stats.n_steps
    assert np.array_equal(seen[-1][1], integ.y)
    integ.on_step = None
    integ.advance(10.0)
    assert integ.t == 10.0


def test_step_api_and_max_step():
    f, j = _decay()
    integ = StiffIntegrator(f, j, 0.0, np.ones(2), max_step=0.05)
    for _ in range(30):
        t_before = integ.t
        integ.step()
        assert 0.0 < integ.t - t_before <= 0.05 * (1 + 1e-12)
        assert 1 <= integ.order <= 5
        assert integ.h <= 0.05


def test_state_restore_bit_identical_between_single_steps():
    # saving between plain step() calls keeps the LU, the remembered Newton rate and the
    # equal-step counter alive, so all of them must be part of the state
    f, jac, y0 = vdp_problem(1000.0)

    def make():
        return StiffIntegrator(f, jac, 0.0, y0, rtol=1e-6, atol=1e-9)

    for n_before in (3, 57, 400):
        integ = make()
        for _ in range(n_before):
            integ.step()
        saved = _savez_roundtrip(integ.get_state())
        ys_a = []
        for _ in range(150):
            integ.step()
            ys_a.append(integ.y.copy())
        stats_a = IntegratorStats(**vars(integ.stats))
        fresh = make()
        fresh.set_state(saved)
        ys_b = []
        for _ in range(150):
            fresh.step()
            ys_b.append(fresh.y.copy())
        assert np.array_equal(np.array(ys_a), np.array(ys_b))
        assert fresh.stats == stats_a
        assert fresh.h == integ.h and fresh.order == integ.order


def test_dae_initial_slope_of_algebraic_component():
    # y0' = -y0, 0 = y1 - 3 t - y0  =>  y1'(0) = 3 - 1 = 2 (needs the explicit t-dependence)
    def f(t, y):
        return np.array([-y[0], y[1] - 3.0 * t - y[0]])

    def jac(t, y):
        return np.array([[-1.0, 0.0], [-1.0, 1.0]])

    integ = StiffIntegrator(f, jac, 0.0, [1.0, 1.0], mass=np.array([1.0, 0.0]), rtol=1e-6, atol=1e-9, first_step=1e-3)
    integ.step()
    assert integ.stats.n_rejected == 0
    assert integ.h_last == 1e-3
    y = integ.advance(2.0)
    assert y[0] == pytest.approx(np.exp(-2.0), rel=1e-4)
    assert y[1] == pytest.approx(6.0 + np.exp(-2.0), rel=1e-6)


def test_heat_dae_first_step_not_tiny():
    f, jac, u0, mass = heat_problem(200, sparse=True)
    integ = StiffIntegrator(f, jac, 0.0, u0, mass=mass, rtol=1e-7, atol=1e-10)
    integ.step()
    assert integ.stats.n_rejected <= 3
    assert integ.h_last > 1e-8


def test_equal_cosimulation_intervals_reuse_step_size_and_lu():
    # communication interval smaller than the natural step: one step per interval, and the
    # round-off differences of the interval lengths must not trigger new LU factorisations
    f, jac, y0 = vdp_problem(1000.0)
    integ = StiffIntegrator(f, jac, 0.0, y0, rtol=1e-6, atol=1e-9)
    integ.advance(20.0)
    steps0, lu0 = integ.stats.n_steps, integ.stats.n_lu
    dt = 0.3  # not a binary fraction: the interval lengths differ by round-off
    for i in range(1, 1001):
        integ.advance(20.0 + i * dt)
    assert integ.stats.n_steps - steps0 == 1000
    assert integ.stats.n_lu - lu0 <= 100


def test_stop_time_remainder_is_spread_evenly():
    # approaching a stop time the rest is split into equal steps instead of ending with a sliver
    f, j = _decay()
    for t_end in (0.9, 3.7, 10.0):
        integ = StiffIntegrator(f, j, 0.0, np.ones(2), rtol=1e-3)
        sizes = []
        integ.on_step = lambda t, y, integ=integ, sizes=sizes: sizes.append(integ.h_last)
        integ.advance(t_end)
        assert integ.t == t_end
        assert len(sizes) >= 3
        assert sizes[-1] == pytest.approx(sizes[-2], rel=1e-9)


def test_sliver_stop_times_do_not_destroy_the_history():
    # a co-simulation master with round-off in its time points asks for tiny intervals; they are
    # reached by interpolation (no fun call) and the following steps stay accurate
    f, jac, y0 = vdp_problem(1000.0)
    rf = Recorder(f)
    integ = StiffIntegrator(rf, jac, 0.0, y0, rtol=1e-6, atol=1e-9)
    ref = StiffIntegrator(f, jac, 0.0, y0, rtol=1e-6, atol=1e-9)
    y0_100 = integ.advance(100.0)
    ref.advance(100.0)
    n_fev = integ.stats.n_fev
    y1 = integ.advance(100.0 + 1e-12)
    y2 = integ.advance(100.0 + 3e-12)
    assert integ.stats.n_fev == n_fev
    assert integ.t == 100.0 + 3e-12 and rf.t_max <= 100.0 + 3e-12
    np.testing.assert_allclose(y2, y0_100 + 3e-12 * f(100.0, y0_100), rtol=1e-13, atol=1e-16)
    assert np.all(np.isfinite(y1))
    assert np.array_equal(integ.dense(integ.t), integ.y)
    # a larger sliver (still below SLIVER_FRAC of the last step): interpolated, not stepped
    t_s = integ.t + 5e-4 * integ.h_last
    y_s0 = integ.y.copy()
    y_s = integ.advance(t_s)
    assert integ.stats.n_fev == n_fev
    dt_s = t_s - 100.0 - 3e-12
    # first-order Taylor over 5e-4 of the last step: its remainder (~1e-6 relative here) sets the tolerance
    np.testing.assert_allclose(y_s, y_s0 + dt_s * f(100.0, y_s0), rtol=1e-5, atol=1e-12)
    assert not np.allclose(y_s, y_s0, rtol=1e-12, atol=0.0)
    y3 = integ.advance(300.0)
    np.testing.assert_allclose(y3, ref.advance(300.0), rtol=1e-4, atol=1e-6)
    assert integ.stats.n_steps - ref.stats.n_steps < 20


def test_lu_reuse_tolerance_saves_factorisations_and_keeps_accuracy():
    f, jac, u0, mass = heat_problem(200, sparse=True)
    ts = np.linspace(0.0, 0.5, 6)
    runs = {}
    for tol in (0.0, 0.3, 0.5):
        integ = StiffIntegrator(f, jac, 0.0, u0, mass=mass, rtol=1e-7, atol=1e-10, lu_reuse_tol=tol)
        runs[tol] = (integ.solve(ts), integ.stats)
    y_exact_lu, s_exact = runs[0.0]
    for tol in (0.3, 0.5):
        y, s = runs[tol]
        assert s.n_lu < s_exact.n_lu
        assert np.max(np.abs(y - y_exact_lu) / (1e-10 + 1e-7 * np.abs(y_exact_lu))) < 20.0
    # dense path with reuse enabled explicitly
    fv, jv, y0 = vdp_problem(1000.0)
    a = StiffIntegrator(fv, jv, 0.0, y0, rtol=1e-6, atol=1e-9)
    b = StiffIntegrator(fv, jv, 0.0, y0, rtol=1e-6, atol=1e-9, lu_reuse_tol=0.3)
    ya, yb = a.advance(500.0), b.advance(500.0)
    assert b.stats.n_lu < a.stats.n_lu
    np.testing.assert_allclose(ya, yb, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="lu_reuse_tol"):
        StiffIntegrator(fv, jv, 0.0, y0, lu_reuse_tol=1.5)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_difference_array_transformations_are_exact_for_polynomials(order):
    from gbrom.numerics.integrate import _rescale_matrix, _shift_matrix

    rng = np.random.default_rng(order)
    coef = rng.standard_normal(order + 1)
    h, tn = 0.3, 1.0

    def diffs(t_points):
        v = np.polyval(coef, t_points)
        out = [v[0]]
        for _ in range(order):
            v = v[:-1] - v[1:]
            out.append(v[0])
        return np.array(out)

    D = diffs(tn - h * np.arange(order + 1))
    for theta in (0.0, 1e-3, 0.37):
        shifted = diffs(tn + theta * h - h * np.arange(order + 1))
        np.testing.assert_allclose(_shift_matrix(order, theta) @ D, shifted, atol=1e-12)
    for rho in (0.2, 1.0, 2.5):
        rescaled = diffs(tn - rho * h * np.arange(order + 1))
        np.testing.assert_allclose(_rescale_matrix(order, rho) @ D, rescaled, atol=1e-11)


def test_dense_derivative_is_the_derivative_of_the_dense_polynomial():
    """dense_derivative against central differences of dense inside the last step (the polynomial of a step of
    order > 1), against the ODE's own right-hand side at the step end, and refused before the first step."""
    f, j = _decay()
    integ = StiffIntegrator(f, j, 0.0, np.array([1.0, 2.0]), rtol=1e-8, atol=1e-10)
    with pytest.raises(ValueError, match="no step"):
        integ.dense_derivative(0.0)
    for _ in range(12):
        integ.step()
    assert integ._order_last > 1
    t0, t1 = integ.t_old, integ.t
    d = 1e-6 * (t1 - t0)
    for t in (t0 + 0.3 * (t1 - t0), t0 + 0.8 * (t1 - t0)):
        fd = (integ.dense(t + d) - integ.dense(t - d)) / (2 * d)
        np.testing.assert_allclose(integ.dense_derivative(t), fd, rtol=1e-6)
    np.testing.assert_allclose(integ.dense_derivative(t1), f(t1, integ.y), rtol=1e-4)
    with pytest.raises(ValueError, match="last step"):
        integ.dense_derivative(t1 + (t1 - t0))


# ---------------------------------------------------------------- the Jacobian at the running mean


def whirl_problem(lam: float = 1e4):
    """A stiff component following a unit circle (limit cycle of period 2π): its rate ∂f_z/∂z = −λ(3 + x) changes by
    a factor 2 around the orbit, so a Jacobian from one side of it serves the other side badly."""

    def f(t, u):
        x, y, z = u
        r2 = x * x + y * y
        return np.array([-y + (1 - r2) * x, x + (1 - r2) * y, -lam * (3 + x) * (z - x)])

    def jac(t, u):
        x, y, z = u
        r2 = x * x + y * y
        return np.array(
            [
                [1 - r2 - 2 * x * x, -1 - 2 * x * y, 0.0],
                [1 - 2 * x * y, 1 - r2 - 2 * y * y, 0.0],
                [-lam * (z - x) + lam * (3 + x), 0.0, -lam * (3 + x)],
            ]
        )

    return f, jac, np.array([1.0, 0.0, 1.0])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"jac_average_time": 0.0}, "jac_average_time"),
        ({"jac_average_time": -1.0}, "jac_average_time"),
        ({"jac_average_time": float("inf")}, "jac_average_time"),
        ({"jac_average_time": float("nan")}, "jac_average_time"),
        ({"jac_average_time": 1.0, "jac_average_mask": np.ones(2, dtype=bool)}, "jac_average_mask"),
        ({"jac_average_time": 1.0, "jac_average_mask": np.ones(3)}, "jac_average_mask"),
        ({"jac_average_mask": np.ones(3, dtype=bool)}, "jac_average_mask needs jac_average_time"),
    ],
)
def test_jacobian_mean_options_are_validated(options, match):
    f, jac, u0 = whirl_problem()
    with pytest.raises(ValueError, match=match):
        StiffIntegrator(f, jac, 0.0, u0, **options)


def test_a_refresh_is_first_evaluated_at_the_running_mean():
    f, jac, u0 = whirl_problem()
    calls = []

    def recording_jac(t, u):
        calls.append(np.array(u))
        return jac(t, u)

    mask = np.array([True, True, False])
    integ = StiffIntegrator(
        f, recording_jac, 0.0, u0, rtol=1e-6, atol=1e-9, jac_average_time=math.pi, jac_average_mask=mask
    )
    integ.advance(2.0)
    state = integ.get_state()
    mean, y = state["jac_mean"], state["y"]
    # the mean lags the orbit: after a third of a period it is well inside the circle
    assert np.hypot(*mean[:2]) < 0.9 * np.hypot(*y[:2])
    calls.clear()
    integ.reset_jacobian()
    integ.step()
    assert np.array_equal(calls[0][mask], mean[mask])  # the mean where the mask says so
    assert np.array_equal(calls[0][~mask], y[~mask])  # the state elsewhere
    # the running mean after the step: mean + min(1, Δt/T) (y − mean)
    after = integ.get_state()
    a = min(1.0, (after["t"] - after["t_old"]) / math.pi)
    assert np.allclose(after["jac_mean"], mean + a * (after["y"] - mean), rtol=0, atol=1e-15)


def test_the_jacobian_at_the_mean_saves_refreshes_on_a_whirl_and_keeps_the_accuracy():
    f, jac, u0 = whirl_problem()
    ts = np.linspace(0.0, 60.0, 301)[1:]
    ref = solve_ivp(f, (0.0, 60.0), u0, method="Radau", rtol=1e-11, atol=1e-13, jac=jac, dense_output=True)
    runs = {}
    for name, opts in (("state", {}), ("mean", {"jac_average_time": math.pi})):
        integ = StiffIntegrator(f, jac, 0.0, u0, rtol=1e-6, atol=1e-9, **opts)
        ys = integ.solve(ts)
        runs[name] = (integ.stats, np.max(np.abs(ys - ref.sol(ts).T)))
    (plain, err_plain), (mean, err_mean) = runs["state"], runs["mean"]
    assert mean.n_newton_failures < plain.n_newton_failures and mean.n_jev < plain.n_jev
    assert err_plain < 1e-4 and err_mean < 1e-4  # both within a few tolerances of the reference


@pytest.mark.parametrize("transform", [None, _savez_roundtrip], ids=["dict", "savez"])
def test_state_restore_bit_identical_with_the_jacobian_mean(transform):
    f, jac, u0 = whirl_problem()

    def make():
        return StiffIntegrator(f, jac, 0.0, u0, rtol=1e-6, atol=1e-9, jac_average_time=math.pi)

    saved = _check_restore(make, 7.0, [9.0, 25.0], transform=transform or (lambda s: s))
    assert not np.array_equal(saved["jac_mean"], saved["y"])  # the mean is its own part of the state
    broken = dict(saved, jac_mean=np.zeros(2))
    with pytest.raises(ValueError, match="jac_mean"):
        make().set_state(broken)
