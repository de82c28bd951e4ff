"""A-posteriori error indicator of the h-ROM: the DEIM residual of the coefficient functions at extra rows.

The h-ROM replaces each coefficient family f (f_v, u, v, w, g: functions of the circumferential clearance, that is
of the rotor position) by its DEIM interpolant U (PᵀU)⁻¹ f(P) from the sampled rows P. At a state the training did
not cover (an eccentricity, tilt or orbit the snapshots never saw) the interpolant is poor, and so is the model.
The indicator measures this directly, at rows the model already evaluates: every node the sampler visits (the
union of the families' sample nodes) carries the values of *every* family, so each family has extra rows E (its
functions at those nodes, minus its own samples) where f is known exactly at no extra coefficient evaluation. With
the offline matrix M_f = U_f[E] (P_fᵀU_f)⁻¹ (shape (n_E, s_f)) the residual there is

    ρ_f = ‖f(E) − M_f f(P)‖₂ / ‖f(E)‖₂        (relative DEIM residual of family f, one group)

and the indicator is the largest over the families and the groups (bearings):

    η = max_{group, f} ρ_f                     [-], 0 for a state the DEIM bases reproduce exactly.

η is a relative interpolation error of the film coefficients (1e-3 = 0.1 %); docs/error_indicator.md relates its
scale to the orbit error on the validation set. Online cost: one product (n_E × s_f) per family and group, on values
the right-hand side computes anyway (independent of the grid; about 1 % of a right-hand side).

The NumPy reference is :meth:`ErrorIndicator.evaluate`; the C core computes the same (``gbrom_error_indicator`` in
gbrom_core.c, its arrays exported by :mod:`gbrom.rom.native.export`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .bases import FAMILIES

__all__ = ["ErrorIndicator", "IndicatorRows"]


@dataclass(frozen=True)
class IndicatorRows:
    """The extra rows of one family of one group and their DEIM reconstruction matrix.

    Attributes
    ----------
    function, bearing, node : ndarray of int (n_E,)
        Function index within the family, bearing (1 or 2) and circumferential node of each extra row.
    operator : ndarray (n_E, s)
        M = U[E] (PᵀU)⁻¹: the DEIM interpolant at the extra rows from the family's sampled values (sample order).
    """

    function: np.ndarray
    bearing: np.ndarray
    node: np.ndarray
    operator: np.ndarray


@dataclass(frozen=True)
class ErrorIndicator:
    """Extra rows per group and family (``groups[k][family]``), see the module docstring."""

    groups: tuple[dict[str, IndicatorRows], ...]

    @classmethod
    def from_deim(cls, reduced_groups, deims, n_theta: int) -> ErrorIndicator:
        """Build the indicator of a reduced model from its groups and DEIM bases.

        Parameters
        ----------
        reduced_groups : list of ReducedGroup
            The model's groups (their ``samples`` fix P and the node set).
        deims : list of dict[str, EmpiricalInterpolation]
            The DEIM bases of each group (``GroupBases.deim``) whose samples the groups use.
        n_theta : int
            Circumferential nodes of the training grid including the periodic duplicate.
        """
        m = int(n_theta) - 1
        if len(deims) != len(reduced_groups):
            raise ParameterError(f"one DEIM set per group is needed, got {len(deims)} for {len(reduced_groups)}")
        keys = np.unique(
            np.concatenate(
                [
                    (np.asarray(g.samples[f][1]) - 1) * m + np.asarray(g.samples[f][2])
                    for g in reduced_groups
                    for f in FAMILIES
                ]
            )
        )
        out = []
        for g, deim in zip(reduced_groups, deims, strict=True):
            nbear = len(g.bearings)
            fam = {}
            for name, nfun in FAMILIES.items():
                U = np.asarray(deim[name].basis, dtype=float)
                fs, bs, ns = (np.asarray(a, dtype=np.int64) for a in g.samples[name])
                pos = np.searchsorted(g.bearings, bs)  # position of the bearing in the group
                rows_p = (fs * nbear + pos) * m + ns
                if U.shape[0] != nfun * nbear * m:
                    raise ParameterError(f"DEIM basis {name} has {U.shape[0]} rows, expected {nfun * nbear * m}")
                sampled = set(rows_p.tolist())
                cand = [
                    (f, b, k % m)
                    for k in keys
                    if (b := int(k // m) + 1) in g.bearings
                    for f in range(nfun)
                    if (f * nbear + g.bearings.index(b)) * m + int(k % m) not in sampled
                ]
                if not cand:
                    raise ParameterError(f"family {name} of group {g.bearings} has no extra rows")
                f_e, b_e, n_e = (np.array(c, dtype=np.int64) for c in zip(*cand, strict=True))
                rows_e = (f_e * nbear + np.searchsorted(g.bearings, b_e)) * m + n_e
                operator = U[rows_e] @ np.linalg.pinv(U[rows_p])
                fam[name] = IndicatorRows(f_e, b_e, n_e, np.ascontiguousarray(operator))
            out.append(fam)
        return cls(tuple(out))

    def arrays(self) -> dict[str, np.ndarray]:
        """The indicator's arrays by name (``g{k}.{family}.rows``: (3, n_E) function, bearing, node;
        ``g{k}.{family}.operator``: (n_E, s))."""
        out = {}
        for k, fam in enumerate(self.groups):
            for name, rows in fam.items():
                out[f"g{k}.{name}.rows"] = np.stack([rows.function, rows.bearing, rows.node])
                out[f"g{k}.{name}.operator"] = rows.operator
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], n_groups: int) -> ErrorIndicator:
        """Inverse of :meth:`arrays`."""
        groups = []
        for k in range(n_groups):
            fam = {}
            for name in FAMILIES:
                f, b, n = np.asarray(arrays[f"g{k}.{name}.rows"], dtype=np.int64)
                fam[name] = IndicatorRows(f, b, n, np.asarray(arrays[f"g{k}.{name}.operator"], dtype=float))
            groups.append(fam)
        return cls(tuple(groups))

    def residuals(self, values: list[dict[str, np.ndarray]], extra: list[dict[str, np.ndarray]]) -> np.ndarray:
        """ρ_f per group and family, shape (n_groups, 5) (family order of :data:`FAMILIES`).

        Parameters
        ----------
        values : list of dict
            Per group, the sampled values f(P) of each family (sample order).
        extra : list of dict
            Per group, the exact values f(E) at the extra rows.
        """
        out = np.empty((len(self.groups), len(FAMILIES)))
        for k, fam in enumerate(self.groups):
            for j, name in enumerate(FAMILIES):
                fe = extra[k][name]
                r = fe - fam[name].operator @ values[k][name]
                out[k, j] = np.sqrt(np.dot(r, r)) / np.sqrt(np.dot(fe, fe))
        return out

    @staticmethod
    def combine(residuals: np.ndarray) -> float:
        """η = the largest ρ_f over groups and families."""
        return float(np.max(residuals))
