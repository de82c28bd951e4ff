"""The projected terms of the h-ROM: Jacobians by finite differences, and the projection of each full-order term."""

import numpy as np
import pytest

from gbrom.discretization.terms import film_terms
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import Grid, OperatingPoint, krpm
from gbrom.reduction import EmpiricalInterpolation
from gbrom.rom.bases import FAMILIES, GroupBases
from gbrom.rom.reduced_model import pair_indices
from gbrom.rom.reductor import assemble_group
from gbrom.rom.terms import (
    ReducedCouetteTerm,
    ReducedEdgeLifting,
    ReducedForceTerm,
    ReducedGroovePumpingTerm,
    ReducedInterfaceTerm,
    ReducedQuadraticTerm,
)

RNG = np.random.default_rng(4)
G, R, RG, NB, S = 2, 5, 3, 10, 4
TERMS = [
    ReducedEdgeLifting(RNG.standard_normal((G, 2, S))),
    ReducedCouetteTerm(RNG.standard_normal((G, R, NB))),
    ReducedGroovePumpingTerm(RNG.standard_normal((G, R, S, NB))),
    ReducedQuadraticTerm(RNG.standard_normal((G, R, S, NB * (NB + 1) // 2)), pair_indices(NB)),
    ReducedInterfaceTerm(RNG.standard_normal((G, RG, S, NB)), RNG.standard_normal((G, RG, S))),
    ReducedForceTerm(RNG.standard_normal((G, 2, S, NB))),
]


@pytest.mark.parametrize("term", TERMS, ids=lambda t: type(t).__name__)
def test_reduced_term_jacobians_match_finite_differences(term):
    assert term.verify(seed=2) < 1e-7


def test_reduced_verify_detects_a_wrong_jacobian():
    class Wrong(ReducedQuadraticTerm):
        def psi_jacobian(self, pb, c, cond):
            return 0.5 * super().psi_jacobian(pb, c, cond)  # the symmetric pairs counted once

    q = TERMS[3]
    assert Wrong(q.quadratic, q.pairs).verify() > 0.1


def test_projected_terms_with_complete_bases_equal_the_full_order_terms():
    """With identity bases and every DEIM index, each projected term evaluates to its full-order term."""
    fom = FullOrderModel(grid=Grid(9, 5))
    ops = fom.ops
    deim = {
        name: EmpiricalInterpolation.from_indices(np.eye(nf * ops.m), np.arange(nf * ops.m))
        for name, nf in FAMILIES.items()
    }
    group = assemble_group(ops, GroupBases((1,), np.eye(ops.n), np.eye(ops.m), deim))
    op = OperatingPoint(krpm(100), 25)
    y = fom.initial_state(op, (0.15, -0.1, 0.02, -0.03))
    rotor = fom.rotor_model(op)
    cond = rotor.conditions(0.0)
    co = fom._coefficients(y[:4], cond, False)[1]
    m = ops.m
    psi_bar = np.concatenate([cond.edge_pressure * co.f_v[:m], y[fom.layout.film[1]], y[fom.layout.gamma[1]]])
    pb = np.concatenate([cond.edge_pressure * co.f_v[:m], y[fom.layout.film[1]], y[fom.layout.gamma[1]]])[None]
    full = {"u": co.u[:, :m], "v": co.v[:, :m], "w": co.w[:, :m], "g": co.g[None, :m]}
    sampled = {k: v.reshape(1, -1) for k, v in full.items()}
    film, interface, force = film_terms(ops)
    reduced = {
        "couette": ReducedCouetteTerm(group.linear[None]),
        "groove_pumping": ReducedGroovePumpingTerm(group.cs[None]),
        "quadratic": ReducedQuadraticTerm(group.quadratic[None], pair_indices(group.nb)),
    }
    for term in film:
        expected = term.apply(ops.fields(psi_bar), full.get(term.family), cond).ravel()
        got = reduced[term.name].apply(pb, sampled.get(term.family), cond)[0]
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.max(np.abs(expected)))
    expected = interface.apply(interface.fields(psi_bar), full["w"], cond)
    got = ReducedInterfaceTerm(group.interface[None], group.interface_source[None]).apply(pb, sampled["w"], cond)
    np.testing.assert_allclose(got[0], expected, rtol=1e-10, atol=1e-12)
    expected = force.apply(force.fields(psi_bar), full["g"], cond)
    got = ReducedForceTerm(group.force[None]).apply(pb, sampled["g"], cond)[0]
    np.testing.assert_allclose(got, expected, rtol=1e-10)
