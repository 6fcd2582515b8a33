"""FMI 2.0 co-simulation slave of the 3-UPU isolator: a thin shell over ``isolator_tmm``.

Every number that reaches an output is computed by :class:`isolator_tmm.simulation.Simulation`;
this module only turns the values a master sets at communication points into the base motion
and actuator forces that the solver samples at its internal steps, and reports the solver's
state back. See README "Using the FMU" for the variables and the input convention.

Built by :func:`isolator_tmm.fmu_build.build_fmu`, which bundles a copy of ``isolator_tmm``
next to this file in the FMU's ``resources`` folder. That copy is imported under a private
module name derived from this module's name (which carries a digest of the bundled sources),
so that an FMU never picks up another ``isolator_tmm`` that the host process has already
imported (another FMU file, or the host's own installation).

Two properties of the pythonfmu 0.7 runtime shape the code below:

* a Python exception that leaves any method called from C makes the runtime release the
  slave object while keeping pointers to it (``handle_py_exception``), so a later FMI call can
  crash the host. No method here lets an exception escape: failures are logged at error
  status, ``do_step`` returns False (the runtime turns that into fmi2Discard), and every later
  step refuses to run until fmi2Reset or fmi2SetFMUstate.
* the runtime re-executes this file's module-level code at every fmi2Instantiate, so that
  code is cheap and idempotent.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import importlib.util
import inspect
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
)
from pythonfmu.enums import Fmi2Initial, Fmi2Status

Array = NDArray[np.float64]

#: isolator_tmm modules this slave imports; the builder bundles them and what they import.
PACKAGE_MODULES = ("simulation", "model", "excitation", "layout", "outputs")
#: file in the FMU's resources folder with start values that replace the defaults below
DEFAULTS_FILE = "isolator3upu_defaults.json"
LINEAR, CUBIC = 1, 3


def _load_package() -> ModuleType:
    """The bundled isolator_tmm under a private name, or the importable one when unbundled."""
    bundled = Path(__file__).resolve().parent / "isolator_tmm"
    if not (bundled / "__init__.py").is_file():
        # imported from a source checkout (tests, the builder): use the package on sys.path
        return importlib.import_module("isolator_tmm")
    name = f"_{__name__}_isolator_tmm"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, bundled / "__init__.py", submodule_search_locations=[str(bundled)])
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load the bundled isolator_tmm from {bundled}")
    package = importlib.util.module_from_spec(spec)
    sys.modules[name] = package
    try:
        spec.loader.exec_module(package)
        # every module now, lazy ones too: a host may delete the unzipped FMU after the run
        # (fmpy does) while this process keeps the package for the next instance
        for path in sorted(bundled.glob("*.py")):
            if path.stem != "__init__":
                importlib.import_module(f"{name}.{path.stem}")
    except BaseException:
        for module in [m for m in sys.modules if m == name or m.startswith(f"{name}.")]:
            del sys.modules[module]
        raise
    return package


_TMM = _load_package()
_mods = {m: importlib.import_module(f"{_TMM.__name__}.{m}") for m in PACKAGE_MODULES}
Simulation = _mods["simulation"].Simulation
SimulationError = _mods["simulation"].SimulationError
IsolatorModel = _mods["model"].IsolatorModel
ModelError = _mods["model"].ModelError
validate_model = _mods["model"].validate
BaseMotion = _mods["excitation"].BaseMotion
output_names = _mods["layout"].output_names
output_unit = _mods["outputs"].output_unit
output_meaning = _mods["outputs"].output_meaning
# isolator_tmm may offer a compiled (numba) backend; the FMU asks for the numpy one, which
# needs nothing beyond numpy and scipy in the host and whose state deep-copies (FMU state)
_BACKEND = ({"backend": "numpy"} if "backend" in inspect.signature(Simulation).parameters
            else {})


# --------------------------------------------------------------------------- variables
@dataclass(frozen=True)
class Variable:
    """One FMU variable as the modelDescription shows it.

    Attributes
    ----------
    name : variable name
    kind : "real", "integer" or "boolean"
    causality : "input", "output" or "parameter"
    unit : FMI unit name (README "Using the FMU"), "" for a dimensionless or non-real variable
    description : one line, shown by importers
    start : start value of inputs and parameters (None for outputs)
    low, high : inclusive FMI min and max, None where there is none
    key : (section, field) of the IsolatorModel value the parameter sets, or None
    """

    name: str
    kind: str
    causality: str
    unit: str
    description: str
    start: float | int | bool | None = None
    low: float | None = None
    high: float | None = None
    key: tuple[str, str] | None = None


def _fmi_unit(unit: str) -> str:
    """The model's unit strings (N*s/m, m/s^2) in the FMI notation used here (N.s/m, m/s2)."""
    return unit.replace("*", ".").replace("^", "")


def _model_parameter(name: str, section: str, field: str, description: str,
                     kind: str = "real") -> Variable:
    """A parameter whose unit, range and default come from the model's field metadata."""
    default_section = getattr(IsolatorModel(), section)
    meta = {f.name: f.metadata for f in dataclasses.fields(default_section)}[field]
    start = getattr(default_section, field)
    unit = _fmi_unit(meta.get("unit", "")) if kind == "real" else ""
    low = meta.get("low")
    high = meta.get("high")
    if kind == "boolean":
        low = high = None
    else:
        # FMI's min is inclusive: an open lower bound (dt > 0) is only checked at initialisation
        low = None if meta.get("low_open") or low is None or math.isinf(low) else low
        high = None if high is None or math.isinf(high) else high
    return Variable(name, kind, "parameter", "" if unit == "-" else unit, description, start,
                    low, high, (section, field))


def _variables() -> tuple[Variable, ...]:
    pose = ("x", "y", "z", "rx", "ry", "rz")
    angle = {"rx": "theta_x", "ry": "theta_y", "rz": "theta_z"}
    rows: list[Variable] = []
    for c in pose:
        if c in angle:
            text = f"base angle {angle[c]} (A = Rz Ry Rx, body to inertial)"
            unit = "rad"
        else:
            text = f"{c} of the base frame origin (top centre of the lower platform), inertial"
            unit = "m"
        rows.append(Variable(f"base_{c}", "real", "input", unit,
                             f"{text}; reached at the end of the step it is set for", 0.0))
    for i in range(1, 4):
        rows.append(Variable(f"actuator_force_{i}", "real", "input", "N",
                             f"actuator force of motor {i} along its axis, tension positive; "
                             f"interpolated linearly over the step", 0.0))
    for name in output_names(3):
        rows.append(Variable(name, "real", "output", output_unit(name), output_meaning(name)))
    for c in pose:
        if c in angle:
            rows.append(Variable(f"platform_v{c}", "real", "output", "rad/s",
                                 f"rate of platform_{c}, d({angle[c]})/dt"))
        else:
            rows.append(Variable(f"platform_v{c}", "real", "output", "m/s",
                                 f"velocity of the upper platform's centre of mass along {c}"))
    for c in pose:
        if c in angle:
            rows.append(Variable(f"platform_a{c}", "real", "output", "rad/s2",
                                 f"second time derivative of platform_{c}"))
        else:
            rows.append(Variable(f"platform_a{c}", "real", "output", "m/s2",
                                 f"acceleration of the upper platform's centre of mass along "
                                 f"{c}"))
    rows += [
        _model_parameter("k_axial", "motor", "k_axial",
                         "axial stiffness of every motor hinge (the isolator's design value)"),
        _model_parameter("c_axial", "motor", "c_axial",
                         "axial damping of every motor hinge (the isolator's design value)"),
        _model_parameter("gravity_enabled", "gravity", "enabled",
                         "gravity along -z on (true) or off (false)", kind="boolean"),
        _model_parameter("g", "gravity", "g", "magnitude of the gravitational acceleration"),
        _model_parameter("dt", "solver", "dt",
                         "internal time step of the solver (> 0); a communication step that is "
                         "no multiple of it ends with one shorter step"),
        _model_parameter("newmark_iterations", "solver", "iterations",
                         "linearisation passes per internal step (1 = lagged single pass)",
                         kind="integer"),
        _model_parameter("newmark_beta", "solver", "beta",
                         "Newmark beta (> 0; 0.25 with gamma 0.5 is the trapezoidal rule)"),
        _model_parameter("newmark_gamma", "solver", "gamma",
                         "Newmark gamma (> 0.5 adds numerical damping; then beta >= "
                         "(gamma + 0.5)^2 / 4)"),
        Variable("interpolation", "integer", "parameter", "",
                 "curve of the base pose between communication points: 3 = cubic Hermite, "
                 "C1, slopes from the last three values; 1 = linear", CUBIC, LINEAR, CUBIC),
    ]
    for c in pose:
        unit = "rad/s" if c in angle else "m/s"
        what = f"rate of base_{c}" if c in angle else f"base velocity along {c}"
        rows.append(Variable(f"base_v{c}0", "real", "parameter", unit,
                             f"{what} at the start time: the initial state moves with the "
                             f"base at this velocity (and the cubic curve starts with it)",
                             0.0))
    for c in pose:
        unit = "rad/s2" if c in angle else "m/s2"
        what = f"second rate of base_{c}" if c in angle else f"base acceleration along {c}"
        rows.append(Variable(f"base_a{c}0", "real", "parameter", unit,
                             f"{what} at the start time: enters the initial state (and the "
                             f"cubic curve's history before the start)", 0.0))
    return tuple(rows)


#: every variable, in value-reference order
VARIABLES: tuple[Variable, ...] = _variables()
INPUTS = tuple(v.name for v in VARIABLES if v.causality == "input")
BASE_INPUTS, FORCE_INPUTS = INPUTS[:6], INPUTS[6:]
OUTPUTS = tuple(v.name for v in VARIABLES if v.causality == "output")
MODEL_OUTPUTS = tuple(output_names(3))
RATE_OUTPUTS = OUTPUTS[len(MODEL_OUTPUTS):len(MODEL_OUTPUTS) + 6]
ACCELERATION_OUTPUTS = OUTPUTS[len(MODEL_OUTPUTS) + 6:]
PARAMETERS = {v.name: v for v in VARIABLES if v.causality == "parameter"}
START_VELOCITY = tuple(f"base_v{c}0" for c in ("x", "y", "z", "rx", "ry", "rz"))
START_ACCELERATION = tuple(f"base_a{c}0" for c in ("x", "y", "z", "rx", "ry", "rz"))


# ------------------------------------------------------------------------ input curves
def _hermite(s: float, order: int) -> tuple[float, float, float, float]:
    """Cubic Hermite basis h00, h10, h01, h11 at s in [0, 1], or its 1st/2nd derivative."""
    if order == 0:
        return (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2)
    if order == 1:
        return (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s)
    return (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)


class InputCurve:
    """The curve the solver samples between the values received at communication points.

    Each value set before ``fmi2DoStep(t, h)`` is taken as the value at the *end* of that
    step, t + h; over the step the curve runs from the previous value to it. ``linear`` joins
    the two by a straight line. ``cubic`` uses a cubic Hermite segment whose end slopes are
    second-order backward differences of the last three values, so that the curve and its
    slope are continuous at every communication point (the solver's Newmark rule turns a kink
    of a prescribed pose into a lasting force oscillation, see README "Using the FMU").
    Before the first step the history is the parabola of the start value, rate and second rate.

    Parameters
    ----------
    t0 : start time, s
    value : values at t0 (m, rad or N)
    rate : rate of change at t0 (m/s, rad/s or N/s)
    rate2 : second rate at t0 (m/s^2, rad/s^2 or N/s^2)
    cubic : cubic Hermite (True) or linear (False) segments
    """

    def __init__(self, t0: float, value: Array, rate: Array, rate2: Array, cubic: bool
                 ) -> None:
        self.cubic = cubic
        self.t_a = self.t_b = t0
        self.p_a = self.p_b = np.array(value, dtype=float)
        self.m_a = self.m_b = np.array(rate, dtype=float)
        self.start_rate2 = np.array(rate2, dtype=float)
        self.t_prev: float | None = None   # time and value of the node before t_a
        self.p_prev: Array | None = None

    def advance(self, t_end: float, value: Array) -> None:
        """Start the segment from the current end (t_b) to the new value at t_end."""
        value = np.array(value, dtype=float)
        span = t_end - self.t_b
        if self.t_prev is None or self.p_prev is None:
            # the history one step back: the parabola of the start value and rates, on
            # which the backward slope below is exact
            t_prev = self.t_b - span
            p_prev = self.p_b - span * self.m_b + 0.5 * span**2 * self.start_rate2
        else:
            t_prev, p_prev = self.t_prev, self.p_prev
        self.t_prev, self.p_prev = self.t_b, self.p_b
        self.t_a, self.p_a, self.m_a = self.t_b, self.p_b, self.m_b
        self.t_b, self.p_b = t_end, value
        if self.cubic:
            a, b = span, self.t_a - t_prev
            self.m_b = (value * (2 * a + b) / (a * (a + b)) - self.p_a * (a + b) / (a * b)
                        + p_prev * a / (b * (a + b)))
        else:
            self.m_b = (value - self.p_a) / span

    def evaluate(self, t: float, order: int = 0) -> Array:
        """Value (order 0), first or second time derivative of the curve at t."""
        span = self.t_b - self.t_a
        if span <= 0.0:
            # before the first step: the start value and rates (Simulation.reset reads them)
            return (self.p_b.copy(), self.m_b.copy(), self.start_rate2.copy())[order]
        # internal steps accumulate time in floating point: stay on the segment
        s = min(max((t - self.t_a) / span, 0.0), 1.0)
        if not self.cubic:
            return (self.p_a + s * (self.p_b - self.p_a), (self.p_b - self.p_a) / span,
                    np.zeros_like(self.p_b))[order]
        h00, h10, h01, h11 = _hermite(s, order)
        value = h00 * self.p_a + h10 * span * self.m_a + h01 * self.p_b + h11 * span * self.m_b
        return value / span**order


class CurveBaseMotion(BaseMotion):
    """The base pose curve as the solver's BaseMotion (m and rad, and their rates)."""

    def __init__(self, curve: InputCurve) -> None:
        self.curve = curve

    def pose(self, t: float) -> Array:
        return self.curve.evaluate(t, 0)

    def velocity(self, t: float) -> Array:
        return self.curve.evaluate(t, 1)

    def acceleration(self, t: float) -> Array:
        return self.curve.evaluate(t, 2)


class CurveForces:
    """The actuator force curve as the solver's actuator callable, N."""

    def __init__(self, curve: InputCurve) -> None:
        self.curve = curve

    def __call__(self, t: float) -> Array:
        return self.curve.evaluate(t, 0)


def internal_steps(span: float, dt: float) -> list[float | None]:
    """Internal step sizes that cover a communication step of ``span`` seconds.

    ``None`` stands for a full step of ``dt`` (the solver's cached coefficients); a
    remainder longer than 1e-6 dt becomes one shorter last step, a shorter one (rounding of
    span / dt) is absorbed by the time snap at the communication point.
    """
    full = int(math.floor(span / dt * (1.0 + 1e-12)))
    rest = span - full * dt
    steps: list[float | None] = [None] * full
    if rest > 1e-6 * dt or full == 0:
        steps.append(rest if full else span)
    return steps


# ------------------------------------------------------------------------------ runtime
@dataclass
class Run:
    """Everything that changes while the FMU steps; an FMU state is a deep copy of it."""

    sim: Any
    base: InputCurve
    forces: InputCurve
    time: float
    outputs: dict[str, float]


@dataclass
class Snapshot:
    """What fmi2GetFMUstate hands out: the run, the variable values and the status."""

    run: Run | None
    values: dict[str, Any]
    error: str | None
    initialized: bool


def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


class Isolator3UPU(Fmi2Slave):
    """3-UPU parallel vibration isolator (DT-TMM): base pose and actuator forces in,
    platform motion, branch strokes and forces, transmitted base force out."""

    author = "isolator-tmm"
    description = (f"3-UPU parallel vibration isolator solved by the discrete-time transfer "
                   f"matrix method (isolator_tmm {_TMM.__version__})")
    version = _TMM.__version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {v.name: (0.0 if v.start is None else v.start)
                                        for v in VARIABLES}
        self._run: Run | None = None
        self._error: str | None = None
        self._initialized = False
        self._t0 = 0.0
        try:
            self._values.update(self._bundled_defaults(kwargs.get("resources")))
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"unreadable {DEFAULTS_FILE} in the FMU: {type(exc).__name__}: {exc}")
        for var in VARIABLES:
            self.register_variable(self._fmi_variable(var))

    # -- variables -------------------------------------------------------------------
    @staticmethod
    def _bundled_defaults(resources: str | None) -> dict[str, Any]:
        """Start values the builder baked into this FMU (build_fmu(parameters=...))."""
        if not resources:
            return {}
        path = Path(resources) / DEFAULTS_FILE
        if not path.is_file():
            return {}
        data = json.loads(path.read_text(encoding="utf-8"))
        return {k: v for k, v in data.items() if k in PARAMETERS}

    def _fmi_variable(self, var: Variable) -> Any:
        kind = {"real": Real, "integer": Integer, "boolean": Boolean}[var.kind]
        name = var.name
        getter: Callable[[], Any] = lambda: self._values[name]  # noqa: E731
        if var.causality == "output":
            return kind(name, causality=Fmi2Causality.output,
                        variability=Fmi2Variability.continuous, description=var.description,
                        getter=getter)
        if var.causality == "input":
            return kind(name, causality=Fmi2Causality.input,
                        variability=Fmi2Variability.continuous, description=var.description,
                        getter=getter, setter=lambda value: self._set_input(name, value))
        return kind(name, causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                    description=var.description, getter=getter,
                    setter=lambda value: self._set_parameter(name, value))

    def _set_input(self, name: str, value: Any) -> None:
        # checked at the next doStep, where a bad value can be refused with a status
        self._values[name] = float(value)

    def _set_parameter(self, name: str, value: Any) -> None:
        if self._initialized:
            if value == self._values[name]:
                return  # some masters write every start value again; no change, no harm
            self._fail(f"parameter {name} is fixed: set it before fmi2ExitInitializationMode "
                       f"(got {value!r} after initialisation; call fmi2Reset to change it)")
            return
        kind = PARAMETERS[name].kind
        self._values[name] = bool(value) if kind == "boolean" else (
            int(value) if kind == "integer" else float(value))

    # the pythonfmu accessors raise on a wrong value reference; an exception must not
    # reach the C layer, and the value list must keep its length
    def get_real(self, vrs: list[int]) -> list[float]:
        return self._guarded_get(super().get_real, vrs, math.nan)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._guarded_get(super().get_integer, vrs, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._guarded_get(super().get_boolean, vrs, False)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._guarded_set(super().set_real, vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._guarded_set(super().set_integer, vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._guarded_set(super().set_boolean, vrs, values)

    def _guarded_get(self, get: Callable[[list[int]], list[Any]], vrs: list[int],
                     fill: Any) -> list[Any]:
        try:
            return get(vrs)
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"fmi2Get of value references {list(vrs)}: {exc}")
            return [fill] * len(vrs)

    def _guarded_set(self, put: Callable[[list[int], list[Any]], None], vrs: list[int],
                     values: list[Any]) -> None:
        try:
            put(vrs, values)
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"fmi2Set of value references {list(vrs)}: {exc}")

    # -- failure ---------------------------------------------------------------------
    def _fail(self, message: str) -> None:
        """Log at error status and refuse every later step (the first cause is kept)."""
        if self._error is None:
            self._error = message
        self._log_error(message)

    def _log_error(self, message: str) -> None:
        # FMI 2.0 hands the message to the logger as a printf format: a bare % is not text
        self.log(message.replace("%", "%%"), Fmi2Status.error)

    # -- life cycle ------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._t0 = float(start_time)

    def exit_initialization_mode(self) -> None:
        try:
            self._initialize()
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")
        finally:
            self._initialized = True

    def _model(self) -> Any:
        """The IsolatorModel of the parameters, validated (ModelError names the field)."""
        model = IsolatorModel()
        changes: dict[str, dict[str, Any]] = {}
        for var in PARAMETERS.values():
            if var.key is not None:
                section, field = var.key
                changes.setdefault(section, {})[field] = self._values[var.name]
        for section, values in changes.items():
            model = dataclasses.replace(
                model, **{section: dataclasses.replace(getattr(model, section), **values)})
        solver = model.solver
        # output_interval is no FMU concern, but the model demands output_interval >= dt
        model = dataclasses.replace(model, solver=dataclasses.replace(
            solver, output_interval=max(solver.output_interval, solver.dt)))
        try:
            return validate_model(model)
        except ModelError as exc:
            names = {f"{v.key[0]}.{v.key[1]}": v.name for v in PARAMETERS.values() if v.key}
            culprit = next((n for key, n in names.items() if str(exc).startswith(key)), None)
            prefix = f"parameter {culprit}: " if culprit else ""
            raise ModelError(f"{prefix}{exc}") from None

    def _initialize(self) -> None:
        interpolation = self._values["interpolation"]
        if interpolation not in (LINEAR, CUBIC):
            raise ValueError(f"parameter interpolation = {interpolation!r}: must be "
                             f"{LINEAR} (linear) or {CUBIC} (cubic)")
        problems = [f"{n} = {self._values[n]!r}"
                    for n in (*INPUTS, *START_VELOCITY, *START_ACCELERATION)
                    if not math.isfinite(self._values[n])]
        if problems:
            raise ValueError(f"non-finite start values: {', '.join(problems)}")
        model = self._model()
        t0 = self._t0
        base = InputCurve(t0, self._input_vector(BASE_INPUTS),
                          self._input_vector(START_VELOCITY),
                          self._input_vector(START_ACCELERATION), interpolation == CUBIC)
        forces = InputCurve(t0, self._input_vector(FORCE_INPUTS), np.zeros(3), np.zeros(3),
                            cubic=False)
        with np.errstate(all="ignore"):
            sim = Simulation(model, CurveBaseMotion(base), CurveForces(forces), **_BACKEND)
            if t0 != 0.0:
                sim.reset(t0)
        outputs = self._outputs_of(sim)
        if not _finite(list(outputs.values())):
            raise SimulationError("the static equilibrium gave non-finite outputs")
        self._run = Run(sim, base, forces, t0, outputs)
        self._values.update(outputs)

    def _input_vector(self, names: Sequence[str]) -> Array:
        return np.array([self._values[n] for n in names], dtype=float)

    @staticmethod
    def _outputs_of(sim: Any) -> dict[str, float]:
        values = {n: float(sim.current_outputs[n]) for n in MODEL_OUTPUTS}
        platform = sim.state.platform
        values.update(zip(RATE_OUTPUTS, (float(v) for v in platform[1]), strict=True))
        values.update(zip(ACCELERATION_OUTPUTS, (float(v) for v in platform[2]), strict=True))
        return values

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._step(current_time, step_size)
        except SimulationError as exc:
            self._fail(f"solver failed in the step from t = {current_time:.9g} s "
                       f"(h = {step_size:.9g} s): {exc}")
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"step from t = {current_time:.9g} s failed: "
                       f"{type(exc).__name__}: {exc}")
        return False

    def _step(self, t: float, h: float) -> bool:
        if self._error is not None:
            self._log_error(f"the FMU stopped after an error and needs fmi2Reset or "
                            f"fmi2SetFMUstate: {self._error}")
            return False
        run = self._run
        if run is None:
            self._fail("fmi2DoStep before fmi2ExitInitializationMode")
            return False
        if not (math.isfinite(h) and h > 0.0):
            self._fail(f"communication step size h = {h!r} s at t = {t:.9g} s: must be > 0")
            return False
        if not math.isfinite(t) or abs(t - run.time) > 1e-9 * max(1.0, abs(run.time)):
            self._fail(f"fmi2DoStep at t = {t!r} s, but the FMU is at t = {run.time:.12g} s "
                       f"(steps must follow each other, or restore a state with "
                       f"fmi2SetFMUstate first)")
            return False
        bad = [f"{n} = {self._values[n]!r}" for n in INPUTS
               if not math.isfinite(self._values[n])]
        if bad:
            self._fail(f"non-finite input at t = {t:.9g} s: {', '.join(bad)}")
            return False
        t_end = t + h
        run.base.advance(t_end, self._input_vector(BASE_INPUTS))
        run.forces.advance(t_end, self._input_vector(FORCE_INPUTS))
        sim = run.sim
        # the master's clock is the reference; the solver accumulates its own steps
        sim.time = t
        with np.errstate(all="ignore"):
            for dt in internal_steps(h, sim.coefficients.dt):
                sim.step(dt)
        sim.time = t_end
        outputs = self._outputs_of(sim)
        if not _finite(list(outputs.values())):
            bad_out = ", ".join(n for n, v in outputs.items() if not math.isfinite(v))
            self._fail(f"solver diverged in the step from t = {t:.9g} s to {t_end:.9g} s: "
                       f"non-finite {bad_out} (smaller dt, more newmark_iterations, or a "
                       f"gentler base motion)")
            return False
        run.time = t_end
        run.outputs = outputs
        self._values.update(outputs)
        return True

    def terminate(self) -> None:
        pass

    # -- FMU state -------------------------------------------------------------------
    def _memo(self, run: Run | None) -> dict[int, Any]:
        """Deep-copy memo that shares the solver's constant parts instead of copying them."""
        if run is None:
            return {}
        sim = run.sim
        return {id(sim.model): sim.model, id(sim.layout): sim.layout, id(sim.data): sim.data}

    def _get_fmu_state(self) -> Any:
        try:
            run = copy.deepcopy(self._run, self._memo(self._run))
            return Snapshot(run, dict(self._values), self._error, self._initialized)
        except Exception as exc:  # any failure, see the module docstring
            message = f"fmi2GetFMUstate failed: {type(exc).__name__}: {exc}"
            self._fail(message)
            # a state the C layer can hold; restoring it stops the FMU with the message
            return Snapshot(None, dict(self._values), message, self._initialized)

    def _set_fmu_state(self, state: Any) -> None:
        if not isinstance(state, Snapshot):
            self._fail(f"fmi2SetFMUstate: not a state of this FMU ({type(state).__name__}; "
                       f"serialized states are not supported)")
            return
        try:
            # copied again: the master may restore the same state several times
            self._run = copy.deepcopy(state.run, self._memo(state.run))
            self._values = dict(state.values)
            self._error = state.error
            self._initialized = state.initialized
        except Exception as exc:  # any failure, see the module docstring
            self._fail(f"fmi2SetFMUstate failed: {type(exc).__name__}: {exc}")

    # canSerializeFMUstate is false; these exist so that a master that calls them anyway
    # meets a logged error at fmi2SetFMUstate rather than an exception in the C layer
    @staticmethod
    def _fmu_state_to_bytes(state: Any) -> bytes:
        return b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> Any:
        return None
