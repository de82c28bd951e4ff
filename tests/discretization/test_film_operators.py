"""Finite-difference operators, the term structure of eq. (5), and single-bearing steady solutions."""

import math

import numpy as np
import pytest
import scipy.optimize as so

from gbrom.discretization.film import LINEAR_CS_TERMS, QUADRATIC_TERMS, STENCILS, FilmOperators, PatternedSum
from gbrom.discretization.terms import FilmConditions, film_terms
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import Grid, RotorBearingParameters
from gbrom.physics.film_coefficients import NGTGeometry, film_coefficients

# spec §12.2 [PROTO] single-bearing steady forces, Λ = 25, r_g = 0, ε along +x
PROTO_72x36 = {
    0.35: {0.1: (-0.43284, 0.08329), 0.3: (-1.29372, 0.26697), 0.5: (-2.15423, 0.49021)},
    0.65: {0.1: (-0.27060, -0.00824), 0.3: (-0.79202, 0.00649), 0.5: (-1.28183, 0.08597)},
}
PROTO_LIMIT = {
    0.35: {0.1: (-0.4314, 0.0827), 0.3: (-1.2893, 0.2649), 0.5: (-2.1467, 0.4860)},
    0.65: {0.1: (-0.2690, -0.0088), 0.3: (-0.7871, 0.0046), 0.5: (-1.2736, 0.0821)},
}


def _grid(n_theta_distinct, n_intervals):
    """The prototype counts distinct θ nodes and z intervals; our Grid counts nodes."""
    return Grid(n_theta_distinct + 1, n_intervals + 1)


def test_fields_equal_sparse_operators():
    ops = FilmOperators(Grid(17, 9), 1.0)
    rng = np.random.default_rng(0)
    psi = rng.random(ops.n_full)
    fields = ops.fields(psi)
    for name in STENCILS:
        np.testing.assert_allclose(fields[name].ravel(), ops.operators[name] @ psi, rtol=1e-13, atol=1e-10)
    ifields = ops.interface_fields(psi)
    for name, val in ifields.items():
        np.testing.assert_allclose(val, ops.operators[name] @ psi, rtol=1e-13, atol=1e-10)


def test_operators_are_second_order_on_smooth_field():
    """Stencils differentiate sin(θ) e^{z̄} with O(h²) error."""
    errs = []
    for n in (17, 33):
        ops = FilmOperators(Grid(n, n), 1.0)
        th, z = np.meshgrid(ops.theta, ops.z)
        f = (np.sin(th) * np.exp(z)).ravel()
        F = ops.fields(f)
        thi, zi = th[1:-1], z[1:-1]
        exact = {
            "theta": np.cos(thi) * np.exp(zi),
            "thetatheta": -np.sin(thi) * np.exp(zi),
            "z": np.sin(thi) * np.exp(zi),
            "zz": np.sin(thi) * np.exp(zi),
            "thetaz": np.cos(thi) * np.exp(zi),
        }
        gz = ops.interface_fields(f)["gamma_z"]
        errs.append(
            [np.max(np.abs(F[k] - v)) for k, v in exact.items()] + [np.max(np.abs(gz - np.sin(ops.theta) * math.e))]
        )
    ratio = np.array(errs[0]) / np.array(errs[1])
    assert np.all(ratio > 3.5), ratio  # halving h divides a second-order error by ~4


def test_patterned_sum_equals_sparse_arithmetic():
    ops = FilmOperators(Grid(11, 7), 1.0)
    rng = np.random.default_rng(1)
    coefs = {k: rng.standard_normal(ops.n) for k in STENCILS}
    ref = sum(np.diag(coefs[k]) @ ops.operators[k].toarray() for k in STENCILS)
    np.testing.assert_allclose(ops.interior_pattern.matrix(coefs).toarray(), ref, atol=1e-10)
    ps = PatternedSum({"a": ops.operators["z"], "b": ops.operators["theta"]})
    assert ps.nnz == (abs(ops.operators["z"]) + abs(ops.operators["theta"])).nnz


def test_term_tables_match_the_paper():
    assert len(LINEAR_CS_TERMS) == 3
    assert len(QUADRATIC_TERMS) == 9


def test_film_jacobian_against_finite_differences():
    ops = FilmOperators(Grid(13, 7), 1.0)
    geo = NGTGeometry.from_parameters(RotorBearingParameters())
    co = film_coefficients(ops.theta, 0.3, -0.2, 0.04, geo)
    rng = np.random.default_rng(2)
    psi = 2.0 + rng.random(ops.n_full)
    cond = FilmConditions(couette=25.0, cs=-25.0)
    film, interface, _ = film_terms(ops)
    c = {None: None, "u": co.u, "v": co.v, "w": co.w}

    def rhs(psi):
        out = None
        for term in film:
            out = term.apply(ops.fields(psi), c[term.family], cond, out)
        return out

    def mid(psi):
        return interface.apply(interface.fields(psi), co.w, cond)

    J = sum(term.psi_jacobian_matrix(psi, c[term.family], cond) for term in film).toarray()
    Jg = interface.psi_jacobian_matrix(psi, co.w, cond).toarray()
    h = 1e-6
    for i in range(ops.n_full):
        e = np.zeros(ops.n_full)
        e[i] = h
        fd = (rhs(psi + e) - rhs(psi - e)).ravel() / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(J)))
        fdg = (mid(psi + e) - mid(psi - e)) / (2 * h)
        np.testing.assert_allclose(Jg[:, i], fdg, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("grid", [Grid(9, 5), Grid(20, 13), Grid(41, 41)])
@pytest.mark.parametrize("lam", [10.0, 25.0, 50.0])
def test_concentric_linear_profile_is_exact(grid, lam):
    """Spec §12.1: P(z̄) = 1 + 0.0858181 Λ z̄ on any grid, and zero force."""
    fom = FullOrderModel(grid=grid)
    sol = fom.steady_bearing(lam, 0.0, 0.0)
    expected = 1.0 + 0.0858181 * lam * fom.ops.z
    np.testing.assert_allclose(
        sol.pressure, np.repeat(expected[:, None], grid.n_circumferential, 1), rtol=0, atol=2e-6 * lam
    )
    assert sol.iterations <= 1
    np.testing.assert_allclose(sol.force, 0.0, atol=1e-12)


@pytest.mark.parametrize(("speed_krpm", "lam", "p_mid"), [(50, 10, 1.87649), (100, 25, 3.33538), (150, 50, 6.19997)])
def test_concentric_with_radial_growth(params, speed_krpm, lam, p_mid):
    from gbrom.parameters import krpm

    fom = FullOrderModel(params, Grid(13, 9))
    rg = params.radial_growth_at(krpm(speed_krpm)) / params.ridge_clearance
    sol = fom.steady_bearing(lam, 0.0, 0.0, growth_ratio=rg)
    assert sol.pressure[-1].mean() == pytest.approx(p_mid, abs=1e-5)


def _force(alpha, grid, eps, lam=25.0):
    fom = FullOrderModel(RotorBearingParameters(groove_fraction=alpha), grid)
    return fom.steady_bearing(lam, eps, 0.0).force


@pytest.mark.parametrize("alpha", [0.35, 0.65])
def test_single_bearing_forces_match_spec_12_2(alpha):
    """Within 0.5 % of the prototype at 72 × 36, and Richardson limits within 0.3 % of its limits."""
    for eps in (0.1, 0.3, 0.5):
        f48 = _force(alpha, _grid(48, 24), eps)
        f72 = _force(alpha, _grid(72, 36), eps)
        ref = np.array(PROTO_72x36[alpha][eps])
        scale = np.linalg.norm(ref)
        assert np.linalg.norm(f72 - ref) / scale < 5e-3, (eps, f72, ref)
        limit = f72 + (f72 - f48) / ((72 / 48) ** 2 - 1)
        assert np.linalg.norm(limit - np.array(PROTO_LIMIT[alpha][eps])) / scale < 3e-3, (eps, limit)


def test_second_order_convergence_under_refinement():
    """Successive differences follow h²: ratios 2.86 (24→36→48) and 1.40 (36→48→72)."""
    f = [_force(0.35, _grid(nt, nt // 2), 0.3) for nt in (24, 36, 48, 72)]
    d = [np.linalg.norm(f[i + 1] - f[i]) for i in range(3)]
    h2 = [1 / n**2 for n in (24, 36, 48, 72)]
    predicted = [(h2[0] - h2[1]) / (h2[1] - h2[2]), (h2[1] - h2[2]) / (h2[2] - h2[3])]
    np.testing.assert_allclose([d[0] / d[1], d[1] / d[2]], predicted, rtol=0.06)


def test_discrete_rotational_invariance():
    """Rotating the eccentricity by a whole number of grid cells rotates the force by the same angle."""
    fom = FullOrderModel(grid=Grid(25, 9))
    k = 5
    a = k * fom.grid.d_theta
    f0 = fom.steady_bearing(25.0, 0.4, 0.0).force
    f1 = fom.steady_bearing(25.0, 0.4 * math.cos(a), 0.4 * math.sin(a)).force
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    np.testing.assert_allclose(f1, R @ f0, atol=1e-11)


def _plain_reynolds_force(n_theta, n_z, lam, eps):
    """Independent conservative finite-volume solver of the plain isothermal Reynolds equation
    ∂θ(PH³∂θP) + ∂z(PH³∂zP) = Λ∂θ(PH), P = 1 at z̄ = 0, ∂zP = 0 at z̄ = L/D (written in P, not ψ)."""
    m = n_theta
    dth = 2 * math.pi / m
    nzn = n_z + 1
    dz = 1.0 / n_z
    th = np.arange(m) * dth
    H = 1 - eps * np.cos(th)
    Hf = 1 - eps * np.cos(th + dth / 2)  # at θ-faces i+1/2

    def resid(x):
        P = np.vstack([np.ones(m), x.reshape(nzn - 1, m)])
        Pe = np.roll(P, -1, axis=1)
        Pf = 0.5 * (P + Pe)
        Qth = Pf * Hf**3 * (Pe - P) / dth - lam * Pf * Hf
        divth = (Qth - np.roll(Qth, 1, axis=1)) / dth
        Pz = 0.5 * (P[1:] + P[:-1])
        Qz = Pz * H**3 * (P[1:] - P[:-1]) / dz
        r = np.empty_like(P[1:])
        r[:-1] = divth[1:-1] * dz + Qz[1:] - Qz[:-1]
        r[-1] = divth[-1] * dz / 2 - Qz[-1]
        return r.ravel()

    x0 = np.ones((nzn - 1) * m)
    sol = so.root(resid, x0, method="hybr", tol=1e-13)
    assert sol.success
    P = np.vstack([np.ones(m), sol.x.reshape(nzn - 1, m)])
    w = np.full(nzn, dz)
    w[0] = w[-1] = dz / 2
    WP = (P - 1) * w[:, None] * dth
    return -2 * np.array([np.sum(WP @ np.cos(th)), np.sum(WP @ np.sin(th))])


def test_zero_groove_depth_reproduces_plain_reynolds():
    """δ → 0 (spec §5.1): Richardson limits of the ψ-form FOM and an independent solver agree."""
    lam, eps = 5.0, 0.4
    params = RotorBearingParameters(groove_depth=0.0)
    ours, ref = [], []
    for n in (16, 24):
        ours.append(FullOrderModel(params, Grid(n + 1, n // 2 + 1)).steady_bearing(lam, eps, 0.0).force)
        ref.append(_plain_reynolds_force(n, n // 2, lam, eps))
    r = (24 / 16) ** 2 - 1
    lim_ours = ours[1] + (ours[1] - ours[0]) / r
    lim_ref = ref[1] + (ref[1] - ref[0]) / r
    assert np.linalg.norm(lim_ours - lim_ref) / np.linalg.norm(lim_ref) < 3e-3
    assert np.linalg.norm(ours[1] - ref[1]) / np.linalg.norm(ref[1]) < 2e-2


def _edge_mass_flux(n_theta, eps=(0.4, 0.1), lam=25.0):
    """Net axial mass flux through the bearing edge of a steady film, relative to its Poiseuille part.

    In steady state no mass enters or leaves a half bearing (the mid-plane flux is zero), so the exact net edge
    flux vanishes; the ψ-form central scheme is not conservative, and its defect must vanish under refinement."""
    from ngt_oracle import ngt_coefficients

    params = RotorBearingParameters()
    fom = FullOrderModel(params, Grid(n_theta + 1, n_theta // 2 + 1))
    ops = fom.ops
    P = fom.steady_bearing(lam, *eps).pressure
    co = film_coefficients(ops.theta, *eps, 0.0, fom.geometry)
    n = ngt_coefficients(
        co.H,
        groove_fraction=params.groove_fraction,
        groove_depth_ratio=params.groove_depth_ratio,
        signed_groove_angle=params.signed_groove_angle,
    )
    dz, dth = ops.spacing.d_z, ops.spacing.d_theta
    Pz = (-3 * P[0] + 4 * P[1] - P[2]) / (2 * dz)
    Pth = (np.roll(P[0], -1) - np.roll(P[0], 1)) / (2 * dth)
    cs = params.member_sign * lam
    Qz = P[0] * (n.f_c.value * Pth + n.f_z.value * Pz) - cs * math.cos(params.signed_groove_angle) * n.f_s.value * P[0]
    return abs(np.sum(Qz)) / np.sum(np.abs(P[0] * n.f_z.value * Pz))


def test_mass_conservation_defect_vanishes_under_refinement():
    d = [_edge_mass_flux(n) for n in (24, 48)]
    assert d[1] < 0.005
    assert d[0] / d[1] > 2.8  # better than first order (measured 3.0 from 24 to 48 nodes)
