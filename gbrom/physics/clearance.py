"""Film thickness of each bearing from the rotor state (spec §1.2 and §3).

The rotor state q = (ε_x, ε_y, ζ̄, φ̄) holds the eccentricity ratios of the rotor centre in the centre-of-mass
plane and the nondimensional tilts ζ̄ = ζR/c (about +x) and φ̄ = φR/c (about +y). Bearing 1 sits at Z = −l₁ and
bearing 2 at Z = +l₂, so the rotor axis crosses the bearing planes at

    ε_x¹ = ε_x − l̄₁ φ̄,  ε_y¹ = ε_y + l̄₁ ζ̄,   ε_x² = ε_x + l̄₂ φ̄,  ε_y² = ε_y − l̄₂ ζ̄.

The ridge film of bearing i is H_r = 1 − r̄_g − ε_x^i cos θ − ε_y^i sin θ (tilt across one bearing neglected).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "bearing_eccentricities",
    "bearing_eccentricity_jacobian",
    "minimum_film_ratio",
    "ridge_film",
    "ridge_film_thickness",
    "rotor_position_from_bearings",
]


def bearing_eccentricity_jacobian(arm1: float, arm2: float) -> np.ndarray:
    """Constant matrix E (4 × 4) with [ε_x¹, ε_y¹, ε_x², ε_y²] = E q, q = (ε_x, ε_y, ζ̄, φ̄).

    Parameters
    ----------
    arm1, arm2 : float
        Nondimensional moment arms l̄₁ = l₁/R and l̄₂ = l₂/R.
    """
    return np.array(
        [
            [1.0, 0.0, 0.0, -arm1],
            [0.0, 1.0, arm1, 0.0],
            [1.0, 0.0, 0.0, arm2],
            [0.0, 1.0, -arm2, 0.0],
        ]
    )


def bearing_eccentricities(q: np.ndarray, arm1: float, arm2: float) -> np.ndarray:
    """Eccentricity ratios of the rotor axis in each bearing, shape (2, 2): row b = (ε_x^b, ε_y^b).

    Parameters
    ----------
    q : ndarray, shape (4,) or (4, k)
        Rotor position (ε_x, ε_y, ζ̄, φ̄), nondimensional.
    """
    e = bearing_eccentricity_jacobian(arm1, arm2) @ np.asarray(q, dtype=float)
    return e.reshape(2, 2, *e.shape[1:])


def minimum_film_ratio(eccentricity: np.ndarray, growth_ratio) -> np.ndarray:
    """Smallest ridge film of each bearing over the clearance, h_min/c = 1 − r̄_g − |ε^b| (<= 0: contact).

    Parameters
    ----------
    eccentricity : ndarray (..., 2)
        Bearing eccentricity ratios (ε_x, ε_y) in the last axis.
    growth_ratio : float or ndarray
        r̄_g = r_g/c (broadcast against the leading axes).
    """
    return 1.0 - growth_ratio - np.hypot(eccentricity[..., 0], eccentricity[..., 1])


def rotor_position_from_bearings(eps1: np.ndarray, eps2: np.ndarray, arm1: float, arm2: float) -> np.ndarray:
    """Inverse of :func:`bearing_eccentricities`: q from the two bearing eccentricities (spec §9)."""
    l1, l2 = arm1, arm2
    ex = (l2 * eps1[0] + l1 * eps2[0]) / (l1 + l2)
    ey = (l2 * eps1[1] + l1 * eps2[1]) / (l1 + l2)
    phi = (eps2[0] - eps1[0]) / (l1 + l2)
    zeta = (eps1[1] - eps2[1]) / (l1 + l2)
    return np.array([ex, ey, zeta, phi])


def ridge_film_thickness(eps_x, eps_y, growth_ratio, cos_sin):
    """Ridge film H_r = 1 − r̄_g − ε_x cos θ − ε_y sin θ (the one formula; arrays broadcast).

    Parameters
    ----------
    eps_x, eps_y : float or ndarray
        Bearing eccentricity ratios [-].
    growth_ratio : float or ndarray
        r̄_g = r_g/c [-].
    cos_sin : tuple of ndarray
        (cos θ, sin θ) at the nodes.
    """
    c, s = cos_sin
    return 1.0 - growth_ratio - eps_x * c - eps_y * s


def ridge_film(theta: np.ndarray, eps_x, eps_y, growth_ratio: float, cos_sin=None):
    """Ridge film H_r and its θ-derivatives at nodes θ.

    Parameters
    ----------
    theta : ndarray
        Circumferential node angles [rad].
    eps_x, eps_y : float
        Bearing eccentricity ratios [-].
    growth_ratio : float
        r̄_g = r_g/c, the radial growth of the rotor over the reference clearance [-].
    cos_sin : tuple of ndarray, optional
        Precomputed (cos θ, sin θ) (the hot loops evaluate at fixed nodes).

    Returns
    -------
    H, dH, d2H : ndarray
        H_r = 1 − r̄_g − ε_x cos θ − ε_y sin θ, dH_r/dθ = ε_x sin θ − ε_y cos θ and d²H_r/dθ² = ε_x cos θ + ε_y sin θ.
    """
    c, s = (np.cos(theta), np.sin(theta)) if cos_sin is None else cos_sin
    H = ridge_film_thickness(eps_x, eps_y, growth_ratio, (c, s))
    dH = eps_x * s - eps_y * c
    d2H = eps_x * c + eps_y * s
    return H, dH, d2H
