"""The film-equation terms as objects: Jacobians by finite differences, restricted evaluation, term sums."""

import numpy as np
import pytest

from gbrom.discretization.film import FilmOperators
from gbrom.discretization.terms import CouetteTerm, FilmConditions, film_terms
from gbrom.parameters import Grid, RotorBearingParameters
from gbrom.physics.film_coefficients import NGTGeometry, film_coefficients

OPS = FilmOperators(Grid(13, 7), 1.0)
FILM, INTERFACE, FORCE = film_terms(OPS)


@pytest.mark.parametrize("term", [*FILM, INTERFACE, FORCE], ids=lambda t: t.name)
def test_term_jacobians_match_finite_differences(term):
    """verify() compares ∂/∂ψ̄, ∂/∂c and the restricted evaluation with finite differences / the full one."""
    assert term.verify(seed=1) < 1e-7


def test_verify_detects_a_wrong_jacobian():
    class WrongSign(CouetteTerm):
        def psi_jacobian(self, fields, c, cond, a):
            a["theta"] += cond.couette

    assert WrongSign(OPS).verify() > 1.0


@pytest.mark.parametrize("rows", [np.array([0, 5, 17, OPS.n - 1]), np.arange(OPS.m)])
def test_restricted_film_terms_read_only_their_source_dofs(rows):
    geo = NGTGeometry.from_parameters(RotorBearingParameters())
    co = film_coefficients(OPS.theta, 0.3, -0.2, 0.04, geo)
    cond = FilmConditions(couette=25.0, cs=-25.0)
    psi = 2.0 + np.random.default_rng(0).random(OPS.n_full)
    c = {None: None, "u": co.u, "v": co.v}
    for term in FILM:
        sub = term.restricted(rows)
        assert sub.source_dofs.size <= 9 * rows.size  # a 3 × 3 stencil per row at most
        full = np.ravel(term.apply(OPS.fields(psi), c[term.family], cond))[rows]
        np.testing.assert_allclose(sub.apply(psi[sub.source_dofs], c[term.family], cond), full, rtol=1e-13)


def test_the_force_is_not_restricted():
    with pytest.raises(NotImplementedError):
        FORCE.restricted(np.arange(3))
