"""``awes-cosim inspect``: what an .fmu, .ssd or .ssp contains, as text."""

from __future__ import annotations

from pathlib import Path

from . import ssp
from .build import BUILD_DIR
from .master import read_description


def _fmu_table(md) -> list[str]:
    lines = [f"{md.modelName} (FMI {md.fmiVersion}, {md.generationTool}): {md.description or ''}",
             f"  {'variable':28s} {'causality':10s} {'type':8s} {'unit':7s} {'start':>12s}  "
             f"{'range':16s} description"]
    for v in md.modelVariables:
        start = "" if v.start is None else str(v.start)
        lines.append(f"  {v.name:28s} {v.causality:10s} {v.type:8s} {v.unit or '':7s} "
                     f"{start[:12]:>12s}  {_range(v):16s} {v.description or ''}")
    return lines


def _range(v) -> str:
    """The model description's min/max as '>= a', '<= b' or '[a, b]'; '' when unbounded."""
    lo, hi = getattr(v, "min", None), getattr(v, "max", None)
    if lo is not None and hi is not None:
        return f"[{float(lo):.6g}, {float(hi):.6g}]"
    if lo is not None:
        return f">= {float(lo):.6g}"
    return "" if hi is None else f"<= {float(hi):.6g}"


def inspect_path(path: Path) -> str:
    """A human-readable listing of an FMU or a system structure."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix.lower() == ".fmu":
        return "\n".join(_fmu_table(read_description(path)))
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        mds = {n: read_description(c.path) for n, c in s.components.items()}
        ssp.check(s, mds)
        out = [f"system '{s.name}' ({path})", f"  master: {s.master or 'defaults'}; "
               f"experiment {s.start_time} s to {s.stop_time} s", "", "components:"]
        for name, c in s.components.items():
            md = mds[name]
            n_in = sum(v.causality == "input" for v in md.modelVariables)
            n_out = sum(v.causality == "output" for v in md.modelVariables)
            out.append(f"  {name:11s} {c.source:28s} {md.description or ''} "
                       f"({n_in} inputs, {n_out} outputs)")
        out += ["", "connections:"]
        for c in s.connections:
            unit = next((v.unit for v in mds[c.start[0]].modelVariables
                         if v.name == c.start[1]), None) or ""
            scaled = "" if (c.factor, c.offset) == (1.0, 0.0) else (
                f"  (x {c.factor:g} {'+' if c.offset >= 0 else '-'} {abs(c.offset):g})")
            out.append(f"  {'.'.join(c.start):28s} -> {'.'.join(c.end):30s} {unit}{scaled}")
        out += ["", "parameters (SI units of the FMUs; origin):"]
        for name, c in s.components.items():
            units = {v.name: v.unit for v in mds[name].modelVariables}
            for p in c.parameters.values():
                out.append(f"  {name + '.' + p.name:32s} = {p.value!s:22s} "
                           f"{units.get(p.name) or '':7s} {p.origin}")
        out += ["", "FMU variables:"]
        for name in s.components:
            out += ["  " + line for line in _fmu_table(mds[name])]
        return "\n".join(out)
