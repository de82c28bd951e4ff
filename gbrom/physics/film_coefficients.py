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
from .ngt import ngt_coefficients

__all__ = [
    "N_INTERFACE_COEFFICIENTS",
    "N_LINEAR_COEFFICIENTS",
    "N_QUADRATIC_COEFFICIENTS",
    "FilmCoefficients",
    "NGTGeometry",
    "film_coefficients",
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


def film_coefficients(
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
