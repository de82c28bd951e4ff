"""Snapshots of full-order runs for the reduction: film and mid-plane states and the coefficient families."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.results import SimulationResult
from ..parameters import RotorBearingParameters
from ..physics.film_coefficients import film_coefficients
from ..state import StateLayout

__all__ = ["FilmSnapshots"]


@dataclass
class FilmSnapshots:
    """Snapshot matrices of one FOM run (or several, concatenated), columns = time samples.

    Attributes
    ----------
    film : ndarray (2, n, k)
        ψ on the interior rows of bearings 1 and 2.
    gamma : ndarray (2, m, k)
        ψ on the mid-plane rows.
    coefficients : dict[str, ndarray]
        Coefficient families at the circumferential nodes, shape (n_functions, 2, m, k).
    """

    film: np.ndarray
    gamma: np.ndarray
    coefficients: dict[str, np.ndarray]

    @classmethod
    def from_states(cls, fom, states: np.ndarray, growth_ratio: float) -> FilmSnapshots:
        """Snapshots from FOM states (rows of ``states``) at a radial growth r̄_g: one value, or one per state."""
        L, ops = fom.layout, fom.ops
        m = ops.m
        states = np.atleast_2d(states)
        k = states.shape[0]
        film = np.stack([states[:, L.film[b]].T for b in (1, 2)])
        gamma = np.stack([states[:, L.gamma[b]].T for b in (1, 2)])
        ecc = fom.bearing_eccentricities(states[:, StateLayout.position].T)  # (2, 2, k)
        theta = np.tile(ops.theta, 2 * k)
        ex = np.repeat(ecc[:, 0, :].T.ravel(), m)  # order: snapshot, bearing, node
        ey = np.repeat(ecc[:, 1, :].T.ravel(), m)
        rg = np.asarray(growth_ratio, dtype=float)
        if rg.ndim:  # one value per snapshot -> per (snapshot, bearing, node)
            rg = np.repeat(rg, 2 * m)
        co = film_coefficients(theta, ex, ey, rg, fom.geometry)

        def shape(a, nf):
            return a.reshape(nf, k, 2, m).transpose(0, 2, 3, 1)

        coefficients = {
            "f_v": shape(co.f_v[None], 1),
            "u": shape(co.u, 3),
            "v": shape(co.v, 9),
            "w": shape(co.w, 4),
            "g": shape(co.g[None], 1),
        }
        return cls(film, gamma, coefficients)

    @classmethod
    def from_result(cls, fom, result: SimulationResult, params: RotorBearingParameters) -> FilmSnapshots:
        """Snapshots from a FOM :class:`SimulationResult` (at constant or varying speed: the radial growth of each
        sample at its own speed)."""
        if result.states is None:
            raise ParameterError("the simulation result carries no states")
        speed = np.asarray(result.speed, dtype=float)
        if np.all(speed == speed[0]):
            return cls.from_states(
                fom, result.states, params.radial_growth_at(float(speed[0])) / params.ridge_clearance
            )
        rg = np.array([params.radial_growth_at(float(w)) for w in speed]) / params.ridge_clearance
        return cls.from_states(fom, result.states, rg)

    @property
    def n_snapshots(self) -> int:
        return self.film.shape[-1]

    def concatenate(self, other: FilmSnapshots) -> FilmSnapshots:
        return FilmSnapshots(
            np.concatenate([self.film, other.film], -1),
            np.concatenate([self.gamma, other.gamma], -1),
            {k: np.concatenate([v, other.coefficients[k]], -1) for k, v in self.coefficients.items()},
        )

    def stacked(self, bearings: tuple[int, ...]) -> dict[str, np.ndarray]:
        """Group snapshot matrices: films of the bearings stacked, families function-major then bearing."""
        idx = [b - 1 for b in bearings]
        k = self.n_snapshots
        out = {
            "film": self.film[idx].reshape(-1, k),
            "gamma": self.gamma[idx].reshape(-1, k),
        }
        for name, arr in self.coefficients.items():
            out[name] = arr[:, idx].reshape(-1, k)
        return out
