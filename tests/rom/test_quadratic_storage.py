"""The quadratic operator G_r stored in float32 and evaluated in float64 (docs/nonlinear_term.md).

The bound on the difference from the float64 path is computed here from the arrays, independently of the term's
code: rounding each entry of G_r to float32 changes it by at most 2⁻²⁴ of its magnitude, so each film row of the
term changes by at most 2⁻²⁴ Σ_{s,p} |G_{a,s,p}| |ψ̄_i ψ̄_j| |v_s| (plus float64 rounding).
"""

import math

import numpy as np
import pytest

from gbrom.errors import ParameterError
from gbrom.parameters import OperatingPoint, krpm
from gbrom.parametric.modelfile import load_model
from gbrom.rom.reduced_model import pair_indices
from gbrom.rom.terms import ReducedQuadraticTerm, quadratic_storage
from gbrom.state import StateLayout

POINT_4 = OperatingPoint(krpm(87.0), 38.0)
E0 = (0.2, 0.2, math.radians(3.0), -math.radians(3.0))


@pytest.fixture(scope="module")
def shipped():
    """The shipped model adapted at test point #4, in float64 and with its quadratic operators in float32.

    The union adaptation assembles the operators online in float64 (the shipped offline operators are already
    stored in float32, which would leave nothing to compare)."""
    rom64 = load_model("models/default-40x40.npz").adapt(krpm(87.0), 38.0, method="union")
    return rom64, rom64.with_quadratic_storage("float32")


def test_float32_storage_halves_the_operator_and_keeps_the_float64_model(shipped):
    rom64, rom32 = shipped
    for g64, g32 in zip(rom64.groups, rom32.groups, strict=True):
        assert g64.quadratic.dtype == np.float64 and g32.quadratic.dtype == np.float32
        assert g32.quadratic.nbytes * 2 == g64.quadratic.nbytes
        np.testing.assert_array_equal(g32.quadratic, g64.quadratic.astype(np.float32))
    term32 = rom32._batches[0].film_terms[0]
    assert term32.storage_dtype == np.float32
    assert term32.storage_bytes * 2 == rom64._batches[0].film_terms[0].storage_bytes


def test_float32_rhs_agrees_with_float64_to_the_storage_rounding(shipped):
    rom64, rom32 = shipped
    rotor = rom64.rotor_model(POINT_4, imbalance=True)
    y = rom64.initial_state(POINT_4, E0)
    f64, f32 = rom64.rhs(0.3, y, rotor), rom32.rhs(0.3, y, rotor)
    # the bound, from the arrays: sampled v and ψ̄_r as the model builds them
    bt = rom64._batches[0]
    cond = rotor.conditions(0.3)
    c = bt.values(rom64._sample(y[StateLayout.position], cond, False))
    pb = bt.extended(y, c["f_v"], cond)
    iu, ju = pair_indices(bt.nb)
    pairs = np.abs(pb[:, iu] * pb[:, ju])  # (G, n_pairs)
    Gabs = np.abs(np.stack([g.quadratic for g in rom64.groups]))  # (G, r, s_v, n_pairs)
    bound = 2.0**-24 * np.einsum("gasp,gp,gs->ga", Gabs, pairs, np.abs(c["v"]))
    bound += 1e-13 * np.max(np.abs(f64[bt.film]))  # float64 rounding of the sums
    diff = np.abs(f32[bt.film] - f64[bt.film]).reshape(bound.shape)
    assert np.all(diff <= bound)
    assert np.max(diff) > 0.0  # the rounding is really applied
    others = np.setdiff1d(np.arange(y.size), bt.film_rows.ravel())
    np.testing.assert_array_equal(f32[others], f64[others])  # only the film rows see G_r


def test_reduced_newton_converges_with_the_float32_operator(shipped):
    rom64, rom32 = shipped
    s64, s32 = rom64.steady_state(POINT_4), rom32.steady_state(POINT_4)
    assert s32.residual < 1e-10 and s32.iterations <= s64.iterations + 1
    # the operator moves by 6e-8 relative, its cancelling sums amplify that ~50-fold: the steady position moves by
    # 7e-7 (1.2e-5 of its largest component, measured at #4), far below the reduction error (~1e-2)
    scale = np.max(np.abs(s64.position))
    assert 0.0 < np.max(np.abs(s32.position - s64.position)) < 5e-5 * scale


def test_float32_orbit_agrees_with_float64(shipped):
    rom64, rom32 = shipped
    y0 = rom64.initial_state(POINT_4, E0)
    kw = dict(revolutions=3, outputs_per_revolution=50, imbalance=True, initial_state=y0)
    a, b = rom64.simulate(POINT_4, **kw), rom32.simulate(POINT_4, **kw)
    rel = np.linalg.norm(b.eccentricity - a.eccentricity) / np.linalg.norm(a.eccentricity)
    assert rel < 1e-4  # measured 5e-6 over 20 revolutions; the reduction error is 1e-2


def test_float32_quadratic_term_jacobians_match_finite_differences():
    rng = np.random.default_rng(5)
    nb = 7
    q = rng.standard_normal((2, 4, 3, nb * (nb + 1) // 2)).astype(np.float32)
    term = ReducedQuadraticTerm(q, pair_indices(nb))
    assert term.quadratic.dtype == np.float64  # evaluated in float64
    assert term.verify(seed=1) < 1e-7


@pytest.mark.parametrize("dtype", ["float16", "int64", "complex128"])
def test_quadratic_storage_rejects_other_dtypes(dtype):
    with pytest.raises(ParameterError, match="float64, float32"):
        quadratic_storage(np.ones((1, 1, 1, 1)), dtype)
    with pytest.raises(ParameterError, match="quadratic operator dtype"):
        ReducedQuadraticTerm(np.ones((1, 1, 1, 1), dtype=dtype), pair_indices(1))


def test_quadratic_storage_rejects_entries_beyond_float32():
    with pytest.raises(ParameterError, match="float32 range"):
        quadratic_storage(np.full((1, 1, 1, 1), 1e39), "float32")
