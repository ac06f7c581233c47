"""Scenarios: timed events that change the running system (libcosim's manipulators).

An event sets a variable to a value at a time (``set``), holds a connected input at a value from a
time on, overriding its connection (``hold``), or gives it back to its connection (``release``).
``set`` on a connected input lasts one step (the connection writes it again); use ``hold`` there.
Targets are inputs or tunable parameters; fixed parameters cannot change during a run.
Two events that change one variable at one communication point are refused: the later would
undo the earlier.

Scenario files are TOML (or JSON with the same structure)::

    [[event]]
    time = 35.0
    variable = "aircraft.rudder_stuck_angle"
    value = 0.0
    unit = "deg"          # optional, converted to the variable's unit

    [[event]]
    time = 35.0
    variable = "aircraft.rudder_stuck"
    value = true
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from . import ssp

if TYPE_CHECKING:
    from .master import Master

ACTIONS = ("set", "hold", "release")


class ScenarioError(ValueError):
    """A scenario that cannot be applied, stated in one line."""


@dataclass
class Event:
    """One timed change of one variable."""

    time: float
    component: str
    variable: str
    action: str = "set"
    value: object = None
    unit: str | None = None
    origin: str = "command line"

    @property
    def target(self) -> str:
        """'component.variable'."""
        return f"{self.component}.{self.variable}"


def rudder_fault(time: float, angle_deg: float, time_origin: str | None = None,
                 angle_origin: str | None = None) -> list[Event]:
    """The paper's fault: the rudder sticks at ``angle_deg`` from ``time`` on (``time_origin``,
    ``angle_origin``: where they came from, if not from --fault-time and --fault-value)."""
    return [Event(time, "aircraft", "rudder_stuck", "set", True, None,
                  time_origin or f"--fault-time {time:g}"),
            Event(time, "aircraft", "rudder_stuck_angle", "set", math.radians(angle_deg), None,
                  angle_origin or f"--fault-value {angle_deg:g}")]


def load(path: str | Path) -> list[Event]:
    """Events of a TOML or JSON scenario file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read scenario ({err.strerror})") from None
    except UnicodeDecodeError:  # an .ssp archive given as the scenario, say
        raise ScenarioError(f"{path}: not a scenario: not UTF-8 text (a TOML or JSON file of "
                            "events)") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise ScenarioError(f"{path}: not valid {kind}: {err}") from None
    expected = '[[event]] tables (TOML) or {"events": [...]} (JSON)'
    keys = set(data) if isinstance(data, dict) else set()
    if len(keys & {"event", "events"}) > 1:
        raise ScenarioError(f"{path}: both 'event' and 'events': give the events once, as "
                            f"{expected}")
    unknown = sorted(keys - {"event", "events"})
    if unknown:
        raise ScenarioError(f"{path}: unknown key(s) {', '.join(unknown)} beside the events "
                            f"({expected})")
    raw = data.get("event", data.get("events")) if isinstance(data, dict) else None
    if not isinstance(raw, list):
        raise ScenarioError(f"{path}: expected {expected}")
    events = []
    for i, e in enumerate(raw, start=1):
        where = f"{path}: event {i}"
        if not isinstance(e, dict):
            raise ScenarioError(f"{where}: not a table")
        unknown = set(e) - {"time", "variable", "action", "value", "unit"}
        if unknown:
            raise ScenarioError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        missing = [k for k in ("time", "variable") if k not in e]
        if missing:
            raise ScenarioError(f"{where}: needs 'time' (a number of s) and 'variable' "
                                f"('component.variable'); no {' or '.join(missing)}")
        try:
            if isinstance(e["time"], bool | str):  # true would be 1 s, "1.5" a number
                raise TypeError
            t = float(e["time"])
        except (TypeError, ValueError):
            raise ScenarioError(f"{where}: time {e['time']!r}: must be a number of s (10, "
                                "not \"10 s\")") from None
        comp, _, var = str(e["variable"]).partition(".")
        action = e.get("action", "set")
        if action not in ACTIONS:
            raise ScenarioError(f"{where}: action '{action}' is not one of {', '.join(ACTIONS)}")
        if action != "release" and "value" not in e:
            raise ScenarioError(f"{where}: '{action}' needs a 'value'")
        if action == "release" and ("value" in e or "unit" in e):
            raise ScenarioError(f"{where}: 'release' takes no value (it gives the input back to "
                                "its connection)")
        if not var:
            raise ScenarioError(f"{where}: variable '{e['variable']}' must be "
                                "'component.variable'")
        events.append(Event(t, comp, var, action, e.get("value"), e.get("unit"), where))
    return events


def due(time: float, t: float, step: float) -> bool:
    """Whether an event at ``time`` has acted by communication point ``t``: it acts at the first
    point it lies within half a step of, or after."""
    return time <= t + 0.5 * step


class ScenarioRunner:
    """Applies events to a master at the communication points they fall on."""

    def __init__(self, events: list[Event], master: Master, units: dict[str, ssp.Unit]) -> None:
        self.master = master
        self.events = sorted(events, key=lambda e: e.time)
        self.applied: list[tuple[float, Event]] = []
        held: set[str] = set()
        acting: dict[tuple[str, int], Event] = {}  # by variable and point: one change each
        for e in self.events:
            self._check(e, units)
            k = self._point(e.time)
            other = acting.setdefault((e.target, k), e) if k >= 0 else e
            if other is not e:  # the later one would silently undo the earlier
                raise ScenarioError(f"{e.origin}: {e.target} at {e.time:g} s: {other.origin} "
                                    "changes it at the same communication point "
                                    f"({master.point(k):g} s), where the later change would "
                                    "undo the earlier; give one of them")
            if e.action == "hold":
                held.add(e.target)
            elif e.action == "release":  # one that gives nothing back would be ignored
                if e.target not in held:
                    raise ScenarioError(f"{e.origin}: {e.target}: 'release' at {e.time:g} s, "
                                        "but no 'hold' event holds it before")
                held.discard(e.target)

    def _point(self, time: float) -> int:
        """The communication point an event at ``time`` acts at (:func:`due`); -1 for one that
        never acts (refused later, naming the stop time)."""
        opt = self.master.options
        last = opt.n_steps - 1
        if not due(time, opt.point(last), opt.step):
            return -1
        k = max(0, math.floor((time - opt.start_time) / opt.step - 0.5) - 1)
        while not due(time, opt.point(k), opt.step):
            k += 1
        return k

    def _check(self, e: Event, units: dict[str, ssp.Unit]) -> None:
        slaves = self.master.slaves
        where = f"{e.origin}: {e.target}"
        start = self.master.options.start_time
        if not e.time >= start:  # NaN too
            raise ScenarioError(f"{e.origin}: time {e.time:g} s: must be at or after the start "
                                f"of the run, {start:g} s")
        if e.component not in slaves:
            raise ScenarioError(f"{where}: no component '{e.component}' "
                                f"(components: {', '.join(slaves)})")
        names = slaves[e.component].variables
        v = names.get(e.variable)
        if v is None:  # as --set says it
            near = difflib.get_close_matches(e.variable, names, n=1) or [
                n for n in names if n.lower() == e.variable.lower()]
            raise ScenarioError(f"{where}: no such variable in {e.component}"
                                + (f" (did you mean {e.component}.{near[0]}?)" if near else ""))
        connected = self.master.input_slot(e.component, e.variable) is not None
        if v.causality != "input" and not (v.causality == "parameter"
                                           and v.variability == "tunable"):
            raise ScenarioError(f"{where}: is a {v.variability or ''} {v.causality}; only inputs "
                                "and tunable parameters change during a run")
        if e.action in ("hold", "release") and not connected:
            if e.action == "release":
                raise ScenarioError(f"{where}: 'release' needs a connected input")
            e.action = "set"  # an unconnected input keeps what it is set to
        if e.action == "release":
            return
        if e.unit is not None and v.type != "Real":
            raise ScenarioError(f"{where}: a unit ('{e.unit}') on a {v.type} value")
        if isinstance(e.value, str) and v.type in ("Real", "Integer"):  # "3", "-3 deg"
            unit = " and its unit in 'unit'" if v.type == "Real" else ""
            raise ScenarioError(f"{where}: value {e.value!r} is a string, not a {v.type} (give "
                                f"the number without quotes{unit})")
        try:
            if isinstance(e.value, bool) and v.type != "Boolean":
                raise TypeError
            if v.type == "Real":
                value = float(e.value)
                if not math.isfinite(value):
                    raise ScenarioError(f"{where}: value {e.value!r} is not finite")
                e.value = ssp.convert(value, e.unit,
                                      self.master.structure.unit_of(e.component, v), units, where,
                                      self.master.structure.units_of(e.component))
            elif v.type == "Integer":
                if isinstance(e.value, float) and not e.value.is_integer():
                    raise TypeError
                e.value = int(e.value)
            elif v.type == "Boolean":
                if not isinstance(e.value, bool) and e.value not in (0, 1):
                    raise TypeError
                e.value = bool(e.value)
            else:
                e.value = str(e.value)
        except (ScenarioError, ssp.SystemStructureError) as err:  # not finite, unit
            raise ScenarioError(str(err)) from None
        except (TypeError, ValueError):
            raise ScenarioError(f"{where}: value {e.value!r} is not a {v.type}") from None
        reason = ssp.out_of_range(v, e.value)
        if reason:
            raise ScenarioError(f"{where}: {reason}")
        if connected and v.type not in ("Real", "Integer", "Boolean"):
            raise ScenarioError(f"{where}: a connected {v.type} input cannot be held")

    def apply(self, t: float, step: float) -> None:
        """Apply the events due at communication point t (:func:`due`)."""
        while self.events and due(self.events[0].time, t, step):
            e = self.events.pop(0)
            connected = self.master.input_slot(e.component, e.variable) is not None
            if e.action == "hold":
                self.master.hold(e.component, e.variable, e.value)
            elif e.action == "release":
                self.master.hold(e.component, e.variable, None)
            elif connected:
                self.master.override_once(e.component, e.variable, e.value)
            else:
                self.master.set_value(e.component, e.variable, e.value)
            self.applied.append((t, e))
