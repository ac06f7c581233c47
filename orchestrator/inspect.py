"""``awes-cosim inspect``: what an .fmu, .ssd or .ssp contains, as text."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from . import ssp
from .build import BUILD_DIR
from .master import read_description

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription, ScalarVariable


def _start(v: ScalarVariable) -> str:
    if v.start is None:
        return ""
    if v.type == "Real":
        return f"{float(v.start):.6g}"
    return str(v.start)


def _fmu_table(md: ModelDescription) -> list[str]:
    rows = [(v.name, v.causality, v.variability or "", v.type, ssp.unit_of(v) or "", _start(v),
             _range(v), v.description or "")
            for v in md.modelVariables]
    head = ("variable", "causality", "variability", "type", "unit", "start", "range",
            "description")
    w = [max(len(r[i]) for r in [head, *rows]) for i in range(7)]
    cs = md.coSimulation
    caps = [] if cs is None else ["  co-simulation: " + ", ".join(
        f"{what} {'yes' if ok else 'no'}" for what, ok in (
            ("variable step", cs.canHandleVariableCommunicationStepSize),
            ("saves its state", cs.canGetAndSetFMUstate),
            ("serializes it", cs.canSerializeFMUstate)))]
    version = f" {md.version}" if getattr(md, "version", None) else ""
    return [f"{md.modelName}{version} (FMI {md.fmiVersion}, {md.generationTool}): "
            f"{md.description or ''}", *caps] + [
        f"  {r[0]:{w[0]}s}  {r[1]:{w[1]}s}  {r[2]:{w[2]}s}  {r[3]:{w[3]}s}  {r[4]:{w[4]}s}  "
        f"{r[5]:>{w[5]}s}  {r[6]:{w[6]}s}  {r[7]}".rstrip() for r in [head, *rows]]


def _range(v: ScalarVariable) -> str:
    """The model description's min/max as '>= a', '> 0', '<= b', '[a, b]' or '(0, b]', a
    String's choices as 'a | b'; '' when unbounded."""
    if ssp.choices(v):
        return " | ".join(ssp.choices(v))
    lo, hi = ssp.bound_of(v, "min"), ssp.bound_of(v, "max")
    strict = ssp.above_zero(v) and lo is not None and float(lo) == 0.0
    if lo is not None and hi is not None:
        return f"{'(' if strict else '['}{float(lo):.6g}, {float(hi):.6g}]"
    if lo is not None:
        return f"{'>' if strict else '>='} {float(lo):.6g}"
    return "" if hi is None else f"<= {float(hi):.6g}"


def _master_text(settings: dict[str, str]) -> str:
    """The structure's master annotation as a phrase: 'step 0.01 s, gauss-seidel, order a b'."""
    if not settings:
        return "defaults"
    known = {"stepSize": "step {} s", "algorithm": "{}", "order": "order {}"}
    return ", ".join([known[k].format(settings[k]) for k in known if k in settings]
                     + [f"{k} {v}" for k, v in settings.items() if k not in known])


def inspect_path(path: Path) -> str:
    """A human-readable listing of an FMU or a system structure."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix.lower() == ".fmu":
        return "\n".join(_fmu_table(read_description(path)))
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        mds = {n: read_description(c.path) for n, c in s.components.items()}
        ssp.check(s, mds)
        stop = "no stop time" if s.stop_time is None else f"{s.stop_time:g} s"
        out = [f"system '{s.name}' ({path})", f"  master: {_master_text(s.master)}; "
               f"experiment {s.start_time:g} s to {stop}", "", "components:"]
        for name, c in s.components.items():
            md = mds[name]
            n_in = sum(v.causality == "input" for v in md.modelVariables)
            n_out = sum(v.causality == "output" for v in md.modelVariables)
            where = c.source if s.workdir is not None else os.path.relpath(c.path)  # .ssd: found
            out.append(f"  {name:11s} {where:28s} {md.description or ''} "
                       f"({n_in} input{'s' * (n_in != 1)}, {n_out} output{'s' * (n_out != 1)})")
        out += ["", "connections:"]
        for c in s.connections:
            unit = next((s.unit_of(c.start[0], v) for v in mds[c.start[0]].modelVariables
                         if v.name == c.start[1]), None) or ""  # a connector's, if the FMU's none
            scaled = "" if (c.factor, c.offset) == (1.0, 0.0) else (
                f"  (x {c.factor:g} {'+' if c.offset >= 0 else '-'} {abs(c.offset):g})")
            if c.suppress_unit_conversion:
                scaled += "  (no unit conversion)"
            out.append(f"  {'.'.join(c.start):28s} -> {'.'.join(c.end):30s} {unit}{scaled}")
        out += ["", "parameters (in the units of the FMUs or of their connectors; origin):"]
        for name, c in s.components.items():
            units = {v.name: s.unit_of(name, v) for v in mds[name].modelVariables}
            for p in c.parameters.values():
                value = f"{p.value:.10g}" if isinstance(p.value, float) else str(p.value)
                out.append(f"  {name + '.' + p.name:36s} = {value:16s} "
                           f"{units.get(p.name) or '':8s} {p.where}")
        out += ["", "FMU variables:"]
        for name in s.components:
            out += ["  " + line for line in _fmu_table(mds[name])]
        return "\n".join(out)
