"""``simulate()``: the Python API under ``awes-cosim run``.

It reads and checks a system structure, applies its parameter bindings, then the convenience
options (wind, turbulence, seed, AFTC), then ``--set`` overrides, runs the master with the fault's
and the scenario's events, streams results.csv, and writes summary.json and the plots. Every
exit path terminates and frees every FMU.
"""

from __future__ import annotations

import contextlib
import ctypes
import difflib
import json
import math
import numbers
import os
import platform
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import __version__, ssp
from . import scenario as scen
from .build import BUILD_DIR, SSP_SOURCE, build_all, staleness
from .master import (
    FmuTerminated,
    Master,
    MasterOptions,
    SimulationError,
    Slave,
    read_cosimulation_description,
)
from .observers import CsvWriter, Observer, Progress, Recorder
from .parallel import environment
from .scratch import mkdtemp
from .summary import distance_to_reference, summarize

if TYPE_CHECKING:
    from types import FrameType

    from fmpy.model_description import ModelDescription, ScalarVariable

DEFAULT_VARIANT = "SystemStructure"
DEFAULT_FAULT_TIME = 35.0  # s, the paper's: the bottom of a loop
# communication steps a run may have: the run keeps every point in memory, about 3 kB a step
# with this system's 119 columns at the end of a run (tracemalloc, the run-pipeline review), so
# 2e6 steps (5.5 h of flight at 10 ms) take about 6 GB, and results.csv 1.3 kB a step
MAX_STEPS = 2e6
# a run past its --timeout stops between two steps; a call into an FMU that has not returned
# this long after the timeout is interrupted (Python FMUs: pythonfmu runs them in this
# interpreter)
STUCK_GRACE = 10.0  # s
TIMED_OUT = "timed out"  # how the summary's error of such a run starts


class RunTimeout(SimulationError):  # noqa: N818 - a failure of the run (exit code 1)
    """The run's wall-clock limit (RunOptions.timeout) has passed."""

    def __init__(self, text: str = f"{TIMED_OUT}: the run's --timeout has passed") -> None:
        super().__init__(text)  # the watchdog raises the class: this text


class _Taken(Exception):  # noqa: N818
    """Raised in a run's own thread to take the place of a watchdog's exception there."""


class UsageError(ValueError):
    """A bad option value, stated in one line."""


class Terminated(KeyboardInterrupt):
    """The process was told to stop (SIGTERM: a batch scheduler's time limit, ``kill``); handled
    like Ctrl-C, so the run ends as "interrupted" with its results and summary written."""


def stop_reason(stop: BaseException | None) -> str:
    """The summary's ``error`` of an interrupted run: which signal stopped it."""
    return "terminated (SIGTERM)" if isinstance(stop, Terminated) else "interrupted (SIGINT)"


class _DeferredStop:
    """SIGINT (Ctrl-C) and SIGTERM while FMUs run, turned into a stop between two steps.

    pythonfmu runs an FMU's code in this interpreter, so the exception a signal handler raises
    lands inside the FMU, which reports it as a failed doStep (measured: Ctrl-C gave "wind:
    doStep failed ... unknown error"). While active, a signal is only recorded and
    :meth:`check` raises it in the master: KeyboardInterrupt, or :class:`Terminated` for
    SIGTERM. A second signal raises at once (for an FMU that hangs; the run still ends as
    "interrupted"), except while the FMUs are being closed. Signals ignored by the parent (a
    background job's SIGINT) stay ignored; off the main thread nothing changes.

    ``timeout`` (s of wall-clock time from now): :meth:`check` raises :class:`RunTimeout` once
    it has passed; if the run is still inside one FMU call STUCK_GRACE s later, a watchdog
    raises RunTimeout in the run's thread (it lands in a Python FMU's code, which reports a
    failed call), also off the main thread (a Dask worker's task). :meth:`disarm` ends it.
    """

    def __init__(self, timeout: float | None = None) -> None:
        self.pending: BaseException | None = None
        self.received: BaseException | None = None  # the last stop asked for, even if raised
        self.closing = False
        self.timeout = timeout
        self.deadline = None if timeout is None else time.monotonic() + timeout
        self.timed_out = False
        self._thread = threading.get_ident()
        self._lock = threading.Lock()
        self._fired = False
        self._watchdog: threading.Timer | None = None
        if timeout is not None:
            self._watchdog = threading.Timer(timeout + STUCK_GRACE, self._interrupt)
            self._watchdog.daemon = True
            self._watchdog.start()
        self._previous: dict = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._record)
            except ValueError:  # not the main thread
                break

    def _record(self, signum: int, frame: FrameType | None) -> None:
        stop = Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        self.received = stop
        if self.pending is not None and not self.closing:
            raise stop
        self.pending = stop

    def check(self) -> None:
        """Raise the stop a signal asked for, if any, or RunTimeout past the deadline."""
        if self.pending is not None:
            stop, self.pending = self.pending, None
            raise stop
        if self.deadline is not None and time.monotonic() > self.deadline:
            self.timed_out = True
            raise RunTimeout(self.timeout_text())

    def timeout_text(self) -> str:
        """The error of a run that timed out."""
        return (f"{TIMED_OUT}: more than --timeout {self.timeout:g} s of wall-clock time"
                + (" (stuck in an FMU call, interrupted)" if self._fired else ""))

    def _interrupt(self) -> None:
        """The watchdog: RunTimeout in the run's thread, unless it was disarmed."""
        with self._lock:
            if self.deadline is None:
                return
            self.timed_out = self._fired = True
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._thread),
                                                       ctypes.py_object(RunTimeout))

    def disarm(self) -> None:
        """No timeout from here on (the FMUs are being closed); a watchdog's exception not yet
        raised is replaced by one raised and taken here.

        Withdrawing it with PyThreadState_SetAsyncExc(thread, NULL) would leave CPython 3.11's
        eval breaker set for good: the interpreter then loops forever at its next Python call
        under any trace or profile function (coverage, a debugger, cProfile)."""
        try:
            with self._lock:
                self.deadline = None
                if self._watchdog is not None:
                    self._watchdog.cancel()
            if self._fired and threading.get_ident() == self._thread:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._thread),
                                                           ctypes.py_object(_Taken))
                until = time.monotonic() + 1.0
                while time.monotonic() < until:  # raised at the loop's first jump back
                    pass
        except (_Taken, RunTimeout):  # or the watchdog's own, raised before it was replaced
            self.deadline = None

    def consume(self) -> bool:
        """Whether a stop was asked for and not yet raised; it is then taken as handled."""
        pending, self.pending = self.pending, None
        return pending is not None

    def close(self) -> None:
        """Put the previous handlers back."""
        for sig, previous in self._previous.items():
            signal.signal(sig, signal.SIG_DFL if previous is None else previous)
        self._previous = {}


@dataclass
class RunOptions:
    """Everything a run can be told; the defaults are the built-in reference scenario."""

    structure: str | None = None  # .ssp or .ssd; None: the built variant below
    variant: str = DEFAULT_VARIANT
    stop_time: float | None = None  # None: the structure's stopTime, else 70 s
    step: float | None = None
    algorithm: str | None = None
    order: list[str] | None = None
    wind: float | None = None
    turbulence: float | None = None
    seed: int | None = None
    fault: str = "rudder-stuck"
    fault_time: float | None = None  # None: DEFAULT_FAULT_TIME (see _fault_events)
    fault_value_deg: float | None = None  # None: 0 deg
    aftc: bool | None = None
    overrides: list[str] = field(default_factory=list)
    replace: list[str] = field(default_factory=list)  # COMPONENT=FMU: swap a subsystem
    scenario_file: str | None = None
    out_dir: str | None = None
    plots: bool = True
    progress: bool = True
    reference: str | None = None
    stop_on_ground: bool = True
    keep_files: bool = True  # False: results stream to a temporary folder, removed at the end
    timeout: float | None = None  # s of wall-clock time the run (with its branches) may take
    debug: bool = False

    def __post_init__(self) -> None:
        """UsageError naming the field for a value of the wrong kind (``aftc="no"``, a
        ``seed`` of 1.7, ``overrides`` as one string), an unknown fault, or a fault time or
        angle given with ``fault="none"``."""
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.default is None:
                continue
            kind = _KINDS[f.name]
            if not _IS[kind](value):
                raise UsageError(f"RunOptions.{f.name} = {value!r}: expected {kind}"
                                 f"{' or None' if f.default is None else ''}")
        if self.timeout is not None and not self.timeout > 0:  # NaN too
            raise UsageError(f"--timeout {self.timeout:g}: must be above 0 s")
        if self.fault not in FAULTS:
            raise UsageError(f"--fault {self.fault}: expected {' or '.join(FAULTS)}")
        if self.fault == "none":
            given = [f"--fault-{k} {v:g}" for k, v in (("time", self.fault_time),
                                                        ("value", self.fault_value_deg))
                     if v is not None]
            if given:
                raise UsageError(f"{' '.join(given)}: the run has no fault (--fault none)")


FAULTS = ("rudder-stuck", "none")
_IS: dict[str, Callable[[object], bool]] = {
    "a number": lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_),
    "an integer": lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_),
    "True or False": lambda v: isinstance(v, bool | np.bool_),
    "a string": lambda v: isinstance(v, str),
    "a path": lambda v: isinstance(v, str | os.PathLike),
    "a list of strings": lambda v: isinstance(v, list | tuple) and all(
        isinstance(x, str) for x in v),
}
_KINDS = {"structure": "a path", "variant": "a string", "stop_time": "a number",
          "step": "a number", "algorithm": "a string", "order": "a list of strings",
          "wind": "a number", "turbulence": "a number", "seed": "an integer", "fault": "a string",
          "fault_time": "a number", "fault_value_deg": "a number", "aftc": "True or False",
          "overrides": "a list of strings", "replace": "a list of strings",
          "scenario_file": "a path", "out_dir": "a path", "plots": "True or False",
          "progress": "True or False", "reference": "a path", "stop_on_ground": "True or False",
          "keep_files": "True or False", "timeout": "a number", "debug": "True or False"}


@dataclass
class RunResult:
    """What a run produced."""

    results: np.ndarray
    summary: dict
    out_dir: Path | None
    parameters: dict
    branches: list[RunResult] = field(default_factory=list)  # see :class:`Branches`
    options: RunOptions | None = None  # what it ran with
    non_si: dict[str, dict] = field(default_factory=dict)  # see :func:`non_si_columns`

    def in_si(self) -> np.ndarray:
        """The results with every Real output column in SI units (results.csv and ``results``
        keep each FMU's own units)."""
        return to_si(self.results, self.non_si)


def check_out_dir(path: str | os.PathLike) -> None:
    """UsageError naming --out when ``path`` exists and is not a folder."""
    if Path(path).exists() and not Path(path).is_dir():
        raise UsageError(f"--out {path}: exists and is not a folder")


def make_out_dir(path: Path, named: bool = True) -> None:
    """Make the output folder ``path`` (and its parents), or a UsageError saying why it cannot
    be made or written in (read-only, no permission), naming --out when the user gave it
    (``named``): found before the work whose files would go there, not at its end."""
    import tempfile

    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{'--out ' if named else ''}{path}: cannot make the folder "
                         f"({err.strerror or err})") from None
    try:
        with tempfile.NamedTemporaryFile(dir=path, prefix=".awes-cosim-write-test-"):
            pass
    except OSError as err:
        raise UsageError(f"{'--out ' if named else ''}{path}: cannot write in the folder "
                         f"({err.strerror or err})") from None


def variant_with_file(variant: str, structure: str | os.PathLike) -> UsageError:
    """The error for a variant given beside a structure file."""
    return UsageError(f"--variant {variant}: a structure file is given too ({structure}); a "
                      "variant names a built system instead of one")


def resolve_structure(opt: RunOptions) -> Path:
    """The structure file to run, building FMUs and archives first when they are missing or
    out of date (:func:`~orchestrator.build.staleness`)."""
    if opt.structure:
        if opt.variant != DEFAULT_VARIANT:
            raise variant_with_file(opt.variant, opt.structure)
        return Path(opt.structure)
    target = BUILD_DIR / "ssp" / f"{opt.variant}.ssp"
    if not (SSP_SOURCE / f"{opt.variant}.ssd").exists():
        names = ", ".join(sorted(p.stem for p in SSP_SOURCE.glob("*.ssd")))
        raise UsageError(f"--variant {opt.variant}: no such variant (available: {names})")
    reason = staleness(BUILD_DIR)
    if reason:
        print(f"building FMUs and SSP archives (awes-cosim build; {reason}) ...", flush=True)
        build_all()
    return target


def parse_override(text: str) -> tuple[str, str, str]:
    """'component.variable=value' -> (component, variable, value text)."""
    name, sep, value = text.partition("=")
    comp, dot, var = name.strip().partition(".")
    if not sep or not dot or not var or not value.strip():
        raise UsageError(f"--set {text!r}: expected component.parameter=value")
    return comp, var, value.strip()


def refuse_owned(overrides: list[str] | tuple[str, ...], owned: dict[str, str]) -> None:
    """UsageError for an override of a variable a study sets itself (``owned``: variable ->
    how the study sets it), so that its tables say what was run."""
    for text in overrides:
        comp, var, _ = parse_override(text)
        if f"{comp}.{var}" in owned:
            raise UsageError(f"--set {text}: the study sets {comp}.{var} itself "
                             f"({owned[f'{comp}.{var}']})")


def _typed(text: str, v: ScalarVariable, units: dict, where: str,
           to_units: dict | None = None, to_unit: str | None = None
           ) -> float | int | bool | str:
    """Parse an override value for variable v; Real values may carry a unit suffix (one of
    ``units``, converted to v's unit, ``to_unit`` (default its FMU's), as its FMU defines it,
    ``to_units``)."""
    try:
        if v.type == "Real":
            import re

            m = re.fullmatch(r"([-+0-9.eE]+)\s*([A-Za-z/.0-9]*)", text)
            if not m:
                raise ValueError
            unit = m.group(2) or None
            return ssp.convert(float(m.group(1)), unit, to_unit or ssp.unit_of(v), units, where,
                               to_units)
        if v.type == "Integer":
            return int(text)
        if v.type == "Boolean":
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "1")
        return text
    except ssp.SystemStructureError as err:
        raise UsageError(str(err)) from None
    except ValueError:
        raise UsageError(f"{where}: '{text}' is not a valid {v.type}") from None


def assemble_parameters(structure: ssp.SystemStructure, variables: dict[str, dict],
                        opt: RunOptions, origins: dict | None = None
                        ) -> dict[str, dict[str, object]]:
    """Bound parameters, then convenience options, then --set overrides, each checked against
    ``variables`` (component -> variable name -> fmpy ScalarVariable) and its declared range.
    ``origins``, if given, receives where each value came from, by (component, variable)."""
    params = {n: {k: p.value for k, p in c.parameters.items()}
              for n, c in structure.components.items()}
    where = {(n, k): f"{p.where}: {n}.{k}" for n, c in structure.components.items()
             for k, p in c.parameters.items()}
    convenience = []  # (component, variable, value, the option as given)
    if opt.wind is not None:
        convenience.append(("wind", "mean_speed", opt.wind, f"--wind {opt.wind}"))
    if opt.turbulence is not None:
        convenience.append(("wind", "turbulence", opt.turbulence,
                            f"--turbulence {opt.turbulence}"))
    if opt.seed is not None:
        convenience.append(("wind", "seed", int(opt.seed), f"--seed {int(opt.seed)}"))
    if opt.aftc is not None:  # a flag without a value; aftc=True has no flag
        convenience.append(("controller", "aftc_enabled", bool(opt.aftc),
                            "RunOptions.aftc = True" if opt.aftc else "--no-aftc"))
    for comp, var, value, given in convenience:
        if comp not in variables or var not in variables[comp]:
            raise UsageError(f"{given.split()[0]}: the system has no {comp}.{var}")
        params[comp][var] = value
        where[comp, var] = given
    by_option = {(comp, var): where[comp, var] for comp, var, _, _ in convenience}
    for text in opt.overrides:
        comp, var, value = parse_override(text)
        flag = f"--set {text}"
        if (comp, var) in by_option:
            raise UsageError(f"{flag}: {by_option[comp, var]} sets {comp}.{var} too; give one "
                             "of them")
        by_option[comp, var] = flag
        if comp not in variables:
            raise UsageError(f"{flag}: no component '{comp}' "
                             f"(components: {', '.join(variables)})")
        v = variables[comp].get(var)
        if v is None:
            near = difflib.get_close_matches(var, variables[comp], n=1) or [
                n for n in variables[comp] if n.lower() == var.lower()]
            raise UsageError(f"{flag}: {comp} has no variable '{var}'"
                             + (f" (did you mean {near[0]}?)" if near else ""))
        if v.causality != "parameter" and v.causality != "input":
            raise UsageError(f"{flag}: {comp}.{var} is an {v.causality}, not a parameter")
        source = next((c.start for c in structure.connections if c.end == (comp, var)), None)
        if source is not None:
            raise UsageError(f"{flag}: {comp}.{var} is connected (from {'.'.join(source)}) and "
                             "set by the master at every step; a scenario 'hold' event "
                             "overrides a connected input")
        params[comp][var] = _typed(value, v, structure.units, flag, structure.units_of(comp),
                                   structure.unit_of(comp, v))
        where[comp, var] = flag
    for (comp, var), value in ((k, params[k[0]][k[1]]) for k in where):
        v = variables[comp].get(var) if comp in variables else None
        reason = ssp.out_of_range(v, value)
        if reason:
            raise UsageError(f"{where[comp, var]}: {reason}")
    if origins is not None:
        origins.update(where)
    return params


def check_options(structure: ssp.SystemStructure, options: list[RunOptions]) -> None:
    """What :func:`simulate` checks before it loads an FMU, from the model descriptions alone:
    the structure (as ``ssp.read`` gives it) against its FMUs (``ssp.check``) and, for each of
    ``options``, every parameter value, binding and option (``assemble_parameters``). Raises the
    same one-line errors; a study calls it before it starts its workers."""
    descriptions = {n: read_cosimulation_description(c.path)
                    for n, c in structure.components.items()}
    ssp.check(structure, descriptions)
    variables = {n: {v.name: v for v in md.modelVariables} for n, md in descriptions.items()}
    described = {n: _Described(variables[n], md) for n, md in descriptions.items()}
    for opt in options:
        params = assemble_parameters(structure, variables, opt)
        mopt = master_options(opt, structure, described)
        events = sorted(_fault_events(opt, mopt, params, described), key=lambda e: e.time)
        fault = scheduled_fault(events, params, described, mopt.start_time)
        _check_run(mopt, fault, params, described, _step_origin(opt, structure.source, mopt),
                   events)


@dataclass
class _Described:
    """A component as its model description gives it: what _param and master_options read of
    a Slave (its variables by name, the description), for checks before any FMU is loaded."""

    variables: dict[str, ScalarVariable]
    md: ModelDescription


Components = Mapping[str, "Slave | _Described"]
"""Loaded slaves, or model descriptions before any FMU is loaded: what the checks read."""


def _param(params: dict, comp: str, name: str, slaves: Components,
           default: object = None) -> Any:
    if name in params.get(comp, {}):
        return params[comp][name]
    v = slaves.get(comp) and slaves[comp].variables.get(name)
    if v is not None and v.start is not None:
        if v.type == "Boolean":  # fmpy keeps the text of the model description
            return v.start in (True, "true", "1")
        return float(v.start) if v.type == "Real" else v.start
    return default


def _default_out() -> Path:
    base = Path("runs") / time.strftime("run-%Y%m%d-%H%M%S")
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    return path


def _step_origin(opt: RunOptions, source: Path, mopt: MasterOptions) -> str:
    """Where the communication step came from: the option, or the structure's master."""
    if opt.step is not None:
        return f"--step {mopt.step:g}"
    return f"{source}: communication step {mopt.step:g} s"


def master_options(opt: RunOptions, structure: ssp.SystemStructure,
                   slaves: Components) -> MasterOptions:
    """The master's step, times, algorithm and order: the options', else the structure's
    (its DefaultExperiment and master annotation), else the defaults; UsageError if bad."""
    m = structure.master
    mopt = MasterOptions(
        step=opt.step if opt.step is not None else float(m.get("stepSize", 0.01)),
        start_time=structure.start_time,
        stop_time=opt.stop_time if opt.stop_time is not None else (
            structure.stop_time or 70.0),
        algorithm=opt.algorithm or m.get("algorithm", "gauss-seidel"),
        order=opt.order or (m["order"].split() if "order" in m else None))
    file = structure.source
    if not (math.isfinite(mopt.stop_time) and mopt.stop_time > mopt.start_time):
        raise UsageError(f"{'--stop-time' if opt.stop_time is not None else 'stop time'} "
                         f"{mopt.stop_time:g}: must be a finite time after the start time, "
                         f"{mopt.start_time:g} s ({file})")
    if not 0 < mopt.step <= mopt.stop_time - mopt.start_time:
        raise UsageError(f"{_step_origin(opt, file, mopt)}: must be above 0 and at most the "
                         f"simulated time, {mopt.stop_time - mopt.start_time:g} s")
    steps = (mopt.stop_time - mopt.start_time) / mopt.step
    if steps > MAX_STEPS:
        raise UsageError(f"{_step_origin(opt, file, mopt)}: {steps:.3g} communication steps for "
                         f"{mopt.stop_time - mopt.start_time:g} s, more than {MAX_STEPS:.0e} "
                         "(the run keeps each in memory, about 3 kB, and writes it to "
                         "results.csv)")
    fixed = [n for n, s in slaves.items()
             if not s.md.coSimulation.canHandleVariableCommunicationStepSize]
    if fixed and not mopt.uniform:  # FMI 2.0: such an FMU is stepped with one step size
        comp = structure.components[fixed[0]]
        raise UsageError(f"{'--stop-time' if opt.stop_time is not None else 'stop time'} "
                         f"{mopt.stop_time:g}: not a whole number of {mopt.step:g} s steps "
                         f"from {mopt.start_time:g} s, and {fixed[0]} ({comp.source}) cannot "
                         "take a shorter last step (canHandleVariableCommunicationStepSize "
                         "is false)")
    if mopt.algorithm not in ssp.ALGORITHMS:
        raise UsageError(f"--algorithm {mopt.algorithm}: expected {' or '.join(ssp.ALGORITHMS)}")
    if opt.order is not None:
        given = ",".join(opt.order)
        unknown = [repr(n) for n in opt.order if n not in slaves]
        twice = sorted({n for n in opt.order if opt.order.count(n) > 1})
        missing = [n for n in slaves if n not in opt.order]
        forms = {"no component {}": unknown, "{} named twice": twice, "{} missing": missing}
        wrong = [form.format(", ".join(names)) for form, names in forms.items() if names]
        if wrong:
            raise UsageError(f"--order {given}: {'; '.join(wrong)} (name every component "
                             f"once: {', '.join(slaves)})")
        if mopt.algorithm == "jacobi":
            raise UsageError(f"--order {given}: an order of Gauss-Seidel; the algorithm is "
                             "jacobi, which steps every component from the same point")
    return mopt


class _Loaded:
    """A system as a run loads it: the structure, then its FMUs, checked, then the Master.
    close() closes whatever of it was loaded, however far loading got."""

    def __init__(self, path: Path, opt: RunOptions) -> None:
        self.structure = ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"],
                                  replacements=ssp.parse_replacements(opt.replace))
        self.slaves: dict[str, Slave] = {}
        self.master: Master | None = None

    def load(self, opt: RunOptions, origins: dict[tuple[str, str], str] | None = None
             ) -> tuple[Master, dict[str, dict[str, object]]]:
        """Instantiate and check every FMU and make the Master; it and the run's parameters."""
        for name, comp in self.structure.components.items():
            self.slaves[name] = Slave(name, comp.path, debug=opt.debug)
        ssp.check(self.structure, {n: s.md for n, s in self.slaves.items()})
        params = assemble_parameters(
            self.structure, {n: s.variables for n, s in self.slaves.items()}, opt, origins)
        self.master = Master(self.structure, self.slaves,
                             master_options(opt, self.structure, self.slaves))
        return self.master, params

    def close(self) -> None:
        try:
            if self.master is not None:
                self.master.close()
            else:
                for s in self.slaves.values():
                    s.close()
        finally:
            self.structure.close()


def _run_options(call: str, options: object, kwargs: dict[str, Any]) -> RunOptions:
    """``options`` with ``kwargs`` applied; UsageError for ``options`` that is not a
    :class:`RunOptions` (a structure's path given first, as to ``awes-cosim run``)."""
    if options is not None and not isinstance(options, RunOptions):
        raise UsageError(f"{call}(options={options!r}): expected a RunOptions or None (a "
                         "structure file is given as structure=...)")
    opt = options or RunOptions()
    names = [f.name for f in fields(RunOptions)]
    unknown = [k for k in kwargs if k not in names]
    if unknown:  # as the CLI suggests an option
        near = difflib.get_close_matches(unknown[0], names, n=1)
        raise UsageError(f"{call}({unknown[0]}=...): no such option"
                         + (f" (did you mean {near[0]}?)" if near else "")
                         + "; the options are the fields of RunOptions")
    return RunOptions(**{**asdict(opt), **kwargs}) if kwargs else opt


def _check_arguments(observers: object, branches: object) -> None:
    """UsageError for observers that are not a list of observers, or branches that are not a
    :class:`Branches`, before any FMU is loaded."""
    if observers is not None:
        if not isinstance(observers, list | tuple):
            raise UsageError(f"simulate(observers={observers!r}): expected a list of "
                             "observers or None")
        for o in observers:
            lacks = [m for m in ("start", "update", "finish") if not callable(getattr(o, m, None))]
            if lacks:
                raise UsageError(f"simulate(observers=...): {o!r} is not an observer (it has "
                                 f"no {', '.join(lacks)}; see orchestrator.observers.Observer)")
    if branches is not None and not isinstance(branches, Branches):
        raise UsageError(f"simulate(branches={branches!r}): expected a Branches (plan, after, "
                         "every) or None")


@contextlib.contextmanager
def open_system(options: RunOptions | None = None, **kwargs: Any
                ) -> Iterator[tuple[Master, dict[str, dict[str, object]]]]:
    """For scripts that step the system themselves: the system a run of ``options`` (fields of
    :class:`RunOptions` as keywords) would load, checked, as a :class:`Master` not yet
    initialized, and the parameters the run would give it. Every FMU is closed on exit.
    Events (the fault, a scenario file) are not applied: the script sets or holds inputs.

        with open_system(fault="none") as (master, params):
            master.initialize(params)
            while master.k < master.n_steps:
                master.step()
    """
    opt = _run_options("open_system", options, kwargs)
    system = _Loaded(resolve_structure(opt), opt)
    try:
        yield system.load(opt)
    finally:
        system.close()


def simulate(options: RunOptions | None = None, observers: list[Observer] | None = None,
             branches: Branches | None = None, **kwargs: Any) -> RunResult:
    """Run a system structure; keyword arguments override fields of :class:`RunOptions`.

    Bad input and failures before the first step raise; a failure while stepping ends the run
    with ``summary["status"] == "failed"`` and the FMU's message in ``summary["error"]``, after
    the results so far are written and summarised. ``branches``: fault runs continued from this
    (fault-free) run's saved states, returned in ``RunResult.branches`` (see :class:`Branches`).
    """
    opt = _run_options("simulate", options, kwargs)
    _check_arguments(observers, branches)
    if branches is not None:
        _check_trunk(opt)
    if opt.keep_files and opt.out_dir:
        check_out_dir(opt.out_dir)
    path = resolve_structure(opt)
    system = _Loaded(path, opt)
    structure, slaves, master = system.structure, system.slaves, None
    saves = None
    if not opt.keep_files:
        out_dir = Path(mkdtemp("awes_run_"))
    else:
        out_dir = Path(opt.out_dir) if opt.out_dir else _default_out()
    status = "failed"
    recorder = Recorder()
    wall0 = time.perf_counter()
    sim_time = 0.0
    init_wall = 0.0
    error = None
    events: list[scen.Event] = []
    stop = _DeferredStop(opt.timeout)
    results: list[RunResult] = []
    trunk = None
    streaming = False
    try:
        origins: dict[tuple[str, str], str] = {}
        master, params = system.load(opt, origins)
        mopt = master.options
        events += _fault_events(opt, mopt, params, slaves)
        if opt.scenario_file:
            events += scen.load(opt.scenario_file)
        runner = scen.ScenarioRunner(events, master, structure.units)
        fault = scheduled_fault(runner.events, params, slaves, mopt.start_time, origins)
        if branches is not None and fault is not None:
            raise UsageError("branches continue a fault-free run: the run itself has a fault "
                             f"({fault['origin']})")
        _check_run(mopt, fault, params, slaves,
                   _step_origin(opt, path, mopt), runner.events)
        reference = load_reference(Path(opt.reference), fault, mopt) if opt.reference else None
        master.initialize(params)
        stop.check()
        init_wall = time.perf_counter() - wall0
        for s in slaves.values():
            s.wall = 0.0  # from here on: time in the FMUs while stepping
        if opt.keep_files:
            make_out_dir(out_dir, named=bool(opt.out_dir))  # bad input: nothing is made
        obs: list[Observer] = [CsvWriter(out_dir / "results.csv"), recorder]
        if opt.progress:
            obs.append(Progress())
        obs += observers or []
        for k, o in enumerate(obs):
            try:
                o.start(master.columns, mopt.start_time, mopt.stop_time)
            except BaseException:  # those started are finished (results.csv's file closed)
                for started in obs[:k]:
                    started.finish()
                raise
        streaming = True  # results.csv is this run's from here on
        alt = master.columns.index("aircraft.altitude") if (
            opt.stop_on_ground and "aircraft.altitude" in master.columns) else None
        if branches is not None and all(s.md.coSimulation.canGetAndSetFMUstate
                                        for s in slaves.values()):
            saves = _Saves(master, branches)
        try:
            status, error = _advance(master, runner, obs, stop, alt, saves, first=True)
        finally:  # also for an observer's error (a full disk): _write_failure says how far
            sim_time = master.time - mopt.start_time
        if branches is not None and status == "completed":
            run = _Run(opt, path, params, slaves, mopt, master, alt, stop)
            try:
                trunk = run.result(status, error, recorder, runner, fault, wall0, init_wall,
                                   None)
                planned = branches.plan(trunk)
            except KeyboardInterrupt:  # a second signal: the run is interrupted, no branch
                trunk, status, error = None, "interrupted", stop_reason(stop.received)
            if trunk is not None:
                _check_plan(opt, planned)
            for b_opt in planned if trunk is not None and saves is not None else ():
                if any(s.failed_status for s in slaves.values()):
                    break  # a branch left an FMU failed: the others run from the start
                results.append(run.branch(b_opt, saves, recorder, origins))
                if stop.consume() or results[-1].summary["status"] == "interrupted":
                    planned = planned[:len(results)]  # a signal stops the branches, not the run
                    break
    except Exception as err:
        bad_input = isinstance(err, UsageError | scen.ScenarioError | ssp.SystemStructureError)
        if opt.keep_files and not bad_input:  # bad input ran nothing: leave the folder alone
            own = type(err).__module__.startswith(__package__)  # else an observer's KeyError
            text = str(err) if own else (f"{type(err).__name__}: {err}" if str(err) else
                                         type(err).__name__)
            _write_failure(out_dir, text, sim_time, time.perf_counter() - wall0,
                           results_written=streaming)
        raise
    finally:
        stop.closing = True  # a signal now is only recorded: every FMU gets closed
        for _ in range(2):  # the watchdog's RunTimeout may land on this very call, once
            try:
                stop.disarm()
                break
            except RunTimeout:
                pass
        wall = time.perf_counter() - wall0
        with contextlib.ExitStack() as closing:  # in this order, each even if one before fails
            closing.callback(stop.close)
            closing.callback(system.close)
            if saves is not None:
                saves.free()
        if not opt.keep_files:
            shutil.rmtree(out_dir, ignore_errors=True)

    if stop.pending is not None and status == "completed":  # a signal while the FMUs closed
        status = "interrupted"
        error = stop_reason(stop.pending)
    if trunk is not None:  # its summary was made before the branches ran (their FMU times)
        result = trunk
        result.summary.update(status=status, error=error)
        # branches not run from a saved state (an FMU that cannot save one, say one from
        # another tool, or one that failed in an earlier branch): runs from the start
        for b_opt in planned[len(results):] if status == "completed" else ():
            try:
                results.append(simulate(b_opt))
            except KeyboardInterrupt:
                break
            except Exception as err:  # as the run would end on its own (run_one)
                results.append(_bare_result(b_opt, params, "failed", str(err)))
            if results[-1].summary["status"] == "interrupted":
                break
    else:
        result = _Run(opt, path, params, slaves, mopt, master, alt, stop).result(
            status, error, recorder, runner, fault, wall0, init_wall, reference, wall=wall)
    result.branches = results
    if not opt.keep_files:
        return result
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = result.summary
    (out_dir / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    if opt.plots or any(out_dir.glob("*.png")):
        from .plots import RUN_PLOTS, plot_run

        for name in RUN_PLOTS:  # an earlier run's plots in this folder are not this run's
            (out_dir / name).unlink(missing_ok=True)
        if opt.plots and len(result.results) > 1 and "loops_completed" in summary:
            plot_run(result.in_si(), summary, out_dir,
                     reference.results if reference is not None else None)
    result.out_dir = out_dir
    return result


def _advance(master: Master, runner: scen.ScenarioRunner, obs: list[Observer],
             stop: _DeferredStop, alt: int | None, saves: _Saves | None = None,
             first: bool = False) -> tuple[str, str | None]:
    """Step from the master's point to the stop time (or the ground), every point to the
    observers (the current one too if ``first``); ``saves`` may save the state at each point
    before its events. Returns the status (completed, interrupted, failed) and error; a
    component that ends the simulation (FmuTerminated) completes it, noted in
    ``master.ended_by``."""
    status, error = "failed", None
    try:
        if first:
            for o in obs:
                o.update(master.time, master.values)
        status = "completed"
        while master.k < master.n_steps:
            if saves is not None:
                saves.offer()
            runner.apply(master.time, master.options.step)
            master.step()
            for o in obs:
                o.update(master.time, master.values)
            stop.check()
            if alt is not None and master.values[alt] < 0.0:
                break  # ground contact: the flight is over
    except KeyboardInterrupt as err:
        status = "interrupted"
        error = stop_reason(err)
    except RunTimeout:
        status, error = "failed", f"{stop.timeout_text()} (at t = {master.time:.2f} s)"
    except FmuTerminated as err:  # the model's own end (fmi2Terminated): a completed run
        status = "completed"
        master.ended_by = {"component": err.component, "time_s": err.time,
                           "message": err.message}
    except SimulationError as err:  # keep what was computed: summary, plots, results.csv
        if stop.received is not None:  # a second signal, raised inside an FMU's code
            status = "interrupted"
            error = stop_reason(stop.received)
        elif stop.timed_out:  # the watchdog, inside an FMU's code
            status, error = "failed", (f"{stop.timeout_text()} (at t = {master.time:.2f} s; "
                                       f"{' '.join(str(err).split())})")
        else:
            status, error = "failed", str(err)
    finally:
        for o in obs:
            o.finish()
    return status, error


@dataclass
class Branches:
    """Fault runs continued from a fault-free run's saved states instead of from the start.

    The fault-free run saves the whole system (:meth:`Master.save_state`) every ``every`` s
    from ``after`` s on (and at its start); ``plan`` receives its :class:`RunResult` and returns
    the branches' options, which may differ from the run's own only in ``fault``,
    ``fault_time`` and ``fault_value_deg``. A branch restores the last state saved before its
    fault first acts and runs on; its results and summary equal those of the same run from the
    start, bit for bit, but for the wall times (``tests/test_closed_loop.py``). When an FMU of
    the system cannot save its state (``canGetAndSetFMUstate`` false: one from another tool,
    swapped in with ``replace``), the branches run from the start instead, after the run.
    """

    plan: Callable[[RunResult], list[RunOptions]]
    after: float = 0.0
    every: float = 1.0


_BRANCH_FIELDS = ("fault", "fault_time", "fault_value_deg")


def _check_trunk(opt: RunOptions) -> None:
    """A run that branches: in memory, without a fault, scenario file or reference."""
    why = ("keep_files" if opt.keep_files else "fault" if opt.fault != "none" else
           "scenario_file" if opt.scenario_file else "reference" if opt.reference else "")
    if why:
        raise UsageError(f"branches need a fault-free run in memory: {why} = "
                         f"{getattr(opt, why)!r}")


def _check_plan(trunk: RunOptions, planned: object) -> None:
    """UsageError unless a Branches plan returned a list of RunOptions, each differing from
    ``trunk`` only in the fault."""
    if not isinstance(planned, list | tuple):
        raise UsageError(f"a Branches plan returns a list of RunOptions, not "
                         f"{type(planned).__name__}")
    for branch in planned:
        if not isinstance(branch, RunOptions):
            raise UsageError(f"a Branches plan returns a list of RunOptions, not one holding "
                             f"{type(branch).__name__}")
        own = {k: v for k, v in asdict(trunk).items() if k not in _BRANCH_FIELDS}
        theirs = {k: v for k, v in asdict(branch).items() if k not in _BRANCH_FIELDS}
        differ = sorted(k for k in own if own[k] != theirs[k])
        if differ:
            raise UsageError(f"a branch may change only {', '.join(_BRANCH_FIELDS)}, not "
                             f"{', '.join(differ)}")


class _Saves:
    """The states a branching run saves, by communication point."""

    def __init__(self, master: Master, branches: Branches) -> None:
        self.master = master
        self.every = max(1, round(branches.every / master.options.step))
        self.first = math.ceil((branches.after - master.options.start_time)
                               / master.options.step - 1e-9)
        self.states: dict[int, object] = {}
        self.warnings: dict[int, dict[str, tuple[int, str | None]]] = {}  # the FMUs' so far

    def offer(self) -> None:
        """Save the state at the current point if it is one of the saving points, with the
        warnings the FMUs had logged by then (a branch's count starts from them)."""
        k = self.master.k
        if k == 0 or (k >= self.first and (k - self.first) % self.every == 0):
            self.states[k] = self.master.save_state()
            self.warnings[k] = {n: (s.warnings, s.first_warning)
                                for n, s in self.master.slaves.items()}

    def before(self, t: float) -> int:
        """The last saving point from which an event at ``t`` still acts where it would in a
        run from the start (events act at the first point within half a step of their time)."""
        h, point = self.master.options.step, self.master.point
        return max(k for k in self.states if k == 0 or t > point(k - 1) + 0.5 * h)

    def free(self) -> None:
        """Free every saved state (the FMUs' copies live until freed); a state an FMU fails to
        free stays with it, and the others are still freed."""
        for state in self.states.values():
            while state.fmus:
                try:
                    self.master.free_state(state)
                except SimulationError:
                    pass  # that FMU's state is popped and left to it
        self.states.clear()


@dataclass
class _Run:
    """What a run's summary and its branches need from the system it ran on."""

    opt: RunOptions
    path: Path
    params: dict
    slaves: dict[str, Slave]
    mopt: MasterOptions
    master: Master
    alt: int | None
    stop: _DeferredStop

    def result(self, status: str, error: str | None, recorder: Recorder,
               runner: scen.ScenarioRunner, fault: dict | None, wall0: float, init_wall: float,
               reference: Reference | None, wall: float | None = None,
               branched_from: float | None = None) -> RunResult:
        """The run's RunResult: its record and summary (nothing written)."""
        res = recorder.result()
        units = non_si_columns(res, self.master)
        si = to_si(res, units)  # the summary is in SI units, the results not
        wall = time.perf_counter() - wall0 if wall is None else wall
        sim_time = (float(res["time"][-1]) if len(res) else self.mopt.start_time) \
            - self.mopt.start_time
        opt, params, slaves = self.opt, self.params, self.slaves
        acted = next((t for t, e in runner.applied if fault and e.origin == fault["origin"]
                      and e.target == "aircraft.rudder_stuck"), None)
        if acted is not None and not math.isclose(acted, fault["time_s"], abs_tol=1e-9):
            # an event off the communication grid acts at the nearest point: the fault's time
            fault = {**fault, "time_s": acted, "scheduled_time_s": fault["time_s"]}
        summary = {
            "status": status,
            "error": error,
            "structure": str(self.path),
            "sim_time_s": sim_time,
            "wall_time_s": wall,
            "real_time_factor": sim_time / wall if wall > 0 else None,
            "wind_mean_mps": _param(params, "wind", "mean_speed", slaves),
            "turbulence": _param(params, "wind", "turbulence", slaves),
            "seed": _param(params, "wind", "seed", slaves),
            "fault": fault,
            "aftc_enabled": bool(_param(params, "controller", "aftc_enabled", slaves, True)),
            "detector_armed_s": _param(params, "controller", "arm_time", slaves),
            "residual_threshold": _param(params, "controller", "residual_threshold", slaves),
            "algorithm": self.mopt.algorithm,
            "step_s": self.mopt.step,
            "order": self.master.order,
            "ended_by": self.master.ended_by,
            "ground_contact_time_s": _ground_contact(si),
            "scenario": [{"time_s": t, "variable": e.target, "action": e.action,
                          "value": e.value} for t, e in runner.applied],
            "options": {k: os.fspath(v) if isinstance(v, os.PathLike) else v  # a Path given
                        for k, v in asdict(opt).items() if v not in (None, [], ())},
            "init_wall_time_s": init_wall,
            "fmu_wall_time_s": {n: s.wall for n, s in slaves.items()},
            "fmu_warnings": {n: {"count": s.warnings, "first": s.first_warning}
                             for n, s in slaves.items() if s.warnings},
            "non_si_columns": units,
        }
        if branched_from is not None:
            summary["branched_from_s"] = branched_from
        summary.update(summarize(
            si, radius=float(_param(params, "controller", "radius", slaves, math.nan)),
            h_min=float(_param(params, "controller", "h_min", slaves, math.nan)),
            force_ref=float(_param(params, "controller", "force_ref", slaves, math.nan)),
            fault=fault, armed_from=summary["detector_armed_s"]))
        if reference is not None:
            summary.update(reference_distances(si, reference, fault))
        summary["provenance"] = provenance(self.master, params)
        return RunResult(res, summary, None, params, options=opt, non_si=units)

    def _interrupted(self, opt: RunOptions) -> RunResult:
        """A branch a signal stopped before it had results."""
        return _bare_result(opt, self.params, "interrupted", stop_reason(self.stop.received))

    def branch(self, opt: RunOptions, saves: _Saves, trunk: Recorder,
               origins: dict) -> RunResult:
        """One branch (see :class:`Branches`): restored, then run to the stop time."""
        wall0 = time.perf_counter()
        master = self.master
        try:  # what would fail before the first step of the run from the start
            runner = scen.ScenarioRunner(_fault_events(opt, self.mopt, self.params, self.slaves),
                                         master, master.structure.units)
            fault = scheduled_fault(runner.events, self.params, self.slaves,
                                    self.mopt.start_time, origins)
            _check_run(self.mopt, fault, self.params, self.slaves, "", runner.events)
            k = saves.before(fault["time_s"] if fault else math.inf)
            master.restore_state(saves.states[k])
        except (UsageError, scen.ScenarioError, SimulationError) as err:
            if self.stop.received is not None and isinstance(err, SimulationError):
                return self._interrupted(opt)  # inside an FMU
            return _bare_result(opt, self.params, "failed", str(err))
        except KeyboardInterrupt:  # a second signal
            return self._interrupted(opt)
        recorder = Recorder()
        recorder.start(master.columns, self.mopt.start_time, self.mopt.stop_time)
        recorder.extend(trunk, k + 1)
        for n, s in self.slaves.items():  # its wall times its own, its warnings as from the start
            s.wall = 0.0
            s.warnings, s.first_warning = saves.warnings[k][n]
        status, error = _advance(master, runner, [recorder], self.stop, self.alt)
        try:
            return replace(self, opt=opt).result(status, error, recorder, runner, fault, wall0,
                                                 0.0, None, branched_from=master.point(k))
        except KeyboardInterrupt:  # a second signal
            return self._interrupted(opt)


def _bare_result(opt: RunOptions, params: dict, status: str, error: str | None) -> RunResult:
    """The result of a run that ended before its first step (as :func:`run_one` reports one
    that raised)."""
    return RunResult(np.empty(0, dtype=[("time", "f8")]),
                     {"status": status, "error": error and " ".join(error.split())}, None,
                     params, options=opt)


def provenance(master: Master, params: dict) -> dict:
    """What a run's numbers depend on, so that it can be told apart and redone later: this
    package and the packages it and the FMUs import (:func:`parallel.environment`, the same a
    study checks its workers against) and the platform; each component's FMU (source in the
    structure, model name, guid, version, generation tool); and every parameter's value at the
    start, bound, set or the FMU's own start value."""
    components = {}
    for name, s in master.slaves.items():
        md = s.md
        components[name] = {
            "source": master.structure.components[name].source,
            "model_name": md.modelName, "guid": md.guid, "version": md.version,
            "generation_tool": md.generationTool,
            "parameters": {v.name: _param(params, name, v.name, master.slaves)
                           for v in md.modelVariables if v.causality == "parameter"}}
    return {"awes-cosim": __version__, **environment(), "platform": platform.platform(),
            "components": components}


def non_si_columns(res: np.ndarray, master: Master) -> dict[str, dict]:
    """The Real output columns of ``res`` in a unit other than SI, each with its unit's name,
    factor and offset (SI = factor * value + offset). The results (results.csv) are in each
    FMU's units, which an FMU from elsewhere may declare otherwise (speeds in km/h, positions in
    km): the master converts them on the connections, so such a system flies as the project's,
    and the summary, distances and plots read them through :func:`to_si`. summary.json records
    this map, so a run read back as a ``--reference`` converts alike."""
    convert = {}
    for name, slave in master.slaves.items():
        units = master.structure.units_of(name)
        for v in slave.md.modelVariables:
            column = f"{name}.{v.name}"
            if v.causality != "output" or v.type != "Real" or column not in res.dtype.names:
                continue
            unit = units.get(master.structure.unit_of(name, v) or "")
            if unit is not None and (unit.factor, unit.offset) != (1.0, 0.0):
                convert[column] = {"unit": unit.name, "factor": unit.factor,
                                   "offset": unit.offset}
    return convert


def to_si(res: np.ndarray, units: dict[str, dict]) -> np.ndarray:
    """``res`` with the columns of ``units`` (:func:`non_si_columns`) in SI units; ``res``
    itself when there are none."""
    units = {c: u for c, u in units.items() if c in (res.dtype.names or ())}
    if not units:
        return res
    out = res.copy()
    for column, u in units.items():
        out[column] = float(u["factor"]) * res[column] + float(u["offset"])
    return out


def _ground_contact(res: np.ndarray) -> float | None:
    """When the aircraft first reached the ground (the run's end, unless stop_on_ground is
    off and it flew on below), or None."""
    if not len(res) or "aircraft.altitude" not in res.dtype.names:
        return None
    below = np.flatnonzero(res["aircraft.altitude"] < 0.0)
    return float(res["time"][below[0]]) if len(below) else None


def _write_failure(out_dir: Path, error: str, sim_time: float, wall: float,
                   results_written: bool) -> None:
    """summary.json of a run that failed (results.csv holds what was computed); an earlier
    run's results.csv (when this one failed before it wrote its own) and plots in the folder
    are removed, as they are not this run's."""
    from .plots import RUN_PLOTS

    out_dir.mkdir(parents=True, exist_ok=True)
    for name in RUN_PLOTS + (() if results_written else ("results.csv",)):
        (out_dir / name).unlink(missing_ok=True)
    (out_dir / "summary.json").write_text(json.dumps(
        {"status": "failed", "error": error, "sim_time_s": sim_time, "wall_time_s": wall},
        indent=2) + "\n")


def scheduled_fault(events: list[scen.Event], params: dict, slaves: Components,
                    start_time: float, origins: dict | None = None) -> dict | None:
    """The rudder fault a run is given, from wherever it comes: the input set from the start
    (``--set``, a parameter set), else the first event that sets aircraft.rudder_stuck
    (``--fault``, a scenario file), at the stuck angle set last before it. None without one.
    ``origins`` (from :func:`assemble_parameters`) names where a start value came from."""
    def origin(var: str) -> str:
        return (origins or {}).get(("aircraft", var), f"aircraft.{var}")

    stuck = [e for e in events if e.target == "aircraft.rudder_stuck" and e.action != "release"
             and e.value]
    if _param(params, "aircraft", "rudder_stuck", slaves, False):  # stuck from the start
        t, source = start_time, origin("rudder_stuck")
    elif stuck:
        t, source = stuck[0].time, stuck[0].origin
    else:
        return None
    angles = [e for e in events if e.target == "aircraft.rudder_stuck_angle"
              and e.action != "release" and e.time <= t]
    angle = angles[-1].value if angles else _param(params, "aircraft", "rudder_stuck_angle",
                                                   slaves, 0.0)
    return {"type": "rudder-stuck", "time_s": t, "value": round(math.degrees(angle), 9),
            "unit": "deg", "origin": source,
            "value_origin": angles[-1].origin if angles else origin("rudder_stuck_angle")}


def _fault_events(opt: RunOptions, mopt: MasterOptions, params: dict,
                  slaves: Components) -> list[scen.Event]:
    """The events of ``--fault``: the rudder sticking at ``fault_time`` (none for 'none', or
    when neither its time nor its angle is given and the run does not span the default time:
    it ends before it, or a structure's run starts after it).
    None either with the rudder stuck from the start (aircraft.rudder_stuck set true), whose
    angle the default fault would set again at 35 s; a --fault-time or --fault-value given
    with it is refused."""
    if opt.fault != "rudder-stuck":
        return []
    if _param(params, "aircraft", "rudder_stuck", slaves, False):  # stuck from the start
        given = ([f"--fault-time {opt.fault_time:g}"] if opt.fault_time is not None else []) + (
            [f"--fault-value {opt.fault_value_deg:g}"] if opt.fault_value_deg is not None else [])
        if given:
            raise UsageError(f"{' '.join(given)}: the rudder is stuck from the start "
                             "(aircraft.rudder_stuck is true); drop it, or give --fault none")
        return []
    angle = 0.0 if opt.fault_value_deg is None else opt.fault_value_deg
    angle_origin = "the default --fault-value 0" if opt.fault_value_deg is None else None
    if opt.fault_time is None:
        if opt.fault_value_deg is None and not (
                mopt.start_time <= DEFAULT_FAULT_TIME < mopt.stop_time):
            return []
        default = f"the default --fault-time {DEFAULT_FAULT_TIME:g}"
        if opt.fault_value_deg is not None:  # what made the fault: the angle given
            default = f"--fault-value {opt.fault_value_deg:g} at {default}"
        return scen.rudder_fault(DEFAULT_FAULT_TIME, angle, default, angle_origin)
    return scen.rudder_fault(opt.fault_time, angle, None, angle_origin)


def _check_run(mopt: MasterOptions, fault: dict | None, params: dict,
               slaves: Components, step_origin: str, events: list[scen.Event]) -> None:
    """What would only fail once the FMUs run: a stuck angle beyond the rudder's travel (the
    fault's, or one an event sets later), a fault after the end, a communication step longer
    than the controller's sample period, an event too late to act."""
    limit = _param(params, "aircraft", "rudder_limit", slaves)
    angles = [(fault["value"], fault["value_origin"])] if fault else []
    angles += [(math.degrees(e.value), e.origin) for e in events
               if e.target == "aircraft.rudder_stuck_angle" and e.action != "release"]
    for angle, origin in angles if limit is not None else ():
        if abs(angle) > math.degrees(limit) + 1e-9:
            raise UsageError(f"{origin}: the rudder cannot stick at {angle:g} deg, beyond its "
                             f"travel aircraft.rudder_limit = {math.degrees(limit):g} deg")
    if fault and not fault["time_s"] < mopt.stop_time:
        hint = ("; give an earlier --fault-time" if "--fault-value" in fault["origin"] else
                "; give an earlier --fault-time or --fault none"
                if "--fault-time" in fault["origin"] else "")
        raise UsageError(f"{fault['origin']}: the run ends at {mopt.stop_time:g} s, before "
                         f"the fault at {fault['time_s']:g} s{hint}")
    last = mopt.point(mopt.n_steps - 1)  # events act at a point, before the step from it
    for e in events:
        if not scen.due(e.time, last, mopt.step):
            raise UsageError(f"{e.origin}: time {e.time:g} s: the run ends at "
                             f"{mopt.stop_time:g} s, so the event would never act (the last "
                             f"step starts at {last:g} s)")
    period = _param(params, "controller", "period", slaves)
    if period is not None and mopt.step > period * (1.0 + 1e-9):
        raise UsageError(f"{step_origin}: longer than the controller's sample period, "
                         f"controller.period = {period:g} s")


@dataclass
class Reference:
    """A reference run's trajectory and loop period (``--reference``)."""

    folder: Path
    results: np.ndarray
    period: float


def load_reference(folder: Path, fault: dict | None, mopt: MasterOptions) -> Reference:
    """Read a reference run's folder and check that it, and the run about to start, cover the
    comparison window: one reference loop period from the fault (else from the start)."""
    from .results import load_results

    where = f"--reference {folder}"
    try:
        summary = json.loads((folder / "summary.json").read_text())
        results = load_results(folder / "results.csv")
    except (OSError, ValueError) as err:
        raise UsageError(f"{where}: not a run folder with results.csv and summary.json "
                         f"({' '.join(str(err).split())})") from None
    missing = [c for c in ("time", "aircraft.x", "aircraft.y", "aircraft.z")
               if c not in (results.dtype.names or ())]
    if not isinstance(summary, dict) or missing:
        raise UsageError(f"{where}: not a run of this system's aircraft ("
                         + (f"results.csv lacks {', '.join(missing)}" if missing else
                            "summary.json is not a run summary") + ")")
    period = summary.get("loop_period_s")
    if period is None:
        raise UsageError(f"{where}: the reference run has no loop period")
    t0 = fault["time_s"] if fault else mopt.start_time
    window = (f"{t0:g}-{t0 + period:.2f} s (from the {'fault' if fault else 'start'}, one "
              "reference loop period)")
    if not len(results):
        raise UsageError(f"{where}: its results.csv has no rows")
    ref_end = float(results["time"][-1])
    if ref_end < t0 + period - 1e-6:
        raise UsageError(f"{where}: its results end at {ref_end:g} s, before the end of the "
                         f"comparison window {window}")
    if mopt.stop_time < t0 + period - 1e-6:
        raise UsageError(f"--stop-time {mopt.stop_time:g}: the run ends before the end of the "
                         f"comparison window {window} with {where}")
    units = summary.get("non_si_columns") or {}
    try:
        results = to_si(results, units)
    except (AttributeError, KeyError, TypeError, ValueError):
        raise UsageError(f"{where}: summary.json's non_si_columns is not a map of column to "
                         "unit, factor and offset") from None
    return Reference(folder, results, float(period))


def reference_distances(res: np.ndarray, ref: Reference, fault: dict | None) -> dict:
    """avg/max distance to a reference run over one of its loop periods from the fault."""
    t0 = fault["time_s"] if fault else float(res["time"][0])
    avg, mx = distance_to_reference(res, ref.results, t0, ref.period)
    return {"reference": str(ref.folder), "avg_distance_to_reference_m": avg,
            "max_distance_to_reference_m": mx, "reference_window_s": [t0, t0 + ref.period]}


def _jsonable(x: object) -> object:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
