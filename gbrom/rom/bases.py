"""Reduced bases of the h-ROM: ranks, POD bases of the film and mid-plane states, DEIM bases of the coefficient
families (paper §3.2-3.3).

The coefficient families of the circumferential clearance are f_v (edge values), u (3 linear c_s terms), v (9
quadratic terms), w (4 mid-plane coefficients) and g = 1/f_v (pressures in the forces).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..errors import ParameterError
from ..reduction import EmpiricalInterpolation, pod
from .snapshots import FilmSnapshots

__all__ = ["FAMILIES", "GroupBases", "ReductionRanks"]

#: DEIM families: name -> number of stacked functions.
FAMILIES = {"f_v": 1, "u": 3, "v": 9, "w": 4, "g": 1}

_MIN_TRIAL_FILM = 1e-6


@dataclass(frozen=True)
class ReductionRanks:
    """Ranks of the reduced bases of one group (the paper's values are the defaults).

    Attributes
    ----------
    film : int
        POD rank r of V (film states), paper: 26.
    gamma : int
        POD rank r_Γ of V_Γ (mid-plane states), paper: 16.
    f_v, u, v : int
        DEIM ranks of f_v, u = [u₁; u₂; u₃] and v = [v₁; …; v₉], paper: 6, 16, 30.
    w : int
        DEIM rank of the mid-plane coefficients [w₀; w₁; w₂; w₃] (not given in the paper).
    g : int
        DEIM rank of 1/f_v, used for the pressures in the forces (not given in the paper).
    oversampling : int
        Extra DEIM samples per family (gappy POD least squares when > 0).
    method : str
        Selection method, "qdeim" (default) or "deim".
    """

    film: int = 26
    gamma: int = 16
    f_v: int = 6
    u: int = 16
    v: int = 30
    w: int = 16
    g: int = 8
    oversampling: int = 0
    method: str = "qdeim"

    def __post_init__(self) -> None:
        for name in ("film", "gamma", "f_v", "u", "v", "w", "g"):
            val = getattr(self, name)
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < 1:
                raise ParameterError(f"rank {name} must be an integer >= 1, got {val!r}")
        if not isinstance(self.oversampling, (int, np.integer)) or self.oversampling < 0:
            raise ParameterError(f"oversampling must be an integer >= 0, got {self.oversampling!r}")
        if self.method not in ("qdeim", "deim"):
            raise ParameterError(f"method must be 'qdeim' or 'deim', got {self.method!r}")

    def deim_rank(self, family: str) -> int:
        return getattr(self, family)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def per_bearing_default(cls) -> ReductionRanks:
        """Half of the paper's ranks, for one bearing of a block-diagonal (per-bearing) basis."""
        return cls(film=13, gamma=8, f_v=3, u=8, v=15, w=8, g=4)

    def scaled(self, factor: float) -> ReductionRanks:
        """These ranks multiplied by ``factor`` (rounded down, at least 1)."""
        if not (math.isfinite(factor) and factor > 0):
            raise ParameterError(f"factor must be a finite number > 0, got {factor!r}")
        names = ("film", "gamma", "f_v", "u", "v", "w", "g")
        return replace(self, **{k: max(1, math.floor(factor * getattr(self, k))) for k in names})

    @classmethod
    def recommended(cls) -> ReductionRanks:
        """gbrom's default per-bearing ranks (parametric study at 40 × 40: below 1 % at the paper's test points)."""
        return cls(film=20, gamma=10, f_v=3, u=10, v=20, w=10, g=6)


@dataclass
class GroupBases:
    """Reduced bases of one group of bearings.

    Attributes
    ----------
    bearings : tuple of int
        The bearings (1, 2) whose films the group holds.
    film : ndarray (len(bearings)·n, r)
        POD basis V.
    gamma : ndarray (len(bearings)·m, r_Γ)
        POD basis V_Γ.
    deim : dict[str, EmpiricalInterpolation]
        DEIM basis and indices per coefficient family.
    """

    bearings: tuple[int, ...]
    film: np.ndarray
    gamma: np.ndarray
    deim: dict[str, EmpiricalInterpolation]
    psi_scale: float = 1.0

    @classmethod
    def from_snapshots(
        cls, snapshots: FilmSnapshots, bearings: tuple[int, ...], ranks: ReductionRanks, info: dict | None = None
    ) -> GroupBases:
        mats = snapshots.stacked(bearings)
        V = _pod_basis(mats["film"], ranks.film, "film", info)
        VG = _pod_basis(mats["gamma"], ranks.gamma, "gamma", info)
        deim = {}
        for name in FAMILIES:
            U = _pod_basis(mats[name], ranks.deim_rank(name), name, info)
            deim[name] = EmpiricalInterpolation.from_basis(U, method=ranks.method, oversampling=ranks.oversampling)
        scale = float(np.sqrt(np.mean(mats["film"] ** 2)))  # RMS nodal ψ: sets the integrator tolerance
        return cls(tuple(bearings), V, VG, deim, scale)


def _pod_basis(X, rank, name, info):
    kmax = min(X.shape)
    if rank > kmax:
        raise ParameterError(f"rank {name} must be <= {kmax} (snapshot matrix {X.shape}), got {rank}")
    res = pod(X, rank=rank)
    if info is not None:
        info.setdefault("singular_values", {})[name] = res.singular_values
        info.setdefault("pod_energy", {})[name] = res.energy
    return res.basis
