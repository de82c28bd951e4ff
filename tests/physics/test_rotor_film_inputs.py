"""RotorModel.film_inputs (ω, Λ, r̄_g, P_edge at many τ, what the batched outputs and the indicator use) against
RotorModel.conditions at each τ, and the schedules' values_at against value."""

import math

import numpy as np
import pytest

from gbrom.errors import ParameterError
from gbrom.parameters import (
    Constant,
    ExternalLoad,
    FunctionSchedule,
    OperatingPoint,
    PiecewiseLinear,
    RotorBearingParameters,
    krpm,
)
from gbrom.physics.rotor import RotorModel

T_END = 2e-3
POINTS = {
    "constant with a load": OperatingPoint(krpm(87), 38.0, ExternalLoad(force_y=lambda t: 3.0 * t / T_END)),
    "ramps": OperatingPoint(
        PiecewiseLinear((0.0, 0.4 * T_END, T_END), (krpm(60), krpm(100), krpm(140))),
        PiecewiseLinear((0.0, T_END), (25.0, 31.0)),
        reference_speed=krpm(100),
    ),
    "callable": OperatingPoint(lambda t: krpm(80) * (1.0 + 50.0 * t), 38.0),
}


@pytest.mark.parametrize("name", list(POINTS))
def test_film_inputs_are_the_conditions_at_each_time(name):
    rotor = RotorModel(RotorBearingParameters(), POINTS[name], imbalance=True)
    taus = np.linspace(0.0, T_END / rotor.groups.time_scale, 301)
    w, lam, growth, edge = rotor.film_inputs(taus)
    conds = [rotor.conditions(t) for t in taus]
    fields = ("speed", "compressibility_number", "growth_ratio", "edge_pressure")
    for got, field in zip((w, lam, growth, edge), fields, strict=True):
        np.testing.assert_array_equal(got, [getattr(c, field) for c in conds])
    varying = name != "constant with a load"
    assert (np.ptp(growth) > 0.0) == varying and (np.ptp(edge) > 0.0) == varying  # the times matter


def test_film_inputs_refuse_a_speed_out_of_range():
    op = OperatingPoint(PiecewiseLinear((0.0, 1e-3, 2e-3), (krpm(80), krpm(80), -1.0)), 38.0)
    rotor = RotorModel(RotorBearingParameters(), op)
    with pytest.raises(ParameterError, match="speed must be a finite number > 0"):
        rotor.film_inputs(np.linspace(0.0, 2e-3 / rotor.groups.time_scale, 11))


@pytest.mark.parametrize(
    "schedule",
    [Constant(3.0), PiecewiseLinear((0.0, 1.0, 2.0), (1.0, 4.0, 2.0)), FunctionSchedule(lambda t: math.sin(t) + 2.0)],
    ids=["constant", "piecewise linear", "function"],
)
def test_values_at_are_the_values(schedule):
    ts = np.array([[-1.0, 0.0, 0.3], [1.0, 1.7, 5.0]])
    got = schedule.values_at(ts)
    assert got.shape == ts.shape
    np.testing.assert_array_equal(got, [[schedule.value(t) for t in row] for row in ts])


def test_an_operating_point_is_held_only_when_no_input_varies():
    assert OperatingPoint(krpm(87), 38.0, ExternalLoad(force_x=3.0)).is_held
    assert not POINTS["constant with a load"].is_held  # ω and Λ constant, a load that grows
    assert POINTS["constant with a load"].is_constant
    assert not POINTS["ramps"].is_held
    assert not POINTS["callable"].is_held
