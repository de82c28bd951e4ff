"""The terms of the semi-discrete film equations as objects (the operator-inference pattern).

Per bearing, with ψ̄ = [ψ_edge; ψ; ψ_Γ] and the coefficient functions of :mod:`gbrom.physics.film_coefficients`
(each a function of the circumferential clearance, constant along z̄), the paper's eq. (5), the mid-plane row and
the bearing force are sums of terms, each linear in one coefficient family (or in none):

    σ ψ' = −Λ_c A ψ̄  +  c_s Σ_i u_i (C_i ψ̄)  +  Σ_k v_k (D_k ψ̄)(E_k ψ̄)          film rows
    0    = Σ_l w_l (Γ_l ψ̄) − c_s w_0                                          mid-plane row
    F̄    = −2 Σ_{j>=1} W_j (g ψ̄_j − P_edge) (cos θ, sin θ)                      force

Each term object evaluates its formula on the grid (:meth:`~FilmTerm.apply`), its Jacobian with respect to ψ̄
(row coefficients of the stencils, assembled by :class:`~gbrom.discretization.film.PatternedSum`) and with respect
to the bearing eccentricities through its coefficient family (:meth:`~FilmTerm.coefficient_sensitivity`), a
restricted evaluation at selected rows (:meth:`~FilmTerm.restricted`, the seam of hyper-reduction, as pyMOR's
``restricted()``), its Galerkin/DEIM projection (:meth:`~FilmTerm.project`) and a finite-difference check of its
Jacobians (:meth:`~FilmTerm.verify`). The full-order model sums the terms; the reduced model evaluates the
projected terms (:mod:`gbrom.rom.terms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .film import INTERFACE_TERMS, LINEAR_CS_TERMS, LINEAR_TERM, QUADRATIC_TERMS, STENCILS, FilmOperators

__all__ = [
    "CouetteTerm",
    "FilmConditions",
    "FilmTerm",
    "ForceTerm",
    "GroovePumpingTerm",
    "InterfaceTerm",
    "ProjectionContext",
    "QuadraticTerm",
    "RestrictedTerm",
    "film_terms",
]


@dataclass(frozen=True)
class FilmConditions:
    """The scalars the terms depend on (an :class:`~gbrom.physics.rotor.InstantConditions` also has them).

    Attributes
    ----------
    couette : float
        Λ_c [-].
    cs : float
        c_s = s_m Λ_c [-].
    edge_pressure : float
        P_edge [-].
    """

    couette: float
    cs: float
    edge_pressure: float = 1.0


@dataclass
class ProjectionContext:
    """What the Galerkin/DEIM projection of a term needs for one bearing of a group.

    Attributes
    ----------
    ops : FilmOperators
    film_test : ndarray (n_z − 2, m, r)
        Rows of the film basis V for this bearing (test functions of the film rows).
    gamma_test : ndarray (m, r_Γ)
        Rows of the mid-plane basis V_Γ for this bearing.
    trial : ndarray (n_full, nb)
        Extended trial basis V̄ of this bearing (edge | film | mid-plane columns).
    deim_rows : callable (family, function) -> ndarray (m, s)
        Rows of a family's DEIM basis for one function and this bearing.
    pairs : (ndarray, ndarray)
        Symmetric pairs (i <= j) of the reduced coordinates ψ̄_r.
    """

    ops: FilmOperators
    film_test: np.ndarray
    gamma_test: np.ndarray
    trial: np.ndarray
    deim_rows: object
    pairs: tuple[np.ndarray, np.ndarray]

    def __post_init__(self):
        self._stencil_trial: dict[str, np.ndarray] = {}

    def stencil_trial(self, name: str) -> np.ndarray:
        """(Op_name V̄) on the interior rows, shape (n_z − 2, m, nb), computed once per stencil."""
        if name not in self._stencil_trial:
            ops = self.ops
            self._stencil_trial[name] = (ops.operators[name] @ self.trial).reshape(ops.nz - 2, ops.m, -1)
        return self._stencil_trial[name]


class FilmTerm:
    """One term of the film (or mid-plane) rows of one bearing.

    Attributes
    ----------
    name : str
    family : str or None
        Coefficient family the term is linear in ("u", "v", "w", "g") or None.
    stencils : tuple of str
        Stencil operators whose fields the term reads.
    """

    name = ""
    family: str | None = None
    stencils: tuple[str, ...] = ()
    equation = "film"

    def __init__(self, ops: FilmOperators):
        self.ops = ops

    # --- full-order evaluation -------------------------------------------------------------------
    def apply(self, fields, c, cond, out=None):
        """The term on the rows of ``fields`` (added to ``out`` when given)."""
        raise NotImplementedError

    def psi_jacobian(self, fields, c, cond, a: dict) -> None:
        """Add the term's row coefficients of ∂/∂ψ̄ = Σ_S diag(a_S) Op_S to ``a``."""
        raise NotImplementedError

    def coefficient_sensitivity(self, fields, dc, cond, out) -> None:
        """Add ∂(term)/∂ε_e through the coefficients to ``out[e]`` (``dc``: (2, n_functions, m))."""

    def fields(self, psi_bar):
        """The stencil fields the term reads."""
        return self.ops.fields(psi_bar)

    # --- restricted evaluation -------------------------------------------------------------------
    def restricted(self, rows: np.ndarray) -> RestrictedTerm:
        """The term evaluated only at the given rows (flattened row indices of the term's equation).

        The restricted term reads ψ̄ only at its ``source_dofs`` (the stencils' support of the rows): the cost is
        proportional to the number of rows, not to the grid.
        """
        return RestrictedTerm(self, np.asarray(rows, dtype=np.int64))

    # --- projection ------------------------------------------------------------------------------
    def project(self, contexts: list[ProjectionContext]) -> dict[str, np.ndarray]:
        """Galerkin/DEIM projection: the reduced arrays of the term, summed over the bearings of a group (before
        the DEIM pseudo-inverse is folded in, see :meth:`fold`)."""
        raise NotImplementedError

    def fold(self, arrays: dict[str, np.ndarray], sampled_pinv: np.ndarray) -> dict[str, np.ndarray]:
        """Fold the DEIM pseudo-inverse (PᵀU)⁺ of the family into the reduced arrays: they then act on sampled
        coefficient values directly."""
        return arrays

    # --- verification ----------------------------------------------------------------------------
    def verify(self, *, seed: int = 0, step: float = 1e-6) -> float:
        """Relative error of the term's Jacobians (∂/∂ψ̄ and ∂/∂c along a random direction) against central
        finite differences at a random state; also checks the restricted evaluation against the full one.

        Returns
        -------
        float
            The largest relative error (about 1e-9 for a correct Jacobian).
        """
        ops = self.ops
        rng = np.random.default_rng(seed)
        cond = FilmConditions(couette=25.0, cs=-25.0, edge_pressure=1.0)
        psi = 2.0 + rng.random(ops.n_full)
        nfun = _FAMILY_SIZE.get(self.family, 0)
        c = 0.5 + rng.random((nfun, ops.m)) if nfun else None
        dc = rng.standard_normal((1, nfun, ops.m)) if nfun else None
        J = self.psi_jacobian_matrix(psi, c, cond).toarray()
        errors = []
        fd = np.empty_like(J)
        for i in range(ops.n_full):
            e = np.zeros(ops.n_full)
            e[i] = step
            fd[:, i] = (self._flat(psi + e, c, cond) - self._flat(psi - e, c, cond)) / (2 * step)
        errors.append(np.max(np.abs(J - fd)) / max(np.max(np.abs(J)), 1e-300))
        if nfun:
            out = np.zeros((1, *self._row_shape()))
            self.coefficient_sensitivity(self.fields(psi), dc, cond, out)
            fdc = (self._flat(psi, c + step * dc[0], cond) - self._flat(psi, c - step * dc[0], cond)) / (2 * step)
            errors.append(np.max(np.abs(out.ravel() - fdc)) / max(np.max(np.abs(fdc)), 1e-300))
        rows = rng.choice(self._flat(psi, c, cond).size, size=min(7, self._flat(psi, c, cond).size), replace=False)
        sub = self.restricted(rows)
        restricted = sub.apply(psi[sub.source_dofs], c, cond)
        full = self._flat(psi, c, cond)[rows]
        errors.append(np.max(np.abs(restricted - full)) / max(np.max(np.abs(full)), 1e-300))
        return float(max(errors))

    def psi_jacobian_matrix(self, psi_bar, c, cond) -> sp.csr_matrix:
        """∂(term)/∂ψ̄ as a sparse matrix (for checks; the models assemble all terms on one pattern)."""
        a = {name: np.zeros(self._row_shape()) for name in self._pattern_names()}
        self.psi_jacobian(self.fields(psi_bar), c, cond, a)
        return self._pattern().matrix({k: np.broadcast_to(v, self._row_shape()).ravel() for k, v in a.items()})

    def _flat(self, psi_bar, c, cond):
        return np.ravel(self.apply(self.fields(psi_bar), c, cond))

    def _row_shape(self):
        return (self.ops.nz - 2, self.ops.m)

    def _pattern(self):
        return self.ops.interior_pattern

    def _pattern_names(self):
        return STENCILS

    def stencil_operator(self, name: str) -> sp.csr_matrix:
        """The sparse stencil operator ``name`` (rows of the term's equation × ψ̄)."""
        return self.ops.operators[name]


_FAMILY_SIZE = {"u": len(LINEAR_CS_TERMS), "v": len(QUADRATIC_TERMS), "w": len(INTERFACE_TERMS) + 1, "g": 1}


class RestrictedTerm:
    """A term evaluated at selected rows only (see :meth:`FilmTerm.restricted`).

    Attributes
    ----------
    rows : ndarray of int
        The selected rows (flattened, of the term's equation).
    source_dofs : ndarray of int
        The entries of ψ̄ the rows depend on.
    """

    def __init__(self, term: FilmTerm, rows: np.ndarray):
        self.term, self.rows = term, rows
        ops = term.ops
        names = term.stencils
        sub = {k: sp.csr_matrix(term.stencil_operator(k)[rows]) for k in names}
        cols = np.unique(np.concatenate([s.indices for s in sub.values()])) if names else np.zeros(0, np.int64)
        self.source_dofs = cols
        self._ops = {k: s[:, cols] for k, s in sub.items()}
        self._nodes = rows % ops.m

    def apply(self, psi_source: np.ndarray, c, cond) -> np.ndarray:
        """The term at the selected rows from ψ̄ at ``source_dofs`` and the coefficients at all nodes."""
        fields = {k: op @ psi_source for k, op in self._ops.items()}
        cr = None if c is None else np.asarray(c)[..., self._nodes]
        return np.ravel(self.term.apply(fields, cr, cond))


# =================================================================================================
# film rows
# =================================================================================================
class CouetteTerm(FilmTerm):
    """The linear Λ term −Λ_c A ψ̄ (A = central θ-difference)."""

    name = "couette"
    stencils = (LINEAR_TERM,)

    def apply(self, fields, c, cond, out=None):
        term = -cond.couette * fields[LINEAR_TERM]
        return term if out is None else out + term

    def psi_jacobian(self, fields, c, cond, a):
        a[LINEAR_TERM] -= cond.couette

    def project(self, contexts):
        linear = 0.0
        for ctx in contexts:
            linear = linear + np.einsum("zia,zij->aj", ctx.film_test, ctx.stencil_trial(LINEAR_TERM))
        return {"linear": linear}


class GroovePumpingTerm(FilmTerm):
    """The c_s-linear groove-pumping terms c_s Σ_i u_i (C_i ψ̄)."""

    name = "groove_pumping"
    family = "u"
    stencils = LINEAR_CS_TERMS

    def apply(self, fields, c, cond, out=None):
        for i, name in enumerate(LINEAR_CS_TERMS):
            term = (cond.cs * c[i]) * fields[name]
            out = term if out is None else out + term
        return out

    def psi_jacobian(self, fields, c, cond, a):
        for i, name in enumerate(LINEAR_CS_TERMS):
            a[name] += cond.cs * c[i]

    def coefficient_sensitivity(self, fields, dc, cond, out):
        for e in range(dc.shape[0]):
            for i, name in enumerate(LINEAR_CS_TERMS):
                out[e] += (cond.cs * dc[e, i]) * fields[name]

    def project(self, contexts):
        cs = 0.0
        for ctx in contexts:
            for k, name in enumerate(LINEAR_CS_TERMS):
                OV = ctx.stencil_trial(name)
                R = np.matmul(ctx.film_test.transpose(1, 2, 0), OV.transpose(1, 0, 2))  # (m, r, nb), sum over z
                cs = cs + np.tensordot(ctx.deim_rows("u", k), R, axes=([0], [0])).transpose(1, 0, 2)
        return {"cs": cs}

    def fold(self, arrays, sampled_pinv):
        cs = np.tensordot(arrays["cs"], sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
        return {"cs": np.ascontiguousarray(cs)}


class QuadraticTerm(FilmTerm):
    """The nine quadratic terms Σ_k v_k (D_k ψ̄)(E_k ψ̄)."""

    name = "quadratic"
    family = "v"
    stencils = tuple(dict.fromkeys(x for pair in QUADRATIC_TERMS for x in pair))

    def apply(self, fields, c, cond, out=None):
        for k, (a, b) in enumerate(QUADRATIC_TERMS):
            term = c[k] * (fields[a] * fields[b])
            out = term if out is None else out + term
        return out

    def psi_jacobian(self, fields, c, cond, a):
        for k, (p, q) in enumerate(QUADRATIC_TERMS):
            a[p] += c[k] * fields[q]
            a[q] += c[k] * fields[p]

    def coefficient_sensitivity(self, fields, dc, cond, out):
        for e in range(dc.shape[0]):
            for k, (a, b) in enumerate(QUADRATIC_TERMS):
                out[e] += dc[e, k] * (fields[a] * fields[b])

    def project(self, contexts):
        quad = 0.0
        for ctx in contexts:
            iu, ju = ctx.pairs
            off = iu != ju
            nint, m, r = ctx.film_test.shape
            # Σ_z V[z,i,a] Y[z,i,j] Z[z,i,k] as a batched product over the circumferential nodes i
            VT = np.ascontiguousarray(ctx.film_test.transpose(1, 0, 2))  # (m, nint, r)
            for k, (dname, ename) in enumerate(QUADRATIC_TERMS):
                Y = np.ascontiguousarray(ctx.stencil_trial(dname).transpose(1, 0, 2))  # (m, nint, nb)
                Z = np.ascontiguousarray(ctx.stencil_trial(ename).transpose(1, 0, 2))
                nb = Y.shape[2]
                VY = (VT[:, :, :, None] * Y[:, :, None, :]).reshape(m, nint, r * nb)
                R = np.matmul(VY.transpose(0, 2, 1), Z).reshape(m, r, nb, nb)
                Rp = R[:, :, iu, ju]
                Rp[:, :, off] += R[:, :, ju[off], iu[off]]  # symmetric pairs: both orderings on i < j
                quad = quad + np.tensordot(ctx.deim_rows("v", k), Rp, axes=([0], [0])).transpose(1, 0, 2)
        return {"quadratic": quad}

    def fold(self, arrays, sampled_pinv):
        quad = np.tensordot(arrays["quadratic"], sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
        return {"quadratic": np.ascontiguousarray(quad)}


# =================================================================================================
# mid-plane row and force
# =================================================================================================
class InterfaceTerm(FilmTerm):
    """The mid-plane condition Σ_l w_l (Γ_l ψ̄) − c_s w_0 (linear in ψ̄; w_0 is the c_s source)."""

    name = "interface"
    family = "w"
    stencils = INTERFACE_TERMS
    equation = "gamma"

    def fields(self, psi_bar):
        return self.ops.interface_fields(psi_bar)

    def apply(self, fields, c, cond, out=None):
        term = -cond.cs * c[0]
        for l, name in enumerate(INTERFACE_TERMS):
            term = term + c[l + 1] * fields[name]
        return term if out is None else out + term

    def psi_jacobian(self, fields, c, cond, a):
        for l, name in enumerate(INTERFACE_TERMS):
            a[name] += c[l + 1]

    def coefficient_sensitivity(self, fields, dc, cond, out):
        out += self.apply(fields, dc.transpose(1, 0, 2), cond)

    def project(self, contexts):
        interface, source = 0.0, 0.0
        for ctx in contexts:
            for l, name in enumerate(INTERFACE_TERMS):
                GV = ctx.ops.operators[name] @ ctx.trial  # (m, nb)
                interface = interface + np.einsum("il,ia,ij->alj", ctx.deim_rows("w", l + 1), ctx.gamma_test, GV)
            source = source + ctx.gamma_test.T @ ctx.deim_rows("w", 0)
        return {"interface": interface, "interface_source": source}

    def fold(self, arrays, sampled_pinv):
        interface = np.tensordot(arrays["interface"], sampled_pinv, axes=([1], [0])).transpose(0, 2, 1)
        return {"interface": interface, "interface_source": arrays["interface_source"] @ sampled_pinv}

    def _row_shape(self):
        return (self.ops.m,)

    def _pattern(self):
        return self.ops.interface_pattern

    def _pattern_names(self):
        return INTERFACE_TERMS


class ForceTerm(FilmTerm):
    """The bearing force F̄ = −2 Σ_{j>=1} W_j (g ψ̄_j − P_edge)(cos θ, sin θ) (trapezoidal quadrature; the edge row
    carries P = P_edge and adds nothing)."""

    name = "force"
    family = "g"
    equation = "force"

    def __init__(self, ops: FilmOperators):
        super().__init__(ops)
        self.weights = ops.force_weights()[1:]  # rows j >= 1, (n_z − 1, m)

    def fields(self, psi_bar):
        return {"psi": psi_bar.reshape(self.ops.nz, self.ops.m)[1:]}

    def apply(self, fields, c, cond, out=None):
        ops = self.ops
        WP = self.weights * (fields["psi"] * c[0] - cond.edge_pressure)
        term = np.array([-2.0 * np.sum(WP @ ops.cos_theta), -2.0 * np.sum(WP @ ops.sin_theta)])
        return term if out is None else out + term

    def apply_states(self, psi_rows: np.ndarray, g: np.ndarray, edge_pressure: np.ndarray) -> np.ndarray:
        """The force for many states at once: ψ̄ rows j >= 1 (k, n_z − 1, m), g (k, m), P_edge (k,) -> (k, 2)."""
        WP = (psi_rows * g[:, None, :] - edge_pressure[:, None, None]) * self.weights
        ops = self.ops
        return np.stack(
            [-2.0 * np.einsum("kji,i->k", WP, ops.cos_theta), -2.0 * np.einsum("kji,i->k", WP, ops.sin_theta)], 1
        )

    def psi_jacobian_rows(self, c) -> tuple[np.ndarray, np.ndarray]:
        """(∂F̄_x/∂ψ̄_j, ∂F̄_y/∂ψ̄_j) on the rows j >= 1, each flattened ((n_z − 1) m,)."""
        Wg = self.weights * c[0]
        return (-2.0 * Wg * self.ops.cos_theta).ravel(), (-2.0 * Wg * self.ops.sin_theta).ravel()

    def coefficient_sensitivity(self, fields, dc, cond, out):
        """Add ∂F̄/∂ε_e through g to ``out[:, e]`` (out: (2 forces, 2 eccentricities))."""
        Wp = self.weights * fields["psi"]
        for e in range(dc.shape[0]):
            out[0, e] += -2.0 * np.sum(Wp @ (dc[e, 0] * self.ops.cos_theta))
            out[1, e] += -2.0 * np.sum(Wp @ (dc[e, 0] * self.ops.sin_theta))

    def project(self, contexts):
        forces = []
        for ctx in contexts:
            ops = ctx.ops
            Ug = ctx.deim_rows("g", 0)  # (m, s_g)
            Vf = ctx.trial.reshape(ops.nz, ops.m, -1)[1:]  # rows j >= 1
            colsum = np.einsum("ji,jia->ia", self.weights, Vf)  # (m, nb)
            forces.append(-2.0 * np.einsum("i,il,ia->la", ops.cos_theta, Ug, colsum))
            forces.append(-2.0 * np.einsum("i,il,ia->la", ops.sin_theta, Ug, colsum))
        return {"force": np.stack(forces)}

    def fold(self, arrays, sampled_pinv):
        return {"force": np.einsum("flj,ls->fsj", arrays["force"], sampled_pinv)}

    def restricted(self, rows):
        raise NotImplementedError("the force is a quadrature over all rows: it is projected, not restricted")

    def verify(self, *, seed: int = 0, step: float = 1e-6) -> float:
        ops = self.ops
        rng = np.random.default_rng(seed)
        cond = FilmConditions(couette=25.0, cs=-25.0, edge_pressure=1.3)
        psi = 2.0 + rng.random(ops.n_full)
        g = 0.5 + rng.random((1, ops.m))
        dx, dy = self.psi_jacobian_rows(g)
        J = np.zeros((2, ops.n_full))
        J[0, ops.m :], J[1, ops.m :] = dx, dy
        fd = np.empty_like(J)
        for i in range(ops.n_full):
            e = np.zeros(ops.n_full)
            e[i] = step
            fd[:, i] = (self._flat(psi + e, g, cond) - self._flat(psi - e, g, cond)) / (2 * step)
        err = np.max(np.abs(J - fd)) / np.max(np.abs(J))
        dg = rng.standard_normal((1, 1, ops.m))
        out = np.zeros((2, 1))
        self.coefficient_sensitivity(self.fields(psi), dg, cond, out)
        fdc = (self._flat(psi, g + step * dg[0], cond) - self._flat(psi, g - step * dg[0], cond)) / (2 * step)
        err_c = np.max(np.abs(out[:, 0] - fdc)) / np.max(np.abs(fdc))
        many = self.apply_states(psi.reshape(ops.nz, ops.m)[None, 1:], g, np.array([cond.edge_pressure]))[0]
        err_b = np.max(np.abs(many - self._flat(psi, g, cond))) / np.max(np.abs(many))
        return float(max(err, err_c, err_b))


def film_terms(ops: FilmOperators) -> tuple[tuple[FilmTerm, ...], InterfaceTerm, ForceTerm]:
    """The terms of one bearing: film rows (Couette, groove pumping, quadratic, in the order they are summed),
    the mid-plane row and the force."""
    return (CouetteTerm(ops), GroovePumpingTerm(ops), QuadraticTerm(ops)), InterfaceTerm(ops), ForceTerm(ops)
