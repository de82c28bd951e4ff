"""gbrom: parametric hyper-reduced order model of a rigid rotor on two herringbone-grooved gas bearings.

The package's top level imports only NumPy/SciPy-based modules (it is also the FMU's bundled runtime): the
full-order model is loaded on first use of ``gbrom.FullOrderModel`` (the FMU runtime never needs it).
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

#: Public names imported on first access (name -> module relative to this package).
_LAZY = {"FullOrderModel": ".model.fom"}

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


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value  # later look-ups skip this hook
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
