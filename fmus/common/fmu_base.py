"""A pythonfmu slave with what FMI tools expect and pythonfmu 0.7 leaves out.

* Every variable carries a unit and a description; the model description gets UnitDefinitions.
* The model description has no generationDateAndTime (optional in FMI 2.0): a rebuild of the
  same code describes it alike (the build sets a guid and version that follow the code).
* ModelStructure lists every output under Outputs and InitialUnknowns (``fmpy validate`` wants
  the latter). Outputs change only in doStep, so Outputs declare no direct feedthrough
  (``dependencies=""``); in initialization mode they may depend on every known, which the
  InitialUnknowns say by leaving ``dependencies`` out.
* In initialization mode outputs are refreshed from the current inputs and parameters on every
  get, so a master can iterate connected values to a fixed point before the first step.
* Parameters may declare a valid range: written to the model description as ``min``/``max``
  (FMI 2.0 section 2.2.7) and checked when the instance enters and leaves initialization mode, so
  a value out of range fails with one message naming the variable, whatever tool sets it.
* The instance checks that its class was imported from its own resources folder: pythonfmu runs
  every FMU in the host's interpreter, and two FMUs whose entry modules share a name would
  otherwise silently run the first one's code.
* pythonfmu 0.7's native wrapper releases one reference too many to the entry module's
  ``__dict__`` on every fmi2Instantiate (measured: the refcount drops by exactly one per
  instantiation), so the second or third instance of an FMU in one process finds a freed dict and
  fails or crashes. Each instance therefore keeps one reference to that dict for good.
* The FMU state can be saved, restored and serialized (fmi2GetFMUstate, fmi2SetFMUstate,
  fmi2SerializeFMUstate, ...; FMI 2.0 section 2.1.8): the state is a deep copy of everything the
  instance's future depends on (variable values, mode, physics objects and their integrator
  state, random generators), sharing only the read-only data tables of :meth:`cached`. A
  serialized state is a pickle: it restores into an instance of the same build of the FMU, in
  any process (a state of another build, a variant with other code, is refused: its pickle
  would bring that build's classes back), and must come from a trusted source.
* What may be set when (FMI 2.0, 3.2.3 and 4.2.4): outputs never; fixed parameters until
  initialization ends (until then a tool may set values in any order, so ranges are checked
  when initialization is entered and left); inputs and tunable parameters at any time, a
  tunable parameter's range checked as it is set. pythonfmu 0.7 turns every exception into
  fmi2Fatal, so a refused set is fatal for the instance, with its message logged.
* Real start values and bounds are written as Python's shortest repr, which reads back as the
  same double (pythonfmu's 16 significant digits do not: 104.71975511965977 became
  104.7197551196598), so a tool that sets every start value runs the FMU as one that sets none.
* DefaultExperiment stepSize is the 10 ms communication step the FMUs are made for (what
  fmpy's simulate_fmu and other tools take when not told).
"""

from __future__ import annotations

import copy
import functools
import io
import pickle
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

if TYPE_CHECKING:
    from collections.abc import Callable, Hashable

_T = TypeVar("_T")

VENDOR_TOOL = "org.awes-cosim"  # VendorAnnotations/Tool of the model descriptions

# SI base-unit exponents of the units this project uses (FMI 2.0 section 2.2.2)
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1}, "m2": {"m": 2}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1}, "kg": {"kg": 1}, "kg/m": {"kg": 1, "m": -1},
    "kg.m2": {"kg": 1, "m": 2}, "s": {"s": 1}, "1/s": {"s": -1},
    "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2},
    "m/(s.N)": {"kg": -1, "s": 1}, "1": {},
}

_KEPT_DICTS: list[dict] = []  # see the module docstring: pythonfmu 0.7 over-releases these

# attributes that describe the instance (its variables, units, caches, name, resources folder),
# not its state: a state set into another instance keeps that instance's
_STRUCTURE = frozenset({"vars", "log_queue", "_cache", "_units", "_outputs", "_real_names",
                        "_real_inputs", "_bounds", "instance_name", "resources", "visible",
                        "guid", "_fixed", "_names", "_free", "tunable_parameters"})
_STATE_FORMAT = 2  # 2: the build (entry module name) in the header

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_TYPES = {float: Real, bool: Boolean, int: Integer, str: String}


class AwesSlave(Fmi2Slave):
    """Base of the project's FMU classes: declare variables with :meth:`declare`."""

    author = "awes-cosim developers"
    license = "MIT"
    default_experiment = DefaultExperiment(step_size=0.01)

    def __init_subclass__(cls, **kwargs: object) -> None:
        """An FMU class's do_step refuses a step that is not above zero (FMI 2.0, fmi2DoStep:
        communicationStepSize > 0; the winch integrated backwards at -0.01 s): logged as an
        error, and the step is not taken."""
        super().__init_subclass__(**kwargs)
        step = cls.__dict__.get("do_step")
        if step is None:
            return

        @functools.wraps(step)
        def do_step(self: AwesSlave, current_time: float, step_size: float) -> bool:
            if not step_size > 0.0:  # NaN too
                self.log(f"communication step {step_size!r} s at t = {current_time!r} s: must "
                         "be above 0", status=Fmi2Status.error)
                return False
            return step(self, current_time, step_size)

        cls.do_step = do_step

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._units: dict[str, str] = {}
        self._outputs: list[str] = []
        self._initializing = False
        self.start_time = 0.0
        self._cache: dict = {}
        self._real_names: dict[int, str] = {}  # value reference -> attribute, for fast gets
        self._real_inputs: dict[int, str] = {}  # settable Real variables
        self._bounds: dict[str, tuple[float | None, float | None, bool]] = {}
        self._choices: dict[str, tuple[str, ...]] = {}
        self._names: dict[int, str] = {}  # value reference -> name, every settable variable
        self._fixed: set[int] = set()  # fixed parameters: settable until initialization ends
        self._free: set[int] = set()  # unbounded inputs: settable any time, nothing to check
        self.tunable_parameters: list[str] = []  # what may change between two doSteps
        self._stepping = False  # initialization has ended
        module = sys.modules.get(type(self).__module__)
        if module is not None:
            _KEPT_DICTS.append(vars(module))
        self._check_origin()

    def data_dir(self) -> Path:
        """Folder of the shared data files: in this instance's resources when built.

        pythonfmu keeps the code of the first extraction of an FMU in the interpreter; a later
        extraction (another simulate_fmu call, say) must read data from its own folder.
        """
        if self.resources:
            bundled = Path(self.resources) / "awes_fmus" / "common" / "data"
            if bundled.exists():
                return bundled
        return Path(__file__).resolve().parent / "data"

    def cached(self, key: Hashable, factory: Callable[[], _T]) -> _T:
        """factory() once per key: data files and tables survive re-setups in init mode."""
        if key not in self._cache:
            self._cache[key] = factory()
        return self._cache[key]

    def _check_origin(self) -> None:
        """Refuse to run when the entry module in sys.modules is not this FMU's own code."""
        module = sys.modules.get(type(self).__module__)
        loaded = getattr(module, "__file__", None)
        if not self.resources or not loaded:
            return
        own = Path(self.resources) / Path(loaded).name
        if not Path(loaded).exists():
            return  # loaded from an earlier extraction of an FMU with the same (hashed) name
        if not own.exists() or own.read_bytes() != Path(loaded).read_bytes():
            raise RuntimeError(
                f"FMU '{self.instance_name}': its entry module {type(self).__module__} is "
                f"already loaded from {loaded} with different code; another FMU with the same "
                "entry module name runs in this process (rebuild with `awes-cosim build`, which "
                "gives every build its own module names)")

    def declare(self, name: str, causality: str, start: float | int | bool | str,
                unit: str = "1", description: str = "",
                tunable: bool = False, minimum: float | None = None,
                maximum: float | None = None, positive: bool = False,
                choices: tuple[str, ...] | None = None) -> None:
        """Register attribute ``name`` as an FMI variable; its type follows ``start``.

        ``minimum``/``maximum`` bound the value (inclusive); ``positive`` asks for a value above
        zero (written as min="0", as FMI bounds are inclusive, and named in the model
        description's VendorAnnotations; the instance rejects zero itself); ``choices``, the
        values a String may take (named there too).
        """
        if unit not in UNITS:
            raise ValueError(f"unit {unit!r} of {name} is not in fmu_base.UNITS")
        if choices is not None:
            if start not in choices:
                raise ValueError(f"start value of {name} = {start!r}: not one of {choices}")
            self._choices[name] = tuple(choices)
        if positive:
            minimum = 0.0 if minimum is None else max(minimum, 0.0)
        if minimum is not None or maximum is not None:
            self._bounds[name] = (minimum, maximum, positive)
            out = check_bounds(name, start, unit, minimum, maximum, positive)
            if out:
                raise ValueError(f"start value of {out}")
        setattr(self, name, start)
        vtype = _TYPES[type(start)]
        kwargs = {"causality": _CAUSALITY[causality], "description": description}
        if causality == "parameter":
            kwargs["variability"] = (Fmi2Variability.tunable if tunable
                                     else Fmi2Variability.fixed)
        elif causality == "input" and vtype is not Real:
            kwargs["variability"] = Fmi2Variability.discrete
        elif causality == "output" and vtype is not Real:
            kwargs["variability"] = Fmi2Variability.discrete
        var = vtype(name, **kwargs)
        self.register_variable(var)
        if causality != "output":
            self._names[var.value_reference] = name
        if causality == "parameter" and tunable:
            self.tunable_parameters.append(name)
        elif causality == "parameter":
            self._fixed.add(var.value_reference)
        elif causality == "input" and name not in self._bounds:
            self._free.add(var.value_reference)
        if vtype is Real:
            self._units[name] = unit
            self._real_names[var.value_reference] = name
            if causality != "output":
                self._real_inputs[var.value_reference] = name
        if causality == "output":
            self._outputs.append(name)

    # ------------------------------------------------------------------ FMI life cycle
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.start_time = start_time

    def enter_initialization_mode(self) -> None:
        self._initializing = True
        self.check_parameters()
        self.setup()

    def exit_initialization_mode(self) -> None:
        self.check_parameters()
        self.setup()
        self.start()
        self._initializing = False
        self._stepping = True

    def _check_set(self, vrs: list[int], values: list | None = None) -> None:
        """Refuse (ValueError naming the variable) a set FMI 2.0 does not allow now: an output
        or unknown reference, a fixed parameter after initialization; after initialization a
        tunable parameter out of its range."""
        for i, vr in enumerate(vrs):
            name = self._names.get(vr)
            if name is None:
                known = next((v.name for v in self.vars.values() if v.value_reference == vr),
                             None)
                raise ValueError(f"{known} is an output: it cannot be set" if known else
                                 f"no variable has value reference {vr}")
            if self._stepping and vr in self._fixed:
                raise ValueError(f"{name} is a fixed parameter: it can be set until "
                                 "initialization ends, not during the run")
            if self._stepping and values is not None and name in self._bounds:
                lo, hi, strict = self._bounds[name]
                out = check_bounds(name, values[i], self._units.get(name, "1"), lo, hi, strict)
                if out:
                    raise ValueError(out)

    def get_real(self, vrs: list[int]) -> list[float]:
        if self._initializing:
            self.initial_outputs()
        try:
            names = self._real_names
            values = self.__dict__
            return [float(values[names[vr]]) for vr in vrs]
        except (KeyError, IndexError, TypeError):
            return super().get_real(vrs)  # raises pythonfmu's error for a non-Real reference

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        if not self._free.issuperset(vrs):  # the inputs a master sets every step: no check
            self._check_set(vrs, values)
        try:
            names = self._real_inputs
            attrs = self.__dict__
            for vr, value in zip(vrs, values, strict=True):
                attrs[names[vr]] = value
        except (KeyError, IndexError, TypeError):
            super().set_real(vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._check_set(vrs, values)
        super().set_integer(vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._check_set(vrs)
        super().set_boolean(vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._check_set(vrs)
        for vr, value in zip(vrs, values, strict=False) if self._stepping else ():
            out = self._not_a_choice(self._names[vr], value)
            if out:
                raise ValueError(out)
        super().set_string(vrs, values)

    def check_parameters(self) -> None:
        """Raise ValueError naming the first variable whose value is outside its declared range."""
        for name, (lo, hi, strict) in self._bounds.items():
            out = check_bounds(name, getattr(self, name), self._units.get(name, "1"), lo, hi,
                               strict)
            if out:
                raise ValueError(out)
        for name in self._choices:
            out = self._not_a_choice(name, getattr(self, name))
            if out:
                raise ValueError(out)

    def _not_a_choice(self, name: str, value: str) -> str:
        """'' if a String ``name`` may take ``value`` (its declared choices, if any), else why."""
        choices = self._choices.get(name)
        if choices is None or value in choices:
            return ""
        return f"{name} = {value!r}: must be one of {', '.join(choices)}"

    def setup(self) -> None:
        """Build the physics objects from the current parameter values."""

    def initial_outputs(self) -> None:
        """Compute outputs in initialization mode from the current inputs."""

    def start(self) -> None:
        """Fix the initial state from the final initialization-mode values."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> FmuState:
        """fmi2GetFMUstate: a copy of the instance's state (see the module docstring)."""
        tables = {id(v): k for k, v in self._cache.items()}
        attrs = {k: v for k, v in self.__dict__.items() if k not in _STRUCTURE}
        return FmuState(copy.deepcopy(attrs, self._shared()), tables, self._build())

    def _build(self) -> str:
        """The build this instance runs: its entry module (hashed per build) and class."""
        return f"{type(self).__module__}.{type(self).__qualname__}"

    def _set_fmu_state(self, state: FmuState | SerializedFmuState) -> None:
        """fmi2SetFMUstate: this instance continues exactly as the one ``state`` was taken of.
        The state is copied again, so it can be set any number of times."""
        if isinstance(state, SerializedFmuState):
            attrs = state.load(self)
        elif isinstance(state, FmuState):
            if state.cls != self._build():
                raise ValueError(f"the FMU state is of {state.cls}, not of this build "
                                 f"({self._build()})")
            attrs = copy.deepcopy(state.attrs, self._shared())
        else:
            raise TypeError(f"not an FMU state of this FMU: {type(state).__name__}")
        for k in [k for k in self.__dict__ if k not in _STRUCTURE and k not in attrs]:
            del self.__dict__[k]  # made after the state was taken (a lazily built buffer)
        self.__dict__.update(attrs)

    def _shared(self) -> dict:
        """deepcopy memo that keeps the cached data tables shared (they are never written)."""
        return {id(v): v for v in self._cache.values()}

    @staticmethod
    def _fmu_state_to_bytes(state: FmuState | SerializedFmuState) -> bytes:
        """fmi2SerializeFMUstate: the state as a pickle; cached tables travel as their keys."""
        if isinstance(state, SerializedFmuState):
            return state.data  # a deserialized state, serialized again
        buf = io.BytesIO()
        pickler = pickle.Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL)
        pickler.persistent_id = lambda obj: state.tables.get(id(obj))
        pickler.dump(state.attrs)
        values = {k: v for k, v in state.attrs.items() if isinstance(v, (bool, int, float, str))}
        return pickle.dumps({"format": _STATE_FORMAT, "class": state.cls, "values": values,
                             "keys": sorted(state.tables.values(), key=repr),
                             "attrs": buf.getvalue()}, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> SerializedFmuState:
        """fmi2DeSerializeFMUstate: kept as bytes until set (the tables are the instance's)."""
        return SerializedFmuState(bytes(data))

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = super().to_xml(model_options or {})
        root.attrib.pop("generationDateAndTime", None)
        variables = root.find("ModelVariables")
        index = {}
        for i, sv in enumerate(variables.findall("ScalarVariable")):
            name = sv.get("name")
            index[name] = i + 1
            real = sv.find("Real")
            if real is not None and name in self._units:
                real.set("unit", self._units[name])
            if real is not None and "start" in real.attrib:  # pythonfmu's 16 digits lose
                real.set("start", _real_text(getattr(self, name)))  # the last bit of some
            typed = real if real is not None else sv.find("Integer")
            if typed is not None and name in self._bounds:
                lo, hi, _ = self._bounds[name]
                for key, bound in (("min", lo), ("max", hi)):
                    if bound is not None:
                        typed.set(key, _real_text(bound) if real is not None else str(int(bound)))
        used = sorted(set(self._units.values()))
        units = Element("UnitDefinitions")
        for u in used:
            unit = SubElement(units, "Unit", name=u)
            SubElement(unit, "BaseUnit", {k: str(int(v)) for k, v in UNITS[u].items()})
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, units)
        above = sorted(n for n, (_, _, strict) in self._bounds.items() if strict)
        if above or self._choices:  # what FMI cannot say, for masters to check before a run:
            vendor = Element("VendorAnnotations")  # which min="0" exclude 0 (FMI bounds are
            tool = SubElement(vendor, "Tool", name=VENDOR_TOOL)  # inclusive), String choices
            checks = SubElement(tool, "Checks", aboveZero=" ".join(above))
            for name, choices in sorted(self._choices.items()):
                SubElement(checks, "OneOf", variable=name, values=" ".join(choices))
            root.insert(list(root).index(variables), vendor)

        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        if self._outputs:
            out_node = SubElement(structure, "Outputs")
            for n in self._outputs:
                SubElement(out_node, "Unknown", index=str(index[n]), dependencies="")
            init_node = SubElement(structure, "InitialUnknowns")
            for n in self._outputs:
                SubElement(init_node, "Unknown", index=str(index[n]))
        return root


class FmuState:
    """A saved state: the copied attributes, the ids of the cached tables they share (to their
    cache keys) and the class it belongs to."""

    __slots__ = ("attrs", "cls", "tables")

    def __init__(self, attrs: dict, tables: dict[int, object], cls: str) -> None:
        self.attrs, self.tables, self.cls = attrs, tables, cls


class SerializedFmuState:
    """A deserialized state, unpickled when set into an instance (which supplies the tables)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def load(self, slave: AwesSlave) -> dict:
        """The state's attributes for ``slave``, its cached tables rebuilt from the state's
        parameter values when this instance has not made them yet."""
        try:
            head = pickle.loads(self.data)
            ok = isinstance(head, dict) and head.get("format") == _STATE_FORMAT
        except Exception:  # any malformed input is the same error for the tool
            ok = False
        if not ok:
            raise ValueError("not a serialized FMU state of this FMU (or of another version)")
        theirs, ours = head["class"].rsplit(".", 1), slave._build().rsplit(".", 1)
        if theirs[1] != ours[1]:
            raise ValueError(f"the serialized state is of a {theirs[1]} FMU, not a {ours[1]}")
        if theirs[0] != ours[0]:
            raise ValueError(f"the serialized state is of another build of this FMU ({theirs[0]}, "
                             f"this one is {ours[0]}): a state restores only into the build "
                             "it was taken of")
        if any(k not in slave._cache for k in head["keys"]):
            before = dict(slave.__dict__)
            try:
                slave.__dict__.update(head["values"])
                slave.setup()  # builds (and caches) the tables from the state's parameters
            finally:
                slave.__dict__.update(before)
        missing = [k for k in head["keys"] if k not in slave._cache]
        if missing:
            raise ValueError(f"the serialized state needs data this instance cannot make: "
                             f"{missing[0]!r}")
        unpickler = pickle.Unpickler(io.BytesIO(head["attrs"]))
        unpickler.persistent_load = slave._cache.__getitem__
        return unpickler.load()


def _real_text(value: float) -> str:
    """A Real for the model description: the shortest text that reads back as the same double
    ('0.1', '104.71975511965977'), without the '.0' of a whole number, as pythonfmu writes it."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def check_bounds(name: str, value: float, unit: str, minimum: float | None, maximum: float | None,
                 positive: bool = False) -> str:
    """'' if value is within its range, else a one-line reason naming the variable."""
    shown = f"{name} = {value:g}" + ("" if unit == "1" else f" {unit}")
    if positive and not value > 0:
        return f"{shown}: must be above 0"
    if minimum is not None and not value >= minimum:
        return f"{shown}: must be at least {minimum:g}"
    if maximum is not None and not value <= maximum:
        return f"{shown}: must be at most {maximum:g}"
    return ""
