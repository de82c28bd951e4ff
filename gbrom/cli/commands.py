"""The ``gbrom`` command-line interface (click).

Subcommands: ``simulate``, ``compare``, ``train``, ``build-fmu``, ``stability``, ``info`` and ``demo`` (the README's
main job). ``gbrom --help`` and ``gbrom COMMAND --help`` describe every option.

Conventions shared by the subcommands:

* speeds are given with a unit: ``100krpm``, ``100000rpm``, ``10471.98rad/s``; a bare number is krpm; allowed
  1..1000 krpm;
* ε₀ = (ε_x, ε_y, ζ̄, φ̄) is nondimensional (eccentricity ratios of the rotor centre and tilts ζ̄ = ζR/c,
  φ̄ = φR/c); a tilt written with ``deg`` follows the paper, whose "3°" is the nondimensional tilt 3π/180 = 0.0524;
* the parametric model file is ``--model-file PATH``, else ``$GBROM_MODEL``, else the shipped
  ``models/default-40x40.npz`` next to the package (editable install) or in the current directory;
* bad arguments exit with status 2 and one line naming the option; a run that cannot go on (rotor contact,
  solver failure, point out of the training box, unreadable model file, FMU failure) prints ``error: ...`` and
  exits with status 1.

FMUs are always run through fmpy in a child process (:func:`run_fmu`), which ends with ``os._exit`` after writing
its results: a known heap-corruption abort at interpreter exit after FMU use can then never turn a good run red.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import numpy as np

from .. import __version__
from ..errors import GbromError, ModelFileError, ParameterError

__all__ = [
    "DEFAULT_MODEL_NAME",
    "MODEL_ENV",
    "FmuRunError",
    "cli",
    "default_model_path",
    "main",
    "parse_eps0",
    "parse_grid",
    "parse_lambda",
    "parse_lambda_list",
    "parse_ranks",
    "parse_speed",
    "parse_speed_list",
    "parse_tilt",
    "run_fmu",
]

DEFAULT_MODEL_NAME = "default-40x40.npz"
MODEL_ENV = "GBROM_MODEL"
SPEED_RANGE_KRPM = (1.0, 1000.0)
_RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
_KRPM = 1e3 * _RPM
_DEG = math.pi / 180.0

#: The paper's test point #4 (the demo): 87 krpm, Λ = 38, ε₀ = (0.2, 0.2, 3°, −3°) in the paper's convention.
DEMO_SPEED_KRPM = 87.0
DEMO_LAMBDA = 38.0
DEMO_EPS0 = (0.2, 0.2, 3.0 * _DEG, -3.0 * _DEG)


def _create_hint(option_name: str = "--model-file PATH") -> str:
    return (
        f"create it with `gbrom train --output models/{DEFAULT_MODEL_NAME}` "
        f"(or `python scripts/train_default_model.py`), or pass {option_name} / set {MODEL_ENV}"
    )


class FmuRunError(GbromError):
    """An FMU run through fmpy failed or stopped before its stop time."""


# =====================================================================================================================
# argument parsing (plain functions raising ValueError; the click types below wrap them)
# =====================================================================================================================
_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_QUANTITY_RE = re.compile(rf"^\s*({_NUMBER})\s*([^\d\s][^\s]*)?\s*$")
_SPEED_UNITS = {"": _KRPM, "krpm": _KRPM, "rpm": _RPM, "rad/s": 1.0}


def _speed_range_text() -> str:
    lo, hi = SPEED_RANGE_KRPM
    return f"allowed {lo:g}..{hi:g} krpm ({lo * 1e3:.0f}..{hi * 1e3:.0f} rpm, {lo * _KRPM:.7g}..{hi * _KRPM:.7g} rad/s)"


def parse_speed(text: str | float) -> float:
    """A rotor speed with an optional unit (``krpm``, ``rpm``, ``rad/s``; bare number: krpm) -> ω [rad/s].

    Raises
    ------
    ValueError
        Not a number, an unknown unit, or outside 1..1000 krpm.
    """
    m = _QUANTITY_RE.match(str(text))
    if not m:
        raise ValueError(
            f"{text!r} is not a speed: give a number with an optional unit krpm, rpm or rad/s "
            "(e.g. 100krpm, 100000rpm, 10471.98rad/s; a bare number is krpm)"
        )
    value, unit = float(m.group(1)), (m.group(2) or "")
    factor = _SPEED_UNITS.get(unit.lower())
    if factor is None:
        raise ValueError(
            f"unknown speed unit {unit!r} in {str(text).strip()!r}: use krpm, rpm or rad/s (a bare number is krpm)"
        )
    k = value * factor / _KRPM
    lo, hi = SPEED_RANGE_KRPM
    if not (math.isfinite(k) and lo * (1 - 1e-12) <= k <= hi * (1 + 1e-12)):
        raise ValueError(f"{str(text).strip()} = {k:.6g} krpm is out of range: {_speed_range_text()}")
    return _canonical_speed(k)


def _canonical_speed(k: float) -> float:
    """ω [rad/s] of ``k`` krpm rounded to 12 significant digits, computed as :func:`gbrom.parameters.krpm` does:
    100krpm, 100000rpm and 10471.975511965977rad/s give the same float as the training plan's ``krpm(100)``
    (a point on the edge of a training box must not look outside it by one ulp)."""
    from ..parameters import krpm

    return krpm(float(f"{k:.12g}"))


def parse_lambda(text: str | float) -> float:
    """A compressibility number Λ = 6μωR²/(p_a c²): a finite number > 0."""
    try:
        lam = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{text!r} is not a number: Λ must be a finite number > 0") from None
    if not (math.isfinite(lam) and lam > 0):
        raise ValueError(f"{text} is out of range: Λ must be a finite number > 0")
    return lam


def parse_tilt(text: str) -> float:
    """A nondimensional tilt ζ̄ = ζR/c: a bare number, or ``<x>deg`` meaning x·π/180 (the paper's convention)."""
    m = _QUANTITY_RE.match(str(text))
    if not m:
        raise ValueError(f"{text!r} is not a tilt: give a nondimensional number or degrees like 3deg")
    value, unit = float(m.group(1)), (m.group(2) or "").lower()
    if unit in ("deg", "°"):
        value *= _DEG
    elif unit:
        raise ValueError(f"unknown tilt unit {m.group(2)!r} in {text!r}: give a nondimensional number or <x>deg")
    if not math.isfinite(value):
        raise ValueError(f"tilt {text!r} is not finite")
    return value


def parse_eps0(values) -> tuple[float, float, float, float]:
    """ε₀ = (ε_x, ε_y, ζ̄, φ̄) from four strings: eccentricity ratios (numbers) and tilts (:func:`parse_tilt`)."""
    values = list(values)
    if len(values) != 4:
        raise ValueError(f"needs 4 values EX EY ZETA PHI, got {len(values)}")
    out = []
    for name, v in zip(("EX", "EY"), values[:2], strict=True):
        try:
            x = float(v)
        except ValueError:
            raise ValueError(f"{name} = {v!r} is not a number (eccentricity ratio, no unit)") from None
        if not math.isfinite(x):
            raise ValueError(f"{name} = {v!r} is not finite")
        out.append(x)
    if math.hypot(out[0], out[1]) >= 1.0:
        e = math.hypot(out[0], out[1])
        raise ValueError(f"|(EX, EY)| = {e:.4g} must be < 1 (eccentricity ratios of the rotor centre)")
    for name, v in zip(("ZETA", "PHI"), values[2:], strict=True):
        try:
            out.append(parse_tilt(v))
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    return tuple(out)


def parse_grid(text: str):
    """``N`` (an N × N grid) or ``NxM`` (n_θ × n_z) -> :class:`~gbrom.parameters.Grid`."""
    from ..parameters import Grid

    m = re.fullmatch(r"\s*(\d+)\s*(?:[xX×]\s*(\d+))?\s*", str(text))
    if not m:
        raise ValueError(f"{text!r} is not a grid: give N (N × N) or NxM (n_theta × n_z), e.g. 40 or 21x11")
    n_theta = int(m.group(1))
    n_z = int(m.group(2)) if m.group(2) else n_theta
    try:
        return Grid(n_theta, n_z)
    except ParameterError as exc:
        raise ValueError(f"{exc} (allowed: n_theta 9..2000, n_z 5..2000)") from None


def _parse_list(text: str, parse_one, *, what: str) -> list[float]:
    text = str(text).strip()
    if not text:
        raise ValueError(f"empty {what} list")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"{text!r}: a range is start:stop:count")
        start, stop = parse_one(parts[0]), parse_one(parts[1])
        try:
            count = int(parts[2])
        except ValueError:
            raise ValueError(f"{text!r}: the count {parts[2]!r} must be an integer >= 1") from None
        if count < 1 or count > 10000:
            raise ValueError(f"{text!r}: the count must be in 1..10000")
        if count == 1 and start != stop:
            raise ValueError(f"{text!r}: a range of one value needs start == stop")
        vals = [float(v) for v in np.linspace(start, stop, count)]
        if parse_one is parse_speed:
            vals = [_canonical_speed(v / _KRPM) for v in vals]
        else:
            vals = [float(f"{v:.12g}") for v in vals]
    else:
        vals = [parse_one(p) for p in text.split(",") if p.strip()]
        if not vals:
            raise ValueError(f"empty {what} list")
    vals = sorted(vals)
    if any(b - a <= 1e-12 * max(abs(a), 1.0) for a, b in itertools.pairwise(vals)):
        raise ValueError(f"{text!r}: the {what} values must be distinct")
    return vals


def parse_speed_list(text: str) -> list[float]:
    """Speeds [rad/s] from ``start:stop:count`` or ``a,b,c`` (each a speed as in :func:`parse_speed`), sorted."""
    return _parse_list(text, parse_speed, what="speed")


def parse_lambda_list(text: str) -> list[float]:
    """Compressibility numbers from ``start:stop:count`` or ``a,b,c``, sorted."""
    return _parse_list(text, parse_lambda, what="Λ")


def parse_ranks(text: str) -> dict[str, Any]:
    """``film=20,gamma=10,...`` -> keyword arguments of :class:`~gbrom.rom.bases.ReductionRanks`."""
    from dataclasses import fields

    from ..rom.bases import ReductionRanks

    names = [f.name for f in fields(ReductionRanks)]
    out: dict[str, Any] = {}
    for item in str(text).split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            raise ValueError(f"{item.strip()!r} is not NAME=VALUE (names: {', '.join(names)})")
        if key not in names:
            raise ValueError(f"unknown rank {key!r} (names: {', '.join(names)})")
        if key == "method":
            out[key] = value
            continue
        try:
            out[key] = int(value)
        except ValueError:
            raise ValueError(f"rank {key} = {value!r} must be an integer") from None
        lo = 0 if key == "oversampling" else 1
        if out[key] < lo:
            raise ValueError(f"rank {key} = {out[key]} must be >= {lo}")
    return out


class _Parsed(click.ParamType):
    """A click type around one of the parse functions (its ValueError becomes a BadParameter, exit status 2)."""

    def __init__(self, name: str, fn, metavar: str | None = None):
        self.name = name
        self._fn = fn
        self._metavar = metavar

    def get_metavar(self, param, ctx=None):  # click >= 8.2 passes ctx
        return self._metavar

    def convert(self, value, param, ctx):
        if not isinstance(value, str):
            return value  # already converted (defaults given as objects)
        try:
            return self._fn(value)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


SPEED = _Parsed("speed", parse_speed, "SPEED")
LAMBDA = _Parsed("lambda", parse_lambda, "LAMBDA")
GRID = _Parsed("grid", parse_grid, "N|NxM")
SPEEDS = _Parsed("speeds", parse_speed_list, "LIST|START:STOP:COUNT")
LAMBDAS = _Parsed("lambdas", parse_lambda_list, "LIST|START:STOP:COUNT")
RANKS = _Parsed("ranks", parse_ranks, "NAME=N,...")
REVOLUTIONS = click.FloatRange(0.0, 1e5, min_open=True)


def _eps0_callback(ctx, param, value):
    if value is None or len(value) == 0:
        return (0.0, 0.0, 0.0, 0.0)
    try:
        return parse_eps0(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc), ctx, param) from None


# =====================================================================================================================
# model file resolution
# =====================================================================================================================
def default_model_path() -> Path:
    """The shipped model: ``models/default-40x40.npz`` next to the package's parent directory (editable install /
    source tree), else in the current directory; the first candidate when neither exists."""
    candidates = [
        Path(__file__).resolve().parents[2] / "models" / DEFAULT_MODEL_NAME,
        Path.cwd() / "models" / DEFAULT_MODEL_NAME,
    ]
    for c in candidates:
        if c.is_file():
            return c
    return candidates[0]


def _model_source(option: Path | None) -> tuple[Path, str]:
    if option is not None:
        return Path(option), "'--model-file'"
    env = os.environ.get(MODEL_ENV, "").strip()
    if env:
        return Path(env), f"'--model-file' (from ${MODEL_ENV})"
    return default_model_path(), "'--model-file' (default model)"


def resolve_model_path(option: Path | None, option_name: str = "--model-file") -> Path:
    """``--model-file``, else ``$GBROM_MODEL``, else the shipped model; a missing file is a usage error."""
    path, hint = _model_source(option)
    if not path.is_file():
        hint = hint.replace("--model-file", option_name)
        what = "--model-file PATH" if option_name == "--model-file" else option_name
        raise click.BadParameter(f"model file {path} not found: {_create_hint(what)}", param_hint=hint)
    return path


def _model_path_if_any(option: Path | None) -> Path | None:
    """Like :func:`resolve_model_path` but None when only the (missing) default would be used."""
    path, _ = _model_source(option)
    if option is None and not os.environ.get(MODEL_ENV, "").strip() and not path.is_file():
        return None
    return resolve_model_path(option)


def _fom_setup(option: Path | None):
    """Physical parameters and training grid of the model file for a FOM run (``--model-file``, ``$GBROM_MODEL``
    or the shipped model when it exists), else the defaults (the paper's parameters, 40 × 40)."""
    from ..parameters import Grid, RotorBearingParameters
    from ..parametric.modelfile import read_metadata
    from ..parametric.training import TrainingPlan

    path = _model_path_if_any(option)
    if path is None:
        return RotorBearingParameters(), Grid(), None
    meta = read_metadata(path)
    try:
        params = RotorBearingParameters.from_dict(meta["parameters"])
        grid = TrainingPlan.from_dict(meta["plan"]).grid
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: invalid metadata ({_one_line(exc)})") from None
    return params, grid, path


def _load(path: Path):
    from ..parametric.modelfile import load_model

    return load_model(path)


# =====================================================================================================================
# the group, error mapping
# =====================================================================================================================
def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text.replace("pass allow_extrapolation=True", "pass --allow-extrapolation")


def _warning_printer():
    """A ``warnings.showwarning`` replacement: one line ``warning: ...`` per distinct message."""
    shown: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = _one_line(message) if isinstance(message, Warning) else " ".join(str(message).split())
        if text not in shown:
            shown.add(text)
            click.echo(f"warning: {text}", err=True)

    return show


class _GbromGroup(click.Group):
    """Maps gbrom's run-time errors to ``error: ...`` (exit 1) and parameter errors to usage errors (exit 2)."""

    def invoke(self, ctx):
        from ..execution.executors import TaskError
        from ..fmu.build import FmuBuildError

        with warnings.catch_warnings():
            warnings.showwarning = _warning_printer()
            try:
                return super().invoke(ctx)
            except (GbromError, FmuBuildError, OSError) as exc:
                self._fail(ctx, exc)
            except TaskError as exc:
                cause = exc.__cause__
                self._fail(ctx, cause if isinstance(cause, GbromError) else exc)
            except ParameterError as exc:
                msg = _one_line(exc)
                if msg.startswith("initial_position"):
                    raise click.BadParameter(msg.replace("initial_position", "ε₀", 1), param_hint="'--eps0'") from None
                raise click.UsageError(msg) from None

    @staticmethod
    def _fail(ctx, exc: BaseException):
        click.echo(f"error: {_one_line(exc)}", err=True)
        ctx.exit(1)


_CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 110}


@click.group(cls=_GbromGroup, context_settings=_CONTEXT)
@click.version_option(__version__, "--version", prog_name="gbrom", message="%(prog)s %(version)s")
def cli():
    """gbrom: parametric hyper-reduced model (h-ROM) of a rigid rotor on two herringbone-grooved gas bearings.

    \b
    Speeds take a unit: 100krpm, 100000rpm, 10471.98rad/s (a bare number is krpm; 1..1000 krpm).
    ε₀ = (EX, EY, ZETA, PHI) is nondimensional; a tilt in 'deg' follows the paper (3deg = 3π/180 = 0.0524).
    The parametric model is --model-file PATH, else $GBROM_MODEL, else models/default-40x40.npz.

    \b
    Examples:
      gbrom demo
      gbrom simulate --speed 87krpm --lambda 38 --eps0 0.2 0.2 3deg -3deg
      gbrom compare --speed 100krpm --lambda 25 --fmu
      gbrom stability --map --speeds 50:150:11 --lambdas 10,25,50
    """


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``gbrom`` and ``python -m gbrom``)."""
    cli.main(args=argv, prog_name="gbrom")


# =====================================================================================================================
# running the models
# =====================================================================================================================
@dataclass
class Run:
    """One timed simulation: the result, the total wall time compared, and its parts [s]."""

    label: str
    result: Any
    total: float
    parts: dict = field(default_factory=dict)
    note: str = ""


def _krpm(speed: float) -> float:
    return speed / _KRPM


def _point_text(speed: float, lam: float, eps0=None, imbalance: bool | None = None) -> str:
    text = f"{_krpm(speed):.6g} krpm ({speed:.6g} rad/s), Λ = {lam:.6g}"
    if eps0 is not None:
        text += f", ε₀ = ({', '.join(f'{v:.6g}' for v in eps0)})"
        tilts = [v / _DEG for v in eps0[2:]]
        if any(v != 0 for v in eps0[2:]):
            text += f" [tilts = {tilts[0]:.4g}°, {tilts[1]:.4g}° in the paper's convention]"
    if imbalance is not None:
        text += f", imbalance {'on' if imbalance else 'off'}"
    return text


def _sim_kwargs(eps0, imbalance, revolutions, opr) -> dict:
    return {
        "revolutions": float(revolutions),
        "outputs_per_revolution": int(opr),
        "initial_position": tuple(eps0),
        "imbalance": bool(imbalance),
    }


def run_fom_point(params, grid, speed, lam, **kw) -> Run:
    """FOM at one point; total = model construction + simulation (steady state included)."""
    from ..model.fom import FullOrderModel
    from ..parameters import OperatingPoint

    t0 = time.perf_counter()
    fom = FullOrderModel(params, grid)
    t1 = time.perf_counter()
    res = fom.simulate(OperatingPoint(speed, lam), **kw)
    t2 = time.perf_counter()
    return Run(f"FOM {grid.label()}", res, t2 - t0, {"build": t1 - t0, "simulate": t2 - t1})


def run_hrom_point(model, speed, lam, *, allow_extrapolation=False, **kw) -> Run:
    """h-ROM at one point; total = adaptation + simulation."""
    from ..parameters import OperatingPoint

    t0 = time.perf_counter()
    rom = model.adapt(speed, lam, allow_extrapolation=allow_extrapolation)
    t1 = time.perf_counter()
    res = rom.simulate(OperatingPoint(speed, lam), **kw)
    t2 = time.perf_counter()
    return Run("h-ROM", res, t2 - t0, {"adapt": t1 - t0, "simulate": t2 - t1})


_FMU_OUTPUTS = (
    *(f"bearing{b}.{q}" for b in (1, 2) for q in ("eps_x", "eps_y", "Fx", "Fy", "h_min")),
    "rotor.x",
    "rotor.y",
    "rotor.tilt_x",
    "rotor.tilt_y",
    "rotor.angle",
    "rom.distance",
)

_WORKER_CODE = "import sys; from gbrom.cli.commands import _fmu_worker; _fmu_worker(sys.argv[1])"


def _fmu_worker(request_path: str) -> None:
    """Body of the FMU child process: one ``fmpy.simulate_fmu``, results to an npz, then ``os._exit``."""
    code = 1
    req = json.loads(Path(request_path).read_text(encoding="utf-8"))
    try:
        from fmpy import simulate_fmu

        messages: list[str] = []

        def logger(component, instance, status, category, message):
            if status >= 1 and len(messages) < 200:
                label = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"][min(int(status), 5)]
                text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
                messages.append(f"{label}: {text}")

        t0 = time.perf_counter()
        res = simulate_fmu(
            req["fmu"],
            start_time=req["start_time"],
            stop_time=req["stop_time"],
            output_interval=req["output_interval"],
            start_values=req["start_values"],
            output=req["output"],
            debug_logging=True,
            logger=logger,
        )
        wall = time.perf_counter() - t0
        arrays = {name: np.asarray(res[name], dtype=float) for name in res.dtype.names}
        meta = {"wall_time": wall, "messages": messages}
        tmp = req["result"] + ".tmp.npz"
        np.savez(tmp, __meta__=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, req["result"])
        code = 0
    except BaseException as exc:  # report anything to the parent; never a traceback at interpreter exit
        Path(req["error"]).write_text(f"{type(exc).__name__}: {_one_line(exc)}", encoding="utf-8")
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def run_fmu(
    fmu_path: str | Path,
    *,
    params,
    speed: float,
    lam: float,
    initial_position=(0.0, 0.0, 0.0, 0.0),
    imbalance: bool = True,
    revolutions: float = 20.0,
    outputs_per_revolution: int = 50,
) -> Run:
    """Simulate the FMU through fmpy in a child process and return its outputs as a ``SimulationResult``.

    The communication step is one output interval (1/``outputs_per_revolution`` of a revolution) and the stop
    time ``revolutions`` periods, so the samples fall on the FOM's output times. The total time is that of
    ``simulate_fmu`` in the child (instantiation, model loading, adaptation and stepping; not the process start).

    Raises
    ------
    FmuRunError
        The child failed, or the FMU stopped (Discard) before the stop time.
    """
    from ..model.results import SimulationResult
    from ..parameters import OperatingPoint

    period = 2.0 * math.pi / speed
    stop = float(revolutions) * period
    n_out = round(revolutions * outputs_per_revolution)
    eps0 = tuple(float(v) for v in initial_position)
    start_values = {
        "rotor.speed": float(speed),
        "bearing.Lambda": float(lam),
        "init.eps_x": eps0[0],
        "init.eps_y": eps0[1],
        "init.zeta": eps0[2],
        "init.phi": eps0[3],
        "imbalance.U1": float(params.imbalance1) if imbalance else 0.0,
        "imbalance.U2": float(params.imbalance2) if imbalance else 0.0,
        "imbalance.phase1": float(params.imbalance1_phase),
        "imbalance.phase2": float(params.imbalance2_phase),
    }
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    with tempfile.TemporaryDirectory(prefix="gbrom_fmu_run_") as tmp:
        req = {
            "fmu": str(Path(fmu_path).resolve()),
            "start_time": 0.0,
            "stop_time": stop,
            "output_interval": stop / n_out,
            "start_values": start_values,
            "output": list(_FMU_OUTPUTS),
            "result": str(Path(tmp) / "result.npz"),
            "error": str(Path(tmp) / "error.txt"),
        }
        req_path = Path(tmp) / "request.json"
        req_path.write_text(json.dumps(req), encoding="utf-8")
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _WORKER_CODE, str(req_path)], env=env, capture_output=True, text=True, check=False
        )
        elapsed = time.perf_counter() - t0
        if not Path(req["result"]).is_file():
            err = Path(req["error"])
            if err.is_file():
                reason = err.read_text(encoding="utf-8")
            else:
                reason = (proc.stderr.strip().splitlines() or ["no message"])[-1]
            raise FmuRunError(f"the FMU run failed (child exit status {proc.returncode}): {reason}")
        with np.load(req["result"], allow_pickle=False) as data:
            meta = json.loads(str(data["__meta__"]))
            cols = {k: np.asarray(data[k]) for k in data.files if k != "__meta__"}
    t = cols["time"]
    if t.size == 0 or not math.isclose(float(t[-1]), stop, rel_tol=1e-9, abs_tol=1e-15):
        last = float(t[-1]) if t.size else 0.0
        detail = next((m for m in reversed(meta["messages"]) if m.startswith(("Discard", "Error", "Fatal"))), None)
        raise FmuRunError(
            f"the FMU run stopped at t = {last:.6g} s before stop_time = {stop:.6g} s "
            f"({max(t.size - 1, 0)} of {n_out} communication steps)"
            + (f"; last FMU message: {detail}" if detail else "")
        )
    if t.size != n_out + 1:
        raise FmuRunError(f"the FMU returned {t.size} samples, expected {n_out + 1}")
    c, R = params.ridge_clearance, params.rotor_radius
    k = t.size
    ecc = np.empty((k, 2, 2))
    force = np.empty((k, 2, 2))
    hmin = np.empty((k, 2))
    for b in (1, 2):
        ecc[:, b - 1, 0], ecc[:, b - 1, 1] = cols[f"bearing{b}.eps_x"], cols[f"bearing{b}.eps_y"]
        force[:, b - 1, 0], force[:, b - 1, 1] = cols[f"bearing{b}.Fx"], cols[f"bearing{b}.Fy"]
        hmin[:, b - 1] = cols[f"bearing{b}.h_min"]
    position = np.column_stack(
        [cols["rotor.x"] / c, cols["rotor.y"] / c, cols["rotor.tilt_x"] * R / c, cols["rotor.tilt_y"] * R / c]
    )
    wall = float(meta["wall_time"])
    result = SimulationResult(
        kind="FMU",
        time=t,
        rotor_position=position,
        rotor_angle=cols["rotor.angle"],
        eccentricity=ecc,
        bearing_force=force,
        min_film=hmin,
        clearance=c,
        speed=np.full(k, float(speed)),
        compressibility_number=np.full(k, float(lam)),
        stats={"wall_time": wall, "n_steps": k - 1, "revolutions": float(revolutions), "process_time": elapsed},
        info={
            "kind": "FMU",
            "fmu": str(fmu_path),
            "operating_point": OperatingPoint(speed, lam).describe(),
            "max_rom_distance": float(np.max(cols["rom.distance"])),
            "fmu_messages": meta["messages"][-20:],
        },
    )
    return Run("FMU (fmpy)", result, wall, {"simulate_fmu": wall}, f"child process {_fmt_s(elapsed)}")


def _build_fmu(model_path: Path, output: Path) -> tuple[Path, float]:
    try:
        from ..fmu.build import build_fmu
    except ImportError as exc:  # pragma: no cover - fmu_build imports nothing heavy
        raise FmuRunError(f"cannot import the FMU builder: {exc}") from None
    t0 = time.perf_counter()
    try:
        path = build_fmu(model_path, output)
    except ImportError as exc:
        raise FmuRunError(f"building the FMU needs pythonfmu (pip install pythonfmu): {exc}") from None
    return Path(path), time.perf_counter() - t0


def _check_fmpy() -> None:
    try:
        import fmpy  # noqa: F401
    except ImportError:
        raise FmuRunError("running the FMU needs fmpy (pip install fmpy)") from None


# =====================================================================================================================
# output helpers
# =====================================================================================================================
def _size(path: Path) -> str:
    n = Path(path).stat().st_size
    for unit, scale in (("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} B"


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.3g} s" if seconds < 100 else f"{seconds:.0f} s"


def _pct(fraction: float) -> str:
    p = 100.0 * float(fraction)
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.3g}" if p >= 0.001 else f"{p:.2e}"


def _slug(*parts) -> str:
    text = "_".join(str(p) for p in parts if p != "")
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text)


def _write_json(path: Path, data) -> Path:
    def default(o):
        if isinstance(o, np.ndarray | np.generic):
            return o.tolist()
        return str(o)

    path.write_text(json.dumps(data, indent=2, default=default) + "\n", encoding="utf-8")
    return path


def _orbit_figures(res) -> list[tuple[float, float, float]]:
    """Per bearing: orbit radius of the last revolution about its mean centre [-], final |ε| [-], max |F| [N]."""
    rev = np.asarray(res.revolutions)
    sel = rev >= rev[-1] - 1.0 - 1e-12
    out = []
    for b in (1, 2):
        orb = np.asarray(res.eccentricity)[:, b - 1]
        last = orb[sel]
        radius = float(np.mean(np.linalg.norm(last - last.mean(axis=0), axis=1)))
        fmax = float(np.max(np.linalg.norm(np.asarray(res.bearing_force)[:, b - 1], axis=1)))
        out.append((radius, float(np.linalg.norm(orb[-1])), fmax))
    return out


def _echo_summary(run: Run, extra: list[str] | None = None) -> None:
    res = run.result
    st = res.stats
    parts = " + ".join(f"{k} {_fmt_s(v)}" for k, v in run.parts.items())
    if run.note:
        parts += f"; {run.note}"
    click.echo(f"  wall time        {_fmt_s(run.total)} ({parts})")
    if res.kind == "FMU":
        click.echo(f"  steps            {st.get('n_steps', '?')} communication steps (fmpy co-simulation)")
    else:
        click.echo(
            f"  steps            {st.get('n_steps', '?')} integrator steps ({st.get('n_rejected', 0)} rejected), "
            f"{st.get('n_fev', '?')} f evals, {st.get('n_jev', '?')} Jacobians, {st.get('n_lu', '?')} LU; "
            f"integration {_fmt_s(st.get('wall_time', float('nan')))}"
        )
    click.echo(
        f"  duration         {st.get('revolutions', 0):g} revolutions = {res.time[-1] * 1e3:.5g} ms, {len(res)} samples"
    )
    c_um = res.clearance * 1e6
    for b, (radius, final, fmax) in enumerate(_orbit_figures(res), start=1):
        click.echo(
            f"  bearing {b}        orbit radius (last revolution) {radius:.4g} c = {radius * c_um:.4g} µm, "
            f"final |ε| = {final:.4g}, max |F| = {fmax:.4g} N"
        )
    for line in extra or []:
        click.echo(line)


def _point_options(f):
    """--speed, --lambda, --eps0, --imbalance, --revolutions, --outputs-per-revolution."""
    opts = [
        click.option(
            "--speed",
            type=SPEED,
            default="100krpm",
            show_default=True,
            help="Rotor speed with unit krpm, rpm or rad/s (bare number: krpm); 1..1000 krpm.",
        ),
        click.option(
            "--lambda",
            "lam",
            type=LAMBDA,
            default="25",
            show_default=True,
            help="Compressibility number Λ = 6μωR²/(p_a c²) > 0 (with the speed it sets the ambient pressure).",
        ),
        click.option(
            "--eps0",
            nargs=4,
            type=str,
            default=None,
            callback=_eps0_callback,
            metavar="EX EY ZETA PHI",
            help="Initial rotor position, nondimensional: eccentricity ratios EX, EY of the centre and tilts "
            "ZETA = ζR/c, PHI = φR/c. A tilt written 'Xdeg' means X·π/180, the paper's convention "
            "(its 3° is ζ̄ = 0.0524, not a physical 3°): --eps0 0.2 0.2 3deg -3deg. Default 0 0 0 0.",
        ),
        click.option("--imbalance/--no-imbalance", default=True, show_default=True, help="Imbalance forces on/off."),
        click.option(
            "--revolutions", type=REVOLUTIONS, default=20.0, show_default=True, help="Duration [revolutions]."
        ),
        click.option(
            "--outputs-per-revolution",
            "opr",
            type=click.IntRange(1, 10000),
            default=50,
            show_default=True,
            help="Output samples per revolution.",
        ),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


_MODEL_FILE_HELP = f"Parametric model file (default: ${MODEL_ENV}, else models/{DEFAULT_MODEL_NAME})."


def _model_file_option(f):
    return click.option(
        "--model-file", type=click.Path(dir_okay=False, path_type=Path), default=None, help=_MODEL_FILE_HELP
    )(f)


def _extrapolation_option(f):
    return click.option(
        "--allow-extrapolation",
        is_flag=True,
        help="Let the h-ROM run farther outside its training box than the model's limit (with a warning).",
    )(f)


def _check_hrom_domain(model, speed, lam, allow_extrapolation: bool) -> None:
    """Raise OutOfDomainError for a point the h-ROM (or FMU) would refuse; warns for a mild extrapolation."""
    model.check_domain(speed, lam, allow_extrapolation=allow_extrapolation)


# =====================================================================================================================
# simulate
# =====================================================================================================================
@cli.command(context_settings=_CONTEXT)
@click.option(
    "--model",
    "kind",
    type=click.Choice(["fom", "hrom", "fmu"]),
    default="hrom",
    show_default=True,
    help="fom: full-order model; hrom: the parametric h-ROM adapted at the point; fmu: the FMU through fmpy.",
)
@_point_options
@click.option("--grid", type=GRID, default=None, help="FOM grid N (N×N) or NxM [default: the model's training grid].")
@_model_file_option
@click.option(
    "--fmu-file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="FMU for --model fmu (default: built from the model file into a temporary folder).",
)
@_extrapolation_option
@click.option("--output-dir", type=click.Path(file_okay=False, path_type=Path), default="out", show_default=True)
@click.option("--name", default=None, help="Base name of the output files [default: <model>_<speed>krpm_L<Λ>].")
def simulate(
    kind,
    speed,
    lam,
    eps0,
    imbalance,
    revolutions,
    opr,
    grid,
    model_file,
    fmu_file,
    allow_extrapolation,
    output_dir,
    name,
):
    """Simulate one operating point; write <dir>/<name>.csv, .npz and an orbit plot .png.

    \b
    Example:
      gbrom simulate --model hrom --speed 87krpm --lambda 38 --eps0 0.2 0.2 3deg -3deg
    """
    from ..analysis.plots import plot_orbits

    if grid is not None and kind != "fom":
        raise click.BadParameter("applies to --model fom only", param_hint="'--grid'")
    if fmu_file is not None and kind != "fmu":
        raise click.BadParameter("applies to --model fmu only", param_hint="'--fmu-file'")
    kw = _sim_kwargs(eps0, imbalance, revolutions, opr)
    extra: list[str] = []
    if kind == "fom":
        meta_params, meta_grid, _ = _fom_setup(model_file)
        grid = grid or meta_grid
        header = f"FOM {grid.label()}"
        click.echo(f"{header} simulation: {_point_text(speed, lam, eps0, imbalance)}")
        run = run_fom_point(meta_params, grid, speed, lam, **kw)
    else:
        path = resolve_model_path(model_file)
        model = _load(path)
        _check_hrom_domain(model, speed, lam, allow_extrapolation)
        d = model.describe()
        model_line = f"  model            {path} ({d['grid']}, {d['coupling']})"
        if kind == "hrom":
            click.echo(f"h-ROM simulation: {_point_text(speed, lam, eps0, imbalance)}")
            click.echo(model_line)
            run = run_hrom_point(model, speed, lam, allow_extrapolation=allow_extrapolation, **kw)
        else:
            _check_fmpy()
            click.echo(f"FMU simulation (fmpy, child process): {_point_text(speed, lam, eps0, imbalance)}")
            click.echo(model_line)
            with tempfile.TemporaryDirectory(prefix="gbrom_fmu_") as tmp:
                fmu = fmu_file
                if fmu is None:
                    fmu, t_build = _build_fmu(path, Path(tmp) / "GasBearingRotor.fmu")
                    click.echo(f"  FMU              built from the model in {_fmt_s(t_build)} (temporary)")
                else:
                    click.echo(f"  FMU              {fmu}")
                run = run_fmu(
                    fmu,
                    params=model.params,
                    speed=speed,
                    lam=lam,
                    initial_position=eps0,
                    imbalance=imbalance,
                    revolutions=revolutions,
                    outputs_per_revolution=opr,
                )
            if run.result.info.get("max_rom_distance", 0.0) > 0:
                dist = run.result.info["max_rom_distance"]
                extra.append(f"  note             outside the training box (normalised distance {dist:.3g})")
    res = run.result
    output_dir.mkdir(parents=True, exist_ok=True)
    base = name or _slug(kind, f"{_krpm(speed):.6g}krpm", f"L{lam:.6g}")
    csv_path = res.save_csv(output_dir / f"{base}.csv")
    npz_path = res.save_npz(output_dir / f"{base}.npz")
    png_path = plot_orbits(res, output_dir / f"{base}.png", labels=[run.label])
    _echo_summary(run, extra)
    click.echo(f"wrote {csv_path}, {npz_path}, {png_path}")


# =====================================================================================================================
# compare
# =====================================================================================================================
def _comparison_table(runs: list[Run], reference: Run) -> tuple[list[str], dict]:
    from ..analysis.metrics import orbit_error

    rows = []
    figures: dict[str, Any] = {}
    head = (
        f"{'model':<22} {'error e1 [%]':>12} {'error e2 [%]':>12} {'wall time [s]':>14} {'speed-up':>9}   "
        "wall time parts"
    )
    rows.append(head)
    rows.append("-" * len(head))
    for run in [reference, *runs]:
        if run is reference:
            e = (math.nan, math.nan)
            e_txt = ("(reference)", "")
        else:
            e = tuple(float(x) for x in orbit_error(run.result, reference.result))
            e_txt = (_pct(e[0]), _pct(e[1]))
        sp = reference.total / run.total
        parts = ", ".join(f"{k} {v:.3g}" for k, v in run.parts.items())
        if run.note:
            parts += f" ({run.note})"
        rows.append(f"{run.label:<22} {e_txt[0]:>12} {e_txt[1]:>12} {run.total:>14.3g} {sp:>8.3g}×   {parts}")
        figures[run.label] = {
            "kind": run.result.kind,
            "error_percent": None if run is reference else [100 * e[0], 100 * e[1]],
            "wall_time_s": run.total,
            "wall_time_parts_s": run.parts,
            "integration_time_s": run.result.stats.get("wall_time"),
            "speedup": sp,
        }
    return rows, figures


@cli.command(context_settings=_CONTEXT)
@_point_options
@click.option("--grid", type=GRID, default=None, help="FOM grid N or NxM [default: the model's training grid].")
@_model_file_option
@click.option("--fmu", "with_fmu", is_flag=True, help="Also run the FMU through fmpy (in a child process).")
@click.option(
    "--fmu-file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="FMU for --fmu (default: built from the model file into a temporary folder).",
)
@_extrapolation_option
@click.option("--output-dir", type=click.Path(file_okay=False, path_type=Path), default="out", show_default=True)
@click.option("--name", default=None, help="Base name of the plot and JSON [default: compare_<speed>krpm_L<Λ>].")
def compare(
    speed,
    lam,
    eps0,
    imbalance,
    revolutions,
    opr,
    grid,
    model_file,
    with_fmu,
    fmu_file,
    allow_extrapolation,
    output_dir,
    name,
):
    """Compare the h-ROM (and with --fmu the FMU) against the FOM at one point.

    Prints the paper's error per bearing, e_i = ||X_i − X_i,FOM||_F / ||X_i,FOM||_F over the run, in %, and the
    wall times side by side with the speed-ups (h-ROM: adaptation + simulation; FOM: model build + simulation;
    FMU: the whole fmpy simulate_fmu call). Writes <dir>/<name>.png (plot_comparison) and <dir>/<name>.json.

    \b
    Example:
      gbrom compare --speed 87krpm --lambda 38 --eps0 0.2 0.2 3deg -3deg --fmu
    """
    from ..analysis.plots import plot_comparison

    if fmu_file is not None:
        with_fmu = True
    path = resolve_model_path(model_file)
    model = _load(path)
    _check_hrom_domain(model, speed, lam, allow_extrapolation)
    if with_fmu:
        _check_fmpy()
    grid = grid or model.plan.grid
    kw = _sim_kwargs(eps0, imbalance, revolutions, opr)
    click.echo(f"comparison at {_point_text(speed, lam, eps0, imbalance)}, {revolutions:g} revolutions")
    click.echo(f"  model: {path} ({model.describe()['grid']}, {model.coupling})")
    click.echo(f"  running FOM {grid.label()} ...")
    fom = run_fom_point(model.params, grid, speed, lam, **kw)
    click.echo("  running h-ROM ...")
    runs = [run_hrom_point(model, speed, lam, allow_extrapolation=allow_extrapolation, **kw)]
    build_time = None
    if with_fmu:
        with tempfile.TemporaryDirectory(prefix="gbrom_fmu_") as tmp:
            fmu = fmu_file
            if fmu is None:
                fmu, build_time = _build_fmu(path, Path(tmp) / "GasBearingRotor.fmu")
                click.echo(f"  built the FMU in {_fmt_s(build_time)} (not counted)")
            click.echo("  running the FMU (fmpy, child process) ...")
            runs.append(
                run_fmu(
                    fmu,
                    params=model.params,
                    speed=speed,
                    lam=lam,
                    initial_position=eps0,
                    imbalance=imbalance,
                    revolutions=revolutions,
                    outputs_per_revolution=opr,
                )
            )
    rows, figures = _comparison_table(runs, fom)
    click.echo("")
    for row in rows:
        click.echo(row)
    output_dir.mkdir(parents=True, exist_ok=True)
    base = name or _slug("compare", f"{_krpm(speed):.6g}krpm", f"L{lam:.6g}")
    png = plot_comparison(fom.result, [r.result for r in runs], output_dir / f"{base}.png", labels=[None] * len(runs))
    data = {
        "operating_point": {"speed_krpm": _krpm(speed), "speed_rad_s": speed, "Lambda": lam},
        "initial_position": list(eps0),
        "imbalance": imbalance,
        "revolutions": revolutions,
        "outputs_per_revolution": opr,
        "model_file": str(path),
        "fom_grid": grid.label(),
        "fmu_build_time_s": build_time,
        "error_metric": "relative Frobenius norm of the orbit per bearing (paper §5.2), in %",
        "results": figures,
    }
    js = _write_json(output_dir / f"{base}.json", data)
    click.echo(f"\nwrote {png}, {js}")


# =====================================================================================================================
# train
# =====================================================================================================================
@cli.command(context_settings=_CONTEXT)
@click.option("--grid", type=GRID, default="40", show_default=True, help="FOM grid N (N×N) or NxM of the snapshots.")
@click.option(
    "--speeds",
    type=SPEEDS,
    default="50,100,150",
    show_default=True,
    help="Training speeds: comma list or start:stop:count (krpm unless a unit is given).",
)
@click.option(
    "--lambdas",
    type=LAMBDAS,
    default="10,25,50",
    show_default=True,
    help="Training compressibility numbers: comma list or start:stop:count.",
)
@click.option("--revolutions", type=REVOLUTIONS, default=20.0, show_default=True, help="Duration of each snapshot run.")
@click.option(
    "--outputs-per-revolution",
    "opr",
    type=click.IntRange(1, 10000),
    default=50,
    show_default=True,
    help="Snapshots per revolution.",
)
@click.option(
    "--ranks",
    type=RANKS,
    default=None,
    help="Online ranks, e.g. film=20,gamma=10,f_v=3,u=10,v=20,w=10,g=6 (others keep the defaults: "
    "the recommended per-bearing ranks, or the paper's for --coupling joint).",
)
@click.option(
    "--stored-rank",
    type=click.IntRange(1, 10000),
    default=40,
    show_default=True,
    help="POD modes stored per training point (>= the online ranks).",
)
@click.option(
    "--coupling",
    type=click.Choice(["per-bearing", "joint"]),
    default="per-bearing",
    show_default=True,
    help="One reduced basis per bearing, or one for both (the paper).",
)
@click.option(
    "--adapt-method",
    type=click.Choice(["union", "grassmann", "nearest"]),
    default="union",
    show_default=True,
    help="Default adaptation of the bases to a new point.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Local worker processes for the snapshot runs (default: serial).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDR",
    help="Dask scheduler address (e.g. tcp://127.0.0.1:8786); exclusive with --workers.",
)
@click.option(
    "--cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=".cache/snapshots",
    show_default=True,
    help="Snapshot cache: an interrupted training resumes from it.",
)
@click.option("--no-cache", is_flag=True, help="Do not read or write the snapshot cache.")
@click.option(
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Model file to write [default: models/model-<grid>.npz].",
)
def train(
    grid,
    speeds,
    lambdas,
    revolutions,
    opr,
    ranks,
    stored_rank,
    coupling,
    adapt_method,
    workers,
    scheduler,
    cache,
    no_cache,
    output,
):
    """Train a parametric h-ROM: FOM snapshot runs at every (speed, Λ) of the tensor grid, POD and DEIM bases.

    \b
    Example (the shipped model):
      gbrom train --grid 40 --speeds 50,100,150 --lambdas 10,25,50 --output models/default-40x40.npz
    """
    from ..execution.executors import ExecutorSpec
    from ..parametric.modelfile import load_model, save_model
    from ..parametric.parametric_model import train_parametric_model
    from ..parametric.training import TrainingPlan
    from ..rom.bases import ReductionRanks

    try:
        spec = ExecutorSpec.from_cli(workers, scheduler)
    except ValueError as exc:
        raise click.UsageError(f"{exc} (give one of them)") from None
    base = ReductionRanks() if coupling == "joint" else ReductionRanks.recommended()
    try:
        online = ReductionRanks(**{**base.to_dict(), **(ranks or {})})
    except ParameterError as exc:
        raise click.BadParameter(str(exc), param_hint="'--ranks'") from None
    plan = TrainingPlan(
        speeds=tuple(speeds),
        compressibility_numbers=tuple(lambdas),
        grid=grid,
        revolutions=float(revolutions),
        outputs_per_revolution=int(opr),
        stored_rank=int(stored_rank),
    )
    output = output or Path("models") / f"model-{grid.label()}.npz"
    if output.suffix != ".npz":
        raise click.BadParameter(f"{output} must end in .npz", param_hint="'--output'")
    n = len(plan.points)
    click.echo(
        f"training on grid {grid.label()}: {len(speeds)} speeds [{', '.join(f'{_krpm(w):.4g}' for w in speeds)}] krpm "
        f"× {len(lambdas)} Λ [{', '.join(f'{x:.4g}' for x in lambdas)}] = {n} FOM runs of {revolutions:g} revolutions"
    )
    click.echo(
        f"  {coupling}, ranks {', '.join(f'{k}={v}' for k, v in online.to_dict().items())}, stored rank {stored_rank}, "
        f"executor {spec.kind}{f' ({spec.workers} workers)' if spec.workers and spec.workers > 1 else ''}, "
        f"cache {'off' if no_cache else cache}"
    )
    t0 = time.perf_counter()
    try:
        model = train_parametric_model(
            plan,
            ranks=online,
            coupling=coupling,
            method=adapt_method,
            executor=spec,
            cache_dir=None if no_cache else cache,
            progress=True,
        )
    except ImportError as exc:
        if spec.kind != "dask":
            raise
        raise GbromError(f"--scheduler needs dask.distributed (pip install distributed): {exc}") from None
    path = save_model(model, output)
    load_model(path)  # the written file must load (format, checksum, enough stored modes)
    cached = sum(bool(r.get("cached")) for p in model.info.get("point_stats", []) for r in p.get("runs", []))
    click.echo(
        f"wrote {path} ({_size(path)}) in {_fmt_s(time.perf_counter() - t0)}"
        + (f"; {cached} of {n} snapshot runs from the cache" if cached else "")
    )


# =====================================================================================================================
# build-fmu
# =====================================================================================================================
@cli.command("build-fmu", context_settings=_CONTEXT)
@click.argument("model", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--output",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    default="dist/GasBearingRotor.fmu",
    show_default=True,
    help="FMU to write (.fmu).",
)
def build_fmu_cmd(model, output):
    """Build the FMI 2.0 co-simulation FMU GasBearingRotor.fmu around a trained model (default: the shipped one)
    and validate it with fmpy (any validation problem is an error).

    \b
    Example:
      gbrom build-fmu models/default-40x40.npz --output dist/GasBearingRotor.fmu
    """
    if model is not None and not model.is_file():
        hint = f"create it with `gbrom train --output {model}` (or `python scripts/train_default_model.py`)"
        raise click.BadParameter(f"model file {model} not found: {hint}", param_hint="'MODEL'")
    path = model if model is not None else resolve_model_path(None, "MODEL")
    if output.suffix != ".fmu":
        raise click.BadParameter(f"{output} must end in .fmu", param_hint="'--output'")
    from ..parametric.modelfile import read_metadata

    read_metadata(path)  # a clear ModelFileError for a file that is not a gbrom model
    fmu, seconds = _build_fmu(path, output)
    click.echo(f"wrote {fmu} ({_size(fmu)}) in {_fmt_s(seconds)} from {path}; fmpy validation: no problems")


# =====================================================================================================================
# stability
# =====================================================================================================================
@cli.command(context_settings=_CONTEXT)
@click.option("--speed", type=SPEED, default="100krpm", show_default=True, help="Speed of a point analysis.")
@click.option("--lambda", "lam", type=LAMBDA, default="25", show_default=True, help="Λ of a point analysis.")
@click.option("--map", "do_map", is_flag=True, help="Compute a stability map over --speeds × --lambdas.")
@click.option(
    "--speeds",
    type=SPEEDS,
    default="50:150:11",
    show_default=True,
    help="Map speeds: start:stop:count or a comma list (krpm unless a unit is given).",
)
@click.option(
    "--lambdas",
    type=LAMBDAS,
    default="10,25,50",
    show_default=True,
    help="Map compressibility numbers: start:stop:count or a comma list.",
)
@click.option(
    "--model",
    "kind",
    type=click.Choice(["fom", "hrom"]),
    default="fom",
    show_default=True,
    help="fom: full-order model on --grid; hrom: the parametric h-ROM adapted at each point (much faster).",
)
@click.option("--grid", type=GRID, default=None, help="FOM grid N or NxM [default: 20].")
@_model_file_option
@click.option(
    "--method", type=click.Choice(["auto", "dense", "arnoldi"]), default="auto", show_default=True, help="Eigen-solver."
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes for the FOM map (the h-ROM map runs serially).",
)
@_extrapolation_option
@click.option("--output-dir", type=click.Path(file_okay=False, path_type=Path), default="out", show_default=True)
@click.option("--name", default=None, help="Base name of the map's PNG and CSV [default: stability_map_<model>].")
def stability(
    speed, lam, do_map, speeds, lambdas, kind, grid, model_file, method, workers, allow_extrapolation, output_dir, name
):
    """Linear stability of the static equilibrium: leading eigenvalue, growth rate [1/s], whirl ratio.

    \b
    Examples:
      gbrom stability --speed 100krpm --lambda 25
      gbrom stability --map --speeds 50:150:11 --lambdas 10,25,50 --model hrom
    """
    from ..analysis.stability import linear_stability, stability_map
    from ..parameters import Grid, OperatingPoint

    if grid is not None and kind != "fom":
        raise click.BadParameter("applies to --model fom only", param_hint="'--grid'")
    if workers is not None and not do_map:
        raise click.BadParameter("applies to --map only", param_hint="'--workers'")
    if kind == "fom":
        from ..model.fom import FullOrderModel

        params, _, _ = _fom_setup(model_file)
        grid = grid or Grid(20, 20)
        model = FullOrderModel(params, grid)
        label = f"FOM {grid.label()}"
    else:
        path = resolve_model_path(model_file)
        pmodel = _load(path)
        label = f"h-ROM ({path.name})"
    if not do_map:
        t0 = time.perf_counter()
        if kind == "hrom":
            model = pmodel.adapt(speed, lam, allow_extrapolation=allow_extrapolation)
        res = linear_stability(model, OperatingPoint(speed, lam), method=method)
        click.echo(f"{label}: {res.summary()}")
        click.echo(f"  ({res.eigenvalues.size} eigenvalues, {res.method}, {_fmt_s(time.perf_counter() - t0)})")
        return
    if kind == "hrom":
        for w in speeds:
            for x in lambdas:
                pmodel.check_domain(w, x, allow_extrapolation=allow_extrapolation)

        def factory(w, x):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # extrapolation warned once per point above
                return pmodel.adapt(w, x, allow_extrapolation=allow_extrapolation)

        target, executor, n_workers = factory, "serial", None
    else:
        target = model
        executor, n_workers = ("process", workers) if workers and workers > 1 else ("serial", None)
    click.echo(f"{label}: stability map over {len(speeds)} speeds × {len(lambdas)} Λ")
    t0 = time.perf_counter()
    smap = stability_map(target, speeds, lambdas, method=method, executor=executor, workers=n_workers, progress=True)
    elapsed = time.perf_counter() - t0
    output_dir.mkdir(parents=True, exist_ok=True)
    base = name or f"stability_map_{kind}"
    from ..analysis.plots import plot_stability_map

    png = plot_stability_map(smap, output_dir / f"{base}.png", title=f"Linear stability ({label})")
    csv_path = output_dir / f"{base}.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(
            [
                "speed_krpm",
                "speed_rad_s",
                "Lambda",
                "re_lambda",
                "im_lambda",
                "growth_rate_1_s",
                "whirl_ratio",
                "stable",
            ]
        )
        for i, w in enumerate(smap.speeds):
            for j, x in enumerate(smap.compressibility_numbers):
                z = complex(smap.leading[i, j])
                wr.writerow(
                    [
                        f"{_krpm(w):.8g}",
                        f"{w:.10g}",
                        f"{x:.8g}",
                        f"{z.real:.8g}",
                        f"{z.imag:.8g}",
                        f"{smap.growth_rate[i, j]:.8g}",
                        f"{smap.whirl_ratio[i, j]:.8g}",
                        int(bool(smap.stable[i, j])),
                    ]
                )
    head = f"{'speed [krpm]':>12} " + " ".join(f"{'Λ=' + format(x, '.4g'):>20}" for x in smap.compressibility_numbers)
    click.echo(head)
    for i, w in enumerate(smap.speeds):
        cells = []
        for j in range(smap.compressibility_numbers.size):
            z = complex(smap.leading[i, j])
            cells.append(f"{z.real:+.4f} {'stable' if z.real < 0 else 'UNSTABLE':>8}")
        click.echo(f"{_krpm(w):>12.4g} " + " ".join(f"{c:>20}" for c in cells))
    click.echo("  (Re λ of the leading eigenvalue, per radian of rotation)")
    for x in smap.compressibility_numbers:
        onset = smap.onset_speed(x)
        text = f"{_krpm(onset):.4g} krpm" if math.isfinite(onset) else "none in the range"
        click.echo(f"  onset of instability at Λ = {x:.4g}: {text}")
    click.echo(f"wrote {png}, {csv_path} ({_fmt_s(elapsed)})")


# =====================================================================================================================
# info
# =====================================================================================================================
def _info_model(path: Path) -> None:
    from ..parametric.modelfile import read_metadata

    meta = read_metadata(path)
    plan = meta.get("plan", {})
    g = plan.get("grid", {})
    speeds = [_krpm(w) for w in plan.get("speeds", [])]
    lams = list(plan.get("compressibility_numbers", []))
    ranks = meta.get("ranks", {})
    rows = [
        ("format", f"{meta.get('format')} version {meta.get('format_version')}"),
        ("gbrom version", f"{meta.get('gbrom_version')} (code {meta.get('code_version')})"),
        ("created", meta.get("created")),
        ("grid", f"{g.get('n_theta')}x{g.get('n_z')} (n_theta × n_z per half bearing)"),
        ("ranks", ", ".join(f"{k}={v}" for k, v in ranks.items()) + f"; stored rank {plan.get('stored_rank')}"),
        ("coupling", meta.get("coupling")),
        (
            "adaptation",
            f"{meta.get('method')}, {meta.get('weights')} weights, max extrapolation {meta.get('max_extrapolation')}",
        ),
        (
            "training runs",
            f"{plan.get('revolutions'):g} revolutions × {plan.get('outputs_per_revolution')} "
            f"snapshots/rev, imbalance {'on' if plan.get('imbalance') else 'off'}, "
            f"ε₀ = {plan.get('initial_positions')}",
        ),
        (
            "training points",
            f"{len(speeds)} speeds × {len(lams)} Λ = {len(speeds) * len(lams)}: "
            f"[{', '.join(f'{s:.4g}' for s in speeds)}] krpm × "
            f"[{', '.join(f'{x:.4g}' for x in lams)}]",
        ),
        (
            "training box",
            f"{min(speeds):.4g}..{max(speeds):.4g} krpm × Λ {min(lams):.4g}..{max(lams):.4g}"
            if speeds and lams
            else "?",
        ),
        ("training time", _fmt_s(meta["training_time_s"]) if meta.get("training_time_s") else "?"),
        ("file size", _size(path)),
        ("checksum", meta.get("checksum")),
    ]
    click.echo(f"gbrom parametric model {path}")
    for k, v in rows:
        click.echo(f"  {k:<16} {v}")


def _info_fmu(path: Path) -> None:
    try:
        from fmpy import read_model_description
    except ImportError:
        raise FmuRunError("reading an FMU needs fmpy (pip install fmpy)") from None
    try:
        md = read_model_description(str(path))
    except Exception as exc:  # fmpy raises various types for a broken archive
        raise ModelFileError(f"{path} is not a readable FMU: {_one_line(exc)}") from None
    cs = md.coSimulation
    de = md.defaultExperiment
    rows = [
        ("FMI version", md.fmiVersion),
        ("model name", md.modelName),
        ("description", md.description),
        ("generation tool", md.generationTool),
        ("generated", md.generationDateAndTime),
        ("GUID", md.guid),
        (
            "co-simulation",
            f"modelIdentifier {cs.modelIdentifier}, variable step "
            f"{cs.canHandleVariableCommunicationStepSize}, FMU state {cs.canGetAndSetFMUstate}"
            if cs
            else "no",
        ),
        ("default experiment", f"start {de.startTime} s, stop {de.stopTime} s, step {de.stepSize} s" if de else "none"),
        ("file size", _size(path)),
    ]
    click.echo(f"FMU {path}")
    for k, v in rows:
        click.echo(f"  {k:<19} {v}")
    units = {}
    for u in getattr(md, "unitDefinitions", []) or []:
        units[u.name] = u
    vars_ = md.modelVariables
    click.echo(f"\nvariables ({len(vars_)}):")
    w = max(len(v.name) for v in vars_) if vars_ else 4
    click.echo(f"  {'name':<{w}}  {'causality':<10} {'type':<8} {'unit':<7} {'start':<14} description")
    for v in vars_:
        unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) else None) or ""
        desc = " ".join((v.description or "").split())
        if len(desc) > 70:
            desc = desc[:67] + "..."
        start = "" if v.start is None else str(v.start)
        if len(start) > 14:
            start = f"{float(v.start):.8g}" if v.type == "Real" else start[:13] + "…"
        click.echo(f"  {v.name:<{w}}  {v.causality:<10} {v.type:<8} {unit:<7} {start:<14} {desc}")
    try:
        with zipfile.ZipFile(path) as zf:
            manifest = json.loads(zf.read("resources/gbrom_fmu.json").decode("utf-8"))
    except KeyError:
        click.echo("\nno gbrom manifest (resources/gbrom_fmu.json) in this FMU")
        return
    except (zipfile.BadZipFile, ValueError) as exc:
        click.echo(f"\nunreadable gbrom manifest: {_one_line(exc)}")
        return
    click.echo("\nmanifest (resources/gbrom_fmu.json):")
    desc = manifest.get("describe") or {}
    for k in (
        "format",
        "gbrom_version",
        "tag",
        "package",
        "backend_module",
        "model_file",
        "default_experiment",
        "start_values",
    ):
        if k in manifest:
            click.echo(f"  {k:<19} {manifest[k]}")
    if desc:
        sp = desc.get("speed")
        lb = desc.get("compressibility_number")
        if sp and lb:
            box = f"{_krpm(sp[0]):.4g}..{_krpm(sp[1]):.4g} krpm × Λ {lb[0]:.4g}..{lb[1]:.4g}"
            click.echo(f"  {'training box':<19} {box}")
        for k in ("grid", "coupling", "ranks", "version", "protocol"):
            if k in desc:
                click.echo(f"  {k:<19} {desc[k]}")


@cli.command(context_settings=_CONTEXT)
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path), metavar="MODEL_OR_FMU")
def info(path):
    """Describe a model file (.npz) or an FMU (.fmu).

    \b
    Examples:
      gbrom info models/default-40x40.npz
      gbrom info dist/GasBearingRotor.fmu
    """
    is_fmu = path.suffix.lower() == ".fmu"
    if not is_fmu and zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            is_fmu = "modelDescription.xml" in zf.namelist()
    if is_fmu:
        _info_fmu(path)
        return
    try:
        _info_model(path)
    except ModelFileError as exc:
        raise ModelFileError(f"{path} is neither an FMU (.fmu) nor a gbrom model file ({_one_line(exc)})") from None


# =====================================================================================================================
# demo
# =====================================================================================================================
@cli.command(context_settings=_CONTEXT)
@_model_file_option
@click.option("--grid", type=GRID, default=None, help="FOM grid N or NxM [default: the model's training grid, 40x40].")
@click.option("--revolutions", type=REVOLUTIONS, default=20.0, show_default=True)
@click.option("--outputs-per-revolution", "opr", type=click.IntRange(1, 10000), default=50, show_default=True)
@click.option(
    "--fmu-output",
    type=click.Path(dir_okay=False, path_type=Path),
    default="dist/GasBearingRotor.fmu",
    show_default=True,
    help="Where the FMU is built.",
)
@click.option("--output-dir", type=click.Path(file_okay=False, path_type=Path), default="out", show_default=True)
def demo(model_file, grid, revolutions, opr, fmu_output, output_dir):
    """The main job: build the FMU from the shipped model and check it against the FOM at the paper's test point #4.

    87 krpm, Λ = 38, ε₀ = (0.2, 0.2, 3°, −3°) (tilts in the paper's convention: ζ̄ = 3π/180), imbalance on,
    20 revolutions × 50 outputs. Runs the FMU through fmpy (child process), the FOM and the bare h-ROM; prints
    the orbit error per bearing (paper metric, %) of the FMU and the h-ROM against the FOM, the wall times and
    the speed-ups; writes out/demo_orbits.png, out/demo_comparison.png and out/demo.json. Exit status 1 if the
    FMU run does not reach its stop time.
    """
    from ..analysis.plots import plot_comparison, plot_orbits

    if fmu_output.suffix != ".fmu":
        raise click.BadParameter(f"{fmu_output} must end in .fmu", param_hint="'--fmu-output'")
    path = resolve_model_path(model_file)
    _check_fmpy()
    speed, lam, eps0 = _canonical_speed(DEMO_SPEED_KRPM), DEMO_LAMBDA, DEMO_EPS0
    t_start = time.perf_counter()
    model = _load(path)
    _check_hrom_domain(model, speed, lam, False)
    grid = grid or model.plan.grid
    d = model.describe()
    box = model.training_box
    click.echo("gbrom demo: the paper's test point #4")
    click.echo(
        f"  point   87 krpm, Λ = 38, ε₀ = (0.2, 0.2, 3°, −3°) [ζ̄ = φ̄ = ±3π/180], imbalance on, "
        f"{revolutions:g} revolutions × {opr} outputs"
    )
    click.echo(
        f"  model   {path} ({d['grid']}, {d['coupling']}, training box "
        f"{_krpm(box['speed'][0]):.4g}..{_krpm(box['speed'][1]):.4g} krpm × Λ "
        f"{box['compressibility_number'][0]:.4g}..{box['compressibility_number'][1]:.4g})"
    )
    kw = _sim_kwargs(eps0, True, revolutions, opr)

    click.echo(f"[1/4] building the FMU -> {fmu_output}")
    fmu, t_build = _build_fmu(path, fmu_output)
    click.echo(f"      {fmu} ({_size(fmu)}, {_fmt_s(t_build)}; fmpy validation: no problems)")
    click.echo("[2/4] FMU through fmpy (child process)")
    try:
        fmu_run = run_fmu(
            fmu,
            params=model.params,
            speed=speed,
            lam=lam,
            initial_position=eps0,
            imbalance=True,
            revolutions=revolutions,
            outputs_per_revolution=opr,
        )
    except FmuRunError as exc:
        click.echo(f"error: {_one_line(exc)}", err=True)
        click.echo("the FMU run did not reach its stop time: demo failed", err=True)
        click.get_current_context().exit(1)
    click.echo(f"      reached stop time {fmu_run.result.time[-1] * 1e3:.5g} ms in {_fmt_s(fmu_run.total)}")
    click.echo(f"[3/4] FOM {grid.label()}")
    fom_run = run_fom_point(model.params, grid, speed, lam, **kw)
    click.echo(f"      {_fmt_s(fom_run.total)}")
    click.echo("[4/4] h-ROM (adaptation + simulation)")
    hrom_run = run_hrom_point(model, speed, lam, **kw)
    click.echo(f"      {_fmt_s(hrom_run.total)}")

    rows, figures = _comparison_table([hrom_run, fmu_run], fom_run)
    click.echo("")
    click.echo("orbit error vs FOM (paper metric: ||X_i − X_i,FOM||_F / ||X_i,FOM||_F per bearing) and wall times:")
    for row in rows:
        click.echo(row)
    from ..analysis.metrics import orbit_error

    e_fh = orbit_error(fmu_run.result, hrom_run.result)
    click.echo(
        f"FMU vs bare h-ROM: e1 = {_pct(e_fh[0])} %, e2 = {_pct(e_fh[1])} % (same reduced model, "
        "stepped per communication interval)"
    )
    output_dir.mkdir(parents=True, exist_ok=True)
    results = [fom_run.result, hrom_run.result, fmu_run.result]
    orbits = plot_orbits(
        results,
        output_dir / "demo_orbits.png",
        labels=[grid.label(), None, None],
        title="Test point #4: FOM, h-ROM and FMU orbits",
    )
    comparison = plot_comparison(fom_run.result, [hrom_run.result, fmu_run.result], output_dir / "demo_comparison.png")
    js = _write_json(
        output_dir / "demo.json",
        {
            "operating_point": {"speed_krpm": DEMO_SPEED_KRPM, "Lambda": DEMO_LAMBDA},
            "initial_position": list(eps0),
            "revolutions": revolutions,
            "outputs_per_revolution": opr,
            "model_file": str(path),
            "fmu": str(fmu),
            "fmu_build_time_s": t_build,
            "fom_grid": grid.label(),
            "results": figures,
            "fmu_vs_hrom_error_percent": [100 * e_fh[0], 100 * e_fh[1]],
        },
    )
    click.echo(f"wrote {orbits}, {comparison}, {js} (demo total {_fmt_s(time.perf_counter() - t_start)})")
