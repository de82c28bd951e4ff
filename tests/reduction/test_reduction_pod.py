"""Tests of gbrom.reduction.pod."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gbrom.reduction import PODResult, pod, principal_angles, thin_svd

HYP = settings(max_examples=40, deadline=None, derandomize=True)


def _orthonormal(rng: np.random.Generator, n: int, r: int) -> np.ndarray:
    return np.linalg.qr(rng.standard_normal((n, r)))[0]


def _matrix_with_singular_values(rng: np.random.Generator, n: int, k: int, s: np.ndarray) -> np.ndarray:
    r = s.size
    return (_orthonormal(rng, n, r) * s) @ _orthonormal(rng, k, r).T


@HYP
@given(
    n=st.integers(1, 60),
    k=st.integers(1, 40),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_basis_orthonormal_and_energy_identity(n: int, k: int, seed: int, data: st.DataObject) -> None:
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, k))
    rank = data.draw(st.integers(1, min(n, k)), label="rank")
    res = pod(X, rank=rank)
    assert isinstance(res, PODResult)
    assert res.basis.shape == (n, rank)
    assert res.rank == rank
    np.testing.assert_allclose(res.basis.T @ res.basis, np.eye(rank), atol=1e-12)
    np.testing.assert_allclose(res.singular_values, np.linalg.svd(X, compute_uv=False), rtol=1e-10, atol=1e-12)
    assert np.all(np.diff(res.singular_values) <= 0)
    # squared relative projection error of the snapshots = discarded energy fraction
    assert res.projection_error(X) ** 2 == pytest.approx(1.0 - res.energy, abs=1e-12)
    s2 = res.singular_values**2
    assert res.energy == pytest.approx(s2[:rank].sum() / s2.sum(), rel=1e-12)


def test_exact_recovery_of_low_rank_matrix() -> None:
    rng = np.random.default_rng(1)
    A = rng.standard_normal((80, 3))
    X = A @ rng.standard_normal((3, 25))
    res = pod(X)  # neither rank nor energy: numerical rank
    assert res.rank == 3
    assert res.energy == pytest.approx(1.0, abs=1e-14)
    assert np.max(principal_angles(res.basis, A)) < 1e-10
    assert res.projection_error(X) < 1e-13
    np.testing.assert_allclose(res.reconstruct(res.project(X)), X, atol=1e-12)
    # a new vector in the span is recovered exactly, one outside is not
    v = A @ rng.standard_normal(3)
    np.testing.assert_allclose(res.reconstruct(res.project(v)), v, atol=1e-12)
    w = rng.standard_normal(80)
    assert res.projection_error(w) > 0.5


def test_energy_criterion_picks_smallest_rank() -> None:
    rng = np.random.default_rng(2)
    s = np.array([4.0, 2.0, 1.0, 0.5])
    X = _matrix_with_singular_values(rng, 30, 12, s)
    ratio = np.cumsum(s**2) / np.sum(s**2)  # [0.7529, 0.9412, 0.9882, 1]
    cases = {0.5: 1, 0.75: 1, 0.76: 2, 0.94: 2, 0.95: 3, 0.988: 3, 0.99: 4, 1.0: 4}
    for e, r in cases.items():
        res = pod(X, energy=e)
        assert res.rank == r, (e, res.rank)
        assert res.energy >= e - 1e-12
        assert res.energy == pytest.approx(ratio[r - 1], rel=1e-12)
    # thresholds exactly equal to a cumulative ratio select that rank, not the next one
    for r in range(1, 5):
        assert pod(X, energy=float(ratio[r - 1])).rank == r


def test_full_rank_default_and_rank_beyond_numerical_rank() -> None:
    rng = np.random.default_rng(3)
    X = _matrix_with_singular_values(rng, 20, 10, np.array([3.0, 1.0]))
    assert pod(X).rank == 2
    res = pod(X, rank=6)  # allowed: orthonormal modes of zero energy are appended
    assert res.rank == 6
    np.testing.assert_allclose(res.basis.T @ res.basis, np.eye(6), atol=1e-12)
    assert res.energy == pytest.approx(1.0)


def test_centering() -> None:
    rng = np.random.default_rng(4)
    mean = rng.standard_normal(40) * 5.0
    A = rng.standard_normal((40, 2))
    coef = rng.standard_normal((2, 15))
    coef -= coef.mean(axis=1, keepdims=True)
    X = mean[:, None] + A @ coef
    res = pod(X, center=True)
    assert res.rank == 2
    np.testing.assert_allclose(res.mean, mean, atol=1e-12)
    assert res.projection_error(X) < 1e-12
    np.testing.assert_allclose(res.reconstruct(res.project(X)), X, atol=1e-11)
    # without centring the mean costs one extra mode
    assert pod(X).rank == 3
    np.testing.assert_array_equal(pod(X).mean, np.zeros(40))


def test_result_is_frozen_and_read_only() -> None:
    res = pod(np.random.default_rng(5).standard_normal((10, 4)), rank=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.rank = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        res.basis[0, 0] = 1.0


def test_thin_svd_shapes() -> None:
    A = np.random.default_rng(6).standard_normal((7, 3))
    u, s, vt = thin_svd(A)
    assert u.shape == (7, 3) and s.shape == (3,) and vt.shape == (3, 3)
    np.testing.assert_allclose((u * s) @ vt, A, atol=1e-13)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rank": 2, "energy": 0.9}, "at most one of rank and energy"),
        ({"rank": 0}, r"rank must be in \[1, 6\], got 0"),
        ({"rank": 7}, r"rank must be in \[1, 6\], got 7"),
        ({"rank": 2.0}, "rank must be an integer"),
        ({"energy": 0.0}, r"energy must be in \(0, 1\]"),
        ({"energy": 1.5}, r"energy must be in \(0, 1\]"),
        ({"energy": -0.1}, r"energy must be in \(0, 1\]"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    X = np.random.default_rng(7).standard_normal((10, 6))
    with pytest.raises(ValueError, match=match):
        pod(X, **kwargs)


def test_bad_snapshots() -> None:
    with pytest.raises(ValueError, match="identically zero"):
        pod(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="all snapshots equal"):
        pod(np.ones((5, 3)), center=True)
    with pytest.raises(ValueError, match="2-D"):
        pod(np.ones(5))
    with pytest.raises(ValueError, match="finite"):
        pod(np.array([[1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="k >= 1 columns"):
        pod(np.zeros((5, 0)))
    res = pod(np.eye(4), rank=2)
    with pytest.raises(ValueError, match="X must have shape"):
        res.projection_error(np.ones(3))
    with pytest.raises(ValueError, match="coefficients must have shape"):
        res.reconstruct(np.ones(3))
