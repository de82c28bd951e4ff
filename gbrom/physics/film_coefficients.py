"""Coefficient functions of the ψ-form of the NGT equation (spec §4.5; the paper's u_i, v_i of eq. 5).

With ψ = P f_v, g = 1/f_v and (·)' = d/dθ, the film right-hand side is

    σ ∂_τψ = −Λ_c ∂_θψ + c_s Σ_{i=1..3} u_i (C_i ψ) + Σ_{k=1..9} v_k (D_k ψ)(E_k ψ)

with the operator pairs of :data:`gbrom.discretization.film.QUADRATIC_TERMS`, and the mid-plane row reads

    w_1 ∂_θψ + w_2 ψ + w_3 ∂_z̄ψ − c_s w_0 = 0,
    w_1 = f_c g, w_2 = f_c g_H H', w_3 = f_z g, w_0 = cos β_s f_s.

Every coefficient depends on θ through (H, H', H'') of the ridge film only, so it is a function of the
circumferential clearance. θ-derivatives are analytic: d/dθ = H' d/dH.

The derivatives with respect to the bearing eccentricities (ε_x, ε_y), needed by the analytic Jacobians, follow
by the chain rule through ∂(H, H', H'')/∂ε_x = (−cos θ, sin θ, cos θ) and ∂/∂ε_y = (−sin θ, −cos θ, sin θ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .clearance import ridge_film

__all__ = [
    "N_INTERFACE_COEFFICIENTS",
    "N_LINEAR_COEFFICIENTS",
    "N_QUADRATIC_COEFFICIENTS",
    "FilmCoefficients",
    "NGTGeometry",
    "film_coefficients",
    "mean_film",
]

N_LINEAR_COEFFICIENTS = 3
N_QUADRATIC_COEFFICIENTS = 9
N_INTERFACE_COEFFICIENTS = 4  # w_0 (source), w_1, w_2, w_3


@dataclass(frozen=True)
class NGTGeometry:
    """The geometric constants the NGT coefficients depend on.

    Attributes
    ----------
    groove_fraction : float
        α_g in (0, 1).
    groove_depth_ratio : float
        δ̄ = δ/c.
    signed_groove_angle : float
        β_s [rad].
    """

    groove_fraction: float
    groove_depth_ratio: float
    signed_groove_angle: float

    @classmethod
    def from_parameters(cls, params) -> NGTGeometry:
        return cls(params.groove_fraction, params.groove_depth_ratio, params.signed_groove_angle)


@dataclass(frozen=True)
class FilmCoefficients:
    """Coefficient functions at nodes θ (shape (m,)), optionally with ε-derivatives.

    Attributes
    ----------
    H : ndarray (m,)
        Ridge film H_r.
    f_v, g : ndarray (m,)
        Mean film f_v and its reciprocal g = 1/f_v.
    u : ndarray (3, m)
        Linear c_s coefficients u_1..u_3.
    v : ndarray (9, m)
        Quadratic coefficients v_1..v_9.
    w : ndarray (4, m)
        Mid-plane coefficients (w_0, w_1, w_2, w_3).
    d_f_v, d_g : ndarray (2, m) or None
        Derivatives with respect to (ε_x, ε_y).
    d_u, d_v, d_w : ndarray (2, 3, m), (2, 9, m), (2, 4, m) or None
    """

    H: np.ndarray
    f_v: np.ndarray
    g: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    d_f_v: np.ndarray | None = None
    d_g: np.ndarray | None = None
    d_u: np.ndarray | None = None
    d_v: np.ndarray | None = None
    d_w: np.ndarray | None = None


def mean_film(ridge_film: np.ndarray, geometry: NGTGeometry) -> np.ndarray:
    """Mean film f_v = H_r + α_g δ̄ of a grooved bearing from its ridge film H_r [-] (g = 1/f_v)."""
    return ridge_film + geometry.groove_fraction * geometry.groove_depth_ratio


def film_coefficients(
    theta: np.ndarray,
    eps_x: float | np.ndarray,
    eps_y: float | np.ndarray,
    growth_ratio: float,
    geometry: NGTGeometry,
    derivatives: bool = False,
    cos_sin: tuple[np.ndarray, np.ndarray] | None = None,
) -> FilmCoefficients:
    """Evaluate the ψ-form coefficient functions at circumferential nodes θ.

    Parameters
    ----------
    theta : ndarray (m,)
        Node angles [rad] (all nodes, or a selection for restricted evaluation).
    eps_x, eps_y : float or ndarray (m,)
        Eccentricity ratios of the bearing each node belongs to [-] (arrays evaluate several bearings at once).
    growth_ratio : float
        r̄_g = r_g/c [-].
    geometry : NGTGeometry
    derivatives : bool
        Also return derivatives with respect to (ε_x, ε_y).
    cos_sin : tuple of ndarray, optional
        Precomputed (cos θ, sin θ).

    Returns
    -------
    FilmCoefficients

    Notes
    -----
    This is the hot path of both models, so it is written in fused closed form (about 80 vector operations)
    rather than with Jet arithmetic; ``tests/physics/test_film_coefficients.py`` checks it against the jets of
    the test oracle ``tests/ngt_oracle.py``. With x = 1/H, y = 1/H_g, S = αy³ + (1−α)x³ and T = αy² + (1−α)x²,
    one has T' = −2S, K_⊥ = 1/S, K_∥'' = 6 f_v and f_s' = sin β_s (3 − T K_⊥'), and g = 1/f_v has g' = −g². Then
    B = f_θ'g² − 4f_θg³, C = −f_θg³ (v₄ = H'²C' + H''C), F = f_c'g² − 4f_c g³.
    """
    theta = np.asarray(theta, dtype=float)
    if cos_sin is None:
        cos_sin = (np.cos(theta), np.sin(theta))
    H, dH, d2H = ridge_film(theta, eps_x, eps_y, growth_ratio, cos_sin)
    a = geometry.groove_fraction
    b = 1.0 - a
    sb, cb = math.sin(geometry.signed_groove_angle), math.cos(geometry.signed_groove_angle)
    s2, c2, sc = sb * sb, cb * cb, sb * cb
    Hg = H + geometry.groove_depth_ratio
    x = 1.0 / H
    y = 1.0 / Hg
    x2, y2 = x * x, y * y
    x3, y3 = x2 * x, y2 * y
    x4, y4 = x3 * x, y3 * y
    S = a * y3 + b * x3
    T = a * y2 + b * x2
    S1 = -3.0 * (a * y4 + b * x4)
    kp = 1.0 / S  # K_⊥
    kp1 = -S1 * kp * kp
    f_v = mean_film(H, geometry)
    kq = a * Hg**3 + b * H**3  # K_∥
    kq1 = 3.0 * (a * Hg * Hg + b * H * H)
    f_t = kq * c2 + kp * s2
    f_t1 = kq1 * c2 + kp1 * s2
    f_z = kq * s2 + kp * c2
    f_c = (kq - kp) * sc
    f_c1 = (kq1 - kp1) * sc
    f_s = (f_v - T * kp) * sb
    f_s1 = (3.0 - T * kp1) * sb
    g = 1.0 / f_v
    g2 = g * g
    g3 = g2 * g
    g4 = g3 * g
    A = f_t * g2
    B = f_t1 * g2 - 4.0 * f_t * g3
    C = -f_t * g3
    C1 = -f_t1 * g3 + 3.0 * f_t * g4
    E = f_c * g2
    F = f_c1 * g2 - 4.0 * f_c * g3
    G = f_z * g2
    fsg = f_s * g
    fsg1 = f_s1 * g - f_s * g2
    fcg = f_c * g
    fcgH = -f_c * g2

    m = theta.shape[0]
    u = np.empty((3, m))
    v = np.empty((9, m))
    w = np.empty((4, m))
    u[0] = sb * fsg
    u[1] = (sb * dH) * fsg1
    u[2] = -cb * fsg
    v[0] = A
    v[1] = A
    v[2] = dH * B
    v[3] = dH * dH * C1 + d2H * C
    v[4] = 2.0 * E
    v[5] = v[4]
    v[6] = dH * F
    v[7] = G
    v[8] = G
    w[0] = cb * f_s
    w[1] = fcg
    w[2] = dH * fcgH
    w[3] = f_z * g
    if not derivatives:
        return FilmCoefficients(H, f_v, g, u, v, w)

    # second H-derivatives, for the partials of the coefficients with respect to H
    x5, y5 = x4 * x, y4 * y
    S2 = 12.0 * (a * y5 + b * x5)
    kp2 = (-S2 + 2.0 * S1 * S1 * kp) * kp * kp
    kq2 = 6.0 * f_v
    f_t2 = kq2 * c2 + kp2 * s2
    f_z1 = kq1 * s2 + kp1 * c2
    f_c2 = (kq2 - kp2) * sc
    f_s2 = (2.0 * S * kp1 - T * kp2) * sb
    g5 = g4 * g
    A1 = f_t1 * g2 - 2.0 * f_t * g3
    B1 = f_t2 * g2 - 6.0 * f_t1 * g3 + 12.0 * f_t * g4
    C2 = -f_t2 * g3 + 6.0 * f_t1 * g4 - 12.0 * f_t * g5
    E1 = f_c1 * g2 - 2.0 * f_c * g3
    F1 = f_c2 * g2 - 6.0 * f_c1 * g3 + 12.0 * f_c * g4
    G1 = f_z1 * g2 - 2.0 * f_z * g3
    fsg2 = f_s2 * g - 2.0 * f_s1 * g2 + 2.0 * f_s * g3
    fcg1 = f_c1 * g - f_c * g2
    fcgH1 = -f_c1 * g2 + 2.0 * f_c * g3
    fzg1 = f_z1 * g - f_z * g2

    # partials with respect to (H, H', H''), shape (3, n_coef, m)
    pu = np.zeros((3, 3, m))
    pv = np.zeros((3, 9, m))
    pw = np.zeros((3, 4, m))
    pu[0, 0] = sb * fsg1
    pu[0, 1] = (sb * dH) * fsg2
    pu[1, 1] = sb * fsg1
    pu[0, 2] = -cb * fsg1
    pv[0, 0] = A1
    pv[0, 1] = A1
    pv[0, 2] = dH * B1
    pv[1, 2] = B
    pv[0, 3] = dH * dH * C2 + d2H * C1
    pv[1, 3] = 2.0 * dH * C1
    pv[2, 3] = C
    pv[0, 4] = 2.0 * E1
    pv[0, 5] = pv[0, 4]
    pv[0, 6] = dH * F1
    pv[1, 6] = F
    pv[0, 7] = G1
    pv[0, 8] = G1
    pw[0, 0] = cb * f_s1
    pw[0, 1] = fcg1
    pw[0, 2] = dH * fcgH1
    pw[1, 2] = fcgH
    pw[0, 3] = fzg1
    c, s = cos_sin
    # ∂(H, H', H'')/∂ε_x = (−cos, sin, cos), ∂/∂ε_y = (−sin, −cos, sin)
    chain = ((-c, s, c), (-s, -c, s))

    def to_eps(partials: np.ndarray) -> np.ndarray:
        out = np.empty((2, *partials.shape[1:]))
        for e in (0, 1):
            out[e] = chain[e][0] * partials[0] + chain[e][1] * partials[1] + chain[e][2] * partials[2]
        return out

    d_f_v = np.stack([-c, -s])
    d_g = np.stack([c * g2, s * g2])
    return FilmCoefficients(H, f_v, g, u, v, w, d_f_v, d_g, to_eps(pu), to_eps(pv), to_eps(pw))
