"""gbrom: parametric hyper-reduced order model of a rigid rotor on two herringbone-grooved gas bearings.

The package's top level imports only NumPy/SciPy-based modules (it is also the FMU's bundled runtime).
"""

__version__ = "0.1.0"

from .errors import (
    ExtrapolationWarning,
    GbromError,
    ModelFileError,
    OutOfDomainError,
    ParameterError,
    RotorContactError,
    SolverError,
)
from .model.fom import FullOrderModel
from .parameters import (
    ExternalLoad,
    Grid,
    OperatingPoint,
    PiecewiseLinear,
    RotorBearingParameters,
    krpm,
    rpm,
    to_rpm,
)

__all__ = [
    "ExternalLoad",
    "ExtrapolationWarning",
    "FullOrderModel",
    "GbromError",
    "Grid",
    "ModelFileError",
    "OperatingPoint",
    "OutOfDomainError",
    "ParameterError",
    "PiecewiseLinear",
    "RotorBearingParameters",
    "RotorContactError",
    "SolverError",
    "__version__",
    "krpm",
    "rpm",
    "to_rpm",
]
