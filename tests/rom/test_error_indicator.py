"""The a-posteriori error indicator (gbrom.rom.indicator): the NumPy reference against an independent full-grid
evaluation of the film residual, the C core against NumPy (1e-9), its export, and its place in the results."""

from pathlib import Path

import numpy as np
import pytest

from gbrom.discretization.terms import film_terms
from gbrom.errors import ParameterError
from gbrom.numerics.integrate import StepRejected
from gbrom.parameters import ExternalLoad, OperatingPoint, PiecewiseLinear, krpm
from gbrom.physics.film_coefficients import film_coefficients
from gbrom.rom.indicator import ROWS_PER_BEARING, ErrorIndicator
from gbrom.rom.native.binding import NativeModel, native_available, native_unavailable_reason
from gbrom.rom.native.driver import error_indicator_batch
from gbrom.rom.native.export import export_bytes
from gbrom.state import StateLayout

REPO = Path(__file__).resolve().parents[2]
OP = OperatingPoint(krpm(87), 38.0)
needs_native = pytest.mark.skipif(not native_available(), reason=f"no compiled core: {native_unavailable_reason()}")


@pytest.fixture(scope="module")
def shipped():
    from gbrom.parametric.modelfile import load_model

    return load_model(REPO / "models" / "default-40x40.npz").adapt(krpm(87), 38.0)


@pytest.fixture(scope="module")
def run(shipped):
    """A short off-centre run of the NumPy model (its states and the indicator it reports)."""
    return shipped.simulate(OP, revolutions=1.0, initial_position=(0.35, -0.1, 0.05, 0.02), engine="numpy")


def _full_grid_eta(rom, tau, y, rotor):
    """η from the full-order film terms on the whole grid (the reconstructed ψ̄, exact coefficients at every node),
    then taken at the indicator's rows: independent of the precomputed stencil rows."""
    cond = rotor.conditions(tau)
    f = rom.rhs(tau, y, rotor)
    rec = rom.reconstruction
    ops = rec["operators"]
    film, _, _ = film_terms(ops)
    m, n = ops.m, ops.n
    ecc = rom.bearing_eccentricities(y[StateLayout.position])
    etas = []
    for k, g in enumerate(rom.groups):
        rows = rom.indicator.groups[k]
        psi = rec["film"][k] @ y[rom.layout.group_films[k]]
        psid = rec["film"][k] @ f[rom.layout.group_films[k]]  # σ ψ̇
        psig = rec["gamma"][k] @ y[rom.layout.group_gammas[k]]
        for pos, b in enumerate(g.bearings):
            co = film_coefficients(ops.theta, ecc[b - 1, 0], ecc[b - 1, 1], cond.growth_ratio, rom.geometry)
            edge = cond.edge_pressure * co.f_v  # the rows never read it (from_bases refuses rows that do)
            full = np.concatenate([edge, psi[pos * n : (pos + 1) * n], psig[pos * m : (pos + 1) * m]])
            fields = ops.fields(full)
            terms = [t.apply(fields, c, cond) for t, c in zip(film, (None, co.u, co.v), strict=True)]
            lhs = psid[pos * n : (pos + 1) * n]
            sel = rows.row[rows.bearing == b]
            R = lhs[sel] - sum(t.ravel()[sel] for t in terms)
            couette = terms[0].ravel()[sel]
            etas.append(np.sqrt(np.sum(R**2) / (np.sum(lhs[sel] ** 2) + np.sum(couette**2))))
    return max(etas)


def test_indicator_is_the_film_residual_at_its_rows(shipped, run):
    rotor = shipped.rotor_model(OP)
    taus = run.time * run.info["reference_speed"]
    for i in (0, 7, 30, len(taus) - 1):
        eta = shipped.error_indicator(taus[i], run.states[i], rotor)
        assert eta == pytest.approx(_full_grid_eta(shipped, taus[i], run.states[i], rotor), rel=1e-9)
        assert eta > 0.0


def test_rows_avoid_the_edge_and_use_sampled_nodes(shipped):
    ops = shipped.reconstruction["operators"]
    for g, rows in zip(shipped.groups, shipped.indicator.groups, strict=True):
        assert rows.row.size == ROWS_PER_BEARING * len(g.bearings)
        j = rows.row // ops.m  # interior row index: 0 is next to the edge
        assert j.min() >= 1 and j.max() <= ops.nz - 3
        for b in g.bearings:
            visited = {int(i) for _, bb, ii in g.samples.values() for i in np.asarray(ii)[np.asarray(bb) == b]}
            assert set(rows.node[rows.bearing == b].tolist()) <= visited
    with pytest.raises(ParameterError, match="n_rows"):
        ErrorIndicator.from_bases(ops, shipped.groups, shipped.reconstruction["film"], [], n_rows=0)


def test_results_and_outputs_carry_it(shipped, run):
    rotor = shipped.rotor_model(OP)
    taus = run.time * run.info["reference_speed"]
    assert run.error_indicator.shape == run.time.shape
    expect = [shipped.error_indicator(t, y, rotor) for t, y in zip(taus[::10], run.states[::10], strict=True)]
    # the run's first output has no dense derivative yet: a right-hand side, as the single-state call (1e-9); the
    # others take psi' from the integrator's dense derivative (no right-hand side), which differs from the
    # right-hand side's by the time-stepping error: within 0.2 %
    assert run.error_indicator[0] == pytest.approx(expect[0], rel=1e-9)
    np.testing.assert_allclose(run.error_indicator[::10], expect, rtol=2e-3)
    assert not np.allclose(run.error_indicator[10::10], expect[1:], rtol=1e-9, atol=0)  # not the rhs form
    out = shipped.outputs(taus[5], run.states[5], rotor)
    assert out["error_indicator"] == pytest.approx(run.error_indicator[5], rel=2e-3)


def test_a_model_without_its_bases_has_none(shipped, run):
    bare = shipped.with_parameters(shipped.params)
    bare.set_error_indicator(None)
    rotor = bare.rotor_model(OP)
    assert np.isnan(bare.error_indicator(0.0, run.states[0], rotor))
    assert "error_indicator" not in bare.outputs(0.0, run.states[0], rotor)


@needs_native
def test_c_core_matches_numpy(shipped, run):
    native = NativeModel(shipped)
    rotor = shipped.rotor_model(OP)
    taus = run.time * run.info["reference_speed"]
    for i in (0, 3, 17, 33, len(taus) - 1):
        native.set_rotor(rotor, taus[i])
        assert native.error_indicator(run.states[i]) == pytest.approx(
            shipped.error_indicator(taus[i], run.states[i], rotor), rel=1e-9
        )


@needs_native
def test_c_core_matches_numpy_from_a_given_derivative(shipped, run):
    """gbrom_error_indicator_rate (ψ̇ from a given dy/dτ, as the sessions pass the dense derivative)."""
    native = NativeModel(shipped)
    rotor = shipped.rotor_model(OP)
    taus = run.time * run.info["reference_speed"]
    rng = np.random.default_rng(4)
    for i in (2, 20, 40):
        y = run.states[i]
        ydot = shipped.rhs(taus[i], y, rotor) / shipped.mass_diagonal(rotor).clip(min=1e-300)
        ydot *= 1.0 + 0.01 * rng.standard_normal(ydot.size)  # any derivative, not only the right-hand side's
        native.set_rotor(rotor, taus[i])
        expect = shipped.error_indicator(taus[i], y, rotor, ydot=ydot)
        assert native.error_indicator(y, ydot) == pytest.approx(expect, rel=1e-9)
        assert expect != pytest.approx(shipped.error_indicator(taus[i], y, rotor), rel=1e-6)  # ydot is used


def _rates_with_gaps(model, taus, states, rotor):
    """dy/dτ rows for the states (M⁻¹f perturbed by 1 %, zero on the algebraic rows) with NaN rows where the
    integrator has none (the first) and a row with one NaN entry: both must fall back to a right-hand side."""
    rng = np.random.default_rng(11)
    M = model.mass_diagonal(rotor)
    rates = np.empty_like(states)
    for k, (t, y) in enumerate(zip(taus, states, strict=True)):
        rates[k] = np.where(M > 0, model.rhs(t, y, rotor) / np.where(M > 0, M, 1.0), 0.0)
    rates *= 1.0 + 0.01 * rng.standard_normal(rates.shape)
    rates[0] = np.nan
    rates[len(taus) // 2, -1] = np.nan
    return rates


def _numpy_etas(model, taus, states, rotor, rates):
    """The NumPy reference row by row: from the rate where its row is finite, else from a right-hand side."""
    return np.array(
        [
            model.error_indicator(t, y, rotor, ydot=r if np.all(np.isfinite(r)) else None)
            for t, y, r in zip(taus, states, rates, strict=True)
        ]
    )


RAMP = OperatingPoint(
    PiecewiseLinear((0.0, 7e-4), (krpm(87), krpm(120))),
    PiecewiseLinear((0.0, 7e-4), (38.0, 30.0)),
    ExternalLoad(force_y=lambda t: 5.0 if t > 3e-4 else 0.0),
)


@needs_native
@pytest.mark.parametrize("op", [OP, RAMP], ids=["constant", "ramp"])
def test_c_core_batch_matches_the_per_sample_path_and_numpy(shipped, run, op):
    """gbrom_error_indicator_many (one call for all samples) against gbrom_error_indicator(_rate) sample by sample
    with the inputs set at each τ, and against NumPy: at a constant point and on a ramp of ω and Λ (the inputs of
    each row given as arrays by error_indicator_batch, or from the schedule through the input callback), with rows
    without a rate."""
    rotor = shipped.rotor_model(op)
    taus = run.time * run.info["reference_speed"]
    states = run.states
    rates = _rates_with_gaps(shipped, taus, states, rotor)
    native = NativeModel(shipped)
    per_sample = []
    for t, y, r in zip(taus, states, rates, strict=True):
        native.set_rotor(rotor, t)
        per_sample.append(native.error_indicator(y, r if np.all(np.isfinite(r)) else None))
    expect = _numpy_etas(shipped, taus, states, rotor, rates)
    batches = (error_indicator_batch(shipped, taus, states, rotor, rates), _many(native, rotor, taus, states, rates))
    for batch in batches:
        np.testing.assert_array_equal(batch, per_sample)
        np.testing.assert_allclose(batch, expect, rtol=1e-10, atol=0)  # η is a residual: C rounds ~3e-12 apart
    if op is RAMP:  # the schedule matters: the inputs held at τ = 0 give other values
        held = NativeModel(shipped)
        held.set_rotor(rotor, 0.0)
        assert not np.allclose(held.error_indicator_many(taus, states, rates)[1:], expect[1:], rtol=1e-6, atol=0)
    without_rates = error_indicator_batch(shipped, taus, states, rotor)
    np.testing.assert_allclose(without_rates, _numpy_etas(shipped, taus, states, rotor, np.full_like(states, np.nan)),
                               rtol=1e-10, atol=0)  # fmt: skip


def _many(native, rotor, taus, states, rates):
    native.set_rotor(rotor, taus[0], follow=True)
    try:
        return native.error_indicator_many(taus, states, rates)
    finally:
        native.follow_schedule(None)


@needs_native
def test_c_core_batch_refuses_bad_shapes_and_reports_a_rejected_row(shipped, run):
    native = NativeModel(shipped)
    native.set_rotor(shipped.rotor_model(OP), 0.0)
    states = run.states[:4]
    with pytest.raises(ParameterError, match="states"):
        native.error_indicator_many(np.zeros(4), states[:, :-1])
    with pytest.raises(ParameterError, match="taus"):
        native.error_indicator_many(np.zeros(3), states)
    with pytest.raises(ParameterError, match="rates"):
        native.error_indicator_many(np.zeros(4), states, states[:2])
    with pytest.raises(ParameterError, match="both speed and compressibility_number"):
        native.error_indicator_many(np.zeros(4), states, speed=np.full(4, krpm(87)))
    with pytest.raises(ParameterError, match="speed must have shape"):
        native.error_indicator_many(np.zeros(4), states, speed=np.ones(3), compressibility_number=np.ones(4))
    with pytest.raises(ParameterError, match="C core"):  # Λ <= 0 in a row: refused, not a NaN
        native.error_indicator_many(np.zeros(4), states, speed=np.full(4, krpm(87)), compressibility_number=-np.ones(4))
    assert native.error_indicator_many(np.zeros(0), states[:0]).shape == (0,)
    bad = states.copy()
    bad[2, StateLayout.position] = (2.0, 0.0, 0.0, 0.0)  # through the bush: a non-positive film
    with pytest.raises(StepRejected):
        native.error_indicator_many(np.zeros(4), bad)


@needs_native
def test_c_core_without_the_section_gives_nan(shipped, run):
    bare = shipped.with_parameters(shipped.params)
    bare.set_error_indicator(None)
    assert len(export_bytes(bare)) < len(export_bytes(shipped))
    native = NativeModel(bare)
    native.set_rotor(bare.rotor_model(OP), 0.0)
    assert np.isnan(native.error_indicator(run.states[0]))


def test_a_film_without_transport_gives_zero_not_nan(shipped, run):
    """Zero film and mid-plane coordinates and no motion: R and the normalisation vanish, η = 0 (NumPy and C)."""
    rotor = shipped.rotor_model(OP)
    y = run.states[0].copy()
    y[shipped.layout.films] = 0.0
    y[shipped.layout.gammas] = 0.0
    ydot = np.zeros_like(y)
    assert shipped.error_indicator(0.0, y, rotor, ydot=ydot) == 0.0
    if native_available():
        native = NativeModel(shipped)
        native.set_rotor(rotor, 0.0)
        assert native.error_indicator(y, ydot) == 0.0


def test_run_statistic_is_a_time_weighted_quantile_in_log_bins():
    """RunStatistic against a weighted 99th percentile computed here: within one bin (4.7 % in η); the end bins take
    what is outside the range; NaN and zero weights are not counted; 0 before anything is."""
    from gbrom.rom.indicator import RUN_BINS, RUN_LOG10_RANGE, RunStatistic

    stat = RunStatistic()
    assert stat.value() == 0.0
    stat.add(float("nan"), 1.0)
    stat.add(0.5, 0.0)
    assert stat.value() == 0.0
    rng = np.random.default_rng(3)
    eta = np.exp(rng.normal(-3.0, 1.0, 2000))
    w = rng.uniform(0.5, 1.5, eta.size)
    for x, dt in zip(eta, w, strict=True):
        stat.add(float(x), float(dt))
    order = np.argsort(eta)
    cum = np.cumsum(w[order]) / w.sum()
    expect = eta[order][np.searchsorted(cum, 0.99)]
    width = 10 ** ((RUN_LOG10_RANGE[1] - RUN_LOG10_RANGE[0]) / RUN_BINS)
    assert expect / width <= stat.value() <= expect * width
    assert RunStatistic.bin(1e-30) == 0 and RunStatistic.bin(0.0) == 0 and RunStatistic.bin(1e9) == RUN_BINS - 1
    high = RunStatistic()
    high.add(1e9, 1.0)
    assert 10 ** RUN_LOG10_RANGE[1] / width <= high.value() <= 10 ** RUN_LOG10_RANGE[1]
    with pytest.raises(ParameterError, match="weights"):
        RunStatistic(np.zeros(3))


def test_run_statistic_value_is_the_sequential_loop_bit_for_bit():
    """RunStatistic.value on sparse histograms (empty bins before, inside and after the quantile's bin) equals the
    plain loop of the C session's run_value written out here, bit for bit (the C session is held to it)."""
    from gbrom.rom.indicator import RUN_BINS, RUN_LOG10_RANGE, RUN_QUANTILE, RunStatistic

    def loop(weights):
        lo, hi = RUN_LOG10_RANGE
        width = (hi - lo) / RUN_BINS
        total = 0.0
        for w in weights:
            total += float(w)
        if not total > 0.0:
            return 0.0
        target, below = RUN_QUANTILE * total, 0.0
        for k, w in enumerate(weights):
            w = float(w)
            if w > 0.0 and below + w >= target:
                return 10.0 ** (lo + (k + min(max((target - below) / w, 0.0), 1.0)) * width)
            below += w
        return 10.0**hi

    rng = np.random.default_rng(11)
    for trial in range(200):
        w = rng.random(RUN_BINS) * 10.0 ** rng.uniform(-9.0, 1.0, RUN_BINS)
        w[rng.random(RUN_BINS) < (0.2 + 0.79 * trial / 200)] = 0.0
        if trial % 7 == 0:
            w[rng.integers(RUN_BINS) :] = 0.0  # empty top bins
        assert RunStatistic(w).value() == loop(w), trial
    one = np.zeros(RUN_BINS)
    one[RUN_BINS - 1] = 2.0
    assert RunStatistic(one).value() == loop(one)
