"""Linear stability (spec §10, paper §5.3)."""

import numpy as np
import pytest

from gbrom.analysis.stability import linear_stability, stability_map
from gbrom.model.fom import FullOrderModel
from gbrom.parameters import Grid, OperatingPoint, krpm


@pytest.fixture(scope="module")
def fom():
    return FullOrderModel(grid=Grid(21, 15))


def test_stable_at_low_speed_and_low_lambda(fom):
    r = linear_stability(fom, OperatingPoint(krpm(50), 10))
    assert r.stable
    assert r.leading_eigenvalue.real < -0.05


def test_unstable_at_high_speed_and_high_lambda(fom):
    r = linear_stability(fom, OperatingPoint(krpm(150), 50))
    assert not r.stable
    assert r.growth_rate > 0
    assert 0.25 < r.whirl_ratio < 0.35  # half-frequency-like whirl near 0.3 (spec §12.3)


def test_onset_near_130_krpm_at_lambda_50(fom):
    smap = stability_map(fom, [krpm(w) for w in (110, 125, 140, 150)], [25.0, 50.0])
    assert np.all(smap.stable[:, 0])  # Λ = 25 stable everywhere
    onset = smap.onset_speed(50.0) / krpm(1)
    assert 120 < onset < 145


def test_dense_and_arnoldi_agree(fom):
    op = OperatingPoint(krpm(140), 50)
    a = linear_stability(fom, op, method="dense")
    b = linear_stability(fom, op, method="arnoldi")
    assert abs(a.leading_eigenvalue.real - b.leading_eigenvalue.real) < 1e-8
    assert abs(abs(a.leading_eigenvalue.imag) - abs(b.leading_eigenvalue.imag)) < 1e-8


def test_eigenvalues_converge_with_the_grid():
    """The leading eigenvalue changes by less on the finer pair of grids (consistent discretisation)."""
    op = OperatingPoint(krpm(140), 50)
    lam = [linear_stability(FullOrderModel(grid=Grid(n, n)), op).leading_eigenvalue for n in (13, 19, 25)]
    assert abs(lam[2] - lam[1]) < abs(lam[1] - lam[0])


def test_rejects_time_varying_point(fom):
    from gbrom.parameters import PiecewiseLinear

    with pytest.raises(ValueError, match="constant"):
        linear_stability(fom, OperatingPoint(PiecewiseLinear((0, 1), (1000.0, 2000.0)), 25))
    with pytest.raises(ValueError, match="method"):
        linear_stability(fom, OperatingPoint(krpm(100), 25), method="qr")


def _blas_threads() -> int:
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def test_linear_stability_runs_with_one_blas_thread(fom, monkeypatch):
    """The dense eigen-solve (and the whole analysis) follows the BLAS policy of numerics.blas even when the
    caller allows more threads."""
    pytest.importorskip("threadpoolctl")
    from threadpoolctl import threadpool_limits

    import gbrom.analysis.stability as stability

    seen = []
    real = stability.sla.eigvals

    def eigvals(*args, **kwargs):
        seen.append(_blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(stability.sla, "eigvals", eigvals)
    with threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads() == 2
        linear_stability(fom, OperatingPoint(krpm(100), 25))
    assert seen == [1]
