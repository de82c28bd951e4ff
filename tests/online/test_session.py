"""Online session of a parametric h-ROM: stepping, rollback, changing inputs, contact, bad inputs, schedules."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from gbrom.errors import ParameterError, RotorContactError
from gbrom.online.session import OnlineSession, simulate_varying
from gbrom.parameters import ExternalLoad, OperatingPoint, PiecewiseLinear, krpm
from gbrom.parametric.modelfile import load_model

SPEED, LAM = krpm(95), 30.0
Q0 = (0.1, 0.05, 0.0, 0.0)


@pytest.fixture(scope="module")
def model(coarse_model_file):
    return load_model(coarse_model_file)


def _started(model, **kw):
    s = OnlineSession(model, **kw)
    s.start(speed=SPEED, compressibility_number=LAM, initial_position=Q0)
    return s


def test_step_by_step_advance_equals_one_shot(model):
    """The integrator keeps its own steps, so many short co-simulation steps end in the same state as one."""
    one = _started(model)
    one.advance(2e-3)
    many = _started(model)
    for t in np.linspace(0.0, 2e-3, 41)[1:]:
        many.advance(float(t))
    assert many.time == pytest.approx(2e-3, rel=1e-12)
    np.testing.assert_array_equal(many.state, one.state)
    np.testing.assert_array_equal(many.outputs()["force"], one.outputs()["force"])


def test_step_advances_one_accepted_step(model):
    s = _started(model)
    t0 = s.time
    s.step()
    assert s.time > t0
    assert s.stats["n_steps"] == 1


def test_get_state_set_state_rollback_is_bit_identical(model):
    s = _started(model)
    s.advance(1e-3)
    saved = s.get_state()
    s.advance(2.5e-3)
    expected = s.state.copy()
    s.advance(3e-3)  # go further, then roll back
    s.set_state(saved)
    assert s.time == pytest.approx(1e-3, rel=1e-12)
    s.advance(2.5e-3)
    np.testing.assert_array_equal(s.state, expected)


def test_state_is_plain_data(model):
    import json

    s = _started(model)
    s.advance(5e-4)
    text = json.dumps(s.get_state(), default=lambda a: np.asarray(a).tolist())
    assert "integrator" in json.loads(text)
    assert OnlineSession(model).get_state() == {"started": False}


def test_input_change_mid_run(model):
    """A side load from t = 1 ms on moves the orbit towards +y; with online adaptation ("union") a far speed
    re-adapts the bases there, with the shipped default (one global basis assembled offline) it keeps its model."""
    offline = _started(model)
    offline.advance(1e-3)
    n = offline.n_adaptations
    offline.set_inputs(OperatingPoint(krpm(130), LAM))
    offline.advance(1.5e-3)
    assert model.method == "offline" and offline.n_adaptations == n

    model = dataclasses.replace(model, method="union")
    base = _started(model)
    pushed = _started(model)
    base.advance(1e-3)
    pushed.advance(1e-3)
    np.testing.assert_array_equal(pushed.state, base.state)
    pushed.set_inputs(OperatingPoint(SPEED, LAM, ExternalLoad(force_y=20.0)))
    base.advance(3e-3)
    pushed.advance(3e-3)
    assert pushed.outputs()["rotor_position"][1] > base.outputs()["rotor_position"][1] + 1e-3
    n = pushed.n_adaptations
    pushed.set_inputs(OperatingPoint(krpm(130), LAM))
    assert pushed.n_adaptations == n + 1
    assert pushed.adapted_point == (krpm(130), LAM)
    pushed.advance(3.5e-3)
    out = pushed.outputs()
    assert out["speed"] == krpm(130)
    assert np.all(np.isfinite(out["force"]))


def test_contact_is_raised_with_the_session_time_and_bearing(model):
    """A large imbalance in bearing 2's plane throws the rotor into bearing 2: the error gives the session's
    physical time (the session started at t = 0.5 s) and the bearing."""
    s = OnlineSession(model, imbalance=((0.0, 0.0), (2e-5, 0.0)))
    s.start(time=0.5, speed=SPEED, compressibility_number=LAM)
    with pytest.raises(RotorContactError) as info:
        s.advance(0.5 + 2e-3)
    err = info.value
    assert err.bearing == 2
    assert 0.5 < err.time < 0.5 + 2e-3
    assert err.time == pytest.approx(s.time0 + s.integ.t / s.reference_speed, rel=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"adapt_tolerance": 0.0}, "adapt_tolerance"),
        ({"adapt_tolerance": math.nan}, "adapt_tolerance"),
        ({"max_step": -1.0}, "max_step"),
    ],
)
def test_bad_session_options_name_the_parameter(model, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        OnlineSession(model, **kwargs)


def test_bad_inputs_name_the_parameter(model):
    s = OnlineSession(model)
    with pytest.raises(ParameterError, match="start"):
        s.advance(1e-3)
    with pytest.raises(ParameterError, match="start"):
        s.set_inputs(OperatingPoint(SPEED, LAM))
    with pytest.raises(ParameterError, match="initial_position"):
        s.start(speed=SPEED, compressibility_number=LAM, initial_position=(0.99, 0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="initial_position"):
        s.start(speed=SPEED, compressibility_number=LAM, initial_position=(0.1, 0.0, 0.0))
    s = _started(model)
    s.advance(1e-3)
    with pytest.raises(ParameterError, match="t_end"):
        s.advance(5e-4)
    with pytest.raises(ParameterError, match="t_end"):
        s.advance(math.inf)


def test_simulate_varying_counts_revolutions_at_the_reference_speed(model):
    """Like the FOM, the duration is revolutions at the operating point's reference speed (here twice ω)."""
    op = OperatingPoint(SPEED, LAM, reference_speed=2 * SPEED)
    res = simulate_varying(model, op, revolutions=2, outputs_per_revolution=10)
    g = op.groups(model.params)
    assert res.time[-1] == pytest.approx(2 * 2 * math.pi * g.time_scale, rel=1e-12)
    assert res.info["reference_speed"] == 2 * SPEED
    assert res.time.size == 21


def test_outputs_carry_the_error_indicator_of_the_state(model):
    """OnlineSession.outputs()["error_indicator"] is the reduced model's indicator at the session's state, with ψ̇
    from the integrator's dense derivative (no right-hand side): within 1 % of the one from the right-hand side."""
    s = _started(model)
    first = s.outputs()["error_indicator"]  # before the first step: from a right-hand side
    assert first == s.rom.error_indicator(s.tau_now, s.state, s.rotor)
    s.advance(1e-3)
    out = s.outputs()
    ydot = s.integ.dense_derivative(s.tau_now)
    # sampled by the advance on the session's engine (the C core for "native": C and NumPy agree to round-off)
    reference = s.rom.error_indicator(s.tau_now, s.state, s.rotor, ydot=ydot)
    if s.engine == "native":
        assert out["error_indicator"] == pytest.approx(reference, rel=1e-9)
    else:
        assert out["error_indicator"] == reference
    assert out["error_indicator"] == pytest.approx(s.rom.error_indicator(s.tau_now, s.state, s.rotor), rel=1e-2)
    assert 0.0 < out["error_indicator"] < 10.0
    # the advance sampled η for the run statistic (after the first revolution) and outputs() reused it; new inputs
    # at the same time (a Λ step beyond the restart threshold) must not reuse it
    assert out["error_indicator_run"] > 0.0
    s.set_inputs(OperatingPoint(s.op.speed_at(0.0), 1.3 * s.op.compressibility_number_at(0.0)))
    again = s.outputs()["error_indicator"]
    ydot = s.integ.dense_derivative(s.tau_now)
    assert again == s.rom.error_indicator(s.tau_now, s.state, s.rotor, ydot=ydot)
    assert again != out["error_indicator"]


@pytest.mark.parametrize("engine", ["numpy", "native"])
def test_ramp_fed_sample_by_sample_costs_what_the_schedule_costs(model, engine):
    """A run-up fed at T/50 under the linear hold continues the line in force at every sample: the integrator
    coasts (no landing on each communication point, no retraction), so it takes about the steps of the same ramp
    given as a schedule, and ends on the same orbit to the integration tolerance. Before, every sample landed the
    integrator: at least one step per interval."""
    period = 2 * math.pi / SPEED
    n = 250  # five revolutions at T/50, from a centred start (no start transient)
    times = period / 50 * np.arange(n + 1)
    ramp = PiecewiseLinear((0.0, times[-1]), (SPEED, 1.04 * SPEED))
    scheduled = OnlineSession(model, engine=engine)
    fed = OnlineSession(model, engine=engine)
    for s in (scheduled, fed):
        s.start(speed=SPEED, compressibility_number=LAM)
    scheduled.set_inputs(OperatingPoint(ramp, LAM))
    for a, b in itertools.pairwise(times):
        fed.set_inputs(OperatingPoint(float(ramp.value(a)), LAM))
        fed.advance(float(b))
        scheduled.advance(float(b))
    st_fed, st_sched = fed.stats, scheduled.stats
    assert st_sched["n_steps"] < 0.9 * n  # the schedule's natural steps are longer than the interval ...
    assert st_fed["n_steps"] <= st_sched["n_steps"] + 5  # ... and so are the fed run's
    assert st_fed["n_retractions"] <= 1 and st_fed["n_restarts"] == 0
    q_fed, q_sched = fed.outputs()["rotor_position"], scheduled.outputs()["rotor_position"]
    assert np.max(np.abs(q_fed - q_sched)) < 1e-3 * np.max(np.abs(q_sched))


def test_a_held_sample_ends_the_linear_hold(model):
    """After a ramp, the same sample again means the input holds from that sample on (not the line continued)."""
    period = 2 * math.pi / SPEED
    dt = period / 50
    s = _started(model)
    for k in range(10):
        s.set_inputs(OperatingPoint(SPEED * (1 + 0.001 * k), LAM))
        s.advance((k + 1) * dt)
    held = SPEED * (1 + 0.001 * 9)
    for k in range(10, 14):
        s.set_inputs(OperatingPoint(held, LAM))
        s.advance((k + 1) * dt)
    assert s.outputs()["speed"] == held
