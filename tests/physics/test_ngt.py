"""NGT coefficient functions: spec §5.4 values, limits, identities and derivatives."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ngt_oracle import Jet, ngt_coefficients

DELTA = 10.0 / 4.5
BETA = -math.radians(19.0)


@pytest.mark.parametrize(
    ("alpha", "expected"),
    [
        (0.35, (11.209853, 2.663636, -3.338518, -0.241760, 1.777778, 0.742578, 0.0858181)),
        (0.65, (20.040877, 4.762026, -5.968573, -0.432216, 2.444444, 1.327574, 0.0858181)),
    ],
)
def test_coefficient_values_spec_5_4(alpha, expected):
    co = ngt_coefficients(np.array([1.0]), groove_fraction=alpha, groove_depth_ratio=DELTA, signed_groove_angle=BETA)
    k = -math.cos(BETA) * co.f_s.value[0] / co.f_z.value[0]  # c_s/Λ = -1 (grooves on the rotor)
    got = (
        co.f_theta.value[0],
        co.f_z.value[0],
        co.f_c.value[0],
        co.f_s.value[0],
        co.f_v.value[0],
        co.delta.value[0],
        k,
    )
    np.testing.assert_allclose(got, expected, rtol=0, atol=1.5e-6)


def test_closed_form_pumping_gradient_and_alpha_symmetry():
    """k of spec §5.3 in closed form, symmetric under α ↔ 1 − α."""
    Hr = 0.9
    H = (Hr + DELTA) / Hr
    tb = math.tan(-BETA)
    for a in (0.2, 0.35, 0.5):
        co = ngt_coefficients(np.array([Hr]), groove_fraction=a, groove_depth_ratio=DELTA, signed_groove_angle=BETA)
        k_code = -math.cos(BETA) * co.f_s.value[0] / co.f_z.value[0]
        k_closed = (
            a * (1 - a) * (H - 1) * (H**3 - 1) * tb / (H**3 + tb**2 * (a * H**3 + 1 - a) * ((1 - a) * H**3 + a)) / Hr**2
        )  # the coefficients are homogeneous (K of degree 3, Δ̄ of degree 1) in (H_r, H_g)
        co2 = ngt_coefficients(
            np.array([Hr]), groove_fraction=1 - a, groove_depth_ratio=DELTA, signed_groove_angle=BETA
        )
        k_mirror = -math.cos(BETA) * co2.f_s.value[0] / co2.f_z.value[0]
        assert k_code == pytest.approx(k_mirror, rel=1e-12)
        assert k_code == pytest.approx(k_closed, rel=1e-12)


def test_plain_film_limit():
    """δ → 0: f_θ = f_z = H³, f_c = f_s = 0, f_v = H (spec §5.1)."""
    H = np.linspace(0.3, 1.7, 9)
    co = ngt_coefficients(H, groove_fraction=0.35, groove_depth_ratio=0.0, signed_groove_angle=BETA)
    np.testing.assert_allclose(co.f_theta.value, H**3, rtol=1e-13)
    np.testing.assert_allclose(co.f_z.value, H**3, rtol=1e-13)
    np.testing.assert_allclose(co.f_c.value, 0.0, atol=1e-13)
    np.testing.assert_allclose(co.f_s.value, 0.0, atol=1e-13)
    np.testing.assert_allclose(co.f_v.value, H, rtol=1e-15)


def test_spec_delta_form_identity():
    """Δ̄ = f_v − T/S equals the spec's α(1−α)δ̄(H_g³ − H_r³)/D̄."""
    H = np.linspace(0.2, 2.0, 11)
    a = 0.35
    co = ngt_coefficients(H, groove_fraction=a, groove_depth_ratio=DELTA, signed_groove_angle=BETA)
    Hg = H + DELTA
    D = a * H**3 + (1 - a) * Hg**3
    np.testing.assert_allclose(co.delta.value, a * (1 - a) * DELTA * (Hg**3 - H**3) / D, rtol=1e-12)
    dK = a * (1 - a) * (Hg**3 - H**3) ** 2 / D
    np.testing.assert_allclose(co.f_theta.value, H**3 * Hg**3 / D + dK * math.cos(BETA) ** 2, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(H=st.floats(0.1, 3.0), alpha=st.floats(0.05, 0.95), depth=st.floats(0.5, 5.0), beta=st.floats(-1.4, 1.4))
def test_jet_derivatives_match_finite_differences(H, alpha, depth, beta):
    def co(x):
        return ngt_coefficients(
            np.array([x]), groove_fraction=alpha, groove_depth_ratio=depth, signed_groove_angle=beta
        )

    h = 1e-5 * H
    c0, cp, cm = co(H), co(H + h), co(H - h)
    for name in ("f_theta", "f_z", "f_c", "f_s", "f_v", "delta"):
        j0, jp, jm = getattr(c0, name), getattr(cp, name), getattr(cm, name)
        for k in range(3):
            fd = (jp.c[k] - jm.c[k]) / (2 * h)
            scale = max(abs(j0.c[k + 1][0]), abs(j0.c[k][0]) / H, 1e-12)
            assert abs(fd[0] - j0.c[k + 1][0]) <= 1e-5 * scale + 1e-8, (name, k)


def test_jet_reciprocal_and_product():
    x = np.array([0.7, 1.3])
    jx = Jet.variable(x, 3)
    r = (jx * jx + 1.0).reciprocal()  # 1/(x²+1)
    f = 1 / (x**2 + 1)
    np.testing.assert_allclose(r.c[0], f)
    np.testing.assert_allclose(r.c[1], -2 * x * f**2)
    np.testing.assert_allclose(r.c[2], (6 * x**2 - 2) * f**3)
    np.testing.assert_allclose(r.c[3], 24 * x * (1 - x**2) * f**4)
