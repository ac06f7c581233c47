"""The co-simulation master: slaves, initialization, Gauss-Seidel or Jacobi stepping.

Split after libcosim: a :class:`Slave` wraps one FMU instance (fmpy) with pre-allocated buffers,
so every step does one batched ``fmi2SetReal`` of the connected inputs and one batched
``fmi2GetReal`` of the outputs per FMU (and one per Integer and Boolean, where it has them);
:class:`Master` owns the connection graph and the algorithm; manipulators (``scenario.py``)
change inputs at given times; observers (``observers.py``) see every step.

Stepping order (Gauss-Seidel): a component whose connected output depends *directly* on one of
its connected inputs (ModelStructure/Outputs dependencies on inputs) is stepped before the
components it feeds; that graph fixes the order where it has edges, and the system structure's
order (its ``order`` annotation, else the order of its elements) decides the rest. A cycle of
connections and direct dependencies is an algebraic loop and is refused. An output without a
dependency list (FMI: "depends on every known") is not taken as feedthrough: co-simulation FMUs
rarely declare it, and taking it would make every feedback loop an algebraic loop. Jacobi steps
every FMU from the values at the start of the step. Communication points are start + k h, the
last one the stop time itself; every doStep is given h itself, bit for bit, except a shorter last
step when the stop time is off the grid (refused for an FMU that cannot vary its step), and
noSetFMUStatePriorToCurrentPoint is false only while a saved state may be restored.

Initialization: all FMUs enter initialization mode; connected values are propagated in the
stepping order until no output changes by more than ``init_tolerance`` (relative to its size, at
least 1), then all exit initialization mode.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import ctypes
import hashlib
import importlib.util
import math
import re
import shutil
import sys
import time
import types
import weakref
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import fmpy
import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Terminated,
)

from . import ssp
from .scratch import mkdtemp

if TYPE_CHECKING:
    from collections.abc import Callable

    from fmpy.model_description import ModelDescription

_T = TypeVar("_T")

ALGORITHMS = ("gauss-seidel", "jacobi")
CONNECTABLE_TYPES = ("Real", "Integer", "Boolean")  # types a connection may carry, in buffer order
_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
MESSAGES_KEPT = 200  # an FMU's last log messages kept in memory (all are counted)


# fmpy's logger proxy is process-wide, so one callback receives every FMU's messages and hands
# each to its instance by name.
_INSTANCES: dict[str, Slave] = {}


def _register(slave: Slave) -> str:
    name, k = slave.name, 1
    while name in _INSTANCES:
        k += 1
        name = f"{slave.name}#{k}"
    _INSTANCES[name] = slave
    return name


def _dispatch(_component: int | None, instance: bytes | None, status: int,
              _category: bytes | None, message: bytes | None) -> None:
    name = instance.decode("utf-8", "replace") if instance else ""
    text = message.decode("utf-8", "replace") if message else ""
    slave = _INSTANCES.get(name)
    if slave is not None:
        slave.receive(status, text)


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)
_CALLBACKS: list[fmi2CallbackFunctions] = []


def _callbacks() -> fmi2CallbackFunctions:
    """The process-wide callback structure; never freed, as FMUs may keep pointers to it."""
    if not _CALLBACKS:
        cb = fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:
            pass
        _CALLBACKS.append(cb)
    return _CALLBACKS[0]

# pythonfmu FMUs import their code into this interpreter from their extraction folder and keep
# it there, so an FMU is extracted once per process (by content) and removed at exit.
_EXTRACTED: dict[str, str] = {}


def _extract(fmu_path: Path) -> str:
    digest = hashlib.sha256(fmu_path.read_bytes()).hexdigest()
    if digest not in _EXTRACTED or not Path(_EXTRACTED[digest]).exists():
        _EXTRACTED[digest] = fmpy.extract(str(fmu_path), unzipdir=mkdtemp("awes_fmu_"))
    return _EXTRACTED[digest]


# pythonfmu 0.7's native wrapper releases one reference too many to its entry module's namespace
# at every fmi2Instantiate, so the second or third instance of any pythonfmu FMU in a process
# finds that namespace freed. Before each instantiation the master adds the reference it will
# release (importing the module first, so that even the first instantiation is covered).
_KEPT_NAMESPACES: list[dict] = []
# The wrapper imports the entry module by name, so two FMUs whose scripts share a name (model.py
# from two vendors) would both run the first one's code. Each FMU's module is loaded from its own
# resources folder and put under its name in sys.modules before each of its instantiations.
_MODULES: dict[str, types.ModuleType] = {}  # resources folder -> its entry module


def _guard_pythonfmu(slave: Slave) -> None:
    if not (slave.md.generationTool or "").startswith("PythonFMU"):
        return
    resources = Path(slave.unzipdir) / "resources"
    name_file = resources / "slavemodule.txt"
    if not name_file.exists():
        return
    name = name_file.read_text().strip()
    module = _MODULES.get(str(resources))
    if module is None:
        if str(resources) not in sys.path:
            sys.path.append(str(resources))  # the script's own imports (pythonfmu among them)
        spec = importlib.util.spec_from_file_location(name, resources / f"{name}.py")
        if spec is None or spec.loader is None or not Path(spec.origin or "").is_file():
            module = importlib.import_module(name)  # not a script file: by name, as the wrapper
        else:
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        _MODULES[str(resources)] = module
    sys.modules[name] = module
    _KEPT_NAMESPACES.append(vars(module))  # the reference this instance will release


@atexit.register
def _remove_extracted() -> None:
    for folder in _EXTRACTED.values():
        shutil.rmtree(folder, ignore_errors=True)


class SimulationError(RuntimeError):
    """A failure during the run, stated in one line (component, time, FMU message)."""


class FmuTerminated(Exception):  # noqa: N818 - not an error: the model ends the run
    """A component asked to end the simulation: its fmi2DoStep returned fmi2Discard and
    fmi2GetBooleanStatus(fmi2Terminated) says so (FMI 2.0, 4.2.3; a Modelica terminate(), say),
    and it logged no error in that call. The run ends completed at the step's start, the last
    communication point all reached."""

    def __init__(self, component: str, time: float, message: str) -> None:
        super().__init__(f"{component} ended the simulation at t = {time:.3f} s: {message}")
        self.component, self.time, self.message = component, time, message


class FmuError(ValueError):
    """A file that this master cannot run as an FMU, stated in one line (bad input)."""


@dataclass
class MasterOptions:
    """How to run the system."""

    step: float = 0.01
    start_time: float = 0.0
    stop_time: float = 70.0
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    init_tolerance: float = 1e-10
    init_max_iterations: int = 100

    @property
    def n_steps(self) -> int:
        """Communication steps: start + k h, the last point the stop time itself. A stop time
        that is not a whole number of steps gets a shorter last step (one stretched by at most
        1e-9 h, as much as an FMU's own tolerance on the step, when it lies that close)."""
        return max(1, math.ceil((self.stop_time - self.start_time) / self.step - 1e-9))

    def point(self, k: int) -> float:
        """Communication point k: start + k h, and exactly the stop time at the last one."""
        return self.stop_time if k >= self.n_steps else self.start_time + k * self.step

    @property
    def uniform(self) -> bool:
        """Whether every step is ``step`` long (the stop time is on the step grid)."""
        return (self.stop_time - self.start_time) / self.step > self.n_steps - 1e-9

    @property
    def declared_stop_time(self) -> float:
        """The stopTime fmi2SetupExperiment gives the FMUs: the stop time, or where the last
        uniform step ends if that is later (start + (n - 1) h + h can pass it by an ulp, or
        by the 1e-9 h stretch of :attr:`n_steps`), as an FMU may refuse to step past it
        (FMI 2.0, 2.1.6)."""
        end = self.point(self.n_steps - 1) + self.step if self.uniform else self.stop_time
        return max(self.stop_time, end)


def read_description(fmu_path: Path) -> ModelDescription:
    """fmpy's model description of an FMU; FmuError naming the file if it cannot be read."""
    try:
        md = fmpy.read_model_description(str(fmu_path), validate=False)
    except Exception as err:
        raise FmuError(f"{fmu_path}: not a readable FMU ({type(err).__name__}: "
                       f"{' '.join(str(err).split())})") from None
    path = Path(fmu_path)
    if path.is_dir():
        xml = (path / "modelDescription.xml").read_bytes()
    elif zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            xml = z.read("modelDescription.xml")
    else:  # a modelDescription.xml itself
        xml = path.read_bytes()
    ssp.note_vendor_annotations(md, xml)
    return md


def read_cosimulation_description(fmu_path: Path) -> ModelDescription:
    """The model description of an FMI 2.0 co-simulation FMU; FmuError naming the file if the
    file is anything else."""
    md = read_description(fmu_path)
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise FmuError(f"{fmu_path}: FMI {md.fmiVersion} "
                       f"{'co-simulation' if md.coSimulation else 'model exchange'} FMU; "
                       "this master runs FMI 2.0 co-simulation FMUs")
    return md


class Slave:
    """One FMU instance with batched, pre-allocated input and output buffers (Real, Integer,
    Boolean)."""

    def __init__(self, name: str, fmu_path: Path, debug: bool = False) -> None:
        self.name = name
        self.md = read_cosimulation_description(fmu_path)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.unzipdir = _extract(Path(fmu_path))
        # the last MESSAGES_KEPT log messages as (number, status, text); received counts all,
        # warnings counts those with fmi2Warning and first_warning keeps the first one's text
        self.messages: collections.deque[tuple[int, int, str]] = collections.deque(
            maxlen=MESSAGES_KEPT)
        self.received = 0
        self.warnings = 0
        self.first_warning: str | None = None
        self.debug = debug
        self.instance_name = _register(self)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.instance_name)
        self.instantiated = False
        self.initialized = False  # after fmi2ExitInitializationMode: fmi2Terminate is allowed
        self.failed_status: int | None = None  # fmi2Error (3) or fmi2Fatal (4) of a failed call
        # every Real, Integer and Boolean output, Reals first (values travel as doubles)
        self.outputs: list[str] = [v.name for t in CONNECTABLE_TYPES for v in self.md.modelVariables
                                   if v.causality == "output" and v.type == t]
        self.inputs: list[str] = []
        self.wall = 0.0  # seconds spent in this FMU's calls

    def receive(self, status: int, message: str) -> None:
        """A log message from this FMU."""
        self.messages.append((self.received, status, message))
        self.received += 1
        if status == 1:
            self.warnings += 1
            if self.first_warning is None:
                self.first_warning = _condensed(message)
        if self.debug:
            print(f"{self.name}: [{_STATUS[status] if 0 <= status < 6 else status}] {message}")

    def instantiate(self) -> None:
        """fmi2Instantiate (guarding pythonfmu FMUs, see :func:`_guard_pythonfmu`)."""
        _guard_pythonfmu(self)
        since = self.received
        try:
            self.fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
        except Exception:  # fmpy raises a bare Exception when fmi2Instantiate returns NULL
            raise SimulationError(f"{self.name}: fmi2Instantiate failed: "
                                  f"{self.last_error(since)}") from None
        self.instantiated = True

    def bind(self, inputs: list[str]) -> None:
        """Allocate the buffers of the connected inputs and the recorded outputs.

        ``in_values`` and ``out_values`` hold every value as a double, Reals first; Integer and
        Boolean values go through their own typed buffers (one batched call per type).
        """
        self.inputs = sorted(inputs, key=lambda n: CONNECTABLE_TYPES.index(self.variables[n].type))
        self._in = self._batches(self.inputs, "Set")
        self._out = self._batches(self.outputs, "Get")
        self._in_buf = (ctypes.c_double * max(1, len(self.inputs)))()
        self._out_buf = (ctypes.c_double * max(1, len(self.outputs)))()
        self.in_values = np.ctypeslib.as_array(self._in_buf)[: len(self.inputs)]
        self.out_values = np.ctypeslib.as_array(self._out_buf)[: len(self.outputs)]

    def _batches(self, names: list[str], verb: str) -> list[tuple]:
        """(type, value references, count, offset, typed buffer or None, fmi2 function) for each
        type present in ``names`` (ordered by type)."""
        out, offset = [], 0
        for t in CONNECTABLE_TYPES:
            vrs = [self.variables[n].valueReference for n in names if self.variables[n].type == t]
            if vrs:
                ctype = {"Real": None, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}[t]
                buf = (ctype * len(vrs))() if ctype else None
                out.append((t, (ctypes.c_uint * len(vrs))(*vrs), len(vrs), offset, buf,
                            getattr(self.fmu, f"fmi2{verb}{t}")))
                offset += len(vrs)
        return out

    def set_inputs(self) -> None:
        """One batched fmi2SetReal of the Real ``in_values`` (and one per other type)."""
        for t, vrs, n, offset, buf, call in self._in:
            if buf is None:
                call(self.fmu.component, vrs, n, self._in_buf)
            else:
                values = self.in_values[offset: offset + n]
                buf[:] = (values != 0.0).astype(int).tolist() if t == "Boolean" else \
                    np.rint(values).astype(int).tolist()
                call(self.fmu.component, vrs, n, buf)

    def get_outputs(self) -> None:
        """One batched fmi2GetReal into ``out_values`` (and one per other type)."""
        for _t, vrs, n, offset, buf, call in self._out:
            if buf is None:
                call(self.fmu.component, vrs, n, self._out_buf)
            else:
                call(self.fmu.component, vrs, n, buf)
                self.out_values[offset: offset + n] = buf[:]

    def set_value(self, name: str, value: float | int | bool | str) -> None:
        """Set one variable of any type (parameters, scenario events)."""
        v = self.variables[name]
        vr = [v.valueReference]
        if v.type == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif v.type == "Integer":
            self.fmu.setInteger(vr, [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        elif v.type == "String":
            self.fmu.setString(vr, [str(value)])
        else:
            raise SimulationError(f"{self.name}.{name}: type {v.type} cannot be set")

    def get_value(self, name: str) -> float | int | bool | str:
        """Read one variable of any type."""
        v = self.variables[name]
        getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                  "Boolean": self.fmu.getBoolean, "String": self.fmu.getString}[v.type]
        return getter([v.valueReference])[0]

    def do_step(self, t: float, h: float, final: bool) -> None:
        """fmi2DoStep. A step that returns fmi2Warning without logging one (FMI 2.0 asks the
        FMU to log it, but its logging categories may filter it out) is counted as a warning."""
        logged, since = self.warnings, self.received
        try:
            status = self.fmu.fmi2DoStep(self.fmu.component, t, h, final)
        except FMICallException as err:
            if err.status == 2 and not self._logged_error(since) and self._wants_to_terminate():
                raise FmuTerminated(self.name, t, self.last_error(since)) from None
            raise
        if status == 1 and self.warnings == logged:
            self.receive(1, f"fmi2DoStep returned fmi2Warning at t = {t:.3f} s without a "
                            "message")

    def _logged_error(self, since: int) -> bool:
        """Whether the FMU logged an fmi2Error or fmi2Fatal message from message ``since`` on:
        a failed step, not the model's end, though pythonfmu 0.7 sets fmi2Terminated after
        every doStep that returns fmi2Discard (measured: the diverged aircraft, the tether
        reeled in, a step longer than the control period)."""
        return any(status in (3, 4) for k, status, _ in self.messages if k >= since)

    def _wants_to_terminate(self) -> bool:
        """After fmi2Discard from fmi2DoStep: fmi2GetBooleanStatus(fmi2Terminated) (False when
        the FMU cannot tell: it returns fmi2Discard there too)."""
        try:
            return bool(self.fmu.getBooleanStatus(fmi2Terminated))
        except Exception:
            return False

    def last_error(self, since: int = 0) -> str:
        """Why a call failed: the FMU's last message with a failing status (discard, error,
        fatal) among those numbered ``since`` on (those the call logged), else its last
        warning, else its last message, condensed to one line."""
        logged = [(status, text) for k, status, text in self.messages if k >= since]
        for wanted in ((2, 3, 4), (1,), (0, 5)):
            for status, text in reversed(logged):
                if status in wanted:
                    return _condensed(text)
        return "no message from the FMU"

    def close(self) -> None:
        """Terminate and free the instance, as far as the FMI 2.0 state machine allows:
        fmi2Terminate only after initialization and without a failed call, fmi2FreeInstance
        unless a call returned fmi2Fatal (then no further call is allowed)."""
        if self.instantiated and self.failed_status != 4:
            if self.initialized and self.failed_status is None:
                try:
                    self.fmu.terminate()
                except Exception:
                    pass
            try:
                # fmi2FreeInstance only: unloading a pythonfmu library and loading it again in
                # the same process crashes the interpreter, so libraries stay loaded
                self.fmu.fmi2FreeInstance(self.fmu.component)
            except Exception:
                pass
            self.instantiated = False
        _INSTANCES.pop(self.instance_name, None)


def _condensed(message: str) -> str:
    """An FMU's log message in one line: its last line, and of an exception that pythonfmu
    logs as its repr (ValueError('...')) the FMU's own words."""
    lines = [ln.strip() for ln in message.splitlines() if ln.strip()]
    last = lines[-1] if lines else message.strip()
    raised = re.fullmatch(r"\w+(Error|Exception)\((['\"])(.*)\2\)", last)
    return raised.group(3) if raised else last


@dataclass
class _Route:
    """Where one FMU's connected inputs come from in the global output vector."""

    source: np.ndarray
    factor: np.ndarray
    offset: np.ndarray
    held: np.ndarray | None = field(default=None)  # NaN where not held
    once: np.ndarray | None = field(default=None)  # NaN where no one-step override


def _direct_inputs(md: ModelDescription) -> dict[str, set[str]]:
    """Output name -> the inputs it depends on directly (ModelStructure/Outputs). A dependency
    on a state or the time is not feedthrough; no dependency list is taken as none (see the
    module docstring)."""
    return {u.variable.name: {d.name for d in (u.dependencies or []) if d.causality == "input"}
            for u in md.outputs}


def _algebraic_loop(structure: ssp.SystemStructure, direct: dict[str, dict[str, set[str]]]
                    ) -> list[str] | None:
    """A cycle of connections and direct dependencies between variables, as 'comp.var' names,
    or None: input -> output inside an FMU where the output depends on it directly, output ->
    input along a connection."""
    edges: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for c in structure.connections:
        edges.setdefault(c.start, []).append(c.end)
    for comp, outputs in direct.items():
        for out, inputs in outputs.items():
            for u in inputs:
                edges.setdefault((comp, u), []).append((comp, out))
    state: dict[tuple[str, str], int] = {}  # 1 on the current path, 2 done
    path: list[tuple[str, str]] = []

    def visit(node: tuple[str, str]) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in edges.get(node, ()):
            if state.get(nxt) == 1:
                cycle = [*path[path.index(nxt):], nxt]
                return [".".join(v) for v in cycle]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in list(edges):
        if node not in state and (found := visit(node)):
            return found
    return None


def stepping_order(structure: ssp.SystemStructure, slaves: dict[str, Slave],
                   preferred: list[str] | None) -> list[str]:
    """Order of a Gauss-Seidel sweep: a component whose connected output depends directly on one
    of its connected inputs goes before the components it feeds; ``preferred`` decides the rest.
    A cycle through direct dependencies (an algebraic loop) is refused, naming its variables."""
    names = list(structure.components)
    rank = {n: i for i, n in enumerate(preferred or names)}
    for n in names:
        rank.setdefault(n, len(rank))
    direct = {n: _direct_inputs(slaves[n].md) for n in names}
    loop = _algebraic_loop(structure, direct)
    if loop:
        raise SimulationError(f"{structure.source}: algebraic loop through direct feedthrough: "
                              f"{' -> '.join(loop)}")
    connected = {c.end for c in structure.connections}
    before: dict[str, set[str]] = {n: set() for n in names}
    for c in structure.connections:
        src = c.start[0]
        if any((src, u) in connected for u in direct[src].get(c.start[1], ())):
            before[c.end[0]].add(src)
    order: list[str] = []
    while len(order) < len(names):
        left = [n for n in names if n not in order]
        ready = [n for n in left if before[n] <= set(order) | {n}]
        # components that feed each other without an algebraic loop: the preference decides
        order.append(min(ready or left, key=rank.__getitem__))
    return order


@dataclass(eq=False)  # one saved point is itself, not its values (kept in a WeakSet)
class MasterState:
    """A saved communication point of a :class:`Master` (see :meth:`Master.save_state`)."""

    k: int
    time: float
    values: np.ndarray
    routes: dict[str, tuple[np.ndarray, np.ndarray]]
    fmus: dict[str, object]


class Master:
    """Connects the slaves of a checked system structure and advances them."""

    def __init__(self, structure: ssp.SystemStructure, slaves: dict[str, Slave],
                 options: MasterOptions) -> None:
        if options.algorithm not in ALGORITHMS:
            raise SimulationError(f"algorithm must be one of {ALGORITHMS}, "
                                  f"got '{options.algorithm}'")
        if not options.step > 0.0:  # NaN too
            raise SimulationError(f"step must be positive, got {options.step}")
        self.structure = structure
        self.slaves = slaves
        self.options = options
        self.order = stepping_order(structure, slaves, options.order)
        descriptions = {n: s.md for n, s in slaves.items()}
        # global vector of all outputs (Integer and Boolean values as doubles)
        self.columns: list[str] = []
        self.slices: dict[str, slice] = {}
        for n in self.order:
            s = slaves[n]
            start = len(self.columns)
            self.columns += [f"{n}.{o}" for o in s.outputs]
            self.slices[n] = slice(start, len(self.columns))
        self.values = np.zeros(len(self.columns))
        index = {c: i for i, c in enumerate(self.columns)}
        per_slave: dict[str, list] = {n: [] for n in self.order}
        for c in structure.connections:
            f, o = ssp.connection_factor(c, descriptions, structure.units_of(c.start[0]),
                                         structure.units_of(c.end[0]))
            per_slave[c.end[0]].append((c.end[1], index[f"{c.start[0]}.{c.start[1]}"], f, o))
        self.routes: dict[str, _Route] = {}
        for n, entries in per_slave.items():
            slaves[n].bind([e[0] for e in entries])
            by_input = {e[0]: e for e in entries}
            entries = [by_input[name] for name in slaves[n].inputs]  # bind orders them by type
            k = len(entries)
            self.routes[n] = _Route(np.array([e[1] for e in entries], dtype=int),
                                    np.array([e[2] for e in entries]),
                                    np.array([e[3] for e in entries]),
                                    np.full(k, np.nan), np.full(k, np.nan))
        fed = {int(i) for r in self.routes.values() for i in r.source}  # outputs passed on
        self._fed = {n: np.array(sorted(i for i in fed if self.slices[n].start <= i
                                        < self.slices[n].stop), dtype=int) for n in self.order}
        self.n_steps = options.n_steps
        self._uniform = options.uniform  # every step h, the last one too (see step)
        self.k = 0
        self.time = options.start_time
        self.ended_by: dict | None = None  # the component that ended the run (FmuTerminated)
        # the states saved and not yet freed: while there are any, a step tells the FMUs that
        # their state may be set back before it (noSetFMUStatePriorToCurrentPoint false)
        self._saved: weakref.WeakSet[MasterState] = weakref.WeakSet()

    def point(self, k: int) -> float:
        """Communication point k (:meth:`MasterOptions.point`)."""
        return self.options.point(k)

    # ----------------------------------------------------------------- plumbing
    def _feed(self, name: str) -> None:
        r = self.routes[name]
        s = self.slaves[name]
        if len(r.source):
            v = self.values[r.source] * r.factor + r.offset
            held = ~np.isnan(r.held)
            v[held] = r.held[held]
            once = ~np.isnan(r.once)
            if once.any():
                v[once] = r.once[once]
                r.once[:] = np.nan
            s.in_values[:] = v
            s.set_inputs()

    def _collect(self, name: str) -> None:
        s = self.slaves[name]
        s.get_outputs()
        self.values[self.slices[name]] = s.out_values

    def _check_passed_on(self, name: str, t: float) -> None:
        """A SimulationError if an output of ``name`` that the master passes to an input is
        NaN or infinite: it would spread through the system one FMU per step while the run
        went on (an FMU's NaN is no failed call in FMI), so the run fails where it started."""
        idx = self._fed[name]
        bad = idx[~np.isfinite(self.values[idx])]
        if len(bad):
            i = int(bad[0])
            to = [f"{n}.{self.slaves[n].inputs[j]}" for n, r in self.routes.items()
                  for j in np.flatnonzero(r.source == i)]
            raise SimulationError(f"{self.columns[i]} is {self.values[i]} at t = {t:.3f} s, "
                                  f"an output passed to {', '.join(to)}")

    def _call(self, name: str, what: str, fn: Callable[..., _T], *args: object) -> _T:
        s = self.slaves[name]
        t0, since = time.perf_counter(), s.received
        try:
            return fn(*args)
        except FMICallException as err:
            status = ""
            if err.status == 5:  # fmi2Pending: an asynchronous doStep, which is not waited for
                with contextlib.suppress(Exception):
                    s.fmu.cancelStep()
                # stepCanceled allows fmi2FreeInstance but not fmi2Terminate (FMI 2.0 4.2.4;
                # the FMU SDK's MASK_fmi2Terminate): closed as after fmi2Error
                s.failed_status = max(s.failed_status or 0, 3)
                status = " (fmi2Pending: this master does not run asynchronous steps)"
            elif err.status in (2, 4):  # fmi2Discard, fmi2Fatal; fmi2Error is the usual
                status = f" (fmi2{_STATUS[err.status].capitalize()})"
            if err.status in (3, 4):  # fmi2Error, fmi2Fatal: the instance cannot go on
                s.failed_status = max(s.failed_status or 0, err.status)
                self._spread_fatal()  # before any other call: freeing a saved state, say
            raise SimulationError(f"{name}: {what} failed{status} at t = {self.time:.3f} s: "
                                  f"{s.last_error(since)}") from None
        finally:
            s.wall += time.perf_counter() - t0

    def set_value(self, component: str, variable: str, value: float | int | bool | str) -> None:
        """Set one variable of a component (an unconnected input or a tunable parameter); a
        failing fmi2Set* ends the run as any failed call does (SimulationError, the FMU's
        status recorded for its closing)."""
        self._call(component, f"setting {variable}", self.slaves[component].set_value,
                   variable, value)

    def input_slot(self, component: str, variable: str) -> int | None:
        """Index of a connected input in its component's input buffer, or None."""
        try:
            return self.slaves[component].inputs.index(variable)
        except ValueError:
            return None

    def _slot(self, component: str, variable: str) -> int:
        i = self.input_slot(component, variable)
        if i is None:
            raise SimulationError(f"{component}.{variable} is not a connected input")
        return i

    def hold(self, component: str, variable: str, value: float | None) -> None:
        """Override a connected input from now on (None releases it)."""
        self.routes[component].held[self._slot(component, variable)] = (
            np.nan if value is None else value)

    def override_once(self, component: str, variable: str, value: float) -> None:
        """Override a connected input for the next step only."""
        self.routes[component].once[self._slot(component, variable)] = value

    # ----------------------------------------------------------------- life cycle
    def initialize(self, parameters: dict[str, dict[str, object]]) -> int:
        """Instantiate, set parameters, iterate connected values to a fixed point.

        Returns the number of sweeps the fixed point took.
        """
        opt = self.options
        for n in self.order:
            s = self.slaves[n]
            self._call(n, "instantiate", s.instantiate)
            for var, value in parameters.get(n, {}).items():
                self.set_value(n, var, value)
            self._call(n, "setupExperiment", s.fmu.setupExperiment, None, opt.start_time,
                        opt.declared_stop_time)
        for n in self.order:
            self._call(n, "enterInitializationMode", self.slaves[n].fmu.enterInitializationMode)
        for n in self.order:
            self._call(n, "initial outputs", self._collect, n)
        for sweep in range(1, opt.init_max_iterations + 1):  # noqa: B007 - returned below
            before = self.values.copy()
            for n in self.order:
                self._call(n, "initial inputs", self._feed, n)
                self._call(n, "initial outputs", self._collect, n)
            change = np.abs(self.values - before) / np.maximum(1.0, np.abs(self.values))
            change[np.isnan(self.values) & np.isnan(before)] = 0.0  # not yet computed: no change
            if float(change.max(initial=0.0)) <= opt.init_tolerance:
                break
        else:
            worst = self.columns[int(np.argmax(change))]
            raise SimulationError(f"initialization did not converge in "
                                  f"{opt.init_max_iterations} sweeps (largest change in {worst})")
        for n in self.order:
            self._call(n, "exitInitializationMode", self.slaves[n].fmu.exitInitializationMode)
            self.slaves[n].initialized = True
        for n in self.order:
            self._call(n, "outputs", self._collect, n)
        for n in self.order:  # NaN while the fixed point is sought, not once it is found
            self._check_passed_on(n, self.time)
        return sweep

    def step(self) -> None:
        """Advance every FMU from communication point k to k + 1 (see :meth:`point`), by the
        step size itself, bit for bit (an FMU that cannot vary its step counts on it), but
        for a shorter last step, end - t exactly (so t + h is the stop time: Sterbenz)."""
        opt = self.options
        t, end = self.point(self.k), self.point(self.k + 1)
        h = opt.step if self.k + 1 < self.n_steps or self._uniform else end - t
        final = not self._saved  # no saved state to go back to
        if opt.algorithm == "gauss-seidel":
            for n in self.order:
                s = self.slaves[n]
                self._call(n, "fmi2SetReal", self._feed, n)
                self._call(n, "doStep", s.do_step, t, h, final)
                self._call(n, "fmi2GetReal", self._collect, n)
                self._check_passed_on(n, end)  # before the next FMU takes it
        else:
            for n in self.order:
                self._call(n, "fmi2SetReal", self._feed, n)
            for n in self.order:
                self._call(n, "doStep", self.slaves[n].do_step, t, h, final)
            for n in self.order:
                self._call(n, "fmi2GetReal", self._collect, n)
                self._check_passed_on(n, end)
        self.k += 1
        self.time = end

    # ----------------------------------------------------------------- saved states
    def save_state(self) -> MasterState:
        """The whole system at the current communication point: every FMU's own state
        (fmi2GetFMUstate) and the master's connection values, held inputs and step counter.
        Free it with :meth:`free_state` when it is no longer needed."""
        cannot = [n for n in self.order
                  if not self.slaves[n].md.coSimulation.canGetAndSetFMUstate]
        if cannot:
            raise SimulationError(f"{cannot[0]}: its FMU cannot save its state "
                                  "(canGetAndSetFMUstate is false in its model description)")
        states = {}
        try:
            for n in self.order:
                states[n] = self._call(n, "fmi2GetFMUstate", self.slaves[n].fmu.getFMUstate)
        except SimulationError:
            self.free_state(MasterState(self.k, self.time, self.values, {}, states))
            raise
        routes = {n: (r.held.copy(), r.once.copy()) for n, r in self.routes.items()}
        state = MasterState(self.k, self.time, self.values.copy(), routes, states)
        self._saved.add(state)
        return state

    def restore_state(self, state: MasterState) -> None:
        """Go back (or forward) to a state saved by :meth:`save_state` of this master; the
        state stays valid and can be restored again."""
        for n in self.order:
            self._call(n, "fmi2SetFMUstate", self.slaves[n].fmu.setFMUstate, state.fmus[n])
        self.values[:] = state.values
        for n, (held, once) in state.routes.items():
            self.routes[n].held[:] = held
            self.routes[n].once[:] = once
        self.k, self.time = state.k, state.time
        self.ended_by = None  # a saved state is one every component stepped on from

    def free_state(self, state: MasterState) -> None:
        """fmi2FreeFMUstate for every FMU state in ``state`` (safe to call more than once)."""
        self._saved.discard(state)
        while state.fmus:
            n, fmu_state = state.fmus.popitem()
            s = self.slaves[n]
            if s.instantiated and s.failed_status != 4:
                self._call(n, "fmi2FreeFMUstate", s.fmu.freeFMUstate, fmu_state)

    def _spread_fatal(self) -> None:
        """After an fmi2Fatal no instance of that FMU is called again: its computations are
        "irreparably corrupted for all FMU instances" (FMI 2.0, 2.1.3)."""
        fatal = {s.unzipdir for s in self.slaves.values() if s.failed_status == 4}
        for s in self.slaves.values():
            if s.unzipdir in fatal:
                s.failed_status = 4

    def close(self) -> None:
        """Terminate and free every FMU (safe to call more than once), none of an FMU that
        returned fmi2Fatal (:meth:`_spread_fatal`)."""
        self._spread_fatal()
        for s in self.slaves.values():
            s.close()
