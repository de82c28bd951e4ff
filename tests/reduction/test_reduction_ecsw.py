"""The sparse NNLS of ECSW (gbrom.reduction.ecsw): exact recovery, the tolerance stop, the Gram accumulation."""

import numpy as np
import pytest

from gbrom.errors import ParameterError
from gbrom.reduction.ecsw import GramAccumulator, sparse_nnls, sparse_nnls_gram


def test_sparse_nnls_recovers_a_sparse_nonnegative_solution():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((120, 40))
    x = np.zeros(40)
    support = np.array([3, 11, 17, 29, 36])
    x[support] = [0.5, 2.0, 1.0, 3.0, 0.25]
    res = sparse_nnls(A, A @ x, rtol=1e-6)  # the residual norm from the Gram matrix resolves ~1e-8
    assert res.converged
    np.testing.assert_array_equal(res.indices, support)
    np.testing.assert_allclose(res.weights, x[support], rtol=1e-9)


def test_sparse_nnls_stops_at_the_tolerance_with_positive_weights():
    rng = np.random.default_rng(1)
    A = np.abs(rng.standard_normal((300, 200))) + 0.1 * rng.standard_normal((300, 200))
    b = A.sum(axis=1)  # the ECSW target: every column with weight 1
    res = sparse_nnls(A, b, rtol=0.05)
    assert res.converged and res.residual <= 0.05
    assert 0 < res.indices.size < 200
    assert np.all(res.weights > 0)
    x = np.zeros(200)
    x[res.indices] = res.weights
    explicit = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
    assert explicit == pytest.approx(res.residual, rel=1e-6)
    tighter = sparse_nnls(A, b, rtol=0.005)
    assert tighter.indices.size > res.indices.size and tighter.residual <= 0.005


def test_gram_accumulation_by_blocks_equals_the_whole_matrix():
    rng = np.random.default_rng(2)
    C, b = rng.standard_normal((50, 7)), rng.standard_normal(50)
    acc = GramAccumulator(7)
    acc.add(C[:20], b[:20])
    acc.add(C[20:], b[20:])
    np.testing.assert_allclose(acc.gram, C.T @ C, rtol=1e-12)
    np.testing.assert_allclose(acc.rhs, C.T @ b, rtol=1e-12)
    assert acc.target_norm2 == pytest.approx(b @ b)
    assert acc.rows == 50


def test_sparse_nnls_rejects_bad_input():
    G = np.eye(3)
    with pytest.raises(ParameterError, match="rtol"):
        sparse_nnls_gram(G, np.ones(3), 3.0, rtol=1.5)
    with pytest.raises(ParameterError, match="target_norm2"):
        sparse_nnls_gram(G, np.ones(3), 0.0, rtol=0.1)
    with pytest.raises(ParameterError, match="gram"):
        sparse_nnls_gram(np.eye(2), np.ones(3), 3.0, rtol=0.1)
    with pytest.raises(ParameterError, match="max_support"):
        sparse_nnls_gram(G, np.ones(3), 3.0, rtol=0.1, max_support=0)
    with pytest.raises(ParameterError, match="n_columns"):
        GramAccumulator(0)
