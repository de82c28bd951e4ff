"""The fused closed-form coefficient functions against an independent Jet-based implementation, θ-derivatives
and ε-derivatives by finite differences."""

import math

import numpy as np
import pytest
from ngt_oracle import ngt_coefficients

from gbrom.physics.clearance import ridge_film
from gbrom.physics.film_coefficients import FilmCoefficients, NGTGeometry, film_coefficients

GEO = NGTGeometry(0.35, 10 / 4.5, -math.radians(19))


def jet_reference_coefficients(
    theta: np.ndarray,
    eps_x: float,
    eps_y: float,
    growth_ratio: float,
    geometry: NGTGeometry,
    derivatives: bool = False,
) -> FilmCoefficients:
    """Evaluate the ψ-form coefficient functions at circumferential nodes θ of one bearing.

    Parameters
    ----------
    theta : ndarray (m,)
        Node angles [rad] (all nodes, or a selection for restricted evaluation).
    eps_x, eps_y : float
        Eccentricity ratios of the bearing [-].
    growth_ratio : float
        r̄_g = r_g/c [-].
    geometry : NGTGeometry
    derivatives : bool
        Also return derivatives with respect to (ε_x, ε_y).

    Returns
    -------
    FilmCoefficients
    """
    theta = np.asarray(theta, dtype=float)
    H, dH, d2H = ridge_film(theta, eps_x, eps_y, growth_ratio)
    co = ngt_coefficients(
        H,
        groove_fraction=geometry.groove_fraction,
        groove_depth_ratio=geometry.groove_depth_ratio,
        signed_groove_angle=geometry.signed_groove_angle,
        order=3,
    )
    sb, cb = math.sin(geometry.signed_groove_angle), math.cos(geometry.signed_groove_angle)
    g = co.f_v.reciprocal()  # order 3
    g_H = g.d()  # order 2
    A = co.f_theta * g * g  # f_θ g²            (order 3)
    B = A.d() + 2.0 * co.f_theta * g * g_H  # (f_θg²)_H + 2 f_θ g g_H (order 2)
    C = co.f_theta * g * g_H  # f_θ g g_H         (order 2)
    E = co.f_c * g * g  # f_c g²            (order 3)
    F = E.d() + 2.0 * co.f_c * g * g_H  # (order 2)
    G = co.f_z * g * g  # f_z g²
    fsg = co.f_s * g  # f_s g
    fsg_H = fsg.d()
    fcg = co.f_c * g
    fcgH = co.f_c * g_H  # (order 2)
    fzg = co.f_z * g

    m = theta.shape[0]
    u = np.empty((3, m))
    v = np.empty((9, m))
    w = np.empty((4, m))
    u[0] = sb * fsg.c[0]
    u[1] = sb * dH * fsg_H.c[0]
    u[2] = -cb * fsg.c[0]
    v[0] = A.c[0]
    v[1] = A.c[0]
    v[2] = dH * B.c[0]
    v[3] = dH**2 * C.c[1] + d2H * C.c[0]
    v[4] = 2.0 * E.c[0]
    v[5] = 2.0 * E.c[0]
    v[6] = dH * F.c[0]
    v[7] = G.c[0]
    v[8] = G.c[0]
    w[0] = cb * co.f_s.c[0]
    w[1] = fcg.c[0]
    w[2] = dH * fcgH.c[0]
    w[3] = fzg.c[0]
    if not derivatives:
        return FilmCoefficients(H, co.f_v.c[0], g.c[0], u, v, w)

    # Partials with respect to (H, H', H'') of each coefficient, shape (3, n_coef, m).
    pu = np.zeros((3, 3, m))
    pv = np.zeros((3, 9, m))
    pw = np.zeros((3, 4, m))
    pu[0, 0] = sb * fsg.c[1]
    pu[0, 1] = sb * dH * fsg_H.c[1]
    pu[1, 1] = sb * fsg_H.c[0]
    pu[0, 2] = -cb * fsg.c[1]
    pv[0, 0] = pv[0, 1] = A.c[1]
    pv[0, 2] = dH * B.c[1]
    pv[1, 2] = B.c[0]
    pv[0, 3] = dH**2 * C.c[2] + d2H * C.c[1]
    pv[1, 3] = 2.0 * dH * C.c[1]
    pv[2, 3] = C.c[0]
    pv[0, 4] = pv[0, 5] = 2.0 * E.c[1]
    pv[0, 6] = dH * F.c[1]
    pv[1, 6] = F.c[0]
    pv[0, 7] = pv[0, 8] = G.c[1]
    pw[0, 0] = cb * co.f_s.c[1]
    pw[0, 1] = fcg.c[1]
    pw[0, 2] = dH * fcgH.c[1]
    pw[1, 2] = fcgH.c[0]
    pw[0, 3] = fzg.c[1]
    c, s = np.cos(theta), np.sin(theta)
    # chain[e, p, node]: ∂(H, H', H'')_p / ∂ε_e
    chain = np.array([[-c, s, c], [-s, -c, s]])

    def to_eps(partials: np.ndarray) -> np.ndarray:
        return np.einsum("epm,pkm->ekm", chain, partials)

    d_f_v = chain[:, 0] * co.f_v.c[1]
    d_g = chain[:, 0] * g.c[1]
    return FilmCoefficients(H, co.f_v.c[0], g.c[0], u, v, w, d_f_v, d_g, to_eps(pu), to_eps(pv), to_eps(pw))


@pytest.mark.parametrize("geo", [GEO, NGTGeometry(0.65, 1.5, 0.4)])
def test_fused_equals_jet_reference(geo):
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    ex = np.r_[np.full(25, 0.3), np.full(25, -0.1)]
    ey = np.r_[np.full(25, 0.05), np.full(25, 0.45)]
    a = film_coefficients(th, ex, ey, 0.04, geo, True)
    b = jet_reference_coefficients(th, ex, ey, 0.04, geo, True)
    for k in ("H", "f_v", "g", "u", "v", "w", "d_f_v", "d_g", "d_u", "d_v", "d_w"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-12, atol=1e-12 * np.max(np.abs(getattr(b, k))))


def test_theta_derivative_coefficients_by_finite_differences():
    """v₃, v₄, v₇, u₂, w₂ are built from θ-derivatives of simpler coefficients (spec §4.5 table)."""
    th = np.linspace(0, 2 * np.pi, 4001)[:-1]
    fc = film_coefficients(th, 0.3, -0.2, 0.04, GEO)
    co = ngt_coefficients(
        fc.H, groove_fraction=0.35, groove_depth_ratio=10 / 4.5, signed_groove_angle=-math.radians(19)
    )
    g, ft, fcc, fs = 1 / co.f_v.value, co.f_theta.value, co.f_c.value, co.f_s.value
    d = th[1] - th[0]

    def D(f):
        return (np.roll(f, -1) - np.roll(f, 1)) / (2 * d)

    sb = math.sin(-math.radians(19))
    checks = {
        "v3": (D(ft * g * g) + 2 * ft * g * D(g), fc.v[2]),
        "v4": (D(ft * g * D(g)), fc.v[3]),
        "v7": (D(fcc * g * g) + 2 * fcc * g * D(g), fc.v[6]),
        "u2": (sb * D(fs * g), fc.u[1]),
        "w2": (fcc * D(g), fc.w[2]),
    }
    for name, (fd, an) in checks.items():
        assert np.max(np.abs(fd - an)) < 1e-5 * np.max(np.abs(an)), name


def test_eccentricity_derivatives_by_finite_differences():
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ex, ey = 0.35, -0.25
    fc = film_coefficients(th, ex, ey, 0.04, GEO, True)
    h = 1e-6
    for e in (0, 1):
        dp, dm = [ex, ey], [ex, ey]
        dp[e] += h
        dm[e] -= h
        a, b = film_coefficients(th, *dp, 0.04, GEO), film_coefficients(th, *dm, 0.04, GEO)
        for name in ("u", "v", "w", "f_v", "g"):
            fd = (getattr(a, name) - getattr(b, name)) / (2 * h)
            an = getattr(fc, "d_" + name)[e]
            assert np.max(np.abs(fd - an)) < 1e-7 * max(np.max(np.abs(an)), 1.0), (e, name)


def test_ridge_film_kinematics():
    th = np.array([0.0, np.pi / 2])
    H, dH, d2H = ridge_film(th, 0.2, 0.1, 0.05)
    np.testing.assert_allclose(H, [1 - 0.05 - 0.2, 1 - 0.05 - 0.1])
    np.testing.assert_allclose(dH, [-0.1, 0.2])
    np.testing.assert_allclose(d2H, [0.2, 0.1])
