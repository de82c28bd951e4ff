"""The core's own input schedule (gbrom_schedule_inputs: piecewise-linear ω and Λ, constant loads) against the
Python callback it replaces: the same inputs bit for bit at every time, hence the same run."""

import ctypes
import math

import numpy as np
import pytest
from shipped import needs_native, shipped_model

from gbrom.errors import ParameterError
from gbrom.parameters import ExternalLoad, OperatingPoint, PiecewiseLinear, krpm
from gbrom.rom.native import binding
from gbrom.rom.native.binding import NativeModel

pytestmark = needs_native

RUN_UP = OperatingPoint(
    PiecewiseLinear((0.0, 1e-3, 4e-3), (krpm(60), krpm(90), krpm(140))),
    PiecewiseLinear((0.0, 2.5e-3), (30.0, 24.0)),
    ExternalLoad(0.3, -0.2, 1e-3, 0.0),
)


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


def test_bad_schedules_are_refused(shipped):
    native = NativeModel(shipped)
    lib, handle = native.lib, binding._P()
    t = np.array([0.0, 1.0])
    w = np.array([1.0, np.nan])
    load = np.zeros(4)
    p = binding._ptr
    args = (2, p(t), p(w), 2, p(t), p(np.ones(2)), p(load), ctypes.byref(handle))
    assert lib.gbrom_schedule_new(1e-4, *args) != 0  # a NaN value
    back = np.array([1.0, 0.0])
    assert lib.gbrom_schedule_new(1e-4, 2, p(back), p(np.ones(2)), 2, p(t), p(np.ones(2)), p(load),
                                  ctypes.byref(handle)) != 0  # fmt: skip  # times not increasing
    with pytest.raises(ParameterError):
        native.check_status(lib.gbrom_schedule_new(-1.0, 2, p(t), p(np.ones(2)), 2, p(t), p(np.ones(2)), p(load),
                                                   ctypes.byref(handle)))  # fmt: skip  # no time scale
