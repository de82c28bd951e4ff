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

from dataclasses import dataclass, field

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
    group_film_sizes, group_gamma_sizes : tuple of int
        For reduced models: the sizes of each group's film and mid-plane coordinates within the joint blocks
        (default one group holding the whole block).
    """

    film_size: int
    gamma_size: int
    joint_film_size: int = 0
    joint_gamma_size: int = 0
    group_film_sizes: tuple[int, ...] = field(default=())
    group_gamma_sizes: tuple[int, ...] = field(default=())

    position = slice(0, 4)
    velocity = slice(4, 8)
    angle = 8
    rotor = slice(0, ROTOR_SIZE)

    @classmethod
    def reduced(cls, film_sizes, gamma_sizes) -> StateLayout:
        """Layout of a reduced model whose groups hold ``film_sizes[k]`` film and ``gamma_sizes[k]`` mid-plane
        coordinates (all film coordinates first, then all mid-plane coordinates)."""
        fs, gs = tuple(int(x) for x in film_sizes), tuple(int(x) for x in gamma_sizes)
        if len(fs) != len(gs):
            raise ValueError("film_sizes and gamma_sizes must have one entry per group")
        return cls(0, 0, sum(fs), sum(gs), fs, gs)

    @staticmethod
    def indices(block: slice) -> np.ndarray:
        """The state indices of a block (e.g. ``StateLayout.indices(StateLayout.velocity)``)."""
        return np.arange(block.start, block.stop)

    @staticmethod
    def rotor_state(position, velocity, angle: float) -> np.ndarray:
        """The 9-entry rotor block [position (4) | velocity (4) | angle]."""
        y = np.empty(ROTOR_SIZE)
        y[StateLayout.position] = position
        y[StateLayout.velocity] = velocity
        y[StateLayout.angle] = angle
        return y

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

    @property
    def film_state(self) -> slice:
        """Everything after the rotor block: film and mid-plane coordinates of both bearings."""
        return slice(ROTOR_SIZE, self.size)

    @property
    def group_films(self) -> list[slice]:
        """Film coordinates of each group of a reduced model."""
        return self._group_slices(self.group_film_sizes or (self.joint_film_size,), ROTOR_SIZE)

    @property
    def group_gammas(self) -> list[slice]:
        """Mid-plane coordinates of each group of a reduced model."""
        sizes = self.group_gamma_sizes or (self.joint_gamma_size,)
        return self._group_slices(sizes, ROTOR_SIZE + 2 * self.film_size + self.joint_film_size)

    @staticmethod
    def _group_slices(sizes, start) -> list[slice]:
        out = []
        for n in sizes:
            out.append(slice(start, start + n))
            start += n
        return out

    def steady_unknowns(self) -> np.ndarray:
        """Unknowns of the static equilibrium: the rotor position and every film coordinate (velocities and
        angle are fixed at zero)."""
        return np.r_[self.indices(self.position), self.indices(self.film_state)]

    def steady_equations(self) -> np.ndarray:
        """Equations of the static equilibrium: the rotor's momentum rows and every film row."""
        return np.r_[self.indices(self.velocity), self.indices(self.film_state)]

    def differential_mask(self) -> np.ndarray:
        """True for differential components, False for the algebraic mid-plane rows."""
        mask = np.ones(self.size, dtype=bool)
        mask[self.gammas] = False
        return mask
