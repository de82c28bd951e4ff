"""The normalised (ω, Λ) distance of a parametric model, including a training grid with a single speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gbrom.parameters import Grid, RotorBearingParameters, krpm
from gbrom.parametric.parametric_model import ParametricModel
from gbrom.parametric.pointdata import PointBases, TrainingPlan
from gbrom.rom.bases import ReductionRanks


def _model(speeds, lams) -> ParametricModel:
    """A parametric model whose bases are placeholders: the distances read only the training grid."""
    plan = TrainingPlan(speeds=speeds, compressibility_numbers=lams, grid=Grid(13, 7))
    placeholder = (np.eye(4, 1), np.ones(1))
    points = [PointBases(w, lam, [placeholder], [placeholder], [{}], [1.0]) for w, lam in plan.points]
    return ParametricModel(RotorBearingParameters(), plan, ReductionRanks(), "joint", points)


def test_distance_on_a_full_grid_is_in_box_widths():
    model = _model((krpm(50), krpm(100), krpm(150)), (10.0, 25.0, 50.0))
    assert model.distance(krpm(100), 30.0) == 0.0
    assert model.distance(krpm(175), 25.0) == pytest.approx(0.25)
    assert model.distance(krpm(25), 70.0) == pytest.approx(math.hypot(0.25, 0.5))
    assert model.point_distance((krpm(50), 10.0), (krpm(150), 50.0)) == pytest.approx(math.sqrt(2.0))


def test_single_speed_axis_measures_relative_speed_deviation():
    """One trained speed: the speed coordinate is scaled by that speed (10 % off is 0.1), not by 1 rad/s."""
    model = _model((krpm(100),), (10.0, 50.0))
    assert model.distance(krpm(100), 30.0) == 0.0
    assert model.distance(krpm(110), 30.0) == pytest.approx(0.1)
    assert model.distance(krpm(90), 60.0) == pytest.approx(math.hypot(0.1, 0.25))
    # the re-adaptation distance (online session) uses the same scales
    assert model.point_distance((krpm(100), 10.0), (krpm(105), 30.0)) == pytest.approx(math.hypot(0.05, 0.5))
    # and the box distance is the distance to the nearest point of the box
    assert model.distance(krpm(90), 60.0) == pytest.approx(model.point_distance((krpm(90), 60.0), (krpm(100), 50.0)))


def test_distance_is_the_box_distance_inside_on_and_just_outside_the_edges():
    """ParametricModel.distance (with its fast path inside the box) is normalized_distance_outside with the edge
    tolerance, bit for bit: inside, on the edges and corners, one ulp and far outside, on both axes."""
    from gbrom.reduction.parameter_grid import normalized_distance_outside

    for speeds, lams in (((krpm(50), krpm(100), krpm(150)), (10.0, 25.0, 50.0)), ((krpm(100),), (10.0, 50.0))):
        model = _model(speeds, lams)
        s, lam = model.axes
        up = np.nextafter(s[-1], 1e9)
        ws = [s[0] * 0.5, np.nextafter(s[0], 0.0), s[0], 0.5 * (s[0] + s[-1]), s[-1], up, 2 * s[-1]]
        ls = [lam[0] * 0.5, np.nextafter(lam[0], 0.0), lam[0], 0.5 * (lam[0] + lam[-1]), lam[-1], 2 * lam[-1]]
        for w in ws:
            for lm in ls:
                d = normalized_distance_outside(model.axes, (w, lm))
                assert model.distance(w, lm) == (0.0 if d < model.EDGE_TOLERANCE else d), (w, lm)
        assert model.distance(2 * s[-1], lam[0]) > 0.0
