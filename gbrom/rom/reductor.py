"""The reductor: offline assembly of the h-ROM's online operators from the film operators and the bases.

Projecting eq. (6) with Vᵀ gives the paper's eq. (7) (see :mod:`gbrom.rom.reduced_model`). Offline assembly never
forms a grid-sized Kronecker product: because every coefficient is constant along z, the sum over grid rows is
split into a sum over z for each circumferential node (a batched matrix product of rank-sized factors) followed by
a contraction with the DEIM basis over the nodes. The reductor needs the grid operators
(:class:`~gbrom.discretization.film.FilmOperators`) and the bases only: the reduced model it returns holds neither
a full-order model nor its operators beyond the bases (kept to project and reconstruct states offline).
"""

from __future__ import annotations

import time as _time

import numpy as np

from ..discretization.film import FilmOperators, concentric_state
from ..discretization.terms import ProjectionContext, film_terms
from ..errors import ParameterError
from ..numerics.blas import single_threaded_blas
from ..parameters import OperatingPoint, RotorBearingParameters
from ..physics.film_coefficients import NGTGeometry
from ..physics.rotor import RotorModel
from .bases import FAMILIES, GroupBases, ReductionRanks
from .ecsw import extended_trial_basis
from .reduced_model import HyperReducedModel, ReducedGroup, pair_indices
from .snapshots import FilmSnapshots

__all__ = ["assemble_group", "build_hrom", "reconstruction_data"]


def _extended_basis(ops: FilmOperators, bases: GroupBases, pos: int) -> np.ndarray:
    """V̄ of one bearing of the group (n_full × nb): rows edge | interior | mid-plane."""
    U_fv = bases.deim["f_v"].basis
    assert U_fv.shape[0] == len(bases.bearings) * ops.m
    return extended_trial_basis(ops, U_fv, bases.film, bases.gamma, pos)


def _family_rows(U: np.ndarray, function: int, pos: int, nbear: int, m: int) -> np.ndarray:
    """Rows of a stacked family basis for one function and one bearing: (m, rank)."""
    start = (function * nbear + pos) * m
    return U[start : start + m]


def assemble_group(ops: FilmOperators, bases: GroupBases) -> ReducedGroup:
    """Offline assembly of the online operators of one group: the Galerkin/DEIM projection of every term of
    :mod:`gbrom.discretization.terms` (no grid-sized Kronecker products).

    Parameters
    ----------
    ops : FilmOperators
        The grid operators and quadrature of the training grid.
    bases : GroupBases
    """
    m, n = ops.m, ops.n
    nbear = len(bases.bearings)
    V, VG = bases.film, bases.gamma
    r, rg = V.shape[1], VG.shape[1]
    dv = bases.deim
    m_fv = dv["f_v"].basis.shape[1]
    pairs = pair_indices(m_fv + r + rg)

    def context(pos):
        return ProjectionContext(
            ops=ops,
            film_test=V[pos * n : (pos + 1) * n].reshape(ops.nz - 2, m, r),
            gamma_test=VG[pos * m : (pos + 1) * m],
            trial=_extended_basis(ops, bases, pos),
            deim_rows=lambda family, function: _family_rows(dv[family].basis, function, pos, nbear, m),
            pairs=pairs,
        )

    contexts = [context(pos) for pos in range(nbear)]
    film, interface, force = film_terms(ops)
    arrays: dict[str, np.ndarray] = {}
    for term in (*film, interface, force):
        projected = term.project(contexts)
        arrays.update(term.fold(projected, dv[term.family].sampled_pinv) if term.family else projected)
    samples = {}
    for name, _nf in FAMILIES.items():
        idx = dv[name].indices
        f, rest = np.divmod(idx, nbear * m)
        p, node = np.divmod(rest, m)
        samples[name] = (f.astype(np.int64), np.asarray(bases.bearings)[p].astype(np.int64), node.astype(np.int64))
    return ReducedGroup(
        bearings=tuple(bases.bearings),
        r=r,
        r_gamma=rg,
        m_fv=m_fv,
        edge=dv["f_v"].sampled_pinv.copy(),
        linear=arrays["linear"],
        cs=arrays["cs"],
        quadratic=arrays["quadratic"],
        interface=arrays["interface"],
        interface_source=arrays["interface_source"],
        force=arrays["force"],
        samples=samples,
        psi_scale=bases.psi_scale,
    )


def reconstruction_data(ops: FilmOperators, bases: list[GroupBases]) -> dict:
    """What a reduced model keeps of its offline set-up to project full-order states and rebuild pressure fields:
    the bases, the full-order layout's film slices and the grid operators (no full-order model)."""
    layout = ops.state_layout
    return {
        "operators": ops,
        "film": [b.film for b in bases],
        "gamma": [b.gamma for b in bases],
        "film_slices": layout.film,
        "gamma_slices": layout.gamma,
        "bases": bases,
    }


def _sampled_quadratic(operators, params, snapshots, operating_point, groups, bases, rtol, diag):
    from .ecsw import ECSWTraining, sampled_quadratic_groups

    if snapshots is None or operating_point is None:
        raise ParameterError("ecsw_rtol needs the training snapshots and the operating point they were computed at")
    if not operating_point.is_constant:
        raise ParameterError("ecsw_rtol needs a constant operating point (one edge pressure for the snapshots)")
    rotor = RotorModel(params, operating_point)
    training = ECSWTraining([snapshots], [rotor.conditions(0.0).edge_pressure])
    return sampled_quadratic_groups(
        operators,
        groups,
        [b.film for b in bases],
        [b.gamma for b in bases],
        [b.deim["f_v"].basis for b in bases],
        training,
        rtol=rtol,
        info=diag,
    )


def build_hrom(
    operators: FilmOperators,
    params: RotorBearingParameters,
    snapshots: FilmSnapshots | None,
    *,
    ranks: ReductionRanks | None = None,
    coupling: str = "joint",
    operating_point: OperatingPoint | None = None,
    bases: list[GroupBases] | None = None,
    info: dict | None = None,
    ecsw_rtol: float | None = None,
) -> HyperReducedModel:
    """Build a hyper-reduced model from full-order snapshots.

    Parameters
    ----------
    operators : FilmOperators
        Grid operators of the training grid (``FullOrderModel.ops``).
    params : RotorBearingParameters
        Physical parameters the snapshots were computed with.
    snapshots : FilmSnapshots or None
        Snapshots (not needed when ``bases`` is given).
    ranks : ReductionRanks, optional
        Ranks per group; default the paper's (joint) or half of them (per bearing).
    coupling : {"joint", "per-bearing"}
        One basis for both bearings (the paper) or one per bearing.
    operating_point : OperatingPoint, optional
        Training point; its concentric state seeds the reduced steady-state Newton.
    bases : list of GroupBases, optional
        Use these bases (e.g. interpolated ones) instead of computing them from the snapshots.
    ecsw_rtol : float, optional
        Replace the assembled quadratic term by the sampled (ECSW) one trained on ``snapshots`` to this relative
        NNLS tolerance (:mod:`gbrom.rom.ecsw`; needs ``snapshots`` and a constant ``operating_point`` for the
        edge pressure). Default None: the assembled G_r.
    """
    if not isinstance(operators, FilmOperators):
        raise ParameterError("operators must be the FilmOperators of the training grid")
    if coupling not in ("joint", "per-bearing"):
        raise ParameterError(f"coupling must be 'joint' or 'per-bearing', got {coupling!r}")
    if ranks is None:
        ranks = ReductionRanks() if coupling == "joint" else ReductionRanks.per_bearing_default()
    group_bearings = [(1, 2)] if coupling == "joint" else [(1,), (2,)]
    t0 = _time.perf_counter()
    diag: dict = dict(info or {})
    with single_threaded_blas():
        if bases is None:
            bases = [GroupBases.from_snapshots(snapshots, gb, ranks, diag) for gb in group_bearings]
        t1 = _time.perf_counter()
        groups = [assemble_group(operators, gb) for gb in bases]
        if ecsw_rtol is not None:
            groups = _sampled_quadratic(operators, params, snapshots, operating_point, groups, bases, ecsw_rtol, diag)
    t2 = _time.perf_counter()
    diag.update(
        {
            "grid": operators.grid.label(),
            "coupling": coupling,
            "ranks": ranks.to_dict(),
            "basis_time": t1 - t0,
            "assembly_time": t2 - t1,
        }
    )
    rec = reconstruction_data(operators, bases)
    diag["fom_differential_size"] = int(operators.state_layout.differential_mask().sum())
    model = HyperReducedModel(params, operators.grid.n_theta, groups, diag, rec)
    if operating_point is not None:
        rotor = model.rotor_model(operating_point, imbalance=False)
        geometry = NGTGeometry.from_parameters(params)
        model.info["concentric_state"] = model.project_state(
            concentric_state(operators, geometry, rotor.conditions(0.0))
        )
    return model
