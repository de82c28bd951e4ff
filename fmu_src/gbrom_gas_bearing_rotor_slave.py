"""pythonfmu slave of the gas-bearing rotor h-ROM: FMI 2.0 co-simulation adapter around a backend.

This module is the FMU's "script". The build (:func:`gbrom.fmu.build.build_fmu`) bundles it under a unique module
name together with a renamed copy of the ``gbrom`` package (``gbrom_rt_<version>_<hash>``), the trained model file
and a manifest ``gbrom_fmu.json`` in the FMU's ``resources/``. At run time the slave imports
``<package>.fmu.backend.Backend`` (the :class:`gbrom.fmu.protocol.CoSimulationBackend` protocol) from
``self.resources``.

The adapter holds no physics and no numerics: FMI variables, units and descriptions, input checks, error mapping
(every failure of a step becomes a logged Discard with the state rolled back to the start of the step; nothing is
ever raised into pythonfmu, which would turn it into Fatal), FMU state get/set/serialize and the model description
extras pythonfmu does not write (units, min/max, InitialUnknowns). See ``fmu_src/README.md``.

Only the standard library, numpy and pythonfmu are imported here; no module-level mutable state.
"""

from __future__ import annotations

import base64
import contextlib
import copy
import importlib
import importlib.util
import json
import math
import sys
import traceback
import warnings
from collections import namedtuple
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

MANIFEST_NAME = "gbrom_fmu.json"
MANIFEST_FORMAT = "gbrom-fmu-manifest/1"
STATE_FORMAT = "gbrom-fmu-state/1"

_TWO_PI = 2.0 * math.pi
_RPM_PER_RAD_S = 60.0 / _TWO_PI
_DEG_PER_RAD = 180.0 / math.pi

# --------------------------------------------------------------------------------------------------------------
# Units (FMI 2.0 <UnitDefinitions>): name, SI base-unit exponents, display units (name, factor) with
# display value = factor * value.
# --------------------------------------------------------------------------------------------------------------
UNITS: tuple[tuple[str, tuple[tuple[str, int], ...], tuple[tuple[str, float], ...]], ...] = (
    ("1", (), ()),
    ("rad/s", (("s", -1), ("rad", 1)), (("rpm", _RPM_PER_RAD_S),)),
    ("m", (("m", 1),), (("um", 1.0e6),)),
    ("Pa", (("kg", 1), ("m", -1), ("s", -2)), (("bar", 1.0e-5),)),
    ("N", (("kg", 1), ("m", 1), ("s", -2)), ()),
    ("N.m", (("kg", 1), ("m", 2), ("s", -2)), ()),
    ("s", (("s", 1),), ()),
    ("kg.m", (("kg", 1), ("m", 1)), ()),
    ("rad", (("rad", 1),), (("deg", _DEG_PER_RAD),)),
)

# --------------------------------------------------------------------------------------------------------------
# FMU variables, in value-reference order. kind: input | parameter | output; type: Real | Boolean | String.
# --------------------------------------------------------------------------------------------------------------
Var = namedtuple("Var", "name kind type unit display_unit min max description")

_FRAME = (
    "Frame: x vertically downward (gravity direction), y horizontal, the rotor spins about +z from x towards y; "
    "bearing 1 at z = -l1, bearing 2 at z = +l2 from the centre of mass."
)

VARIABLES: tuple[Var, ...] = (
    # inputs (held over each communication step)
    Var(
        "rotor.speed",
        "input",
        "Real",
        "rad/s",
        "rpm",
        0.0,
        None,
        "Rotor spin speed omega about +z (the rotor surface moves from +x towards +y), > 0; held over each "
        "communication step (run-up and coast-down allowed).",
    ),
    Var(
        "bearing.Lambda",
        "input",
        "Real",
        "1",
        None,
        0.0,
        None,
        "Compressibility (bearing) number Lambda = 6 mu omega R^2 / (p_a c^2) of both bearings, > 0; together "
        "with rotor.speed it sets the ambient pressure (ambient.pressure).",
    ),
    Var(
        "load.Fx",
        "input",
        "Real",
        "N",
        None,
        None,
        None,
        "External force on the rotor at its centre of mass, x component (x vertically downward, along gravity), "
        "in addition to the rotor weight, which the model includes. " + _FRAME,
    ),
    Var(
        "load.Fy",
        "input",
        "Real",
        "N",
        None,
        None,
        None,
        "External force on the rotor at its centre of mass, y component (y horizontal, x-y-z right-handed with "
        "the spin about +z). " + _FRAME,
    ),
    Var(
        "load.Mx",
        "input",
        "Real",
        "N.m",
        None,
        None,
        None,
        "External moment on the rotor about the +x axis through its centre of mass (right-hand rule).",
    ),
    Var(
        "load.My",
        "input",
        "Real",
        "N.m",
        None,
        None,
        None,
        "External moment on the rotor about the +y axis through its centre of mass (right-hand rule).",
    ),
    # parameters (fixed)
    Var(
        "init.eps_x",
        "parameter",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Initial eccentricity ratio x_G/c of the rotor centre (centre-of-mass plane), x downward; c = bearing "
        "clearance. Initial velocities are zero.",
    ),
    Var(
        "init.eps_y",
        "parameter",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Initial eccentricity ratio y_G/c of the rotor centre (centre-of-mass plane), y horizontal.",
    ),
    Var(
        "init.zeta",
        "parameter",
        "Real",
        "1",
        None,
        None,
        None,
        "Initial nondimensional tilt zeta*R/c, zeta = rotation about +x [rad] (R rotor radius, c clearance); "
        "moves the rotor axis at bearing 1 by y1 = y_G + l1*zeta and at bearing 2 by y2 = y_G - l2*zeta.",
    ),
    Var(
        "init.phi",
        "parameter",
        "Real",
        "1",
        None,
        None,
        None,
        "Initial nondimensional tilt phi*R/c, phi = rotation about +y [rad]; moves the rotor axis at bearing 1 "
        "by x1 = x_G - l1*phi and at bearing 2 by x2 = x_G + l2*phi.",
    ),
    Var(
        "imbalance.U1",
        "parameter",
        "Real",
        "kg.m",
        None,
        0.0,
        None,
        "Imbalance (mass times radius) in the plane of bearing 1 (z = -l1); centrifugal force U1*omega^2.",
    ),
    Var(
        "imbalance.U2",
        "parameter",
        "Real",
        "kg.m",
        None,
        0.0,
        None,
        "Imbalance (mass times radius) in the plane of bearing 2 (z = +l2); centrifugal force U2*omega^2.",
    ),
    Var(
        "imbalance.phase1",
        "parameter",
        "Real",
        "rad",
        "deg",
        None,
        None,
        "Angular position of imbalance 1: its force points along rotor.angle + phase1, measured from +x towards +y.",
    ),
    Var(
        "imbalance.phase2",
        "parameter",
        "Real",
        "rad",
        "deg",
        None,
        None,
        "Angular position of imbalance 2: its force points along rotor.angle + phase2, measured from +x towards +y.",
    ),
    Var(
        "model.file",
        "parameter",
        "String",
        None,
        None,
        None,
        None,
        "Trained h-ROM model: a path relative to the FMU resources folder (default: the bundled model) or an "
        "absolute path to a model file compatible with the bundled runtime.",
    ),
    Var(
        "rom.strict",
        "parameter",
        "Boolean",
        None,
        None,
        None,
        None,
        "If true, a step with (speed, Lambda) outside the model's training box is discarded; if false, the "
        "model extrapolates, logs a warning and sets rom.in_domain = false.",
    ),
    Var(
        "solver.max_step",
        "parameter",
        "Real",
        "s",
        None,
        0.0,
        None,
        "Largest internal sub-step of the stiff integrator, > 0; each communication step is integrated with "
        "sub-steps no longer than this.",
    ),
    # outputs (values at the current communication point)
    Var(
        "bearing1.Fx",
        "output",
        "Real",
        "N",
        None,
        None,
        None,
        "Aerodynamic force of bearing 1 (z = -l1) on the rotor, x component (x downward).",
    ),
    Var(
        "bearing1.Fy",
        "output",
        "Real",
        "N",
        None,
        None,
        None,
        "Aerodynamic force of bearing 1 (z = -l1) on the rotor, y component (y horizontal).",
    ),
    Var(
        "bearing2.Fx",
        "output",
        "Real",
        "N",
        None,
        None,
        None,
        "Aerodynamic force of bearing 2 (z = +l2) on the rotor, x component (x downward).",
    ),
    Var(
        "bearing2.Fy",
        "output",
        "Real",
        "N",
        None,
        None,
        None,
        "Aerodynamic force of bearing 2 (z = +l2) on the rotor, y component (y horizontal).",
    ),
    Var(
        "bearing1.eps_x",
        "output",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Eccentricity ratio x1/c of the rotor axis at the bearing 1 centre (x downward).",
    ),
    Var(
        "bearing1.eps_y",
        "output",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Eccentricity ratio y1/c of the rotor axis at the bearing 1 centre (y horizontal).",
    ),
    Var(
        "bearing2.eps_x",
        "output",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Eccentricity ratio x2/c of the rotor axis at the bearing 2 centre (x downward).",
    ),
    Var(
        "bearing2.eps_y",
        "output",
        "Real",
        "1",
        None,
        -1.0,
        1.0,
        "Eccentricity ratio y2/c of the rotor axis at the bearing 2 centre (y horizontal).",
    ),
    Var(
        "bearing1.x",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement of the rotor axis at the bearing 1 centre (z = -l1), x component (downward): x1 = x_G - l1*phi.",
    ),
    Var(
        "bearing1.y",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement of the rotor axis at the bearing 1 centre (z = -l1), y component: y1 = y_G + l1*zeta.",
    ),
    Var(
        "bearing2.x",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement of the rotor axis at the bearing 2 centre (z = +l2), x component (downward): x2 = x_G + l2*phi.",
    ),
    Var(
        "bearing2.y",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement of the rotor axis at the bearing 2 centre (z = +l2), y component: y2 = y_G - l2*zeta.",
    ),
    Var("bearing1.h_min", "output", "Real", "m", "um", 0.0, None, "Minimum (ridge) film thickness in bearing 1."),
    Var("bearing2.h_min", "output", "Real", "m", "um", 0.0, None, "Minimum (ridge) film thickness in bearing 2."),
    Var(
        "rotor.x",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement x_G of the rotor centre (centre-of-mass plane), x component (downward).",
    ),
    Var(
        "rotor.y",
        "output",
        "Real",
        "m",
        "um",
        None,
        None,
        "Displacement y_G of the rotor centre (centre-of-mass plane), y component (horizontal).",
    ),
    Var(
        "rotor.tilt_x",
        "output",
        "Real",
        "rad",
        "deg",
        None,
        None,
        "Rotor tilt zeta: small rotation about +x (right-hand rule).",
    ),
    Var(
        "rotor.tilt_y",
        "output",
        "Real",
        "rad",
        "deg",
        None,
        None,
        "Rotor tilt phi: small rotation about +y (right-hand rule).",
    ),
    Var(
        "rotor.angle",
        "output",
        "Real",
        "rad",
        "deg",
        None,
        None,
        "Rotor spin angle, the integral of rotor.speed from the start (about +z, from +x towards +y); phase "
        "reference of the imbalances.",
    ),
    Var(
        "ambient.pressure",
        "output",
        "Real",
        "Pa",
        "bar",
        0.0,
        None,
        "Ambient (lubricant) pressure implied by rotor.speed and bearing.Lambda of the last step: "
        "p_a = 6 mu omega R^2 / (Lambda c^2).",
    ),
    Var(
        "rom.in_domain",
        "output",
        "Boolean",
        None,
        None,
        None,
        None,
        "True while (rotor.speed, bearing.Lambda) lies inside the model's training box; false while the model "
        "extrapolates.",
    ),
    Var(
        "rom.distance",
        "output",
        "Real",
        "1",
        None,
        0.0,
        None,
        "Distance of (rotor.speed, bearing.Lambda) to the training box, in coordinates normalised by the box's "
        "spans (0 inside).",
    ),
)

INPUT_NAMES = tuple(v.name for v in VARIABLES if v.kind == "input")
PARAMETER_NAMES = tuple(v.name for v in VARIABLES if v.kind == "parameter")
OUTPUT_NAMES = tuple(v.name for v in VARIABLES if v.kind == "output")
#: Outputs taken from ``backend.outputs()``; ``rom.*`` come from ``in_domain()`` / ``distance()``.
BACKEND_OUTPUT_NAMES = tuple(n for n in OUTPUT_NAMES if not n.startswith("rom."))

#: Start values used when the manifest gives none (paper defaults: 100 krpm, Lambda = 25, U = 3e-8 kg m).
DEFAULT_START_VALUES: tuple[tuple[str, Any], ...] = (
    ("rotor.speed", 100_000.0 / _RPM_PER_RAD_S),
    ("bearing.Lambda", 25.0),
    ("load.Fx", 0.0),
    ("load.Fy", 0.0),
    ("load.Mx", 0.0),
    ("load.My", 0.0),
    ("init.eps_x", 0.0),
    ("init.eps_y", 0.0),
    ("init.zeta", 0.0),
    ("init.phi", 0.0),
    ("imbalance.U1", 3.0e-8),
    ("imbalance.U2", 3.0e-8),
    ("imbalance.phase1", 0.0),
    ("imbalance.phase2", 0.0),
    ("model.file", ""),
    ("rom.strict", False),
    ("solver.max_step", 1.0e-5),
)
DEFAULT_EXPERIMENT = (0.0, 0.02, 2.0e-5)  # start, stop, communication step [s]

_BACKEND_METHODS = ("describe", "start", "advance", "outputs", "in_domain", "distance", "get_state", "set_state")


# --------------------------------------------------------------------------------------------------------------
# JSON-safe, bit-exact state codec (no pickle): numpy arrays and scalars keep dtype, shape and bytes; tuples stay
# tuples; floats go through repr (exact round trip); dict keys must be strings.
# --------------------------------------------------------------------------------------------------------------
_TAG = "__gbrom_type__"


def encode_state(obj: Any) -> Any:
    """Convert a state tree into a JSON-serialisable tree that :func:`decode_state` inverts exactly."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("object arrays cannot be serialized")
        order = "F" if obj.flags.f_contiguous and not obj.flags.c_contiguous else "C"  # keep Fortran layout
        return {
            _TAG: "ndarray",
            "dtype": obj.dtype.str,
            "shape": list(obj.shape),
            "order": order,
            "data": base64.b64encode(obj.tobytes(order=order)).decode("ascii"),
        }
    if isinstance(obj, np.generic):
        a = np.asarray(obj)
        if a.dtype.hasobject:
            raise TypeError("object scalars cannot be serialized")
        return {_TAG: "npscalar", "dtype": a.dtype.str, "data": base64.b64encode(a.tobytes()).decode("ascii")}
    if obj is None or type(obj) in (bool, int, float, str):
        return obj
    if isinstance(obj, bytes):
        return {_TAG: "bytes", "data": base64.b64encode(obj).decode("ascii")}
    if isinstance(obj, tuple):
        return {_TAG: "tuple", "items": [encode_state(v) for v in obj]}
    if isinstance(obj, list):
        return [encode_state(v) for v in obj]
    if isinstance(obj, dict):
        if all(type(k) is str for k in obj) and _TAG not in obj:
            return {k: encode_state(v) for k, v in obj.items()}
        return {_TAG: "dict", "items": [[encode_state(k), encode_state(v)] for k, v in obj.items()]}
    for plain in (bool, int, float, str):  # subclasses (e.g. IntEnum): store the plain value
        if isinstance(obj, plain):
            return plain(obj)
    raise TypeError(f"cannot serialize a value of type {type(obj).__name__}")


def decode_state(obj: Any) -> Any:
    """Inverse of :func:`encode_state`."""
    if isinstance(obj, list):
        return [decode_state(v) for v in obj]
    if isinstance(obj, dict):
        tag = obj.get(_TAG)
        if tag is None:
            return {k: decode_state(v) for k, v in obj.items()}
        if tag == "ndarray":
            data = base64.b64decode(obj["data"])
            flat = np.frombuffer(data, dtype=np.dtype(obj["dtype"]))
            order = obj.get("order", "C")
            return flat.reshape(tuple(obj["shape"]), order=order).copy(order=order)
        if tag == "npscalar":
            return np.frombuffer(base64.b64decode(obj["data"]), dtype=np.dtype(obj["dtype"]))[0].copy()
        if tag == "bytes":
            return base64.b64decode(obj["data"])
        if tag == "tuple":
            return tuple(decode_state(v) for v in obj["items"])
        if tag == "dict":
            return {decode_state(k): decode_state(v) for k, v in obj["items"]}
        raise ValueError(f"unknown tag {tag!r} in serialized state")
    return obj


def state_to_bytes(state: Any) -> bytes:
    return json.dumps(encode_state(state), separators=(",", ":"), allow_nan=True).encode("utf-8")


def state_from_bytes(data: bytes) -> Any:
    return decode_state(json.loads(bytes(data).decode("utf-8")))


def copy_state(obj: Any) -> Any:
    """Deep copy of a state tree (faster than copy.deepcopy for the dicts of arrays and scalars of a state)."""
    if isinstance(obj, np.ndarray):
        return obj.copy(order="K")
    if obj is None or isinstance(obj, bool | int | float | str | bytes | np.generic):
        return obj
    if isinstance(obj, dict):
        return {k: copy_state(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [copy_state(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(copy_state(v) for v in obj)
    return copy.deepcopy(obj)


# --------------------------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------------------------
def _read_manifest(resources: str | None) -> tuple[dict[str, Any], str | None]:
    """The build manifest from the resources folder, or ({}, reason) when it cannot be read."""
    if not resources:
        return {}, "the FMU resources folder is unknown"
    path = Path(resources) / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return {}, f"cannot read the FMU manifest {path}: {exc}"
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        return {}, f"{path} is not a {MANIFEST_FORMAT} manifest"
    return manifest, None


def _import_runtime_package(resources: Path, package: str):
    """Import the bundled runtime package ``package`` from ``resources`` (not from wherever sys.path points).

    A module of that name already imported from a folder that still exists has the same content (the name
    carries a content hash) and is reused. One whose folder is gone (an earlier, cleaned-up extraction of the
    same FMU) is dropped with its submodules and imported again from ``resources``.
    """
    init = resources / package / "__init__.py"
    module = sys.modules.get(package)
    if module is not None:
        origin = getattr(module, "__file__", None)
        if origin and Path(origin).is_file():
            return module
        for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
            del sys.modules[name]
    if not init.is_file():
        raise FileNotFoundError(f"bundled runtime package {package!r} not found in {resources}")
    spec = importlib.util.spec_from_file_location(package, init, submodule_search_locations=[str(init.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[package] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(package, None)
        raise
    return module


def _fmt_time(t: float) -> str:
    return f"{t:.9g}"


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


# --------------------------------------------------------------------------------------------------------------
# The slave
# --------------------------------------------------------------------------------------------------------------
class GasBearingRotor(Fmi2Slave):
    """Rigid rotor on two herringbone-grooved gas journal bearings (parametric h-ROM), FMI 2.0 co-simulation."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = "gbrom"
        self.description = (
            "Rigid rotor on two herringbone-grooved gas journal bearings: parametric hyper-reduced order model "
            "(h-ROM), valid for any rotor speed and compressibility number in its training box. " + _FRAME
        )
        manifest, problem = _read_manifest(self.resources)
        defaults = dict(DEFAULT_START_VALUES)
        experiment = DEFAULT_EXPERIMENT
        try:
            experiment = tuple(float(x) for x in manifest.get("default_experiment", DEFAULT_EXPERIMENT))
            defaults["model.file"] = str(manifest.get("model_file", ""))
            overrides = dict(manifest.get("start_values") or {})
            unknown = sorted(set(overrides) - set(defaults))
            if unknown:
                raise ValueError(f"start values for unknown inputs or parameters {', '.join(unknown)}")
            defaults.update(overrides)
            values = {var.name: self._coerce(var, defaults[var.name]) for var in VARIABLES if var.kind != "output"}
        except Exception as exc:
            problem = problem or f"invalid FMU manifest: {exc}"
            values = {
                var.name: self._coerce(var, dict(DEFAULT_START_VALUES)[var.name])
                for var in VARIABLES
                if var.kind != "output"
            }
        self._manifest = manifest
        self._failure: str | None = problem  # set => every step is discarded with this reason
        self._init_problem = problem
        self._tag = str(manifest.get("tag", ""))
        self.version = str(manifest.get("gbrom_version", "unknown"))
        start, stop, step = experiment
        self.default_experiment = DefaultExperiment(start_time=start, stop_time=stop, step_size=step)
        self._values: dict[str, Any] = values
        self._outputs: dict[str, Any] = {n: math.nan for n in OUTPUT_NAMES}
        self._outputs["rom.in_domain"] = True

        self._phase = "instantiated"  # -> initialization -> stepping -> terminated
        self._start_time = float(start)
        self._time = float(start)
        self._backend = None
        self._errors = None  # the bundled cosim module (error classes)
        self._model_path: str | None = None
        self._threadpool = None
        self._was_in_domain = True
        self._logged_warnings: set[str] = set()

        for var in VARIABLES:
            self._register(var)

    # ---------------------------------------------------------------- variables
    @staticmethod
    def _coerce(var: Var, value: Any) -> Any:
        if var.type == "Real":
            return float(value)
        if var.type == "Boolean":
            return bool(value)
        return str(value)

    def _register(self, var: Var) -> None:
        name = var.name
        kwargs: dict[str, Any] = {"description": var.description}
        if var.kind == "input":
            kwargs.update(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous)
            getter = self._value_getter(name)
            setter = self._value_setter(var)
        elif var.kind == "parameter":
            kwargs.update(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            getter = self._value_getter(name)
            setter = self._value_setter(var)
        else:
            variability = Fmi2Variability.continuous if var.type == "Real" else Fmi2Variability.discrete
            kwargs.update(causality=Fmi2Causality.output, variability=variability, initial=Fmi2Initial.calculated)
            getter = self._output_getter(name)
            setter = self._output_setter(name)
        cls = {"Real": Real, "Boolean": Boolean, "String": String}[var.type]
        self.register_variable(cls(name, getter=getter, setter=setter, **kwargs), nested=False)

    def _value_getter(self, name: str):
        return lambda: self._values[name]

    def _output_getter(self, name: str):
        return lambda: self._outputs[name]

    def _value_setter(self, var: Var):
        def setter(value: Any) -> None:
            try:
                if var.kind == "parameter" and self._phase not in ("instantiated", "initialization"):
                    if self._coerce(var, value) != self._values[var.name]:
                        self._log(
                            f"parameter {var.name} is fixed after initialization; the new value {value!r} is ignored",
                            Fmi2Status.warning,
                        )
                    return
                self._values[var.name] = self._coerce(var, value)
            except Exception as exc:  # never raise into pythonfmu (it would be Fatal)
                self._log(f"cannot set {var.name} to {value!r}: {exc}", Fmi2Status.error)

        return setter

    def _output_setter(self, name: str):
        def setter(value: Any) -> None:
            self._log(f"{name} is an output and cannot be set; ignored", Fmi2Status.warning)

        return setter

    # ---------------------------------------------------------------- logging
    def _log(self, message: str, status: Fmi2Status = Fmi2Status.ok) -> None:
        """Log through pythonfmu; the importer treats the message as a printf format with '#' escapes (FMI 2.0)."""
        try:
            text = f"[{self.instance_name}] {message}".replace("%", "%%").replace("#", "##")
            self.log(text, status)
        except Exception:
            pass

    # ---------------------------------------------------------------- model description
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        # to_xml runs only at build time (inside pythonfmu's builder): fail the build loudly there
        if self._init_problem:
            raise RuntimeError(self._init_problem)
        root = super().to_xml(model_options or {})
        self._extend_model_description(root)
        return root

    def _extend_model_description(self, root: Element) -> None:
        # <UnitDefinitions> right after <CoSimulation> (schema order)
        units = Element("UnitDefinitions")
        for name, base, displays in UNITS:
            unit = SubElement(units, "Unit", {"name": name})
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in base})
            for dname, factor in displays:
                SubElement(unit, "DisplayUnit", {"name": dname, "factor": repr(factor)})
        position = [child.tag for child in root].index("CoSimulation") + 1
        root.insert(position, units)

        specs = {v.name: v for v in VARIABLES}
        index_of: dict[str, int] = {}
        model_variables = root.find("ModelVariables")
        for i, sv in enumerate(model_variables, start=1):
            spec = specs[sv.get("name")]
            index_of[spec.name] = i
            typed = sv[0]
            if spec.type == "Real":
                if spec.unit is not None:
                    typed.set("unit", spec.unit)
                if spec.display_unit is not None:
                    typed.set("displayUnit", spec.display_unit)
                if spec.min is not None:
                    typed.set("min", repr(float(spec.min)))
                if spec.max is not None:
                    typed.set("max", repr(float(spec.max)))
                if spec.kind != "output":  # exact start (pythonfmu writes 16 digits)
                    typed.set("start", repr(float(self._values[spec.name])))
            sv.set("description", self._describe(spec))

        # <ModelStructure>: outputs have no direct feedthrough (values at the communication point, computed by the
        # step that ended there); at initialization they depend on the parameters and on speed and Lambda.
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        initial = SubElement(structure, "InitialUnknowns")
        knowns = [index_of[n] for n in ("rotor.speed", "bearing.Lambda", *PARAMETER_NAMES)]
        deps = " ".join(str(i) for i in sorted(knowns))
        for name in OUTPUT_NAMES:
            SubElement(outputs, "Unknown", {"index": str(index_of[name]), "dependencies": ""})
        for name in OUTPUT_NAMES:
            SubElement(initial, "Unknown", {"index": str(index_of[name]), "dependencies": deps})

    def _describe(self, spec: Var) -> str:
        text = spec.description
        box = (self._manifest.get("describe") or {}) if isinstance(self._manifest, dict) else {}
        if spec.name == "rotor.speed" and box.get("speed"):
            lo, hi = box["speed"]
            text += (
                f" Training range {lo:.6g} to {hi:.6g} rad/s ({lo * _RPM_PER_RAD_S:.6g} to "
                f"{hi * _RPM_PER_RAD_S:.6g} rpm)."
            )
        if spec.name == "bearing.Lambda" and box.get("compressibility_number"):
            lo, hi = box["compressibility_number"]
            text += f" Training range {lo:.6g} to {hi:.6g}."
        return text

    # ---------------------------------------------------------------- FMI life cycle
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        try:
            self._start_time = float(start_time)
            self._time = self._start_time
        except Exception as exc:
            self._log(f"setupExperiment: {exc}", Fmi2Status.error)

    def enter_initialization_mode(self):
        self._phase = "initialization"

    def exit_initialization_mode(self):
        try:
            self._initialize()
        except BaseException as exc:
            self._fail(f"initialization failed: {self._explain(exc)}")
        self._phase = "stepping"

    def terminate(self):
        self._phase = "terminated"

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._do_step(float(current_time), float(step_size))
        except BaseException as exc:  # never let anything reach pythonfmu (Fatal)
            self._log(f"step from t = {_fmt_time(current_time)} s discarded: {self._explain(exc)}", Fmi2Status.discard)
            return False

    # ---------------------------------------------------------------- set-up
    def _fail(self, reason: str) -> None:
        self._failure = reason
        self._log(reason, Fmi2Status.error)

    def _resolve_model_path(self) -> str:
        name = self._values["model.file"]
        if not name:
            raise ValueError("parameter model.file is empty")
        path = Path(name)
        if not path.is_absolute():
            path = Path(self.resources) / path
        return str(path)

    def _load_backend(self, model_path: str) -> None:
        package = self._manifest["package"]
        _import_runtime_package(Path(self.resources), package)
        self._errors = importlib.import_module(package + ".fmu.protocol")
        module = importlib.import_module(self._manifest.get("backend_module", package + ".fmu.backend"))
        backend_class = module.Backend
        backend = backend_class.load(model_path)
        missing = [m for m in _BACKEND_METHODS if not callable(getattr(backend, m, None))]
        if missing:
            raise TypeError(f"the backend {backend_class.__name__} lacks {', '.join(missing)}")
        self._backend = backend
        self._model_path = model_path
        try:  # small-matrix numerics are slower with several BLAS threads: one thread inside the backend calls
            from threadpoolctl import ThreadpoolController

            self._threadpool = ThreadpoolController()
        except Exception:
            self._threadpool = None
        self._log(f"loaded model {model_path} with {module.__name__}.Backend", Fmi2Status.ok)

    @contextlib.contextmanager
    def _forward_warnings(self):
        """Capture Python warnings (e.g. ExtrapolationWarning) and log each distinct one once, as a Warning."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                yield
            finally:
                for w in caught:
                    text = f"{w.category.__name__}: {w.message}"
                    if text not in self._logged_warnings:
                        self._logged_warnings.add(text)
                        self._log(text, Fmi2Status.warning)

    def _numerics(self, method: str, *args, **kwargs):
        """Call ``backend.start`` / ``backend.advance`` with BLAS limited to one thread (when threadpoolctl is
        installed): the small dense systems of the h-ROM get slower with several threads."""
        if self._threadpool is not None:
            with self._threadpool.limit(limits=1, user_api="blas"):
                return getattr(self._backend, method)(*args, **kwargs)
        return getattr(self._backend, method)(*args, **kwargs)

    def _check_inputs(self) -> str | None:
        for name in INPUT_NAMES:
            if not _finite(self._values[name]):
                return f"input {name} = {self._values[name]!r} is not finite"
        if self._values["rotor.speed"] <= 0.0:
            return f"input rotor.speed = {self._values['rotor.speed']!r} rad/s must be > 0"
        if self._values["bearing.Lambda"] <= 0.0:
            return f"input bearing.Lambda = {self._values['bearing.Lambda']!r} must be > 0"
        return None

    def _check_parameters(self) -> str | None:
        for name in PARAMETER_NAMES:
            spec = next(v for v in VARIABLES if v.name == name)
            if spec.type == "Real" and not _finite(self._values[name]):
                return f"parameter {name} = {self._values[name]!r} is not finite"
        if self._values["solver.max_step"] <= 0.0:
            return f"parameter solver.max_step = {self._values['solver.max_step']!r} s must be > 0"
        for name in ("imbalance.U1", "imbalance.U2"):
            if self._values[name] < 0.0:
                return f"parameter {name} = {self._values[name]!r} kg m must be >= 0"
        return None

    def _initialize(self) -> None:
        if self._failure:
            self._log(self._failure, Fmi2Status.error)
            return
        problem = self._check_parameters() or self._check_inputs()
        if problem:
            self._fail(f"initialization failed: {problem}")
            return
        self._load_backend(self._resolve_model_path())
        v = self._values
        with self._forward_warnings():
            self._numerics(
                "start",
                time=self._start_time,
                speed=v["rotor.speed"],
                compressibility_number=v["bearing.Lambda"],
                initial_position=(v["init.eps_x"], v["init.eps_y"], v["init.zeta"], v["init.phi"]),
                imbalance=((v["imbalance.U1"], v["imbalance.phase1"]), (v["imbalance.U2"], v["imbalance.phase2"])),
                max_step=v["solver.max_step"],
                strict=v["rom.strict"],
            )
            outputs, problem = self._read_outputs()
        if problem:
            self._fail(f"initialization failed: {problem}")
            return
        self._outputs = outputs
        self._time = self._start_time
        self._was_in_domain = bool(outputs["rom.in_domain"])
        if not self._was_in_domain:
            self._log(self._domain_message(outputs, "starts"), Fmi2Status.warning)

    def _read_outputs(self) -> tuple[dict[str, Any], str | None]:
        values = self._backend.outputs()
        outputs: dict[str, Any] = {}
        missing = [n for n in BACKEND_OUTPUT_NAMES if n not in values]
        if missing:
            return {}, f"the backend outputs lack {', '.join(missing)}"
        for name in BACKEND_OUTPUT_NAMES:
            outputs[name] = float(values[name])
            if not math.isfinite(outputs[name]):
                return {}, f"the backend returned a non-finite output {name} = {outputs[name]!r}"
        outputs["rom.in_domain"] = bool(self._backend.in_domain())
        outputs["rom.distance"] = float(self._backend.distance())
        if not math.isfinite(outputs["rom.distance"]):
            return {}, f"the backend returned a non-finite rom.distance = {outputs['rom.distance']!r}"
        return outputs, None

    def _domain_message(self, outputs: dict[str, Any], verb: str) -> str:
        return (
            f"(speed, Lambda) = ({self._values['rotor.speed']:.6g} rad/s, {self._values['bearing.Lambda']:.6g}) "
            f"{verb} outside the training box at t = {_fmt_time(self._time)} s (normalised distance "
            f"{outputs['rom.distance']:.3g}); the model extrapolates (rom.in_domain = false)"
        )

    # ---------------------------------------------------------------- stepping
    def _discard(self, t0: float, t1: float, reason: str) -> bool:
        self._log(
            f"step from t = {_fmt_time(t0)} s to {_fmt_time(t1)} s discarded (state kept at t = "
            f"{_fmt_time(self._time)} s): {reason}",
            Fmi2Status.discard,
        )
        return False

    def _do_step(self, current_time: float, step_size: float) -> bool:
        t_end = current_time + step_size
        if self._phase != "stepping":
            when = "after fmi2Terminate" if self._phase == "terminated" else "before exitInitializationMode"
            return self._discard(current_time, t_end, f"doStep called {when}")
        if self._failure:
            return self._discard(current_time, t_end, f"the instance is unusable: {self._failure}")
        if not (math.isfinite(current_time) and math.isfinite(step_size)) or step_size < 0.0:
            return self._discard(current_time, t_end, f"invalid communication step size {step_size!r}")
        if abs(current_time - self._time) > 1e-9 * max(1.0, abs(self._time)):
            return self._discard(
                current_time,
                t_end,
                f"currentCommunicationPoint {current_time!r} s differs from "
                f"the FMU time {self._time!r} s (use setFMUstate to go back)",
            )
        if t_end <= self._time:
            return True  # zero-length step: nothing to integrate
        problem = self._check_inputs()
        if problem:
            return self._discard(current_time, t_end, problem)

        v = self._values
        strict = bool(v["rom.strict"])
        with self._forward_warnings():
            # restored if the step fails; a backend that declares STATE_IS_FRESH returns new objects every time
            state = self._backend.get_state()
            snapshot = state if getattr(self._backend, "STATE_IS_FRESH", False) else copy_state(state)
            try:
                self._numerics(
                    "advance",
                    t_end,
                    speed=v["rotor.speed"],
                    compressibility_number=v["bearing.Lambda"],
                    load=(v["load.Fx"], v["load.Fy"], v["load.Mx"], v["load.My"]),
                )
                outputs, problem = self._read_outputs()
                if problem is None and strict and not outputs["rom.in_domain"]:
                    problem = (
                        f"(speed, Lambda) = ({v['rotor.speed']:.6g} rad/s, {v['bearing.Lambda']:.6g}) is "
                        f"outside the training box (normalised distance {outputs['rom.distance']:.3g}) and "
                        "rom.strict = true"
                    )
            except BaseException as exc:
                problem = self._explain(exc)
            if problem is not None:
                return self._rollback(snapshot, current_time, t_end, problem)

        self._outputs = outputs
        self._time = t_end
        in_domain = bool(outputs["rom.in_domain"])
        if in_domain != self._was_in_domain:
            if in_domain:
                self._log(f"(speed, Lambda) back inside the training box at t = {_fmt_time(t_end)} s", Fmi2Status.ok)
            else:
                self._log(self._domain_message(outputs, "moved"), Fmi2Status.warning)
            self._was_in_domain = in_domain
        return True

    def _rollback(self, snapshot: Any, t0: float, t1: float, reason: str) -> bool:
        try:
            self._backend.set_state(copy_state(snapshot))
        except BaseException as exc:
            self._failure = f"restoring the state after a failed step failed: {self._explain(exc)}"
            reason += f"; {self._failure}"
        return self._discard(t0, t1, reason)

    def _explain(self, exc: BaseException) -> str:
        """One-line description of an exception; known gbrom errors with their attributes."""
        errors = self._errors
        name = type(exc).__name__
        if errors is not None and isinstance(exc, errors.RotorContactError):
            return (
                f"{name}: rotor contact in bearing {exc.bearing} at t = {_fmt_time(exc.time)} s, angle "
                f"{exc.angle * _DEG_PER_RAD:.1f} deg, minimum film {exc.min_film:.3g} m"
            )
        if errors is not None and isinstance(exc, errors.SolverError):
            return f"{name}: solver failure at t = {_fmt_time(exc.time)} s: {exc.reason}"
        if errors is not None and isinstance(exc, errors.OutOfDomainError):
            return f"{name}: outside the training box (normalised distance {exc.distance:.3g}): {exc}"
        if isinstance(exc, ValueError) or (errors is not None and isinstance(exc, errors.GbromError)):
            return f"{name}: {exc}"
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
        return f"unexpected {name}: {exc}{where}"

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        try:
            backend_state = None
            if self._backend is not None and self._phase in ("stepping", "terminated") and not self._failure:
                with self._forward_warnings():
                    backend_state = copy_state(self._backend.get_state())
                encode_state(backend_state)  # fail here (logged), not later in a static serializer
            return {
                "format": STATE_FORMAT,
                "tag": self._tag,
                "phase": self._phase,
                "start_time": self._start_time,
                "time": self._time,
                "values": dict(self._values),
                "outputs": dict(self._outputs),
                "failure": self._failure,
                "was_in_domain": self._was_in_domain,
                "logged_warnings": sorted(self._logged_warnings),
                "model_path": self._model_path,
                "backend": backend_state,
            }
        except BaseException as exc:
            self._log(f"getFMUstate failed: {self._explain(exc)}", Fmi2Status.error)
            return {"format": STATE_FORMAT, "invalid": f"getFMUstate failed: {self._explain(exc)}"}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
                raise ValueError("not a gbrom FMU state")
            if "invalid" in state:
                raise ValueError(state["invalid"])
            if state["tag"] != self._tag:
                raise ValueError(f"the state comes from another FMU build ({state['tag']!r}, this is {self._tag!r})")
            if set(state["values"]) != set(self._values):
                raise ValueError("the state has other variables than this FMU")
            backend_state = state["backend"]
            if backend_state is not None:
                model_path = state["model_path"]
                if self._backend is None or model_path != self._model_path:
                    self._load_backend(model_path)
                with self._forward_warnings():
                    self._backend.set_state(copy_state(backend_state))
            self._values.clear()
            self._values.update(state["values"])
            self._outputs = dict(state["outputs"])
            self._phase = state["phase"]
            self._start_time = float(state["start_time"])
            self._time = float(state["time"])
            self._failure = state["failure"]
            self._was_in_domain = bool(state["was_in_domain"])
            self._logged_warnings = set(state["logged_warnings"])
        except BaseException as exc:
            self._fail(f"setFMUstate failed, the instance is unusable: {self._explain(exc)}")

    # pythonfmu calls these two on the class (not the instance); whatever happens they must not raise
    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        try:
            return state_to_bytes(state)
        except BaseException as exc:
            return state_to_bytes({"format": STATE_FORMAT, "invalid": f"serializing the state failed: {exc}"})

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        try:
            return state_from_bytes(data)
        except BaseException as exc:
            return {"format": STATE_FORMAT, "invalid": f"de-serializing the state failed: {exc}"}
