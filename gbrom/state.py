"""The one documented state layout of the rotor-bearing system, with named slices.

Full-order state (spec §8, plus the rotor angle):

    y = [ ε_x, ε_y, ζ̄, φ̄ | ε_x', ε_y', ζ̄', φ̄' | Θ | ψ¹ (n) | ψ² (n) | ψ_Γ¹ (m) | ψ_Γ² (m) ]

* ``position`` (4): eccentricity ratios of the rotor centre and nondimensional tilts ζ̄ = ζR/c, φ̄ = φR/c;
* ``velocity`` (4): their derivatives with respect to τ = ω_ref t;
* ``angle``: rotor angle Θ [rad] (phase reference of the imbalance; Θ' = ω/ω_ref);
* ``film[b]``: ψ = P f_v on the interior rows of bearing b (b = 1, 2), n = (n_θ−1)(n_z−2) values;
* ``gamma[b]``: ψ on the mid-plane row of bearing b, m = n_θ−1 values (algebraic).

The reduced model uses the same rotor block followed by its reduced film and mid-plane coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ROTOR_SIZE", "StateLayout"]

ROTOR_SIZE = 9


@dataclass(frozen=True)
class StateLayout:
    """Named slices of a state vector with a 9-entry rotor block and per-bearing film and mid-plane blocks.

    Parameters
    ----------
    film_size : int
        Length of each bearing's film block (n for the FOM); 0 when the model uses a joint block.
    gamma_size : int
        Length of each bearing's mid-plane block (m for the FOM).
    joint_film_size, joint_gamma_size : int
        For reduced models whose coordinates are shared by both bearings: sizes of the joint blocks.
    """

    film_size: int
    gamma_size: int
    joint_film_size: int = 0
    joint_gamma_size: int = 0

    position = slice(0, 4)
    velocity = slice(4, 8)
    angle = 8
    rotor = slice(0, ROTOR_SIZE)

    @property
    def size(self) -> int:
        return ROTOR_SIZE + 2 * self.film_size + 2 * self.gamma_size + self.joint_film_size + self.joint_gamma_size

    @property
    def film(self) -> dict[int, slice]:
        n = self.film_size
        return {1: slice(ROTOR_SIZE, ROTOR_SIZE + n), 2: slice(ROTOR_SIZE + n, ROTOR_SIZE + 2 * n)}

    @property
    def gamma(self) -> dict[int, slice]:
        start = ROTOR_SIZE + 2 * self.film_size
        m = self.gamma_size
        return {1: slice(start, start + m), 2: slice(start + m, start + 2 * m)}

    @property
    def films(self) -> slice:
        """All film coordinates (both bearings, or the joint reduced block)."""
        return slice(ROTOR_SIZE, ROTOR_SIZE + 2 * self.film_size + self.joint_film_size)

    @property
    def gammas(self) -> slice:
        """All mid-plane coordinates."""
        start = ROTOR_SIZE + 2 * self.film_size + self.joint_film_size
        return slice(start, self.size)

    def differential_mask(self) -> np.ndarray:
        """True for differential components, False for the algebraic mid-plane rows."""
        mask = np.ones(self.size, dtype=bool)
        mask[self.gammas] = False
        return mask
