"""System structure: read an .ssp or .ssd (SSP 1.0) and validate it, first against the schema,
then for meaning against the FMUs it names.

Meaning checks: every connector exists in its FMU with the right causality, type and unit; every
connection joins an output to an input of the same type with compatible units; no input is driven by
two sources; every input is connected or has a start value; every bound parameter is a parameter of
its FMU, of the right type, in a unit convertible to the FMU's. Errors raise
:class:`SystemStructureError` whose message is one line naming the file, the line, the element and
the variable.

Units: a value may be given in any unit of the SSD's or SSV's ``Units`` (for example deg or rpm);
it is converted to the FMU variable's unit through their base-unit factors (SSP 1.0, 5.3.3). An
FMU's units are its own UnitDefinitions: two FMUs may define one unit name differently (each
FMU's "rpm" is read with that FMU's factor), and a connection converts between them.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import weakref
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from lxml import etree

from .scratch import mkdtemp

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription, ScalarVariable

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
}
PARAMETER_MAPPING = "application/x-ssp-parameter-mapping"
PARAMETER_SET = "application/x-ssp-parameter-set"
MASTER_ANNOTATION = "org.awes-cosim.master"
TYPES = ("Real", "Integer", "Boolean", "String")
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class SystemStructureError(ValueError):
    """A problem in a system structure or parameter set, stated in one line."""


@dataclass(frozen=True)
class Unit:
    """A unit by its SI base-unit exponents, factor and offset (value_SI = factor * v + offset)."""

    name: str
    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0


def unit_from_element(el: etree._Element) -> Unit:
    """Unit from an ssc:Unit or FMI Unit element with a BaseUnit child."""
    base = el.find("ssc:BaseUnit", NS)
    if base is None:
        base = el.find("BaseUnit")
    attrs = base.attrib if base is not None else {}
    return Unit(el.get("name"), tuple(int(attrs.get(b, 0)) for b in _BASE),
                float(attrs.get("factor", 1.0)), float(attrs.get("offset", 0.0)))


@dataclass
class Parameter:
    """One parameter value as written in a parameter set, under the name it is applied by."""

    name: str
    type: str
    value: object
    unit: str | None
    origin: str  # "file:line" of the value
    mapped_by: str = ""  # "file:line" of the parameter mapping entry that renamed it, if any
    factor: float = 1.0  # the mapping entry's LinearTransformation, applied by check()
    offset: float = 0.0
    suppress_unit_conversion: bool = False

    @property
    def where(self) -> str:
        """Where the value comes from, for messages: its file and line, and its mapping's."""
        return f"{self.origin} (mapped by {self.mapped_by})" if self.mapped_by else self.origin


@dataclass
class Connector:
    """A component connector."""

    name: str
    kind: str
    type: str | None
    unit: str | None
    line: int


@dataclass
class Component:
    """One FMU instance of the system."""

    name: str
    source: str
    path: Path | None
    line: int
    connectors: dict[str, Connector] = field(default_factory=dict)
    parameters: dict[str, Parameter] = field(default_factory=dict)


@dataclass
class Connection:
    """A signal from an output connector (``start``) to an input connector (``end``), however
    the .ssd names them."""

    start: tuple[str, str]
    end: tuple[str, str]
    factor: float
    offset: float
    line: int
    suppress_unit_conversion: bool = False
    # the connectors' units (SSP 1.0: a connector's unit is its variable's; the FMU variable's
    # own counts where the connector gives none, and is then the same unit or convertible)
    start_unit: str | None = None
    end_unit: str | None = None


@dataclass
class SystemStructure:
    """A parsed system structure; ``workdir`` holds extracted archive contents, if any."""

    name: str
    source: Path
    components: dict[str, Component]
    connections: list[Connection]
    units: dict[str, Unit]  # the SSD's and SSVs' units, then any only an FMU defines
    start_time: float = 0.0
    stop_time: float | None = None
    master: dict[str, str] = field(default_factory=dict)
    workdir: Path | None = None
    component_units: dict[str, dict[str, Unit]] = field(default_factory=dict)  # set by check

    def units_of(self, component: str) -> dict[str, Unit]:
        """The units ``component``'s variables are in: its FMU's UnitDefinitions first."""
        return self.component_units.get(component, self.units)

    def unit_of(self, component: str, v: ScalarVariable) -> str | None:
        """The unit a component's variable is in: the FMU's (:func:`unit_of`), else the unit
        of the component's connector for it (SSP 1.0: a connector without a unit has its
        variable's, so one with a unit gives it to a variable the FMU declares none for)."""
        k = self.components[component].connectors.get(v.name) if (
            component in self.components) else None
        return unit_of(v) or (k.unit if k is not None else None)

    def close(self) -> None:
        """Remove files extracted from an archive."""
        if self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None

    def __enter__(self) -> SystemStructure:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- reading

def _schema(name: str) -> etree.XMLSchema:
    import fmpy.ssp

    return etree.XMLSchema(file=os.path.join(os.path.dirname(fmpy.ssp.__file__), "schema",
                                             name))


def _parse(data: bytes, label: str, schema: str) -> etree._Element:
    try:
        root = etree.fromstring(data, etree.XMLParser(remove_blank_text=True))
    except etree.XMLSyntaxError as err:
        raise SystemStructureError(
            f"{label}:{err.lineno}: not well-formed XML: {err.msg}") from None
    xsd = _schema(schema)
    if not xsd.validate(root):
        e = xsd.error_log[0]
        raise SystemStructureError(f"{label}:{e.line}: schema violation: {e.message}")
    return root


def _value(el: etree._Element, label: str) -> tuple[str, object, str | None]:
    for t in TYPES:
        v = el.find(f"ssv:{t}", NS)
        if v is not None:
            raw = v.get("value")
            try:
                if t == "Real":
                    value = float(raw)
                elif t == "Integer":
                    value = int(raw)
                elif t == "Boolean":
                    if raw not in ("true", "false", "1", "0"):
                        raise ValueError(raw)
                    value = raw in ("true", "1")
                else:
                    value = raw
            except (TypeError, ValueError):
                raise SystemStructureError(
                    f"{label}:{v.sourceline}: parameter '{el.get('name')}': '{raw}' is not a "
                    f"valid {t}") from None
            return t, value, v.get("unit")
    raise SystemStructureError(f"{label}:{el.sourceline}: parameter '{el.get('name')}' has no "
                               "supported value (Real, Integer, Boolean, String)")


def _parameter_set(root: etree._Element, label: str, units: dict[str, Unit]) -> list[Parameter]:
    for u in root.findall("ssv:Units/ssc:Unit", NS):
        units.setdefault(u.get("name"), unit_from_element(u))
    out = []
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        t, value, unit = _value(p, label)
        out.append(Parameter(p.get("name"), t, value, unit, f"{label}:{p.sourceline}"))
    return out


def uri_path(ref: str, context: str = "") -> str:
    """The file a ``source`` URI (xs:anyURI, RFC 3986) names: relative to the .ssd (or inside
    the .ssp) with percent-escapes decoded and '.' segments removed ('./resources/a%20b.fmu'
    is 'resources/a b.fmu'), or an absolute path for a file: URI. Other schemes are refused."""
    import posixpath
    from urllib.parse import unquote, urlsplit

    parts = urlsplit(ref)
    if len(parts.scheme) == 1:  # a Windows drive ('C:/models/a.fmu'), not a scheme
        return ref
    if parts.fragment or parts.query:  # in SSP 1.0 a fragment selects an SSD of an .ssp or a
        # system of this .ssd, which this reader does not run; a file has no query
        what = f"fragment '#{parts.fragment}'" if parts.fragment else f"query '?{parts.query}'"
        raise SystemStructureError(f"{context + ': ' if context else ''}source '{ref}': a "
                                   f"{what} is not supported (a file's relative path or "
                                   "file: URI is)")
    if parts.scheme == "file":
        return unquote(parts.path)
    if parts.scheme:
        raise SystemStructureError(f"{context + ': ' if context else ''}source '{ref}': "
                                   f"{parts.scheme}: URIs are not supported (relative and "
                                   "file: ones are)")
    return posixpath.normpath(unquote(parts.path)) if parts.path else ref


class _Files:
    """Access to the files an .ssd references, from a folder or an .ssp archive."""

    def __init__(self, source: Path, fmu_dirs: list[Path]) -> None:
        self.source = source
        self.fmu_dirs = fmu_dirs
        self.archive = zipfile.ZipFile(source) if source.suffix.lower() == ".ssp" else None
        self.workdir: Path | None = None

    def label(self, ref: str) -> str:
        try:
            ref = uri_path(ref)
        except SystemStructureError:  # read() says why, with its context
            pass
        inside = self.archive is not None and not Path(ref).is_absolute()
        return f"{self.source}!/{ref}" if inside else str(self.source.parent / ref)

    def read(self, ref: str, context: str) -> bytes:
        ref = uri_path(ref, context)
        if self.archive and not Path(ref).is_absolute():
            try:
                return self.archive.read(ref)
            except KeyError:
                raise SystemStructureError(f"{context}: '{ref}' is not in {self.source}") from None
        path = self.source.parent / ref
        if not path.exists():
            raise SystemStructureError(f"{context}: file '{ref}' not found ({path})")
        return path.read_bytes()

    def fmu(self, ref: str, context: str) -> Path:
        ref = uri_path(ref, context)
        if self.archive and not Path(ref).is_absolute():
            if self.workdir is None:
                self.workdir = Path(mkdtemp("awes_ssp_"))
            try:
                return Path(self.archive.extract(ref, self.workdir))
            except KeyError:
                raise SystemStructureError(f"{context}: '{ref}' is not in {self.source}") from None
        candidates = [self.source.parent / ref] + [d / Path(ref).name for d in self.fmu_dirs]
        for c in candidates:
            if c.exists():
                return c
        looked = ", ".join(str(c) for c in candidates)
        raise SystemStructureError(f"{context}: FMU '{ref}' not found (looked in {looked}; "
                                   "run `awes-cosim build`)")


def read(path: str | os.PathLike, fmu_dirs: list[Path] | None = None,
         replacements: dict[str, Path] | None = None) -> SystemStructure:
    """Read and schema-validate an .ssp archive or an .ssd file.

    FMUs of an .ssd are looked up relative to it, then by file name in ``fmu_dirs``; a component
    named in ``replacements`` runs that FMU instead (:func:`check` then holds it to the
    component's connectors and parameters).
    """
    source = Path(path)
    if not source.exists():
        raise SystemStructureError(f"{source}: no such file")
    if source.suffix.lower() == ".fmu":
        raise SystemStructureError(f"{source}: an FMU, not a system structure (.ssp or .ssd); "
                                   "`awes-cosim inspect` describes an FMU, `--replace "
                                   "COMPONENT=FMU` runs one in the system")
    if source.is_dir():
        inside = sorted(p.name for p in source.iterdir() if p.suffix.lower() in (".ssp", ".ssd"))
        raise SystemStructureError(f"{source}: a folder, not a system structure (.ssp or .ssd)"
                                   + (f"; it holds {', '.join(inside)}" if inside else ""))
    kinds = {".ssv": "a parameter set (.ssv), not a system structure (.ssp or .ssd); an .ssd's "
                     "ParameterBinding applies it",
             ".ssm": "a parameter mapping (.ssm), not a system structure (.ssp or .ssd); an "
                     ".ssd's ParameterBinding applies it",
             ".ssb": "a signal dictionary (.ssb), not a system structure (.ssp or .ssd)"}
    if source.suffix.lower() not in (".ssp", ".ssd", ".xml", ".zip"):
        raise SystemStructureError(f"{source}: " + kinds.get(
            source.suffix.lower(), "not a system structure (an .ssp archive or an .ssd file)"))
    try:
        files = _Files(source, fmu_dirs or [])
    except zipfile.BadZipFile:
        raise SystemStructureError(f"{source}: not a valid .ssp (zip) archive") from None
    try:
        if files.archive:
            label = f"{source}!/SystemStructure.ssd"
            data = files.read("SystemStructure.ssd", str(source))
        else:
            label, data = str(source), source.read_bytes()
        root = _parse(data, label, "SystemStructureDescription.xsd")
        structure = _structure(root, label, files, replacements or {})
        structure.workdir = files.workdir
        return structure
    except BaseException:
        if files.workdir is not None:
            shutil.rmtree(files.workdir, ignore_errors=True)
        raise
    finally:
        if files.archive:
            files.archive.close()


def parse_replacements(items: list[str] | tuple[str, ...] | None) -> dict[str, Path]:
    """``COMPONENT=FMU`` strings (the --replace option) -> {component: path of the FMU}."""
    out: dict[str, Path] = {}
    for text in items or ():
        name, sep, path = text.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise SystemStructureError(f"--replace {text!r}: expected component=path/to/model.fmu")
        fmu = Path(path.strip())
        if fmu.suffix.lower() != ".fmu":
            raise SystemStructureError(f"--replace {text}: {fmu} is not an .fmu file")
        if not fmu.is_file():
            raise SystemStructureError(f"--replace {text}: {fmu}: no such file")
        if name.strip() in out:
            raise SystemStructureError(f"--replace {text}: {name.strip()} is replaced twice "
                                       f"(also by {out[name.strip()]})")
        out[name.strip()] = fmu.resolve()
    return out


def _safe_member(ref: str) -> bool:
    parts = Path(ref).parts
    return bool(parts) and not Path(ref).is_absolute() and ".." not in parts and ":" not in ref


def bundle(path: str | os.PathLike, fmu_dirs: list[Path] | None = None,
           replacements: dict[str, Path] | None = None,
           structure: SystemStructure | None = None) -> bytes:
    """A self-contained .ssp archive (bytes) of a structure, with components replaced.

    The FMUs go to ``resources/<component>.fmu``, parameter sets and mappings keep their
    relative paths (or go to ``parameters/`` when theirs leaves the folder), and the .ssd's
    sources are rewritten to match. This is what travels to the workers of a campaign: one
    file, no shared file system. ``structure``: ``path`` already read (with the
    replacements), by a caller that keeps it.
    """
    import contextlib

    source = Path(path)
    opened = contextlib.nullcontext(structure) if structure is not None else read(
        source, fmu_dirs, replacements)
    with opened as structure:
        files = _Files(source, fmu_dirs or [])
        try:
            data = (files.read("SystemStructure.ssd", str(source)) if files.archive
                    else source.read_bytes())
            root = etree.fromstring(data)
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w") as zf:
                for c in root.iter(f"{{{NS['ssd']}}}Component"):
                    ref = f"resources/{c.get('name')}.fmu"
                    zf.write(structure.components[c.get("name")].path, ref, zipfile.ZIP_STORED)
                    c.set("source", ref)
                members: dict[str, str] = {}
                for b in (b for tag in ("ParameterBinding", "ParameterMapping")
                          for b in root.iter(f"{{{NS['ssd']}}}{tag}")):
                    ref = b.get("source")
                    if not ref:
                        continue
                    if ref not in members:
                        path = uri_path(ref, f"{source}:{b.sourceline}")
                        member = path if _safe_member(path) else (
                            f"parameters/{len(members)}_{Path(path).name}")
                        zf.writestr(member, files.read(ref, f"{source}: parameter file"),
                                    zipfile.ZIP_DEFLATED)
                        members[ref] = member
                    b.set("source", members[ref])
                zf.writestr("SystemStructure.ssd", etree.tostring(
                    root, xml_declaration=True, encoding="UTF-8"), zipfile.ZIP_DEFLATED)
        finally:
            if files.archive:
                files.archive.close()
    return buf.getvalue()


def content_digest(archive: bytes) -> str:
    """A digest of what an .ssp archive runs: every member's name and content, FMUs opened
    member by member, without the build stamps of their model descriptions (guid,
    generationDateAndTime, which other tools change at every export; this project's builds keep
    the guid for the same code and write no time), so rebuilding unchanged code keeps it and any
    change to code, data, parameter sets or structure changes it."""
    import hashlib
    import re

    h = hashlib.sha256()

    def walk(zf: zipfile.ZipFile, prefix: str) -> None:
        for name in sorted(zf.namelist()):
            content = zf.read(name)
            if name.lower().endswith(".fmu"):
                with zipfile.ZipFile(io.BytesIO(content)) as inner:
                    walk(inner, f"{prefix}{name}!/")
                continue
            if name == "modelDescription.xml":
                content = re.sub(rb'\s(generationDateAndTime|guid)="[^"]*"', b"", content)
            h.update(f"{prefix}{name}".encode() + b"\0" + hashlib.sha256(content).digest())

    with zipfile.ZipFile(io.BytesIO(archive)) as zf:
        walk(zf, "")
    return h.hexdigest()[:16]


def _structure(root: etree._Element, label: str, files: _Files,
               replacements: dict[str, Path]) -> SystemStructure:
    units = {u.get("name"): unit_from_element(u) for u in root.findall("ssd:Units/ssc:Unit", NS)}
    system = root.find("ssd:System", NS)
    if system.find("ssd:Elements/ssd:System", NS) is not None:
        raise SystemStructureError(f"{label}: nested systems are not supported")
    ref = system.find("ssd:Elements/ssd:SignalDictionaryReference", NS)
    if ref is not None:
        raise SystemStructureError(f"{label}:{ref.sourceline}: signal dictionary reference "
                                   f"'{ref.get('name')}': signal dictionaries are not supported "
                                   "(connect the components' connectors directly)")
    components: dict[str, Component] = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name = c.get("name")
        if name in components:
            raise SystemStructureError(f"{label}:{c.sourceline}: component '{name}' defined twice")
        ctype = c.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            raise SystemStructureError(f"{label}:{c.sourceline}: component '{name}': type "
                                       f"'{ctype}' is not supported (FMUs only)")
        ctx = f"{label}:{c.sourceline}: component '{name}'"
        if c.get("implementation", "any") == "ModelExchange":
            raise SystemStructureError(f"{ctx}: implementation 'ModelExchange' is not "
                                       "supported (this master runs FMI 2.0 co-simulation "
                                       "FMUs: CoSimulation or any)")
        if name in replacements:
            fmu = replacements[name]
            comp = Component(name, str(fmu), fmu, c.sourceline)
        else:
            comp = Component(name, c.get("source"), files.fmu(c.get("source"), ctx), c.sourceline)
        for k in c.findall("ssd:Connectors/ssd:Connector", NS):
            typed = next((k.find(f"ssc:{t}", NS) for t in TYPES
                          if k.find(f"ssc:{t}", NS) is not None), None)
            comp.connectors[k.get("name")] = Connector(
                k.get("name"), k.get("kind"),
                None if typed is None else etree.QName(typed).localname,
                None if typed is None else typed.get("unit"), k.sourceline)
        for p in _bindings(c, label, files, units):
            comp.parameters[p.name] = p
        components[name] = comp
    for name, fmu in replacements.items():
        if name not in components:
            raise SystemStructureError(f"--replace {name}={fmu}: no component '{name}' in "
                                       f"{label} (components: {', '.join(components)})")
    for p in _bindings(system, label, files, units):
        comp_name, _, var = p.name.partition(".")
        if comp_name not in components or not var:
            raise SystemStructureError(f"{p.where}: system parameter '{p.name}' must be "
                                       "'component.parameter' of a component of the system")
        p.name = var
        components[comp_name].parameters[var] = p

    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        lt = c.find("ssc:LinearTransformation", NS)
        if c.find("ssc:BooleanMappingTransformation", NS) is not None or \
                c.find("ssc:IntegerMappingTransformation", NS) is not None:
            raise SystemStructureError(f"{label}:{c.sourceline}: only linear transformations "
                                       "are supported on connections")
        start, end = (c.get("startElement"), c.get("startConnector")), (c.get("endElement"),
                                                                      c.get("endConnector"))
        if None in start or None in end:
            raise SystemStructureError(f"{label}:{c.sourceline}: connections to the system's "
                                       "own connectors are not supported")
        kinds = [getattr(components[e].connectors.get(k), "kind", None)
                 if e in components else None for e, k in (start, end)]
        if kinds == ["input", "output"]:  # start and end name no direction: the data flows
            start, end = end, start       # from the output to the input (SSP 1.0, Connection)
        start_unit, end_unit = (getattr(components[e].connectors.get(k), "unit", None)
                                if e in components else None for e, k in (start, end))
        connections.append(Connection(start, end,
                                       float(lt.get("factor", 1.0)) if lt is not None else 1.0,
                                       float(lt.get("offset", 0.0)) if lt is not None else 0.0,
                                       c.sourceline,
                                       c.get("suppressUnitConversion") in ("true", "1"),
                                       start_unit, end_unit))
    exp = root.find("ssd:DefaultExperiment", NS)
    start_time, stop_time, master = 0.0, None, {}
    if exp is not None:
        start_time = float(exp.get("startTime", 0.0))
        stop_time = float(exp.get("stopTime")) if exp.get("stopTime") else None
        if stop_time is not None and not stop_time > start_time:
            raise SystemStructureError(f"{label}:{exp.sourceline}: DefaultExperiment stopTime "
                                       f"{stop_time:g} is not after startTime {start_time:g}")
        for a in exp.findall("ssd:Annotations/ssc:Annotation", NS):
            if a.get("type") == MASTER_ANNOTATION:
                for child in a:
                    _check_master(child, label, list(components))
                    master.update(child.attrib)
    return SystemStructure(root.get("name"), files.source, components, connections, units,
                           start_time, stop_time, master)


ALGORITHMS = ("gauss-seidel", "jacobi")


def _check_master(el: etree._Element, label: str, components: list[str]) -> None:
    """The master annotation's stepSize, algorithm and order, as --step, --algorithm and
    --order would be checked, naming the file and line."""
    where = f"{label}:{el.sourceline}: master annotation"
    step = el.get("stepSize")
    if step is not None:
        try:
            ok = 0 < float(step) < math.inf
        except ValueError:
            ok = False
        if not ok:
            raise SystemStructureError(f"{where}: stepSize '{step}' is not a time above 0 s")
    algorithm = el.get("algorithm")
    if algorithm is not None and algorithm not in ALGORITHMS:
        raise SystemStructureError(f"{where}: algorithm '{algorithm}' is not one of "
                                   f"{', '.join(ALGORITHMS)}")
    order = el.get("order")
    if order is not None and sorted(order.split()) != sorted(components):
        raise SystemStructureError(f"{where}: order '{order}' must name every component once: "
                                   f"{' '.join(components)}")


def _resolved_against_the_ssd(el: etree._Element, where: str) -> None:
    """Refuse sourceBase="component" (a source inside the component's FMU), which this reader
    does not resolve; the default, SSD, is."""
    if el.get("sourceBase", "SSD") != "SSD":
        raise SystemStructureError(f"{where}: sourceBase '{el.get('sourceBase')}' is not "
                                   "supported (the default, SSD, is)")


@dataclass
class _Entry:
    """One ssm:MappingEntry: parameter ``source`` of the set applied as ``target``."""

    source: str
    target: str
    factor: float
    offset: float
    suppress_unit_conversion: bool
    where: str  # "file:line"


def _mapping(pm: etree._Element, label: str, files: _Files) -> list[_Entry]:
    """The entries of an ssd:ParameterMapping: from the .ssm file it names or given inline."""
    where = f"{label}:{pm.sourceline}: parameter mapping"
    kind = pm.get("type", PARAMETER_MAPPING)
    if kind != PARAMETER_MAPPING:
        raise SystemStructureError(f"{where}: type '{kind}' is not supported "
                                   f"({PARAMETER_MAPPING} is)")
    _resolved_against_the_ssd(pm, where)
    src = pm.get("source")
    inline = pm.find("ssm:ParameterMapping", NS)
    if src and inline is not None:
        raise SystemStructureError(f"{where}: both a source and an inline mapping")
    if src:
        map_label = files.label(src)
        root = _parse(files.read(src, where), map_label, "SystemStructureParameterMapping.xsd")
    elif inline is not None:
        map_label = label
        xsd = _schema("SystemStructureParameterMapping.xsd")
        if not xsd.validate(inline):
            e = xsd.error_log[0]
            raise SystemStructureError(f"{label}:{inline.sourceline}: schema violation: "
                                       f"{e.message}")
        root = inline
    else:
        raise SystemStructureError(f"{where}: neither a source nor an inline "
                                   "ssm:ParameterMapping")
    out = []
    for e in root.findall("ssm:MappingEntry", NS):
        at = f"{map_label}:{e.sourceline}"
        if any(e.find(f"ssc:{t}", NS) is not None for t in (
                "BooleanMappingTransformation", "IntegerMappingTransformation",
                "EnumerationMappingTransformation")):
            raise SystemStructureError(f"{at}: mapping entry '{e.get('source')}': only linear "
                                       "transformations are supported in parameter mappings")
        if not e.get("source") or not e.get("target"):
            raise SystemStructureError(f"{at}: mapping entry needs a source and a target name")
        lt = e.find("ssc:LinearTransformation", NS)
        out.append(_Entry(e.get("source"), e.get("target"),
                          float(lt.get("factor", 1.0)) if lt is not None else 1.0,
                          float(lt.get("offset", 0.0)) if lt is not None else 0.0,
                          e.get("suppressUnitConversion") in ("true", "1"), at))
    return out


def _mapped(found: list[Parameter], entries: list[_Entry], where: str) -> list[Parameter]:
    """``found`` under the names a parameter mapping gives (SSP 1.0, 5.3.4 and SSM): a mapped
    parameter is applied by each of its entries' targets, with their transformations, and no
    longer by its own name; the others keep theirs. An entry whose source is not in the set, or
    two values for one target, is an error naming both places."""
    by_name = {p.name: p for p in found}
    targets: dict[str, str] = {}
    mapped: list[Parameter] = []
    for e in entries:
        p = by_name.get(e.source)
        if p is None:
            raise SystemStructureError(f"{e.where}: mapping entry source '{e.source}' is not a "
                                       f"parameter of the binding at {where}")
        if e.target in targets:
            raise SystemStructureError(f"{e.where}: target '{e.target}' is mapped twice (also "
                                       f"at {targets[e.target]})")
        targets[e.target] = e.where
        mapped.append(Parameter(e.target, p.type, p.value, p.unit, p.origin, e.where, e.factor,
                                e.offset, e.suppress_unit_conversion))
    sources = {e.source for e in entries}
    kept = [p for p in found if p.name not in sources]
    for p in kept:
        if p.name in targets:
            raise SystemStructureError(f"{targets[p.name]}: target '{p.name}' is also a "
                                       f"parameter of the set under its own name ({p.origin})")
    return kept + mapped


def _bindings(element: etree._Element, label: str, files: _Files,
              units: dict[str, Unit]) -> list[Parameter]:
    out: list[Parameter] = []
    for b in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        found: list[Parameter] = []
        src = b.get("source")
        _resolved_against_the_ssd(b, f"{label}:{b.sourceline}: parameter binding")
        kind = b.get("type", PARAMETER_SET)
        if kind != PARAMETER_SET:
            raise SystemStructureError(f"{label}:{b.sourceline}: parameter binding: type "
                                       f"'{kind}' is not supported ({PARAMETER_SET} is)")
        if src:
            ref_label = files.label(src)
            root = _parse(files.read(src, f"{label}:{b.sourceline}"), ref_label,
                          "SystemStructureParameterValues.xsd")
            found.extend(_parameter_set(root, ref_label, units))
        for ps in b.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            found.extend(_parameter_set(ps, label, units))
        prefix = b.get("prefix", "")  # prepended to the source's names (SSP 1.0, 5.3.4)
        for p in found:  # before name resolution or mapping
            p.name = prefix + p.name
        pm = b.find("ssd:ParameterMapping", NS)
        if pm is not None:
            found = _mapped(found, _mapping(pm, label, files), f"{label}:{b.sourceline}")
        out.extend(found)
    return out


def referenced_files(ssd: Path) -> list[str]:
    """Relative paths of the FMUs and parameter sets an .ssd file references."""
    root = etree.parse(str(ssd)).getroot()
    refs = [c.get("source") for c in root.iter(f"{{{NS['ssd']}}}Component")]
    refs += [b.get("source") for tag in ("ParameterBinding", "ParameterMapping")
             for b in root.iter(f"{{{NS['ssd']}}}{tag}") if b.get("source")]
    return list(dict.fromkeys(refs))


# ----------------------------------------------------------------------------- meaning

def convert(value: float, from_unit: str | None, to_unit: str | None, units: dict[str, Unit],
            context: str, to_units: dict[str, Unit] | None = None) -> float:
    """Convert a value from ``from_unit`` (defined in ``units``) to ``to_unit`` (defined in
    ``to_units``, default ``units``); no unit means the variable's own unit. One name defined
    alike on both sides, or on one side only, is the same unit."""
    if from_unit is None or to_unit is None:
        return value
    a, b = units.get(from_unit), (units if to_units is None else to_units).get(to_unit)
    if from_unit == to_unit and (a is None or b is None or a == b):
        return value
    if a is None or b is None:
        missing, known = (from_unit, b) if a is None else (to_unit, a)
        alike = sorted(n for n, u in units.items() if known is not None
                       and u.exponents == known.exponents) if a is None else []
        hint = f" (defined units convertible to {to_unit}: {', '.join(alike)})" if alike else ""
        raise SystemStructureError(f"{context}: unit '{missing}' is not defined{hint}")
    if a.exponents != b.exponents:
        raise SystemStructureError(f"{context}: unit '{from_unit}' cannot be converted to "
                                   f"'{to_unit}'")
    si = a.factor * value + a.offset
    return (si - b.offset) / b.factor


def fmu_units(model_description: ModelDescription) -> dict[str, Unit]:
    """Units declared in an FMU's model description (fmpy objects)."""
    out = {}
    for u in model_description.unitDefinitions:
        bu = u.baseUnit
        exps = tuple(int(getattr(bu, k, 0) or 0) for k in _BASE) if bu else (0,) * len(_BASE)
        out[u.name] = Unit(u.name, exps, float(getattr(bu, "factor", 1.0) or 1.0) if bu else 1.0,
                           float(getattr(bu, "offset", 0.0) or 0.0) if bu else 0.0)
    return out


def check(structure: SystemStructure, descriptions: dict) -> None:
    """Validate the meaning of a structure against its FMUs' model descriptions."""
    label = str(structure.source)
    variables = {name: {v.name: v for v in md.modelVariables}
                 for name, md in descriptions.items()}
    own = {name: fmu_units(md) for name, md in descriptions.items()}
    units = dict(structure.units)  # a value's unit: the SSD's or SSV's, else an FMU's
    for defined in own.values():
        for name, u in defined.items():
            units.setdefault(name, u)
    scoped = {name: {**units, **defined} for name, defined in own.items()}
    once: dict[str, str] = {}  # guid -> first component of an FMU that allows one instance
    for comp in structure.components.values():
        md = descriptions[comp.name]
        if md.coSimulation is not None and md.coSimulation.canBeInstantiatedOnlyOncePerProcess:
            if md.guid in once:
                raise SystemStructureError(
                    f"{label}:{comp.line}: components '{once[md.guid]}' and '{comp.name}' use "
                    f"one FMU ({comp.source}) that can be instantiated only once per process "
                    "(canBeInstantiatedOnlyOncePerProcess)")
            once[md.guid] = comp.name
    for comp in structure.components.values():
        fmu_vars = variables[comp.name]
        for k in comp.connectors.values():
            where = f"{label}:{k.line}: connector '{comp.name}.{k.name}'"
            v = fmu_vars.get(k.name)
            if v is None:
                raise SystemStructureError(f"{where}: no such variable in {comp.source}")
            if k.kind in ("input", "output", "parameter") and v.causality != k.kind:
                raise SystemStructureError(f"{where}: declared {k.kind} but the FMU's variable "
                                           f"is {v.causality}")
            if k.type and k.type != v.type:
                raise SystemStructureError(f"{where}: type {k.type} but the FMU's variable is "
                                           f"{v.type}")
            if k.unit and unit_of(v):
                convert(1.0, k.unit, unit_of(v), units, where, scoped[comp.name])
            elif k.unit and k.unit not in units:  # the variable's unit: it must be defined
                raise SystemStructureError(f"{where}: unit '{k.unit}' is not defined")
        for p in comp.parameters.values():
            where = f"{p.where}: parameter '{comp.name}.{p.name}'"
            v = fmu_vars.get(p.name)
            if v is None:
                raise SystemStructureError(f"{where}: no such variable in {comp.source}")
            if v.causality not in ("parameter", "input") or v.variability == "constant":
                raise SystemStructureError(f"{where}: the FMU's variable is {v.causality}, "
                                           "not a parameter")
            if p.type != v.type and not (p.type == "Integer" and v.type == "Real"):
                raise SystemStructureError(f"{where}: {p.type} value for a {v.type} variable")
            transformed = (p.factor, p.offset) != (1.0, 0.0)
            if transformed and v.type != "Real":
                raise SystemStructureError(f"{where}: a linear transformation applies to Real "
                                           f"parameters only (the FMU's variable is {v.type})")
            if p.type in ("Real", "Integer") and v.type == "Real":
                # the unit conversion first, then the mapping's transformation, or the
                # transformation alone with suppressUnitConversion (SSM, as on connections)
                to_unit = structure.unit_of(comp.name, v)
                x = float(p.value) if p.suppress_unit_conversion else convert(
                    float(p.value), p.unit, to_unit, units, where, scoped[comp.name])
                p.value, p.unit = p.factor * x + p.offset, to_unit
                p.factor, p.offset, p.suppress_unit_conversion = 1.0, 0.0, False  # applied once
                if not math.isfinite(p.value):
                    raise SystemStructureError(f"{where}: value is not finite")

    drivers: dict[tuple[str, str], Connection] = {}
    for c in structure.connections:
        where = f"{label}:{c.line}: connection {'.'.join(c.start)} -> {'.'.join(c.end)}"
        for (comp_name, conn_name), role in ((c.start, "output"), (c.end, "input")):
            comp = structure.components.get(comp_name)
            if comp is None:
                raise SystemStructureError(f"{where}: no component '{comp_name}'")
            if conn_name not in comp.connectors:
                raise SystemStructureError(f"{where}: '{comp_name}' has no connector "
                                           f"'{conn_name}'")
            v = variables[comp_name][conn_name]
            if v.causality != role:
                raise SystemStructureError(f"{where}: '{comp_name}.{conn_name}' is "
                                           f"{v.causality}, expected {role}")
        src = variables[c.start[0]][c.start[1]]
        dst = variables[c.end[0]][c.end[1]]
        if src.type != dst.type:
            raise SystemStructureError(f"{where}: {src.type} output to {dst.type} input")
        if src.type not in ("Real", "Integer", "Boolean"):
            raise SystemStructureError(f"{where}: {src.type} connections are not supported "
                                       "(Real, Integer, Boolean are)")
        if src.type != "Real" and (c.factor, c.offset) != (1.0, 0.0):
            raise SystemStructureError(f"{where}: a linear transformation applies to Real "
                                       "connections only")
        su, du = unit_of(src) or c.start_unit, unit_of(dst) or c.end_unit
        if su and du and not c.suppress_unit_conversion:
            convert(1.0, su, du, scoped[c.start[0]], where, scoped[c.end[0]])
        if c.end in drivers:
            first = drivers[c.end]
            raise SystemStructureError(f"{where}: input '{'.'.join(c.end)}' is already driven "
                                       f"by {'.'.join(first.start)} (line {first.line})")
        drivers[c.end] = c
    for comp in structure.components.values():
        for name, p in comp.parameters.items():
            if (comp.name, name) in drivers:
                raise SystemStructureError(
                    f"{p.where}: {comp.name}.{name} is a connected input (from "
                    f"{'.'.join(drivers[comp.name, name].start)}): the connection would "
                    "overwrite this value")
    for comp in structure.components.values():
        for v in descriptions[comp.name].modelVariables:
            if v.causality == "input" and (comp.name, v.name) not in drivers and v.start is None \
                    and v.name not in comp.parameters:
                raise SystemStructureError(f"{label}:{comp.line}: input '{comp.name}.{v.name}' "
                                           "is neither connected nor has a start value")
    structure.units, structure.component_units = units, scoped


VENDOR_TOOL = "org.awes-cosim"  # the FMUs' VendorAnnotations (fmus/common/fmu_base.py)
_ABOVE_ZERO: weakref.WeakSet = weakref.WeakSet()  # fmpy's variables whose min="0" is exclusive
_CHOICES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # String variable -> values


def note_vendor_annotations(md: ModelDescription, xml: bytes) -> None:
    """Read this project's VendorAnnotations of a model description (``xml``, as fmpy read it
    into ``md``): the variables that must be above zero (FMI min is inclusive) and the values
    a String may take."""
    try:
        root = etree.fromstring(xml)
    except etree.XMLSyntaxError:
        return  # fmpy read it: nothing of ours in it
    above: set[str] = set()
    choices: dict[str, tuple[str, ...]] = {}
    for checks in root.iterfind(f"VendorAnnotations/Tool[@name='{VENDOR_TOOL}']/Checks"):
        above.update(checks.get("aboveZero", "").split())
        choices.update((c.get("variable"), tuple(c.get("values", "").split()))
                       for c in checks.iterfind("OneOf"))
    for v in md.modelVariables:
        if v.name in above:
            _ABOVE_ZERO.add(v)
        if v.name in choices:
            _CHOICES[v] = choices[v.name]


def above_zero(v: ScalarVariable) -> bool:
    """Whether the FMU says ``v`` must be above zero (its min="0" excludes 0)."""
    return v in _ABOVE_ZERO


def choices(v: ScalarVariable) -> tuple[str, ...]:
    """The values the FMU says String ``v`` may take; () when it does not say."""
    return _CHOICES.get(v, ())


def unit_of(v: ScalarVariable) -> str | None:
    """A variable's unit: its own, else its declaredType's, whose attributes are the variable's
    defaults (FMI 2.0, 2.2.7; fmpy reads only the variable's own attribute). Tools such as
    Dymola write units on the type alone (declaredType="Modelica.SIunits.Angle")."""
    own = getattr(v, "unit", None)
    declared = getattr(v, "declaredType", None)
    return own or (getattr(declared, "unit", None) if declared is not None else None)


def bound_of(v: ScalarVariable, which: str) -> float | None:
    """A variable's ``min`` or ``max``: its own, else its declaredType's (as :func:`unit_of`)."""
    value = getattr(v, which, None)
    declared = getattr(v, "declaredType", None)
    if value is None and declared is not None:
        value = getattr(declared, which, None)
    return None if value is None else float(value)


def out_of_range(v: ScalarVariable | None, value: object) -> str:
    """Why a value violates its variable's min/max (model description; above 0 or one of a
    String's values where the FMU's VendorAnnotations say so), or ''."""
    if v is not None and choices(v) and isinstance(value, str):
        return "" if value in choices(v) else f"'{value}' is not one of {', '.join(choices(v))}"
    if v is None or v.type not in ("Real", "Integer") or isinstance(value, bool | str):
        return ""
    if v.type == "Integer" and not -2**31 <= int(value) < 2**31:  # fmi2Integer is 32 bits
        return (f"{int(value)} is outside the range of {v.name}, a 32-bit Integer "
                f"({-2**31} to {2**31 - 1})")
    if not math.isfinite(float(value)):
        return f"{value} is not a finite value for {v.name}"
    unit = f" {unit_of(v)}" if unit_of(v) and unit_of(v) != "1" else ""
    low, high = bound_of(v, "min"), bound_of(v, "max")
    if above_zero(v) and not float(value) > 0.0:
        return f"{value:g}{unit}: {v.name} must be above 0"
    if low is not None and not float(value) >= float(low):
        return f"{value:g}{unit} is below the minimum of {v.name}, {float(low):g}{unit}"
    if high is not None and not float(value) <= float(high):
        return f"{value:g}{unit} is above the maximum of {v.name}, {float(high):g}{unit}"
    return ""


def connection_factor(c: Connection, descriptions: dict, units: dict[str, Unit],
                      dst_units: dict[str, Unit] | None = None) -> tuple[float, float]:
    """Overall (factor, offset) of a connection, its transformation and unit conversion: the
    output's unit read in ``units``, the input's in ``dst_units`` (default ``units``); a
    variable without a unit in its FMU is in its connector's unit, if that has one."""
    src = next(v for v in descriptions[c.start[0]].modelVariables if v.name == c.start[1])
    dst = next(v for v in descriptions[c.end[0]].modelVariables if v.name == c.end[1])
    f, o = c.factor, c.offset
    su, du = unit_of(src) or c.start_unit, unit_of(dst) or c.end_unit
    a = units.get(su) if su else None
    b = (units if dst_units is None else dst_units).get(du) if du else None
    if a is not None and b is not None and a != b and not c.suppress_unit_conversion:
        # the unit conversion first, then the transformation (SSP 1.0, LinearTransformation):
        # y = f ((a.f x + a.o) - b.o) / b.f + o
        f, o = f * a.factor / b.factor, f * (a.offset - b.offset) / b.factor + o
    return f, o
