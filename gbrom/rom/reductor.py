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

from ..discretization.film import (
    INTERFACE_TERMS,
    LINEAR_CS_TERMS,
    LINEAR_TERM,
    QUADRATIC_TERMS,
    FilmOperators,
    concentric_state,
)
from ..errors import ParameterError
from ..numerics.blas import single_threaded_blas
from ..parameters import OperatingPoint, RotorBearingParameters
from ..physics.film_coefficients import NGTGeometry
from .bases import FAMILIES, GroupBases, ReductionRanks
from .reduced_model import HyperReducedModel, ReducedGroup, pair_indices
from .snapshots import FilmSnapshots

__all__ = ["assemble_group", "build_hrom", "reconstruction_data"]


def _extended_basis(ops: FilmOperators, bases: GroupBases, pos: int) -> np.ndarray:
    """V̄ of one bearing of the group (n_full × nb): rows edge | interior | mid-plane."""
    m, n = ops.m, ops.n
    nbear = len(bases.bearings)
    U_fv = bases.deim["f_v"].basis
    V, VG = bases.film, bases.gamma
    m_fv, r, rg = U_fv.shape[1], V.shape[1], VG.shape[1]
    Vb = np.zeros((ops.n_full, m_fv + r + rg))
    Vb[ops.edge, :m_fv] = U_fv[pos * m : (pos + 1) * m]
    Vb[ops.interior, m_fv : m_fv + r] = V[pos * n : (pos + 1) * n]
    Vb[ops.gamma, m_fv + r :] = VG[pos * m : (pos + 1) * m]
    assert U_fv.shape[0] == nbear * m
    return Vb


def _family_rows(U: np.ndarray, function: int, pos: int, nbear: int, m: int) -> np.ndarray:
    """Rows of a stacked family basis for one function and one bearing: (m, rank)."""
    start = (function * nbear + pos) * m
    return U[start : start + m]


def assemble_group(ops: FilmOperators, bases: GroupBases) -> ReducedGroup:
    """Offline assembly of the online operators of one group (no grid-sized Kronecker products).

    Parameters
    ----------
    ops : FilmOperators
        The grid operators and quadrature of the training grid.
    bases : GroupBases
    """
    m, nz = ops.m, ops.nz
    nint = nz - 2
    nbear = len(bases.bearings)
    V, VG = bases.film, bases.gamma
    r, rg = V.shape[1], VG.shape[1]
    dv = bases.deim
    m_fv = dv["f_v"].basis.shape[1]
    nb = m_fv + r + rg
    iu, ju = pair_indices(nb)
    off = iu != ju

    linear = np.zeros((r, nb))
    cs = np.zeros((r, dv["u"].basis.shape[1], nb))
    quad = np.zeros((r, dv["v"].basis.shape[1], iu.size))
    interface = np.zeros((rg, dv["w"].basis.shape[1], nb))
    source = np.zeros((rg, dv["w"].basis.shape[1]))
    force = np.zeros((2 * nbear, dv["g"].basis.shape[1], nb))
    W = ops.force_weights()
    for pos in range(nbear):
        Vbar = _extended_basis(ops, bases, pos)
        Vb = V[pos * ops.n : (pos + 1) * ops.n].reshape(nint, m, r)
        OV = {
            name: (ops.operators[name] @ Vbar).reshape(nint, m, nb)
            for name in {LINEAR_TERM, *LINEAR_CS_TERMS, *(x for pair in QUADRATIC_TERMS for x in pair)}
        }
        linear += np.einsum("zia,zij->aj", Vb, OV[LINEAR_TERM])
        Uu = dv["u"].basis
        for k, name in enumerate(LINEAR_CS_TERMS):
            R = np.matmul(Vb.transpose(1, 2, 0), OV[name].transpose(1, 0, 2))  # (m, r, nb), sum over z
            cs += np.tensordot(_family_rows(Uu, k, pos, nbear, m), R, axes=([0], [0])).transpose(1, 0, 2)
        Uv = dv["v"].basis
        # Σ_z V[z,i,a] Y[z,i,j] Z[z,i,k] as a batched product over the circumferential nodes i
        VT = np.ascontiguousarray(Vb.transpose(1, 0, 2))  # (m, nint, r)
        for k, (dname, ename) in enumerate(QUADRATIC_TERMS):
            Y = np.ascontiguousarray(OV[dname].transpose(1, 0, 2))  # (m, nint, nb)
            Z = np.ascontiguousarray(OV[ename].transpose(1, 0, 2))
            VY = (VT[:, :, :, None] * Y[:, :, None, :]).reshape(m, nint, r * nb)
            R = np.matmul(VY.transpose(0, 2, 1), Z).reshape(m, r, nb, nb)
            Rp = R[:, :, iu, ju]
            Rp[:, :, off] += R[:, :, ju[off], iu[off]]  # symmetric pairs: both orderings on i < j
            quad += np.tensordot(_family_rows(Uv, k, pos, nbear, m), Rp, axes=([0], [0])).transpose(1, 0, 2)
        # mid-plane rows
        Uw = dv["w"].basis
        VGb = VG[pos * m : (pos + 1) * m]  # (m, rg)
        for l, name in enumerate(INTERFACE_TERMS):
            GV = ops.operators[name] @ Vbar  # (m, nb)
            interface += np.einsum("il,ia,ij->alj", _family_rows(Uw, l + 1, pos, nbear, m), VGb, GV)
        source += VGb.T @ _family_rows(Uw, 0, pos, nbear, m)
        # forces: F̄ = −2 Σ_i (cos, sin)θ_i g_i Σ_{j>=1} W_j Ψ̄[j, i]   (edge row: P − P_edge = 0)
        Ug = _family_rows(dv["g"].basis, 0, pos, nbear, m)  # (m, s_g)
        Vf = Vbar.reshape(nz, m, nb)[1:]  # rows j >= 1
        colsum = np.einsum("ji,jia->ia", W[1:], Vf)  # (m, nb)
        force[2 * pos] = -2.0 * np.einsum("i,il,ia->la", ops.cos_theta, Ug, colsum)
        force[2 * pos + 1] = -2.0 * np.einsum("i,il,ia->la", ops.sin_theta, Ug, colsum)

    # fold the DEIM pseudo-inverses: operators act on sampled values directly
    cs = np.tensordot(cs, dv["u"].sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
    quad = np.tensordot(quad, dv["v"].sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
    interface = np.tensordot(interface, dv["w"].sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
    source = source @ dv["w"].sampled_pinv
    force = np.einsum("flj,ls->fsj", force, dv["g"].sampled_pinv)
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
        linear=linear,
        cs=np.ascontiguousarray(cs),
        quadratic=np.ascontiguousarray(quad),
        interface=interface,
        interface_source=source,
        force=force,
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
