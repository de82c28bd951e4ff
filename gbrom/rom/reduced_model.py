"""Hyper-reduced model (h-ROM): POD-Galerkin projection of the films plus DEIM of the coefficient functions.

Offline (paper §3.2-3.3). Snapshots of one FOM run give POD bases V (film states ψ of the bearings of a group,
rank r), V_Γ (mid-plane states, rank r_Γ) and DEIM bases with sample indices for the coefficient families of
the circumferential clearance: f_v (edge values), u (3 linear c_s terms), v (9 quadratic terms), w (4
mid-plane coefficients) and g = 1/f_v (pressures in the forces). The extended reduced vector of a group is

    ψ̄_r = [P_edge c_fv ; a ; b],     Ψ̄ ≈ V̄ ψ̄_r

(c_fv the DEIM coefficients of f_v, a and b the film and mid-plane coordinates). Projecting eq. (6) with Vᵀ
gives the paper's eq. (7):

    σ a' = −Λ_c A_r ψ̄_r + c_s F_r (u_s ⊗ ψ̄_r) + G_r (v_s ⊗ ψ̄_r ⊗ ψ̄_r)
    0    = K_r (w_s ⊗ ψ̄_r) − c_s S_r w_s
    F̄    = Q_r (g_s ⊗ ψ̄_r)

where u_s, v_s, w_s, g_s are the coefficient functions sampled at the DEIM indices only; the DEIM
pseudo-inverses (PᵀU)⁺ are folded into the operators offline. G_r is stored on the symmetric pairs
(i <= j) of ψ̄_r, so each evaluation is one BLAS matrix-vector product.

Offline assembly never forms a grid-sized Kronecker product: because every coefficient is constant along z,
the sum over grid rows is split into a sum over z for each circumferential node (a batched matrix product of
rank-sized factors) followed by a contraction with the DEIM basis over the nodes.

Online, the arrays' shapes depend only on the ranks (:meth:`HyperReducedModel.online_shapes`): the cost is
independent of the grid.

The bearings are grouped: ``coupling="joint"`` (the paper) uses one basis for both bearings,
``coupling="per-bearing"`` a block-diagonal basis (one group per bearing, cheaper quadratic terms).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.transient import TransientModel
from ..numerics.integrate import StepRejected
from ..parameters import RotorBearingParameters
from ..physics.clearance import bearing_eccentricity_jacobian, ridge_film_thickness
from ..physics.film_coefficients import NGTGeometry, film_coefficients, mean_film
from ..physics.rotor import RotorModel
from ..state import StateLayout
from .bases import FAMILIES

__all__ = ["HyperReducedModel", "ReducedGroup"]

_MIN_TRIAL_FILM = 1e-6


@dataclass
class ReducedGroup:
    """Online arrays of one group; every shape depends on the ranks only.

    Attributes
    ----------
    bearings : tuple of int
    r, r_gamma, m_fv : int
        Film rank, mid-plane rank, number of edge (f_v) DEIM modes.
    edge : ndarray (m_fv, s_fv)
        (PᵀU_fv)⁺: edge coefficients c_fv from sampled f_v.
    linear : ndarray (r, nb)
        A_r = Vᵀ A V̄ (nb = m_fv + r + r_Γ).
    cs : ndarray (r, s_u, nb)
        F_r with the DEIM pseudo-inverse of u folded in.
    quadratic : ndarray (r, s_v, n_pairs)
        G_r on the symmetric pairs of ψ̄_r (off-diagonal pairs carry both orderings).
    interface : ndarray (r_Γ, s_w, nb)
        K_r.
    interface_source : ndarray (r_Γ, s_w)
        S_r.
    force : ndarray (2·len(bearings), s_g, nb)
        Q_r: (F̄_x, F̄_y) of each bearing of the group.
    samples : dict[str, tuple[ndarray, ndarray, ndarray]]
        Per family: (function index, bearing, circumferential node) of each DEIM sample.
    """

    bearings: tuple[int, ...]
    r: int
    r_gamma: int
    m_fv: int
    edge: np.ndarray
    linear: np.ndarray
    cs: np.ndarray
    quadratic: np.ndarray
    interface: np.ndarray
    interface_source: np.ndarray
    force: np.ndarray
    samples: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    psi_scale: float = 1.0

    @property
    def nb(self) -> int:
        return self.m_fv + self.r + self.r_gamma

    def arrays(self) -> dict[str, np.ndarray]:
        """The online arrays by name (for saving and for shape checks)."""
        out = {
            "edge": self.edge,
            "linear": self.linear,
            "cs": self.cs,
            "quadratic": self.quadratic,
            "interface": self.interface,
            "interface_source": self.interface_source,
            "force": self.force,
            "psi_scale": np.array(self.psi_scale),
        }
        for k, (f, b, i) in self.samples.items():
            out[f"samples_{k}"] = np.stack([f, b, i])
        return out

    @classmethod
    def from_arrays(cls, bearings, arrays: dict[str, np.ndarray]) -> ReducedGroup:
        edge = np.asarray(arrays["edge"])
        linear = np.asarray(arrays["linear"])
        interface = np.asarray(arrays["interface"])
        samples = {k: tuple(np.asarray(arrays[f"samples_{k}"], dtype=np.int64)) for k in FAMILIES}
        r = linear.shape[0]
        r_gamma = interface.shape[0]
        return cls(
            tuple(int(b) for b in bearings),
            r,
            r_gamma,
            edge.shape[0],
            edge,
            linear,
            np.asarray(arrays["cs"]),
            np.asarray(arrays["quadratic"]),
            interface,
            np.asarray(arrays["interface_source"]),
            np.asarray(arrays["force"]),
            samples,
            float(arrays.get("psi_scale", 1.0)),
        )


def pair_indices(nb: int) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric pairs (i <= j) of the extended reduced vector ψ̄_r of length nb: the quadratic term's columns."""
    iu, ju = np.triu_indices(nb)
    return iu, ju


class _Sampler:
    """Evaluates all sampled coefficient values with one call of the coefficient functions."""

    def __init__(self, groups: list[ReducedGroup], n_theta_distinct: int):
        m = n_theta_distinct
        keys = []
        for g in groups:
            for name in FAMILIES:
                _, b, i = g.samples[name]
                keys.append((b - 1) * m + i)
        keys = np.unique(np.concatenate(keys))
        self.bearing = keys // m  # 0-based
        node = keys % m
        self.theta = node * (2.0 * math.pi / m)
        self.cos_sin = (np.cos(self.theta), np.sin(self.theta))
        self.select = []
        for g in groups:
            sel = {}
            for name in FAMILIES:
                f, b, i = g.samples[name]
                pos = np.searchsorted(keys, (b - 1) * m + i)
                sel[name] = (f, pos, b - 1)
            self.select.append(sel)


class HyperReducedModel(TransientModel):
    """Online hyper-reduced model of the rotor on two HGJBs.

    Parameters
    ----------
    params : RotorBearingParameters
        Physical parameters (must match the FOM the operators were built from).
    n_theta : int
        Circumferential nodes of the training grid including the periodic duplicate (fixes the node angles of the
        DEIM samples); the online cost does not depend on it.
    groups : list of ReducedGroup
        Online operators (one group for ``coupling="joint"``, two for ``"per-bearing"``).
    info : dict, optional
        Offline diagnostics (training point, singular values, assembly time).
    reconstruction : dict, optional
        Bases needed to reconstruct full pressure fields (offline use only).
    """

    kind = "h-ROM"

    def __init__(
        self,
        params: RotorBearingParameters,
        n_theta: int,
        groups: list[ReducedGroup],
        info: dict | None = None,
        reconstruction: dict | None = None,
    ):
        self.params = params
        self.n_theta = int(n_theta)
        self.groups = list(groups)
        self.info = dict(info or {})
        self.reconstruction = reconstruction
        self.geometry = NGTGeometry.from_parameters(params)
        self.layout = StateLayout.reduced([g.r for g in self.groups], [g.r_gamma for g in self.groups])
        self._film_slices, self._gamma_slices = self.layout.group_films, self.layout.group_gammas
        self._sampler = _Sampler(self.groups, self.n_theta - 1)
        self._pairs = [pair_indices(g.nb) for g in self.groups]
        self._E = bearing_eccentricity_jacobian(*self.arms)
        self._force_rows = []
        for g in self.groups:
            rows = []
            for b in g.bearings:
                rows += [2 * (b - 1), 2 * (b - 1) + 1]
            self._force_rows.append(np.array(rows))
        # flattened operators for single BLAS calls
        # Operators flattened so that each term is two small matrix-vector products, ψ̄_r first, then the
        # sampled coefficients: no outer product is ever formed online.
        self._cs2 = [np.ascontiguousarray(g.cs.transpose(0, 1, 2).reshape(-1, g.nb)) for g in self.groups]
        self._quad2 = [np.ascontiguousarray(g.quadratic.reshape(-1, g.quadratic.shape[2])) for g in self.groups]
        self._if2 = [np.ascontiguousarray(g.interface.reshape(-1, g.nb)) for g in self.groups]
        self._force2 = [np.ascontiguousarray(g.force.reshape(-1, g.nb)) for g in self.groups]
        self._pair_flat = [iu * g.nb + ju for g, (iu, ju) in zip(self.groups, self._pairs, strict=True)]
        nu = self._sampler.theta.size
        self._flat = []
        for sel in self._sampler.select:
            self._flat.append({name: (f * nu + pos) for name, (f, pos, _b) in sel.items()})
        self._build_stacked()

    # ---------------------------------------------------------------------------------------------
    def online_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of every array used online (grid-independent by construction)."""
        out = {}
        for k, g in enumerate(self.groups):
            for name, arr in g.arrays().items():
                out[f"group{k}.{name}"] = tuple(arr.shape)
        return out

    def integrator_options(self) -> dict:
        return {}

    def tolerances(self, rtol: float, atol: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-component integrator tolerances that reproduce the FOM's error norm.

        The FOM measures the local error in the RMS norm over its N differential unknowns with scales
        atol + rtol|y_i|; its nodal values ψ_i have scale ≈ rtol ψ_rms. For orthonormal V, ||δψ|| = ||δa||, so the
        same norm, written in the n reduced differential coordinates, has scale c·rtol·ψ_rms on the film
        coordinates (no relative part: a dominant mode of large amplitude must not loosen its own tolerance) and
        c·(atol + rtol|y|) on the rotor states, with c = sqrt(N/n). Both models thus integrate to the same
        accuracy criterion (a per-coordinate criterion made the h-ROM take 1.6-2.4 times the FOM's steps).
        """
        n_rom = int(self.layout.differential_mask().sum())
        n_fom = int(self.info.get("fom_differential_size", n_rom))
        c = math.sqrt(n_fom / n_rom)
        rt = np.full(self.layout.size, c * rtol)
        at = np.full(self.layout.size, c * atol)
        for k, g in enumerate(self.groups):
            for sl in (self._film_slices[k], self._gamma_slices[k]):
                rt[sl] = 0.0
                at[sl] = c * rtol * g.psi_scale
        return rt, at

    # ---------------------------------------------------------------------------------------------
    def _sample(self, q, cond, derivatives):
        ecc = self.bearing_eccentricities(q)
        s = self._sampler
        co = film_coefficients(
            s.theta, ecc[s.bearing, 0], ecc[s.bearing, 1], cond.growth_ratio, self.geometry, derivatives, s.cos_sin
        )
        if not np.all(co.H > _MIN_TRIAL_FILM):
            raise StepRejected("non-positive film thickness in a trial state")
        return ecc, co

    @staticmethod
    def _values(co, sel):
        f, pos, _ = sel["f_v"]
        out = {"f_v": co.f_v[pos], "g": co.g[sel["g"][1]]}
        for name in ("u", "v", "w"):
            f, pos, _ = sel[name]
            out[name] = getattr(co, name)[f, pos]
        return out

    def _derivatives(self, co, sel):
        """d(sampled values)/dq, shape (s, 4) per family."""
        E = self._E
        out = {}
        for name in FAMILIES:
            f, pos, b = sel[name]
            if name == "f_v":
                d = co.d_f_v[:, pos]
            elif name == "g":
                d = co.d_g[:, pos]
            else:
                d = getattr(co, "d_" + name)[:, f, pos]  # (2, s)
            out[name] = d[0][:, None] * E[2 * b] + d[1][:, None] * E[2 * b + 1]
        return out

    def _psi_bar(self, g: ReducedGroup, vals, y, k, cond):
        e = cond.edge_pressure * (g.edge @ vals["f_v"])
        return np.concatenate([e, y[self._film_slices[k]], y[self._gamma_slices[k]]])

    def _evaluate(self, tau, y, rotor, derivatives):
        cond = rotor.conditions(tau)
        ecc, co = self._sample(y[StateLayout.position], cond, derivatives)
        return cond, ecc, co

    def _build_stacked(self) -> None:
        """Batched operators when every group has the same shapes (per-bearing coupling): one BLAS call per
        term for both bearings instead of a Python loop over the groups."""
        self._stacked = None
        g0 = self.groups[0]
        if len(self.groups) < 2 or any(g.arrays().keys() != g0.arrays().keys() for g in self.groups):
            return
        if any(
            any(a.shape != b.shape for a, b in zip(g.arrays().values(), g0.arrays().values(), strict=True))
            for g in self.groups
        ):
            return
        G = len(self.groups)
        st = {
            "edge": np.stack([g.edge for g in self.groups]),
            "linear": np.stack([g.linear for g in self.groups]),
            "cs": np.stack(self._cs2),
            "quad": np.stack(self._quad2),
            "interface": np.stack(self._if2),
            "source": np.stack([g.interface_source for g in self.groups]),
            "force": np.stack(self._force2),
            "flat": {name: np.stack([fl[name] for fl in self._flat]) for name in FAMILIES},
            "G": G,
            "r": g0.r,
            "rg": g0.r_gamma,
            "m_fv": g0.m_fv,
            "nb": g0.nb,
            "s_g": g0.force.shape[1],
            "film": slice(self._film_slices[0].start, self._film_slices[-1].stop),
            "gamma": slice(self._gamma_slices[0].start, self._gamma_slices[-1].stop),
            "force_rows": np.concatenate(self._force_rows),
            "pair_flat": self._pair_flat[0],
        }
        contiguous = all(
            self._film_slices[k].start == self._film_slices[k - 1].stop
            and self._gamma_slices[k].start == self._gamma_slices[k - 1].stop
            for k in range(1, G)
        )
        if contiguous:
            self._stacked = st

    def _rhs_stacked(self, cond, co, y, f) -> np.ndarray:
        st = self._stacked
        G, r, rg, m_fv, nb = st["G"], st["r"], st["rg"], st["m_fv"], st["nb"]
        fl = st["flat"]
        PB = np.empty((G, nb))
        PB[:, :m_fv] = np.matmul(st["edge"], co.f_v.take(fl["f_v"])[:, :, None])[:, :, 0] * cond.edge_pressure
        PB[:, m_fv : m_fv + r] = y[st["film"]].reshape(G, r)
        PB[:, m_fv + r :] = y[st["gamma"]].reshape(G, rg)
        pairs = (PB[:, :, None] * PB[:, None, :]).reshape(G, nb * nb).take(st["pair_flat"], axis=1)
        v_s = co.v.ravel().take(fl["v"])
        u_s = co.u.ravel().take(fl["u"])
        w_s = co.w.ravel().take(fl["w"])
        film = np.matmul(np.matmul(st["quad"], pairs[:, :, None]).reshape(G, r, -1), v_s[:, :, None])[:, :, 0]
        film += cond.cs * np.matmul(np.matmul(st["cs"], PB[:, :, None]).reshape(G, r, -1), u_s[:, :, None])[:, :, 0]
        film -= cond.couette * np.matmul(st["linear"], PB[:, :, None])[:, :, 0]
        f[st["film"]] = film.ravel()
        gam = np.matmul(np.matmul(st["interface"], PB[:, :, None]).reshape(G, rg, -1), w_s[:, :, None])[:, :, 0]
        gam -= cond.cs * np.matmul(st["source"], w_s[:, :, None])[:, :, 0]
        f[st["gamma"]] = gam.ravel()
        g_s = co.g.take(fl["g"])
        frc = np.matmul(np.matmul(st["force"], PB[:, :, None]).reshape(G, -1, st["s_g"]), g_s[:, :, None])[:, :, 0]
        forces = np.zeros(4)
        forces[st["force_rows"]] = frc.ravel()
        return forces

    def rhs(self, tau: float, y: np.ndarray, rotor: RotorModel) -> np.ndarray:
        """Reduced right-hand side f_r(τ, y_r) of M_r y_r' = f_r."""
        cond, _ecc, co = self._evaluate(tau, y, rotor, False)
        L = self.layout
        if self._stacked is not None:
            f = np.empty(L.size)
            forces = self._rhs_stacked(cond, co, y, f)
            f[StateLayout.position] = y[StateLayout.velocity]
            f[StateLayout.velocity] = rotor.generalized_forces(
                y[StateLayout.velocity], y[StateLayout.angle], forces, cond
            )
            f[StateLayout.angle] = cond.speed_ratio
            return f
        f = np.empty(L.size)
        forces = np.zeros(4)
        u_all, v_all, w_all = co.u.ravel(), co.v.ravel(), co.w.ravel()
        for k, g in enumerate(self.groups):
            fl = self._flat[k]
            pb = np.empty(g.nb)
            pb[: g.m_fv] = cond.edge_pressure * (g.edge @ co.f_v.take(fl["f_v"]))
            pb[g.m_fv : g.m_fv + g.r] = y[self._film_slices[k]]
            pb[g.m_fv + g.r :] = y[self._gamma_slices[k]]
            pairs = np.multiply.outer(pb, pb).ravel().take(self._pair_flat[k])
            film = (self._quad2[k] @ pairs).reshape(g.r, -1) @ v_all.take(fl["v"])
            film += (cond.cs * (self._cs2[k] @ pb)).reshape(g.r, -1) @ u_all.take(fl["u"])
            film -= cond.couette * (g.linear @ pb)
            f[self._film_slices[k]] = film
            w_s = w_all.take(fl["w"])
            f[self._gamma_slices[k]] = (self._if2[k] @ pb).reshape(g.r_gamma, -1) @ w_s - cond.cs * (
                g.interface_source @ w_s
            )
            forces[self._force_rows[k]] += (self._force2[k] @ pb).reshape(-1, g.force.shape[1]) @ co.g.take(fl["g"])
        f[StateLayout.position] = y[StateLayout.velocity]
        f[StateLayout.velocity] = rotor.generalized_forces(y[StateLayout.velocity], y[StateLayout.angle], forces, cond)
        f[StateLayout.angle] = cond.speed_ratio
        return f

    def bearing_forces(self, tau, y, rotor) -> np.ndarray:
        """Nondimensional aerodynamic forces [F̄x¹, F̄y¹, F̄x², F̄y²]."""
        cond, _ecc, co = self._evaluate(tau, y, rotor, False)
        forces = np.zeros(4)
        for k, g in enumerate(self.groups):
            vals = self._values(co, self._sampler.select[k])
            pb = self._psi_bar(g, vals, y, k, cond)
            forces[self._force_rows[k]] += (self._force2[k] @ pb).reshape(-1, g.force.shape[1]) @ vals["g"]
        return forces

    def jacobian(self, tau: float, y: np.ndarray, rotor: RotorModel) -> np.ndarray:
        """Analytic dense Jacobian ∂f_r/∂y_r (reduced coordinates and rotor states)."""
        cond, _ecc, co = self._evaluate(tau, y, rotor, True)
        L = self.layout
        N = L.size
        J = np.zeros((N, N))
        dF = np.zeros((4, N))  # d forces / d y
        for k, g in enumerate(self.groups):
            sel = self._sampler.select[k]
            vals = self._values(co, sel)
            dvals = self._derivatives(co, sel)
            pb = self._psi_bar(g, vals, y, k, cond)
            nb, r, rg = g.nb, g.r, g.r_gamma
            iu, ju = self._pairs[k]
            cols = np.r_[
                np.arange(self._film_slices[k].start, self._film_slices[k].stop),
                np.arange(self._gamma_slices[k].start, self._gamma_slices[k].stop),
            ]
            de_dq = cond.edge_pressure * (g.edge @ dvals["f_v"])  # (m_fv, 4)
            fr = self._film_slices[k]
            gr = self._gamma_slices[k]
            # film rows: d/dψ̄
            Fu = np.tensordot(g.cs, vals["u"], axes=([1], [0]))  # (r, nb)
            Gv = np.tensordot(g.quadratic, vals["v"], axes=([1], [0]))  # (r, n_pairs)
            Msym = np.zeros((r, nb, nb))
            Msym[:, iu, ju] = Gv
            Msym[:, ju, iu] += Gv
            Jpsi = -cond.couette * g.linear + cond.cs * Fu + Msym @ pb  # (∂/∂ψ_i of Σ_p G_p ψ_i ψ_j)
            # film rows: d/dq through the sampled coefficients and the edge
            Ju_q = cond.cs * (np.tensordot(g.cs, pb, axes=([2], [0])) @ dvals["u"])  # (r, 4)
            Jv_q = np.tensordot(g.quadratic, pb[iu] * pb[ju], axes=([2], [0])) @ dvals["v"]
            J[fr, 0:4] = Ju_q + Jv_q + Jpsi[:, : g.m_fv] @ de_dq
            J[fr, cols] = Jpsi[:, g.m_fv :]
            # mid-plane rows
            Kw = np.tensordot(g.interface, vals["w"], axes=([1], [0]))  # (rg, nb)
            Kq = (np.tensordot(g.interface, pb, axes=([2], [0])) - cond.cs * g.interface_source) @ dvals["w"]
            J[gr, 0:4] = Kq + Kw[:, : g.m_fv] @ de_dq
            J[gr, cols] = Kw[:, g.m_fv :]
            # forces
            Qg = np.tensordot(g.force, vals["g"], axes=([1], [0]))  # (nf, nb)
            Qq = np.einsum("fsj,j->fs", g.force, pb) @ dvals["g"]  # (nf, 4)
            rows = self._force_rows[k]
            dF[rows, 0:4] += Qq + Qg[:, : g.m_fv] @ de_dq
            dF[np.ix_(rows, cols)] += Qg[:, g.m_fv :]
            del nb, rg
        T = rotor.T
        J[StateLayout.velocity, :] = T @ dF
        J[StateLayout.velocity, StateLayout.velocity] += rotor.gyroscopic_matrix(cond)
        J[StateLayout.velocity, StateLayout.angle] += rotor.angle_derivative(y[StateLayout.angle], cond)
        J[StateLayout.position, StateLayout.velocity] = np.eye(4)
        return J

    # ---------------------------------------------------------------------------------------------
    def project_state(self, fom_state: np.ndarray) -> np.ndarray:
        """Galerkin projection of a full-order state onto the reduced coordinates (rotor block copied)."""
        if self.reconstruction is None:
            raise ParameterError("this model carries no bases for projection; use reduced_state_from()")
        y = np.zeros(self.layout.size)
        y[StateLayout.rotor] = fom_state[StateLayout.rotor]
        film, gamma = self.reconstruction["film_slices"], self.reconstruction["gamma_slices"]
        for k, g in enumerate(self.groups):
            V, VG = self.reconstruction["film"][k], self.reconstruction["gamma"][k]
            psi = np.concatenate([fom_state[film[b]] for b in g.bearings])
            psig = np.concatenate([fom_state[gamma[b]] for b in g.bearings])
            y[self._film_slices[k]] = V.T @ psi
            y[self._gamma_slices[k]] = VG.T @ psig
        return y

    def consistent_gamma(self, tau: float, y: np.ndarray, rotor: RotorModel) -> np.ndarray:
        """Solve the (linear) reduced mid-plane equations for the mid-plane coordinates."""
        y = np.array(y, dtype=float)
        J = self.jacobian(tau, y, rotor)
        f = self.rhs(tau, y, rotor)
        gs = self.layout.gammas
        y[gs] -= np.linalg.solve(J[gs, gs], f[gs])
        return y

    steady_newton_name = "reduced steady-state Newton"

    def steady_initial_guess(self, rotor: RotorModel) -> np.ndarray:
        """The reduced image of the training point's concentric state starts the steady Newton."""
        if "concentric_state" not in self.info:
            raise ParameterError("no initial state for the reduced steady state")
        return np.array(self.info["concentric_state"], dtype=float)

    def _forces_closed_form(self, y, cond) -> np.ndarray | None:
        """Bearing forces [F̄x¹, F̄y¹, F̄x², F̄y²] with g and f_v in closed form at their sampled nodes (no
        coefficient functions; batched groups only, else None)."""
        st = self._stacked
        if st is None:
            return None
        ecc = self.bearing_eccentricities(y[StateLayout.position])
        s = self._sampler
        fl = st["flat"]
        fv = mean_film(
            ridge_film_thickness(ecc[s.bearing, 0], ecc[s.bearing, 1], cond.growth_ratio, s.cos_sin), self.geometry
        )
        G, r, m_fv, nb = st["G"], st["r"], st["m_fv"], st["nb"]
        PB = np.empty((G, nb))
        PB[:, :m_fv] = np.matmul(st["edge"], fv.take(fl["f_v"])[:, :, None])[:, :, 0] * cond.edge_pressure
        PB[:, m_fv : m_fv + r] = y[st["film"]].reshape(G, r)
        PB[:, m_fv + r :] = y[st["gamma"]].reshape(G, st["rg"])
        g_s = 1.0 / fv.take(fl["g"])
        frc = np.matmul(np.matmul(st["force"], PB[:, :, None]).reshape(G, -1, st["s_g"]), g_s[:, :, None])[:, :, 0]
        forces = np.zeros(4)
        forces[st["force_rows"]] = frc.ravel()
        return forces

    def outputs(self, tau, y, rotor, store_pressure=False) -> dict:
        if not store_pressure:  # g and f_v in closed form at the sampled nodes: no coefficient functions needed
            cond = rotor.conditions(tau)
            forces = self._forces_closed_form(y, cond)
            if forces is None:
                out = self.outputs_batch(np.array([tau]), np.asarray(y)[None, :], rotor)
                return {k: v[0] for k, v in out.items()}
            ecc = self.bearing_eccentricities(y[StateLayout.position])
            return {
                "eccentricity": ecc,
                "force": forces.reshape(2, 2) * rotor.groups.force_scale,
                "min_film": (1.0 - cond.growth_ratio - np.hypot(ecc[:, 0], ecc[:, 1])) * self.params.ridge_clearance,
            }
        cond = rotor.conditions(tau)
        forces = self.bearing_forces(tau, y, rotor)
        ecc = self.bearing_eccentricities(y[StateLayout.position])
        out = {
            "eccentricity": ecc,
            "force": forces.reshape(2, 2) * rotor.groups.force_scale,
            "min_film": (1.0 - cond.growth_ratio - np.hypot(ecc[:, 0], ecc[:, 1])) * self.params.ridge_clearance,
        }
        if store_pressure:
            out["pressure"] = self.reconstruct_pressure(tau, y, rotor) * rotor.groups.reference_pressure
        return out

    def outputs_batch(self, taus, states, rotor, store_pressure=False) -> dict:
        """Vectorised :meth:`outputs` for many reduced states (rows of ``states``)."""
        taus = np.asarray(taus, dtype=float)
        k = taus.size
        conds = [rotor.conditions(t) for t in taus]
        rg = np.array([c.growth_ratio for c in conds])
        pe = np.array([c.edge_pressure for c in conds])
        ecc = self.bearing_eccentricities(states[:, StateLayout.position].T).transpose(2, 0, 1)  # (k, 2, 2)
        s = self._sampler
        H = ridge_film_thickness(ecc[:, s.bearing, 0], ecc[:, s.bearing, 1], rg[:, None], s.cos_sin)
        if np.any(H <= _MIN_TRIAL_FILM):
            raise ParameterError("an output state has a non-positive film thickness")
        fv = mean_film(H, self.geometry)
        forces = np.zeros((k, 4))
        for j, g in enumerate(self.groups):
            sel = s.select[j]
            e = pe[:, None] * (fv[:, sel["f_v"][1]] @ g.edge.T)
            pb = np.concatenate([e, states[:, self._film_slices[j]], states[:, self._gamma_slices[j]]], axis=1)
            gs = 1.0 / fv[:, sel["g"][1]]
            forces[:, self._force_rows[j]] += np.einsum("fsj,ks,kj->kf", g.force, gs, pb)
        out = {
            "eccentricity": ecc,
            "force": forces.reshape(k, 2, 2) * rotor.groups.force_scale,
            "min_film": (1.0 - rg[:, None] - np.hypot(ecc[:, :, 0], ecc[:, :, 1])) * self.params.ridge_clearance,
        }
        if store_pressure:
            out["pressure"] = np.stack(
                [self.reconstruct_pressure(t, y, rotor) for t, y in zip(taus, states, strict=True)]
            )
            out["pressure"] *= rotor.groups.reference_pressure
        return out

    def reconstruct_pressure(self, tau, y, rotor) -> np.ndarray:
        """Full nondimensional pressure fields (2, n_z, m) reconstructed from the reduced state (offline only)."""
        if self.reconstruction is None:
            raise ParameterError("this model carries no bases for reconstruction")
        rec = self.reconstruction
        ops = rec["operators"]
        cond = rotor.conditions(tau)
        ecc = self.bearing_eccentricities(y[StateLayout.position])
        m, nz, n = ops.m, ops.nz, ops.n
        P = np.zeros((2, nz, m))
        for k, g in enumerate(self.groups):
            psi = rec["film"][k] @ y[self._film_slices[k]]
            psig = rec["gamma"][k] @ y[self._gamma_slices[k]]
            for pos, b in enumerate(g.bearings):
                co = film_coefficients(ops.theta, ecc[b - 1, 0], ecc[b - 1, 1], cond.growth_ratio, self.geometry)
                full = np.concatenate(
                    [cond.edge_pressure * co.f_v, psi[pos * n : (pos + 1) * n], psig[pos * m : (pos + 1) * m]]
                )
                P[b - 1] = full.reshape(nz, m) * co.g
        return P

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "grid": self.info.get("grid", "?"),
            "coupling": self.info.get("coupling", "joint" if len(self.groups) == 1 else "per-bearing"),
            "ranks": [
                {
                    "film": g.r,
                    "gamma": g.r_gamma,
                    "f_v": g.m_fv,
                    **{k: int(g.samples[k][0].size) for k in ("u", "v", "w", "g")},
                }
                for g in self.groups
            ],
            "unknowns": self.layout.size,
        }

    # ---------------------------------------------------------------------------------------------
    def with_parameters(self, params: RotorBearingParameters) -> HyperReducedModel:
        """The same reduced model (shared online arrays) with other rotor parameters, e.g. other imbalances.

        Only the rotor equations may differ: the film operators were built for ``self.params``.
        """
        if not isinstance(params, RotorBearingParameters):
            raise ParameterError("params must be a RotorBearingParameters")
        other = copy.copy(self)
        other.params = params
        return other

    def transfer_state(self, y: np.ndarray, source: HyperReducedModel) -> np.ndarray:
        """Carry a state of ``source`` (another adaptation of the same parametric model) into this model's
        coordinates by projection: a_new = V_newᵀ V_old a_old per group (the rotor block is copied; the
        mid-plane coordinates should then be re-solved with :meth:`consistent_gamma`)."""
        if self.reconstruction is None or source.reconstruction is None:
            raise ParameterError("both models must carry their bases to transfer a state")
        out = np.zeros(self.layout.size)
        out[StateLayout.rotor] = y[StateLayout.rotor]
        new, old = self.reconstruction, source.reconstruction
        Lo = source.layout
        for k in range(len(self.groups)):
            out[self._film_slices[k]] = new["film"][k].T @ (old["film"][k] @ y[Lo.group_films[k]])
            out[self._gamma_slices[k]] = new["gamma"][k].T @ (old["gamma"][k] @ y[Lo.group_gammas[k]])
        return out
