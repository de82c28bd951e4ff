"""The core's own input schedule (gbrom_schedule_inputs: piecewise-linear ω and Λ; loads constant, pulses or
piecewise linear) against the Python callback it replaces: the same inputs bit for bit at every time, hence the
same run."""

import ctypes
import math

import numpy as np
import pytest
from shipped import needs_native, shipped_model

from gbrom.errors import ParameterError
from gbrom.parameters import ExternalLoad, OperatingPoint, PiecewiseLinear, PulseLoad, krpm
from gbrom.rom.native import binding
from gbrom.rom.native.binding import NativeModel

pytestmark = needs_native

RUN_UP = OperatingPoint(
    PiecewiseLinear((0.0, 1e-3, 4e-3), (krpm(60), krpm(90), krpm(140))),
    PiecewiseLinear((0.0, 2.5e-3), (30.0, 24.0)),
    ExternalLoad(
        PulseLoad(1e-3, 2.5e-3, 0.6),  # a shock
        PulseLoad(2e-3, math.inf, -0.4),  # a step that stays
        PiecewiseLinear((0.0, 3e-3), (0.0, 2e-3)).value,  # a ramp of moment
        1e-3,
    ),
)
KNOTS = [0.0, 1e-3, 2e-3, 2.5e-3, 3e-3, 4e-3]


@pytest.fixture(scope="module")
def shipped():
    return shipped_model().adapt(krpm(100), 25.0)


def test_schedule_inputs_equal_the_python_ones_bit_for_bit(shipped):
    rotor = shipped.rotor_model(RUN_UP, imbalance=True)
    native = NativeModel(shipped)
    native.set_rotor(rotor, follow=True)
    assert native._schedule  # the core's schedule, not the callback
    scale = rotor.groups.time_scale
    knots = [0.0, 1e-3, 2.5e-3, 4e-3]
    taus = (
        np.concatenate([np.linspace(-1e-3, 6e-3, 2001), np.array(knots), np.nextafter(np.array(knots), np.inf)]) / scale
    )
    out = (ctypes.c_double * 7)()
    for tau in taus:
        assert native._input_function(native._schedule, float(tau), out) == 0
        expected = NativeModel._inputs_at(rotor, float(tau))
        assert tuple(out) == expected, tau


def test_a_run_up_takes_the_callbacks_steps_exactly(shipped, monkeypatch):
    kw = dict(revolutions=4, initial_position=(0.1, 0.0, 0.0, 0.0), imbalance=True, engine="native")
    core = shipped.simulate(RUN_UP, **kw)
    monkeypatch.setattr(NativeModel, "_follow_in_core", lambda self, rotor: False)  # the Python callback instead
    callback = shipped.simulate(RUN_UP, **kw)
    assert core.stats["n_fev"] == callback.stats["n_fev"]
    np.testing.assert_array_equal(core.states, callback.states)


def test_time_dependent_loads_keep_the_callback(shipped):
    op = OperatingPoint(krpm(100), 25.0, ExternalLoad(lambda t: 0.1 * math.sin(1e3 * t), 0.0, 0.0, 0.0))
    native = NativeModel(shipped)
    native.set_rotor(shipped.rotor_model(op), follow=True)
    assert native._schedule is None and native._followed is not None
    native.follow_schedule(None)
    assert native._schedule is None and native._input_function is None


@pytest.mark.parametrize(
    "component",
    [PulseLoad(3e-3, 1e-3, 1.0), PulseLoad(1e-3, 1e-3, 1.0)],
    ids=["ends-before-it-starts", "empty"],
)
def test_a_pulse_that_is_never_on_is_zero(shipped, component):
    op = OperatingPoint(krpm(100), 25.0, ExternalLoad(force_x=component))
    rotor = shipped.rotor_model(op)
    native = NativeModel(shipped)
    native.set_rotor(rotor, follow=True)
    assert native._schedule
    out = (ctypes.c_double * 7)()
    for t in (0.0, 1e-3, 2e-3, 5e-3):
        native._input_function(native._schedule, t / rotor.groups.time_scale, out)
        assert out[3] == component(t) == 0.0


def _new(lib, kinds, counts, data, time_scale=1e-4):
    handle = binding._P()
    status = lib.gbrom_schedule_new(
        time_scale, (ctypes.c_int * 6)(*kinds), (ctypes.c_int * 6)(*counts), binding._ptr(data), ctypes.byref(handle)
    )
    if status == 0:
        lib.gbrom_schedule_free(handle)
    return status


def test_bad_schedules_are_refused(shipped):
    lib = NativeModel(shipped).lib
    one = np.array([0.0, 1.0] * 6)  # six constant channels: knot 0, value 1
    assert _new(lib, [0] * 6, [1] * 6, one) == 0
    assert _new(lib, [0] * 6, [1] * 6, one, time_scale=-1.0) != 0  # no time scale
    assert _new(lib, [1] + [0] * 5, [1] * 6, np.concatenate([[0.0, 1.0, 1.0], one[2:]])) != 0  # speed as steps
    assert _new(lib, [0] * 6, [2] + [1] * 5, np.concatenate([[1.0, 0.0, 5.0, 6.0], one[2:]])) != 0  # knots backwards
    nan = one.copy()
    nan[3] = np.nan
    assert _new(lib, [0] * 6, [1] * 6, nan) != 0  # a NaN value
    assert _new(lib, [0] * 5 + [2], [1] * 6, one) != 0  # no such kind
    with pytest.raises(ParameterError):
        NativeModel(shipped).check_status(_new(lib, [0] * 6, [0] * 6, one))  # no knots
