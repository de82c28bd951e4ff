"""Offline construction of the sampled (ECSW) quadratic film term of the h-ROM.

The assembled quadratic term (G_r (ψ̄_r ⊗ ψ̄_r)) v_s pays r·s_v multiply-adds per pair of ψ̄_r. Its Galerkin
definition is a sum over the interior grid nodes n of the film equations,

    term_a(ψ̄_r) = Σ_n V[n, a] q_n,    q_n = Σ_k v_k(θ_n) (W_Dk[n] · ψ̄_r)(W_Ek[n] · ψ̄_r),

with W_S[n] = (Op_S V̄)[n, :] the stencil rows applied to the extended trial basis. ECSW (energy-conserving
sampling and weighting, Farhat et al.) keeps a small weighted subset S of the nodes, term_a ≈ Σ_{n∈S} ξ_n V[n, a] q_n
with ξ_n > 0, trained so that the weighted sum reproduces the exact sum over training states:

    columns  c_n^t = V[n, :]ᵀ q_n(ψ̄_r^t) / ‖b^t‖,    target  b^t = Σ_n c_n^t,

for ψ̄_r^t the projections of full-order snapshots with the true coefficients v_k of each snapshot (every row
block scaled to unit target norm, so that each snapshot weighs alike). The weights come from the sparse NNLS of
:mod:`gbrom.reduction.ecsw`. The Gram matrix of the columns is cheap: with the per-snapshot scaling it is
(V Vᵀ) ⊙ (Qᵀ Q), Q[t, n] = q_n(ψ̄_r^t)/‖b^t‖, so no (states·r) × nodes matrix is formed.

The coefficients v_k are then evaluated exactly at the θ-nodes of S online (the group's ``samples["v"]`` lists
every (k, bearing, node)): no DEIM of v, and the rotor-position Jacobian path (coefficient Jacobian times
coefficient derivatives) is the one of every other family. The error indicator's rows are kept out of S.

``target="residual"`` (a study: :class:`~gbrom.rom.terms.ReducedSampledResidualTerm`) trains the weights for the
whole film residual instead: q_n also carries c_s Σ_i u_i(θ_n)(W_Ci[n]·ψ̄) − Λ_c (W_θ[n]·ψ̄) with each snapshot's own
c_s and Λ_c (:attr:`ECSWTraining.couette`, :attr:`ECSWTraining.cs`). The sum of the terms is nearly zero near an
equilibrium (σ ȧ ≈ 0), so each snapshot's rows are then scaled by the norm of its three projected terms stacked
(‖[b_quad; b_u; b_Λ]‖), not by the norm of their sum.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..discretization.film import LINEAR_CS_TERMS, LINEAR_TERM, QUADRATIC_TERMS, STENCILS, FilmOperators
from ..errors import ParameterError
from ..reduction.ecsw import NNLSResult, sparse_nnls_gram
from .indicator import ErrorIndicator
from .reduced_model import ReducedGroup
from .snapshots import FilmSnapshots

__all__ = ["ECSW_TARGETS", "ECSWTraining", "aligned_edge_basis", "extended_trial_basis", "sampled_quadratic_groups"]

#: What the ECSW weights reproduce: the quadratic film term (the shipped models), or the whole film residual
#: (quadratic + groove pumping + Couette; the study of :class:`~gbrom.rom.terms.ReducedSampledResidualTerm`).
ECSW_TARGETS = ("quadratic", "residual")

#: Re-solves of the NNLS with the error indicator's rows excluded (they are chosen from the sampled θ-nodes, so S
#: and the rows move together; the exclusions accumulate).
MAX_INDICATOR_ATTEMPTS = 40


def aligned_edge_basis(group: ReducedGroup, basis: np.ndarray, m: int) -> np.ndarray:
    """The f_v DEIM basis U of a group from any basis U' of the same span: U = U' (PᵀU')⁻¹ edge⁻¹.

    The group's edge lifting gives the edge values U·edge·f_v,s from the sampled f_v; the interpolant
    U(PᵀU)⁻¹ depends only on span(U) and the samples P, so any U' of the same span and the stored samples and
    ``edge`` = (PᵀU)⁻¹ recover U (a model file stores ``edge`` and the samples, not U).

    Parameters
    ----------
    group : ReducedGroup
    basis : ndarray (len(bearings)·m, m_fv)
        U' (e.g. from :meth:`~gbrom.parametric.parametric_model.ParametricModel.offline_bases`).
    m : int
        Distinct circumferential nodes.
    """
    _, b, i = group.samples["f_v"]
    pos = np.array([group.bearings.index(int(x)) for x in b])
    P = pos * m + i
    if group.edge.shape[0] != group.edge.shape[1] or basis.shape[1] != group.m_fv:
        raise ParameterError("aligning the f_v basis needs as many f_v samples as modes")
    return basis @ np.linalg.solve(basis[P], np.linalg.inv(group.edge))


def extended_trial_basis(ops: FilmOperators, edge_basis: np.ndarray, film: np.ndarray, gamma: np.ndarray, pos: int):
    """V̄ of one bearing of a group (n_full × nb): rows edge | interior | mid-plane, columns edge (U_fv rows at the
    bearing's edge nodes) | film | mid-plane.

    Parameters
    ----------
    edge_basis : ndarray (len(bearings)·m, m_fv)
        The group's f_v DEIM basis U_fv.
    film, gamma : ndarray
        The group's film basis V ((len(bearings)·n, r)) and mid-plane basis V_Γ ((len(bearings)·m, r_Γ)).
    pos : int
        Position of the bearing in the group.
    """
    m, n = ops.m, ops.n
    m_fv, r, rg = edge_basis.shape[1], film.shape[1], gamma.shape[1]
    Vb = np.zeros((ops.n_full, m_fv + r + rg))
    Vb[ops.edge, :m_fv] = edge_basis[pos * m : (pos + 1) * m]
    Vb[ops.interior, m_fv : m_fv + r] = film[pos * n : (pos + 1) * n]
    Vb[ops.gamma, m_fv + r :] = gamma[pos * m : (pos + 1) * m]
    return Vb


@dataclass
class ECSWTraining:
    """Training states of the sampled quadratic term: full-order snapshots and their edge pressures.

    Attributes
    ----------
    snapshots : list of FilmSnapshots
        Snapshot sets (e.g. one per training run), with the exact coefficients at every node.
    edge_pressure : list of ndarray or float
        P_edge [-] of each snapshot set (one value, or one per snapshot).
    stride : int
        Use every ``stride``-th snapshot of each set.
    couette, cs : list of ndarray or float, optional
        Λ_c and c_s [-] of each snapshot set (one value, or one per snapshot): needed by the residual target only.
    """

    snapshots: list
    edge_pressure: list
    stride: int = 1
    couette: list | None = None
    cs: list | None = None

    def __post_init__(self):
        if len(self.snapshots) != len(self.edge_pressure):
            raise ParameterError("one edge pressure (or array of them) per snapshot set is needed")
        for name in ("couette", "cs"):
            values = getattr(self, name)
            if values is not None and len(values) != len(self.snapshots):
                raise ParameterError(f"{name}: one value (or array of them) per snapshot set is needed")
        if not isinstance(self.stride, (int, np.integer)) or self.stride < 1:
            raise ParameterError(f"stride must be an integer >= 1, got {self.stride!r}")
        for s in self.snapshots:
            if not isinstance(s, FilmSnapshots):
                raise ParameterError("snapshots must be FilmSnapshots")


def _group_candidates(ops, group: ReducedGroup, edge_basis, film, gamma):
    """Stencil rows W (N, 6, nb) and test rows V (N, r) of every interior node of the group's bearings, the
    bearing and the interior row of each, and which nodes read the edge row (their W needs the f_v basis)."""
    W, T, bearing, row, reads_edge = [], [], [], [], []
    n = ops.n
    U = edge_basis if edge_basis is not None else np.zeros((len(group.bearings) * ops.m, group.m_fv))
    for pos, b in enumerate(group.bearings):
        Vb = extended_trial_basis(ops, U, film, gamma, pos)
        W.append(np.stack([ops.operators[s] @ Vb for s in STENCILS], axis=1))  # (n, 6, nb)
        T.append(film[pos * n : (pos + 1) * n])
        bearing.append(np.full(n, b, dtype=np.int64))
        row.append(np.arange(n, dtype=np.int64))
        edge = np.zeros(n, dtype=bool)
        for s in STENCILS:
            edge |= np.asarray(abs(ops.operators[s][:, ops.edge]).sum(axis=1)).ravel() > 0
        reads_edge.append(edge)
    return (
        np.concatenate(W),
        np.concatenate(T),
        np.concatenate(bearing),
        np.concatenate(row),
        np.concatenate(reads_edge),
    )


def _per_snapshot(value, snaps, sel, name):
    v = np.asarray(value, dtype=float)
    if v.ndim and v.shape != (snaps.n_snapshots,):
        raise ParameterError(f"{name}: one value or one per snapshot ({snaps.n_snapshots}), got {v.shape}")
    return np.broadcast_to(v, (snaps.n_snapshots,))[sel]


def _training_products(ops, group: ReducedGroup, film, gamma, training: ECSWTraining, target: str = "quadratic"):
    """Q[t, n] = q_n(ψ̄^t): the full-order quadratic term (or, ``target="residual"``, the whole film residual) at
    every interior node of the group's bearings for every training state, from the reconstructed film Vaᵗ,
    mid-plane V_Γ bᵗ and the exact edge row P_edge f_v; and for the residual the scale of each state's rows,
    ‖[Vᵀ q_quad; Vᵀ q_u; Vᵀ q_Λ]‖ (states,) (else None)."""
    m, n = ops.m, ops.n
    residual = target == "residual"
    if residual and (training.couette is None or training.cs is None):
        raise ParameterError("the residual target needs the training states' couette and cs (ECSWTraining)")
    Q, scales = [], []
    for i_set, (snaps, pe) in enumerate(zip(training.snapshots, training.edge_pressure, strict=True)):
        sel = np.arange(0, snaps.n_snapshots, training.stride)
        mats = snaps.stacked(group.bearings)
        a = film.T @ mats["film"][:, sel]  # (r, T)
        bcoord = gamma.T @ mats["gamma"][:, sel]
        pe = np.asarray(pe, dtype=float)
        if pe.ndim and pe.shape != (snaps.n_snapshots,):
            raise ParameterError(f"edge_pressure: one value or one per snapshot ({snaps.n_snapshots}), got {pe.shape}")
        pe = np.broadcast_to(pe, (snaps.n_snapshots,))[sel]
        psi, psig = film @ a, gamma @ bcoord
        if residual:
            lam = _per_snapshot(training.couette[i_set], snaps, sel, "couette")
            cs = _per_snapshot(training.cs[i_set], snaps, sel, "cs")
        parts = []
        b_terms = np.zeros((3, film.shape[1], sel.size))  # Vᵀ q of each term
        for pos, b in enumerate(group.bearings):
            full = np.empty((ops.n_full, sel.size))
            full[ops.edge] = snaps.coefficients["f_v"][0, b - 1][:, sel] * pe[None, :]
            full[ops.interior] = psi[pos * n : (pos + 1) * n]
            full[ops.gamma] = psig[pos * m : (pos + 1) * m]
            F = {s: ops.operators[s] @ full for s in STENCILS}  # (n, T)
            v = snaps.coefficients["v"][:, b - 1][:, np.arange(n) % m][:, :, sel]  # (9, n, T)
            q = sum(v[k] * (F[d] * F[e]) for k, (d, e) in enumerate(QUADRATIC_TERMS))
            if residual:
                u = snaps.coefficients["u"][:, b - 1][:, np.arange(n) % m][:, :, sel]  # (3, n, T)
                qu = cs[None, :] * sum(u[i] * F[name] for i, name in enumerate(LINEAR_CS_TERMS))
                qc = -lam[None, :] * F[LINEAR_TERM]
                Vb = film[pos * n : (pos + 1) * n]
                for j, qj in enumerate((q, qu, qc)):
                    b_terms[j] += Vb.T @ qj
                q = q + qu + qc
            parts.append(q.T)
        Q.append(np.concatenate(parts, axis=1))
        if residual:
            scales.append(np.sqrt(np.sum(b_terms**2, axis=(0, 1))))
    return np.concatenate(Q), (np.concatenate(scales) if residual else None)


def _solve(Q, T, rtol, max_support, exclude, norms=None):
    """Scaled Gram matrix and sparse NNLS, excluded candidates removed (each state's rows scaled by 1/``norms``,
    default the norm of its target Vᵀ q_t)."""
    if norms is None:
        norms = np.linalg.norm(Q @ T, axis=1)  # (states,): ‖Vᵀ q_t‖
    keep_states = norms > 0
    Qs = Q[keep_states] / norms[keep_states, None]
    allowed = np.flatnonzero(~exclude)
    Qa, Ta = Qs[:, allowed], T[allowed]
    gram = (Ta @ Ta.T) * (Qa.T @ Qa)
    # the target is the sum over *all* nodes (excluded ones included): b = C 1
    full_T = T
    cross = (Ta @ full_T.T) * (Qa.T @ Qs)  # C_allowedᵀ C_all
    rhs = cross.sum(axis=1)
    bb = float(np.sum((Qs @ full_T) ** 2))
    res = sparse_nnls_gram(gram, rhs, bb, rtol=rtol, max_support=max_support)
    return allowed[res.indices], res


def sampled_quadratic_groups(
    ops: FilmOperators,
    groups: list[ReducedGroup],
    film: list[np.ndarray],
    gamma: list[np.ndarray],
    edge_bases: list[np.ndarray],
    training: ECSWTraining,
    *,
    rtol: float = 1e-3,
    max_support: int | None = None,
    info: dict | None = None,
    target: str = "quadratic",
) -> list[ReducedGroup]:
    """The groups with their quadratic term replaced by the sampled (ECSW) one.

    Parameters
    ----------
    ops : FilmOperators
        Grid operators of the training grid.
    groups : list of ReducedGroup
        The assembled groups (their other terms, DEIM samples of the other families and edge lifting are kept).
    film, gamma, edge_bases : list of ndarray
        Per group: the film basis V, the mid-plane basis V_Γ and the f_v DEIM basis U_fv (or None: a model file
        does not store U_fv; then the nodes whose stencils read the edge row are left out of S).
    training : ECSWTraining
        Training snapshots.
    rtol : float
        Relative NNLS residual ‖Cξ − b‖/‖b‖ over the training states, in (0, 1).
    max_support : int, optional
        Largest |S| per group.
    info : dict, optional
        Filled with per-group diagnostics (|S|, residual, distinct θ-nodes, NNLS history).
    target : {"quadratic", "residual"}
        What the weights reproduce over the training states (:data:`ECSW_TARGETS`): the quadratic term, or the
        whole film residual (each snapshot's own Λ_c and c_s from ``training``; the rows of a snapshot scaled by the
        norm of its three projected terms stacked). The groups are the same kind either way (their quadratic term
        is sampled; :meth:`~gbrom.rom.reduced_model.HyperReducedModel.with_sampled_residual` evaluates the residual).

    Returns
    -------
    list of ReducedGroup
        Groups of one batch have equal shapes: a smaller S is padded with zero-weight copies of its first node,
        fewer θ-nodes with repeats of the last one.
    """
    if not (len(groups) == len(film) == len(gamma) == len(edge_bases)):
        raise ParameterError("groups, film, gamma and edge_bases must have one entry per group")
    if target not in ECSW_TARGETS:
        raise ParameterError(f"target must be one of {', '.join(ECSW_TARGETS)}, got {target!r}")
    built = []
    diag = []
    for g, V, VG, U in zip(groups, film, gamma, edge_bases, strict=True):
        if (U is not None and U.shape[1] != g.m_fv) or V.shape[1] != g.r or VG.shape[1] != g.r_gamma:
            raise ParameterError("the bases do not match the group's ranks")
        W, T, bearing, row, reads_edge = _group_candidates(ops, g, U, V, VG)
        Q, norms = _training_products(ops, g, V, VG, training, target)
        # without the f_v basis, the nodes next to the edge cannot be evaluated online: not candidates (the
        # target keeps their contribution)
        exclude = reads_edge.copy() if U is None else np.zeros(W.shape[0], dtype=bool)
        for _attempt in range(MAX_INDICATOR_ATTEMPTS):
            S, res = _solve(Q, T, rtol, max_support, exclude, norms)
            part = _make_sampled(g, S, res, W, T, bearing, row, ops.m)
            # the indicator's rows must stay out of S (they are chosen from the group's sampled nodes)
            rows = ErrorIndicator.from_bases(ops, [part], [V], [VG]).groups[0]
            ind = set(zip(rows.bearing.tolist(), rows.row.tolist(), strict=True))
            hit = [k for k, n in enumerate(S) if (int(bearing[n]), int(row[n])) in ind]
            if not hit:
                break
            exclude[S[hit]] = True
        else:
            raise ParameterError("could not keep the error indicator's rows out of the sampled nodes")
        built.append((part, S, res))
        diag.append(
            {
                "bearings": list(g.bearings),
                "nodes": int(S.size),
                "theta_nodes": int(part.samples["v"][0].size // len(QUADRATIC_TERMS)),
                "residual": res.residual,
                "converged": res.converged,
                "history": res.history,
                "training_states": int(Q.shape[0]),
                "excluded": int(exclude.sum()),
                "candidates": int(W.shape[0]),
            }
        )
    out = _pad([p for p, _, _ in built])
    if info is not None:
        info["ecsw"] = {"rtol": rtol, "target": target, "groups": diag}
    return out


def _make_sampled(g: ReducedGroup, S, res: NNLSResult, W, T, bearing, row, m) -> ReducedGroup:
    node = row[S] % m
    keys = np.stack([bearing[S], node], axis=1)
    uniq, slot = np.unique(keys, axis=0, return_inverse=True)
    nf = len(QUADRATIC_TERMS)
    nu = uniq.shape[0]
    samples = dict(g.samples)
    samples["v"] = (
        np.repeat(np.arange(nf, dtype=np.int64), nu),
        np.tile(uniq[:, 0], nf).astype(np.int64),
        np.tile(uniq[:, 1], nf).astype(np.int64),
    )
    sq = {
        "test": np.ascontiguousarray((T[S] * res.weights[:, None]).T),
        "stencil": np.ascontiguousarray(W[S]),
        "slot": slot.ravel().astype(np.int64),
        "nodes": np.stack([bearing[S], 1 + row[S] // m, node], axis=1).astype(np.int64),
        "weights": res.weights.copy(),
    }
    return replace(g, quadratic=None, samples=samples, sampled_quadratic=sq)


def _pad(groups: list[ReducedGroup]) -> list[ReducedGroup]:
    ns = max(g.sampled_quadratic["weights"].size for g in groups)
    nf = len(QUADRATIC_TERMS)
    nu = max(g.samples["v"][0].size // nf for g in groups)
    out = []
    for g in groups:
        sq = dict(g.sampled_quadratic)
        k = ns - sq["weights"].size
        if k:
            sq["test"] = np.concatenate([sq["test"], np.zeros((sq["test"].shape[0], k))], axis=1)
            sq["stencil"] = np.concatenate([sq["stencil"], np.repeat(sq["stencil"][:1], k, axis=0)])
            sq["slot"] = np.concatenate([sq["slot"], np.repeat(sq["slot"][:1], k)])
            sq["nodes"] = np.concatenate([sq["nodes"], np.repeat(sq["nodes"][:1], k, axis=0)])
            sq["weights"] = np.concatenate([sq["weights"], np.zeros(k)])
        f, b, i = g.samples["v"]
        n0 = f.size // nf
        if n0 < nu:
            b2, i2 = b.reshape(nf, n0), i.reshape(nf, n0)
            b = np.concatenate([b2, np.repeat(b2[:, -1:], nu - n0, axis=1)], axis=1).ravel()
            i = np.concatenate([i2, np.repeat(i2[:, -1:], nu - n0, axis=1)], axis=1).ravel()
            f = np.repeat(np.arange(nf, dtype=np.int64), nu)
        samples = {**g.samples, "v": (f, b, i)}
        out.append(replace(g, samples=samples, sampled_quadratic=sq))
    return out
