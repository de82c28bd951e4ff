"""What a trained parametric model is made of, as plain data: the training plan and the bases kept per point.

These classes are what a model file stores and what the online runtime (the parametric model, the FMU) reads; they
depend on nothing offline (no FOM, no training, no executors), so loading a model file imports no training code.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import ParameterError
from ..parameters import Grid, krpm

__all__ = ["OfflineModel", "PointBases", "TrainingPlan"]


@dataclass(frozen=True)
class TrainingPlan:
    """What to train: the (ω, Λ) tensor grid and the FOM runs that provide the snapshots.

    Attributes
    ----------
    speeds : tuple of float
        Training rotor speeds [rad/s], strictly increasing (default the paper's 50, 100, 150 krpm).
    compressibility_numbers : tuple of float
        Training Λ values, strictly increasing (default 10, 25, 50).
    grid : Grid
        FOM grid of each half bearing.
    revolutions : float
        Duration of each snapshot run [revolutions].
    outputs_per_revolution : int
        Snapshots per revolution.
    imbalance : bool
        Imbalance on during the snapshot runs.
    initial_positions : tuple of 4-tuples
        ε₀ of the snapshot runs (nondimensional); one FOM run per entry and training point, their snapshots
        concatenated. Default: the paper's single run from ε₀ = 0.
    rtol, atol : float
        FOM integrator tolerances.
    stored_rank : int
        Number of POD modes kept per training point in the model file (>= the online ranks; the extra modes
        serve the union-of-neighbours basis).
    """

    speeds: tuple[float, ...] = (krpm(50), krpm(100), krpm(150))
    compressibility_numbers: tuple[float, ...] = (10.0, 25.0, 50.0)
    grid: Grid = field(default_factory=Grid)
    revolutions: float = 20.0
    outputs_per_revolution: int = 50
    imbalance: bool = True
    initial_positions: tuple[tuple[float, float, float, float], ...] = ((0.0, 0.0, 0.0, 0.0),)
    rtol: float = 1e-6
    atol: float = 1e-8
    stored_rank: int = 40

    def __post_init__(self) -> None:
        for name in ("speeds", "compressibility_numbers"):
            vals = tuple(float(v) for v in getattr(self, name))
            if len(vals) < 1 or any(not (math.isfinite(v) and v > 0) for v in vals):
                raise ParameterError(f"{name} must be positive finite numbers, got {vals}")
            if any(b <= a for a, b in itertools.pairwise(vals)):
                raise ParameterError(f"{name} must be strictly increasing, got {vals}")
            object.__setattr__(self, name, vals)
        ips = tuple(tuple(float(v) for v in ip) for ip in self.initial_positions)
        if len(ips) < 1 or any(len(ip) != 4 for ip in ips):
            raise ParameterError("initial_positions must be a non-empty sequence of 4-tuples (ε_x, ε_y, ζ̄, φ̄)")
        object.__setattr__(self, "initial_positions", ips)
        if not (isinstance(self.stored_rank, int) and self.stored_rank >= 1):
            raise ParameterError(f"stored_rank must be an integer >= 1, got {self.stored_rank!r}")

    @property
    def points(self) -> list[tuple[float, float]]:
        """Training points (ω [rad/s], Λ), speed-major."""
        return [(w, lam) for w in self.speeds for lam in self.compressibility_numbers]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["grid"] = {"n_theta": self.grid.n_theta, "n_z": self.grid.n_z}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainingPlan:
        d = dict(d)
        d["grid"] = Grid(int(d["grid"]["n_theta"]), int(d["grid"]["n_z"]))
        d["speeds"] = tuple(d["speeds"])
        d["compressibility_numbers"] = tuple(d["compressibility_numbers"])
        d["initial_positions"] = tuple(tuple(ip) for ip in d["initial_positions"])
        return cls(**d)


@dataclass
class PointBases:
    """What the parametric model keeps of one training point.

    Attributes
    ----------
    speed, compressibility_number : float
        The training point (ω [rad/s], Λ).
    film, gamma : list of (basis, singular values) per group
        POD bases with ``stored_rank`` modes (or fewer) and their singular values.
    deim : list of dict family -> (basis, singular values) per group
    psi_scale : list of float
        RMS nodal ψ per group (integrator tolerance scale).
    """

    speed: float
    compressibility_number: float
    film: list[tuple[np.ndarray, np.ndarray]]
    gamma: list[tuple[np.ndarray, np.ndarray]]
    deim: list[dict[str, tuple[np.ndarray, np.ndarray]]]
    psi_scale: list[float]
    stats: dict = field(default_factory=dict)


@dataclass
class OfflineModel:
    """One reduced model assembled offline: the online operators of a fixed basis and the domain it serves.

    The reduced operators do not depend on (ω, Λ) (these enter the online model only as scalars: Λ, c_s, σ, p_a and
    the radial growth), so a fixed basis can be assembled once, offline, and stored in the model file; online, a
    point only selects its model.

    Attributes
    ----------
    kind : {"cell", "global"}
        "cell": the union of the bases of the four corners of one training cell, serving the points of that cell;
        "global": the union of every training point's bases, serving the whole box.
    speed_range : (float, float)
        Speeds the model serves [rad/s] (its cell, or the training box).
    compressibility_range : (float, float)
        Λ values it serves.
    corners : tuple of int
        Indices (in ``TrainingPlan.points``) of the training points whose bases were combined.
    groups : list of ReducedGroup
        The online operators, one per bearing group.
    film, gamma : list of ndarray
        The POD bases of each group (to project full-order states and carry states between models).
    concentric_state : ndarray
        Reduced image of the concentric state at the domain's centre (seeds the reduced steady-state Newton).
    """

    kind: str
    speed_range: tuple[float, float]
    compressibility_range: tuple[float, float]
    corners: tuple[int, ...]
    groups: list
    film: list[np.ndarray]
    gamma: list[np.ndarray]
    concentric_state: np.ndarray

    def __post_init__(self) -> None:
        if self.kind not in ("cell", "global"):
            raise ParameterError(f"kind must be 'cell' or 'global', got {self.kind!r}")
        if not (len(self.groups) == len(self.film) == len(self.gamma) >= 1):
            raise ParameterError("one film and one mid-plane basis per reduced group are needed")

    @property
    def centre(self) -> tuple[float, float]:
        """Centre (ω [rad/s], Λ) of the domain the model serves."""
        return (0.5 * sum(self.speed_range), 0.5 * sum(self.compressibility_range))
