"""Test oracle: narrow groove theory (NGT) coefficient functions of the local ridge clearance, with their derivatives.

An independent, jet-based implementation that the tests check the fused closed form of
:func:`gbrom.physics.film_coefficients.film_coefficients` against (the package itself does not use it).

All functions are of the nondimensional ridge film H = H_r = h_r/c (spec §4.2); the groove film is
H_g = H + δ̄. With α = α_g the groove fraction and β_s the signed groove angle:

    K_∥ = α H_g³ + (1−α) H³                      (strips in parallel)
    K_⊥ = 1/S,   S = α H_g⁻³ + (1−α) H⁻³         (strips in series)
    f_v = α H_g + (1−α) H = H + α δ̄              (mean film)
    Δ̄  = f_v − T/S,   T = α H_g⁻² + (1−α) H⁻²    (mean film minus the normal-flux effective film)
    f_θ = K_∥ cos²β_s + K_⊥ sin²β_s,   f_z = K_∥ sin²β_s + K_⊥ cos²β_s,
    f_c = (K_∥ − K_⊥) sin β_s cos β_s,  f_s = Δ̄ sin β_s.

These equal the spec's forms (K_⊥ + ΔK cos²β_s etc.; Δ̄ = α(1−α)δ̄(H_g³−H³)/D̄, see ``docs/physics.md`` for
the identity T/S = h_n,eff). Writing them through the power sums S and T makes every H-derivative a closed
form, which the analytic Jacobians need up to third order.

Derivatives are carried by :class:`Jet`, a truncated univariate Taylor jet (value and H-derivatives up to a
fixed order, vectorised over nodes) — forward-mode differentiation by hand, no tape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Jet", "NGTCoefficients", "ngt_coefficients"]


class Jet:
    """Value and derivatives d^k/dH^k, k = 0..order, of a function of H, vectorised over nodes.

    ``c`` has shape (order + 1, *shape); ``c[k]`` is the k-th derivative (not the Taylor coefficient).
    Products follow Leibniz' rule and are truncated at the lower order of the two factors.
    """

    __slots__ = ("c",)

    def __init__(self, c: np.ndarray):
        self.c = c

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    @classmethod
    def variable(cls, x: np.ndarray, order: int) -> Jet:
        c = np.zeros((order + 1, *np.shape(x)))
        c[0] = x
        if order >= 1:
            c[1] = 1.0
        return cls(c)

    @classmethod
    def power(cls, x: np.ndarray, p: float, order: int) -> Jet:
        """Jet of x**p for the plain variable x."""
        c = np.empty((order + 1, *np.shape(x)))
        coef = 1.0
        for k in range(order + 1):
            c[k] = coef * x ** (p - k)
            coef *= p - k
        return cls(c)

    def d(self) -> Jet:
        """Derivative with respect to H (order drops by one)."""
        return Jet(self.c[1:])

    def __add__(self, other: Jet | float) -> Jet:
        if isinstance(other, Jet):
            k = min(self.order, other.order)
            return Jet(self.c[: k + 1] + other.c[: k + 1])
        c = self.c.copy()
        c[0] = c[0] + other
        return Jet(c)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.c)

    def __sub__(self, other: Jet | float) -> Jet:
        return self + (-other)

    def __rsub__(self, other: float) -> Jet:
        return (-self) + other

    def __mul__(self, other: Jet | float) -> Jet:
        if not isinstance(other, Jet):
            return Jet(self.c * other)
        k = min(self.order, other.order)
        a, b = self.c, other.c
        out = np.empty((k + 1, *np.broadcast_shapes(a.shape[1:], b.shape[1:])))
        for n in range(k + 1):
            acc = 0.0
            for j in range(n + 1):
                acc = acc + math.comb(n, j) * a[j] * b[n - j]
            out[n] = acc
        return Jet(out)

    __rmul__ = __mul__

    def reciprocal(self) -> Jet:
        """Jet of 1/f (orders up to 3)."""
        if self.order > 3:
            raise NotImplementedError("reciprocal is implemented up to third order")
        f = self.c
        inv = 1.0 / f[0]
        out = np.empty_like(f)
        out[0] = inv
        if self.order >= 1:
            out[1] = -f[1] * inv**2
        if self.order >= 2:
            out[2] = 2.0 * f[1] ** 2 * inv**3 - f[2] * inv**2
        if self.order >= 3:
            out[3] = -6.0 * f[1] ** 3 * inv**4 + 6.0 * f[1] * f[2] * inv**3 - f[3] * inv**2
        return Jet(out)


@dataclass(frozen=True)
class NGTCoefficients:
    """NGT coefficient jets at a set of nodes (each a :class:`Jet` in H)."""

    f_theta: Jet
    f_z: Jet
    f_c: Jet
    f_s: Jet
    f_v: Jet
    delta: Jet  # Δ̄
    k_parallel: Jet
    k_perpendicular: Jet


def ngt_coefficients(
    H: np.ndarray,
    *,
    groove_fraction: float,
    groove_depth_ratio: float,
    signed_groove_angle: float,
    order: int = 3,
) -> NGTCoefficients:
    """NGT coefficient functions f_θ, f_z, f_c, f_s, f_v (and Δ̄, K_∥, K_⊥) of the ridge film H.

    Parameters
    ----------
    H : ndarray
        Nondimensional ridge film thickness H_r = h_r/c (> 0) at the nodes, any shape.
    groove_fraction : float
        α_g in (0, 1).
    groove_depth_ratio : float
        δ̄ = δ/c (>= 0).
    signed_groove_angle : float
        β_s [rad] (negative for grooves on the rotor pumping inward, spec §4.4).
    order : int
        Highest H-derivative carried by the jets (<= 3).

    Returns
    -------
    NGTCoefficients
        Jets whose ``c[k]`` arrays have the shape of ``H``.
    """
    H = np.asarray(H, dtype=float)
    a = float(groove_fraction)
    dbar = float(groove_depth_ratio)
    Hg = H + dbar
    hr_m3 = Jet.power(H, -3.0, order)
    hg_m3 = Jet.power(Hg, -3.0, order)
    hr_m2 = Jet.power(H, -2.0, order)
    hg_m2 = Jet.power(Hg, -2.0, order)
    S = a * hg_m3 + (1.0 - a) * hr_m3
    T = a * hg_m2 + (1.0 - a) * hr_m2
    k_perp = S.reciprocal()
    k_par = a * Jet.power(Hg, 3.0, order) + (1.0 - a) * Jet.power(H, 3.0, order)
    f_v = Jet.variable(H, order) + a * dbar
    delta = f_v - T * k_perp
    s, c = math.sin(signed_groove_angle), math.cos(signed_groove_angle)
    f_theta = k_par * (c * c) + k_perp * (s * s)
    f_z = k_par * (s * s) + k_perp * (c * c)
    f_c = (k_par - k_perp) * (s * c)
    f_s = delta * s
    return NGTCoefficients(f_theta, f_z, f_c, f_s, f_v, delta, k_par, k_perp)
