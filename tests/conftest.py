"""Shared fixtures: coarse grids keep the default test run fast."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

from gbrom.fom import FullOrderModel
from gbrom.parameters import Grid, RotorBearingParameters


@pytest.fixture(scope="session")
def params():
    return RotorBearingParameters()


@pytest.fixture(scope="session")
def coarse_fom(params):
    """A 21 × 11 grid: cheap, still resolves the orbits to a few per cent."""
    return FullOrderModel(params, Grid(21, 11))


@pytest.fixture(scope="session")
def tiny_fom(params):
    """A 13 × 7 grid for finite-difference Jacobian checks over every column."""
    return FullOrderModel(params, Grid(13, 7))
