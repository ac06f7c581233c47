"""System structures: the built .ssp archives are valid SSP 1.0 and the checker catches errors."""

from __future__ import annotations

import math
import re
import shutil
import time
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from orchestrator import ssp
from orchestrator.build import BUILD_DIR, SSP_SOURCE

VARIANTS = sorted(p.stem for p in SSP_SOURCE.glob("*.ssd"))


@pytest.mark.parametrize("variant", VARIANTS)
def test_fmpy_reads_every_built_archive_with_validation(built, variant):
    """fmpy.ssp.ssd.read_ssd validates the .ssd and its .ssv files against the SSP schemas."""
    ssd = read_ssd(str(built[f"ssp:{variant}"]), validate=True)
    names = {e.name for e in ssd.system.elements}
    assert names == {"aircraft", "tether", "winch", "wind", "controller"}
    with zipfile.ZipFile(built[f"ssp:{variant}"]) as zf:
        members = set(zf.namelist())
    assert {f"resources/{n}.fmu" for n in names} <= members


def test_variants_differ_only_by_the_recovery_switch(built):
    """no_aftc is the nominal system with aftc_enabled = false and nothing else."""
    params = {}
    for variant in ("SystemStructure", "no_aftc"):
        with ssp.read(built[f"ssp:{variant}"]) as s:
            params[variant] = {(c, k): p.value for c, comp in s.components.items()
                               for k, p in comp.parameters.items()}
    diff = {k for k in params["SystemStructure"] if params["SystemStructure"][k]
            != params["no_aftc"][k]}
    assert diff == {("controller", "aftc_enabled")}
    assert params["no_aftc"][("controller", "aftc_enabled")] is False


def test_parameter_units_are_converted_to_the_fmus_units(built):
    """Table 3's -5 deg, Table 2's 5000 rpm and 12.3056 deg arrive in rad and rad/s."""
    with ssp.read(built["ssp:SystemStructure"]) as s:
        mds = {n: fmpy.read_model_description(str(c.path)) for n, c in s.components.items()}
        ssp.check(s, mds)
        ctl = s.components["controller"].parameters
        assert ctl["elevator_trim"].value == pytest.approx(-5 * 3.141592653589793 / 180)
        assert ctl["omega_max"].value == pytest.approx(5000 * 2 * 3.141592653589793 / 60)
        assert s.components["aircraft"].parameters["rotor_theta0"].value == pytest.approx(
            0.214774, rel=1e-5)


def _mutated(tmp_path: Path, edit) -> Path:
    """A copy of the nominal .ssd (with its parameter sets) after a text edit."""
    folder = tmp_path / "ssp"
    shutil.copytree(SSP_SOURCE, folder)
    path = folder / "SystemStructure.ssd"
    path.write_text(edit(path.read_text()))
    return path


def _check(path: Path):
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        mds = {n: fmpy.read_model_description(str(c.path)) for n, c in s.components.items()}
        ssp.check(s, mds)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('startConnector="x" endElement="tether"',
                         'startConnector="xx" endElement="tether"'),
     r"SystemStructure\.ssd:\d+: connection aircraft\.xx -> tether\.aircraft_x: 'aircraft' has "
     r"no connector 'xx'"),
    (lambda t: t.replace('<ssd:Connector name="ground_force" kind="input"><ssc:Real unit="N"/>',
                         '<ssd:Connector name="ground_force" kind="input"><ssc:Real unit="m"/>'),
     r"connector 'controller\.ground_force': unit 'm' cannot be converted to 'N'"),
    (lambda t: t.replace('startElement="tether" startConnector="ground_force" '
                         'endElement="controller" endConnector="ground_force"',
                         'startElement="tether" startConnector="force_x" '
                         'endElement="controller" endConnector="ground_force"/>\n'
                         '      <ssd:Connection startElement="tether" '
                         'startConnector="ground_force" endElement="controller" '
                         'endConnector="ground_force"'),
     r"input 'controller\.ground_force' is already driven by tether\.force_x"),
    (lambda t: t.replace('<ssd:Connector name="x" kind="input">',
                         '<ssd:Connector name="x" kind="output">', 1),
     r"connector 'controller\.x': declared output but the FMU's variable is input"),
    (lambda t: t.replace('<ssd:System name="awes">', '<ssd:System name="awes" bogus="1">'),
     r"SystemStructure\.ssd:\d+: schema violation: .*bogus"),
    (lambda t: t.replace('source="resources/winch.fmu"', 'source="resources/winch2.fmu"'),
     r"FMU 'resources/winch2\.fmu' not found"),
    (lambda t: t.replace('algorithm="gauss-seidel"', 'algorithm="newton"'),
     r"SystemStructure\.ssd:\d+: master annotation: algorithm 'newton' is not one of "
     r"gauss-seidel, jacobi"),
    (lambda t: t.replace('aircraft wind"', 'aircraft"'),
     r"SystemStructure\.ssd:\d+: master annotation: order 'controller tether winch aircraft' "
     r"must name every component once"),
    (lambda t: t.replace('stepSize="0.01"', 'stepSize="-1"'),
     r"SystemStructure\.ssd:\d+: master annotation: stepSize '-1' is not a time above 0 s"),
    (lambda t: t.replace('startTime="0" stopTime="70"', 'startTime="80" stopTime="70"'),
     r"SystemStructure\.ssd:\d+: DefaultExperiment stopTime 70 is not after startTime 80"),
])
def test_the_checker_names_the_file_line_and_variable(tmp_path, built, edit, message):
    """Broken structures fail with one line naming where and what."""
    path = _mutated(tmp_path, edit)
    with pytest.raises(ssp.SystemStructureError) as err:
        _check(path)
    text = str(err.value)
    assert "\n" not in text
    assert re.search(message, text), text


def test_a_connection_may_name_the_input_first(tmp_path, built):
    """SSP 1.0: a Connection's start and end name no direction, the data flows from the output
    to the input; wind.wind_x -> aircraft.wind_x written input first is the same connection."""
    forward = ('startElement="wind" startConnector="wind_x" endElement="aircraft" '
               'endConnector="wind_x"')
    backward = ('startElement="aircraft" startConnector="wind_x" endElement="wind" '
                'endConnector="wind_x"')

    def edit(t: str) -> str:
        assert forward in t
        return t.replace(forward, backward)

    structures = []
    for path in (SSP_SOURCE / "SystemStructure.ssd", _mutated(tmp_path, edit)):
        with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
            mds = {n: fmpy.read_model_description(str(c.path)) for n, c in s.components.items()}
            ssp.check(s, mds)
            structures.append(sorted((c.start, c.end) for c in s.connections))
    assert (("wind", "wind_x"), ("aircraft", "wind_x")) in structures[1]
    assert structures[1] == structures[0]


def _archive_with_ssd(tmp_path: Path, built, edit) -> Path:
    """The built reference archive with its SystemStructure.ssd edited."""
    out = tmp_path / "edited.ssp"
    with zipfile.ZipFile(built["ssp:SystemStructure"]) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "SystemStructure.ssd":
                data = edit(data.decode()).encode()
            dst.writestr(item, data)
    return out


def test_sources_are_read_as_uris(tmp_path, built):
    """A source is an xs:anyURI (RFC 3986): inside an archive './resources/wind.fmu' and a
    percent-escaped 'parameters/w%69nd.ssv' name the same members, and the system reads as the
    built one; a scheme other than file: is one line naming the source."""
    def escaped(t: str) -> str:
        assert 'source="resources/' in t and 'source="parameters/wind.ssv"' in t
        return t.replace('source="resources/', 'source="./resources/').replace(
            'source="parameters/wind.ssv"', 'source="parameters/w%69nd.ssv"')

    values = []
    for path in (built["ssp:SystemStructure"], _archive_with_ssd(tmp_path, built, escaped)):
        with ssp.read(path) as s:
            values.append({(n, k): p.value for n, c in s.components.items()
                           for k, p in c.parameters.items()})
    assert values[0] and values[1] == values[0]
    web = _archive_with_ssd(tmp_path, built, lambda t: t.replace(
        'source="resources/winch.fmu"', 'source="https://example.org/winch.fmu"'))
    with pytest.raises(ssp.SystemStructureError,
                       match=r"source 'https://example\.org/winch\.fmu': https: URIs are not "
                             r"supported \(relative and file: ones are\)"):
        ssp.read(web)


def test_a_source_resolved_against_the_component_is_refused(tmp_path, built):
    """sourceBase="component" (a parameter set inside the FMU) is refused, naming the binding,
    not read from beside the .ssd."""
    path = _mutated(tmp_path, lambda t: t.replace(
        '<ssd:ParameterBinding source="parameters/winch.ssv"/>',
        '<ssd:ParameterBinding source="parameters/winch.ssv" sourceBase="component"/>'))
    with pytest.raises(ssp.SystemStructureError,
                       match=r"SystemStructure\.ssd:\d+: parameter binding: sourceBase "
                             r"'component' is not supported \(the default, SSD, is\)"):
        _check(path)


WINCH = '<ssd:Component name="winch" source="resources/winch.fmu"'


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace(WINCH, WINCH + ' implementation="ModelExchange"'),
     r"SystemStructure\.ssd:\d+: component 'winch': implementation 'ModelExchange' is not "
     r"supported"),
    (lambda t: t.replace(WINCH, WINCH.replace('.fmu"', '.fmu#VariantB.ssd"')),
     r"SystemStructure\.ssd:\d+: component 'winch': source 'resources/winch\.fmu#VariantB\.ssd'"
     r": a fragment '#VariantB\.ssd' is not supported"),
    (lambda t: t.replace(WINCH, WINCH.replace("resources/winch.fmu", "#other-system")),
     r"component 'winch': source '#other-system': a fragment '#other-system' is not supported"),
    (lambda t: t.replace("<ssd:Elements>", '<ssd:Elements><ssd:SignalDictionaryReference '
                         'name="bus" dictionary="signals"/>', 1),
     r"SystemStructure\.ssd:\d+: signal dictionary reference 'bus': signal dictionaries are not "
     r"supported"),
    (lambda t: t.replace('<ssd:ParameterBinding source="parameters/winch.ssv"/>',
                         '<ssd:ParameterBinding type="text/csv" '
                         'source="parameters/winch.ssv"/>'),
     r"SystemStructure\.ssd:\d+: parameter binding: type 'text/csv' is not supported "
     r"\(application/x-ssp-parameter-set is\)"),
])
def test_what_the_reader_does_not_support_is_one_line_not_ignored(tmp_path, built, edit,
                                                                   message):
    """SSP 1.0 elements and attributes this reader does not run are refused, naming them: a
    component that must be run as Model Exchange, a source's fragment (an SSD of an .ssp or a
    system of this .ssd), a signal dictionary reference, a parameter source of another type;
    each was read as if it were not there (the FMU's co-simulation, the FMU without its
    fragment, no element, the file as an .ssv)."""
    path = _mutated(tmp_path, edit)
    with pytest.raises(ssp.SystemStructureError) as err:
        _check(path)
    assert "\n" not in str(err.value)
    assert re.search(message, str(err.value)), str(err.value)


def test_a_bad_parameter_value_names_its_file_and_line(tmp_path, built):
    """A value that is not a number is reported with the .ssv file and line."""
    path = _mutated(tmp_path, lambda t: t)
    ssv = path.parent / "parameters" / "controller.ssv"
    text = re.sub(r'(name="k_c"[^>]*><ssv:Real value=")[^"]*', r"\1fast", ssv.read_text())
    ssv.write_text(text)
    with pytest.raises(ssp.SystemStructureError, match=r"controller\.ssv:\d+: schema violation"):
        _check(path)


def test_an_unconnected_input_without_start_value_is_refused(tmp_path, built):
    """Every input is connected or has a start value (all of this project's inputs do, so a
    start-less input is simulated by removing the start from a copy of the model description)."""
    with ssp.read(SSP_SOURCE / "SystemStructure.ssd", fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        mds = {n: fmpy.read_model_description(str(c.path)) for n, c in s.components.items()}
        s.connections = [c for c in s.connections if c.end != ("winch", "speed_ref")]
        next(v for v in mds["winch"].modelVariables if v.name == "speed_ref").start = None
        with pytest.raises(ssp.SystemStructureError,
                           match=r"input 'winch\.speed_ref' is neither connected nor has a start"):
            ssp.check(s, mds)


def test_the_initial_state_is_the_top_of_the_parameter_sets_circle(built):
    """aircraft.ssv's initial state is what orchestrator.initial derives from controller.ssv's
    traction frame and wind.ssv's wind: at the top of the circle (L = R_t, M = N = 0), 35 m/s
    along +M, alpha 7 deg, no sideslip (one derivation, not two sets of numbers)."""
    import math

    from fmus.common import quaternion as quat
    from fmus.controller.traction import TractionFrame
    from orchestrator.initial import state_on_circle

    with ssp.read(built["ssp:SystemStructure"]) as s:
        mds = {n: fmpy.read_model_description(str(c.path)) for n, c in s.components.items()}
        ssp.check(s, mds)
        ctl = {k: p.value for k, p in s.components["controller"].parameters.items()}
        ac = {k: p.value for k, p in s.components["aircraft"].parameters.items()}
        wind = s.components["wind"].parameters["mean_speed"].value
    frame = TractionFrame(ctl["l_min"], ctl["h_min"], ctl["radius"], ctl["elevation"])
    expected = state_on_circle(frame, (wind, 0.0, 0.0))
    for k, v in expected.items():
        assert ac[k] == pytest.approx(v, abs=2e-6), k
    pos_b = frame.to_frame((ac["initial_x"], ac["initial_y"], ac["initial_z"]))
    assert pos_b == pytest.approx((ctl["radius"], 0.0, 0.0), abs=1e-4)
    q = quat.from_euler(ac["initial_roll"], ac["initial_pitch"], ac["initial_yaw"])
    v_rel = np.subtract(quat.rotate(q, (ac["initial_u"], ac["initial_v"], ac["initial_w"])),
                        (wind, 0.0, 0.0))
    v_body = quat.rotate_inverse(q, tuple(v_rel))
    assert math.degrees(math.atan2(v_body[2], v_body[0])) == pytest.approx(7.0, abs=1e-3)
    assert abs(v_body[1]) < 1e-4


def test_a_bundle_is_one_archive_with_the_replaced_fmu_and_every_parameter_set(
        built, ideal_winch, tmp_path):
    """bundle() of the source .ssd with the winch replaced: the archive reads back (schema and
    meaning checks) with the variant's bytes as its winch and the same parameters as the built
    system; the original .ssd is untouched."""
    before = (SSP_SOURCE / "SystemStructure.ssd").read_bytes()
    data = ssp.bundle(SSP_SOURCE / "SystemStructure.ssd", [BUILD_DIR / "fmus"],
                      {"winch": ideal_winch})
    assert (SSP_SOURCE / "SystemStructure.ssd").read_bytes() == before
    path = tmp_path / "bundle.ssp"
    path.write_bytes(data)
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        assert zf.read("resources/winch.fmu") == ideal_winch.read_bytes()
    assert {f"resources/{c}.fmu" for c in ("aircraft", "tether", "winch", "wind", "controller")
            } <= names and "parameters/controller.ssv" in names
    with ssp.read(path) as bundled, ssp.read(built["ssp:SystemStructure"]) as reference:
        for s in (bundled, reference):  # converts the values to the FMUs' units
            ssp.check(s, {n: fmpy.read_model_description(str(c.path))
                          for n, c in s.components.items()})
        assert {n: {k: p.value for k, p in c.parameters.items()}
                for n, c in bundled.components.items()} == {
            n: {k: p.value for k, p in c.parameters.items()}
            for n, c in reference.components.items()}
        assert len(bundled.connections) == len(reference.connections)


def test_the_content_digest_follows_what_runs_not_when_it_was_packed(built, ideal_winch,
                                                                    tmp_path):
    """Two bundles of one system (zip times differ) and an FMU exported again with a new guid
    and build time (as other tools do; this project's builds keep the guid and write no time)
    digest alike; a changed parameter value or a replaced FMU does not."""
    source = SSP_SOURCE / "SystemStructure.ssd"
    first = ssp.bundle(source, [BUILD_DIR / "fmus"])
    time.sleep(1.1)  # zip stamps have a resolution of 2 s; make them differ
    second = ssp.bundle(source, [BUILD_DIR / "fmus"])
    assert ssp.content_digest(first) == ssp.content_digest(second)
    rebuilt = tmp_path / "winch.fmu"
    with zipfile.ZipFile(BUILD_DIR / "fmus" / "winch.fmu") as src, \
            zipfile.ZipFile(rebuilt, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data, n = re.subn(rb'guid="[^"]*"', b'guid="{00000000-1111-2222-3333-4444'
                                  b'44444444}" generationDateAndTime="2030-01-01T00:00:00Z"', data)
                assert n == 1
            dst.writestr(item.filename, data)
    assert ssp.content_digest(ssp.bundle(source, [BUILD_DIR / "fmus"], {"winch": rebuilt})) \
        == ssp.content_digest(first)
    assert ssp.content_digest(ssp.bundle(source, [BUILD_DIR / "fmus"],
                                         {"winch": ideal_winch})) != ssp.content_digest(first)
    changed = _mutated(tmp_path / "edited", lambda t: t)
    ssv = changed.parent / "parameters" / "winch.ssv"
    ssv.write_text(ssv.read_text().replace('value="0.16"', 'value="0.2"'))
    assert ssp.content_digest(ssp.bundle(changed, [BUILD_DIR / "fmus"])) != \
        ssp.content_digest(first)


@pytest.mark.parametrize("item, message", [
    ("winch", "expected component=path/to/model.fmu"),
    ("winch=ssp/SystemStructure.ssd", "is not an .fmu file"),
    ("winch=missing.fmu", "missing.fmu: no such file"),
])
def test_bad_replacements_are_named(item, message):
    with pytest.raises(ssp.SystemStructureError, match=re.escape(message)):
        ssp.parse_replacements([item])


def _connection_between(src_unit: str, dst_unit: str, factor: float, offset: float,
                        suppress: bool = False):
    """A connection a.y -> b.u with the given units and transformation, and the units it uses."""
    from types import SimpleNamespace

    units = {"rad": ssp.Unit("rad", (), 1.0, 0.0),
             "deg": ssp.Unit("deg", (), math.pi / 180.0, 0.0),
             "K": ssp.Unit("K", (0, 0, 0, 0, 1, 0, 0), 1.0, 0.0),
             "degC": ssp.Unit("degC", (0, 0, 0, 0, 1, 0, 0), 1.0, 273.15)}
    md = {"a": SimpleNamespace(modelVariables=[SimpleNamespace(name="y", unit=src_unit)]),
          "b": SimpleNamespace(modelVariables=[SimpleNamespace(name="u", unit=dst_unit)])}
    c = ssp.Connection(("a", "y"), ("b", "u"), factor, offset, 1, suppress)
    return c, md, units


@pytest.mark.parametrize("src_unit, dst_unit, x, converted", [
    ("rad", "deg", 1.0, 180.0 / math.pi),
    ("degC", "K", 20.0, 293.15),
    ("K", "degC", 300.0, 26.85),
])
def test_a_linear_transformation_acts_on_the_converted_value(src_unit, dst_unit, x, converted):
    """SSP 1.0 (LinearTransformation): target = factor * source + offset, with source already
    converted to the target's unit; without a transformation the conversion alone."""
    for factor, offset in ((1.0, 0.0), (2.0, 1.0), (-0.5, 10.0)):
        f, o = ssp.connection_factor(*_connection_between(src_unit, dst_unit, factor, offset))
        assert f * x + o == pytest.approx(factor * converted + offset, rel=1e-12)


DECLARED_TYPE_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{0}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="m"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Angle"><Real quantity="Angle" unit="rad" min="-3" max="3"/></SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous">
      <Real unit="deg"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous">
      <Real declaredType="Angle" start="0"/></ScalarVariable>
    <ScalarVariable name="w" valueReference="3" causality="input" variability="continuous">
      <Real declaredType="Angle" unit="deg" max="90" start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def test_a_unit_and_range_given_by_the_declared_type_count(tmp_path):
    """FMI 2.0, 2.2.7: a declaredType's attributes are the variable's defaults (Dymola writes
    units on the type alone): u of type Angle is in rad with [-3, 3], so a deg output feeds it
    times pi/180 and 5 is refused; w's own unit and max win over the type's."""
    (tmp_path / "modelDescription.xml").write_text(DECLARED_TYPE_MD)
    md = fmpy.read_model_description(str(tmp_path / "modelDescription.xml"), validate=False)
    _, u, w = md.modelVariables
    assert u.unit is None  # what fmpy reads: the type's attribute is not copied
    assert (ssp.unit_of(u), ssp.bound_of(u, "min"), ssp.bound_of(u, "max")) == ("rad", -3.0, 3.0)
    assert (ssp.unit_of(w), ssp.bound_of(w, "max")) == ("deg", 90.0)
    units = ssp.fmu_units(md)
    for dst, factor in (("u", math.pi / 180.0), ("w", 1.0)):
        c = ssp.Connection(("a", "y"), ("b", dst), 1.0, 0.0, 1)
        f, o = ssp.connection_factor(c, {"a": md, "b": md}, units)
        assert (f, o) == (pytest.approx(factor, rel=1e-15), 0.0)
    assert ssp.out_of_range(u, 5.0) == "5 rad is above the maximum of u, 3 rad"
    assert ssp.out_of_range(w, 60.0) == ""


UNIT_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{{name}}}"
    numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}"/>
  <UnitDefinitions><Unit name="rpm"><BaseUnit {rpm}/></Unit></UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="n" valueReference="1" causality="{causality}" variability="continuous">
      <Real unit="rpm"{start}/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>{outputs}</ModelStructure>
</fmiModelDescription>
"""
RPM_RAD = 'rad="1" s="-1" factor="0.10471975511965977"'  # rev/min as rad/s


def _unit_system(tmp_path, src_rpm: str, dst_rpm: str, value: float | None = None):
    """A system a.n -> b.n whose FMUs each define 'rpm' (src_rpm, dst_rpm: BaseUnit
    attributes), b.n given ``value`` rpm by the structure's own 'rpm' (rev/min as rad/s) if
    not None, checked; returns the structure and the model descriptions."""
    mds = {}
    for name, rpm, causality in (("a", src_rpm, "output"), ("b", dst_rpm, "input")):
        path = tmp_path / f"{name}.xml"
        path.write_text(UNIT_MD.format(
            name=name, rpm=rpm, causality=causality,
            start="" if causality == "output" else ' start="0"',
            outputs='<Outputs><Unknown index="1"/></Outputs>' if causality == "output" else ""))
        mds[name] = fmpy.read_model_description(str(path), validate=False)
    comps = {n: ssp.Component(n, f"{n}.fmu", None, i, {"n": ssp.Connector(
        "n", "output" if n == "a" else "input", "Real", None, i)}) for i, n in enumerate("ab")}
    if value is not None:
        del comps["b"].connectors["n"]
        comps["b"].parameters["n"] = ssp.Parameter("n", "Real", value, "rpm", "p.ssv:3")
        connections = []
    else:
        connections = [ssp.Connection(("a", "n"), ("b", "n"), 1.0, 0.0, 5)]
    own = ssp.fmu_units(mds["a"])
    structure = ssp.SystemStructure("s", tmp_path / "s.ssd", comps, connections,
                                    {"rpm": ssp.Unit("rpm", own["rpm"].exponents,
                                                     own["rpm"].factor)})
    ssp.check(structure, mds)
    return structure, mds


def test_each_fmu_reads_a_unit_name_with_its_own_definition(tmp_path):
    """Two FMUs may define one unit name differently: a.n in a's 'rpm' (rev/min) feeds b.n in
    b's 'rpm' (here rev/s, a vendor's slip) through both definitions (1/60); alike
    definitions connect at 1; unlike dimensions are refused; a value given in the structure's
    'rpm' is converted to b's."""
    rpm_rev_s = 'rad="1" s="-1" factor="6.283185307179586"'
    for dst, factor in ((RPM_RAD, 1.0), (rpm_rev_s, 1.0 / 60.0)):
        structure, mds = _unit_system(tmp_path, RPM_RAD, dst)
        c = structure.connections[0]
        f, o = ssp.connection_factor(c, mds, structure.units_of("a"), structure.units_of("b"))
        assert (f, o) == (pytest.approx(factor, rel=1e-12), 0.0)
    with pytest.raises(ssp.SystemStructureError,
                       match=r"s\.ssd:5: connection a\.n -> b\.n: unit 'rpm' cannot be "
                             r"converted to 'rpm'$"):
        _unit_system(tmp_path, RPM_RAD, 's="-1" factor="0.016666666666666666"')
    structure, _ = _unit_system(tmp_path, RPM_RAD, rpm_rev_s, value=120.0)
    assert structure.components["b"].parameters["n"].value == pytest.approx(2.0, rel=1e-12)


COUNTER_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{m}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="m"/>
  <ModelVariables>
    <ScalarVariable name="k" valueReference="1" causality="output"><Integer/></ScalarVariable>
    <ScalarVariable name="j" valueReference="2" causality="input"><Integer start="0"/>
    </ScalarVariable>
    <ScalarVariable name="gain" valueReference="3" causality="parameter" variability="fixed">
      <Real start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


@pytest.mark.parametrize("factor, refused", [(1.0, False), (2.0, True)])
def test_an_integer_connection_takes_no_transformation_and_a_real_takes_an_integer(
        tmp_path: Path, factor: float, refused: bool) -> None:
    """a.k -> b.j (Integer) with a LinearTransformation factor 2 would scale counts: refused,
    naming the line; without one it connects. An ssv:Integer 3 for the Real b.gain is a Real
    3.0 (an Integer is a valid value of a Real parameter)."""
    (tmp_path / "m.xml").write_text(COUNTER_MD)
    md = fmpy.read_model_description(str(tmp_path / "m.xml"), validate=False)
    comps = {n: ssp.Component(n, "m.fmu", None, i) for i, n in enumerate("ab")}
    comps["a"].connectors["k"] = ssp.Connector("k", "output", "Integer", None, 3)
    comps["b"].connectors["j"] = ssp.Connector("j", "input", "Integer", None, 4)
    comps["b"].parameters["gain"] = ssp.Parameter("gain", "Integer", 3, None, "p.ssv:2")
    structure = ssp.SystemStructure("s", tmp_path / "s.ssd", comps,
                                    [ssp.Connection(("a", "k"), ("b", "j"), factor, 0.0, 7)], {})
    if refused:
        with pytest.raises(ssp.SystemStructureError, match=r"^\S*s\.ssd:7: connection a\.k -> "
                           r"b\.j: a linear transformation applies to Real connections only$"):
            ssp.check(structure, {"a": md, "b": md})
        return
    ssp.check(structure, {"a": md, "b": md})
    gain = structure.components["b"].parameters["gain"].value
    assert gain == 3.0 and isinstance(gain, float)


def test_suppressed_unit_conversion_applies_the_transformation_alone():
    """suppressUnitConversion="true": the transformation replaces the conversion (SSP 1.0)."""
    f, o = ssp.connection_factor(*_connection_between("rad", "deg", 2.0, 1.0, suppress=True))
    assert (f, o) == (2.0, 1.0)


def test_suppress_unit_conversion_is_read_and_lets_unlike_units_connect(tmp_path, built):
    """A connection from an output in m to an input in N is refused unless it suppresses the
    conversion (then only its transformation applies)."""
    connect = ('startElement="tether" startConnector="ground_force" '
               'endElement="controller" endConnector="ground_force"')
    unlike = connect.replace('"tether" startConnector="ground_force"',
                             '"winch" startConnector="reeled_out"')
    with pytest.raises(ssp.SystemStructureError, match=r"connection winch\.reeled_out -> "
                       r"controller\.ground_force: unit 'm' cannot be converted to 'N'"):
        _check(_mutated(tmp_path / "a", lambda t: t.replace(connect, unlike)))
    path = _mutated(tmp_path / "b", lambda t: t.replace(
        connect, unlike + ' suppressUnitConversion="true"'))
    _check(path)
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        c = next(c for c in s.connections if c.end == ("controller", "ground_force"))
        assert c.suppress_unit_conversion


def test_a_binding_prefix_is_prepended_to_the_parameter_names(tmp_path, built):
    """SSP 1.0: a system-level binding of a component's bare-named .ssv with prefix "winch."
    gives the same parameters as the component's own binding."""
    own = '''        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="parameters/winch.ssv"/>
        </ssd:ParameterBindings>
'''

    def move(t: str) -> str:
        assert own in t
        return t.replace(own, "").replace(
            '<ssd:System name="awes">\n', '<ssd:System name="awes">\n    <ssd:ParameterBindings>'
            '<ssd:ParameterBinding source="parameters/winch.ssv" prefix="winch."/>'
            '</ssd:ParameterBindings>\n', 1)

    values = []
    for path in (SSP_SOURCE / "SystemStructure.ssd", _mutated(tmp_path, move)):
        with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
            values.append({k: p.value for k, p in s.components["winch"].parameters.items()})
    assert values[0] and values[1] == values[0]


def test_a_system_level_value_overrides_the_components_own(tmp_path, built):
    """The system's binding is the outer one: a value it gives winch.tau (an inline set with
    prefix "winch.") replaces the one of the winch's own winch.ssv; the others stay."""
    inline = ('<ssd:ParameterBindings><ssd:ParameterBinding prefix="winch."><ssd:ParameterValues>'
              '<ssv:ParameterSet version="1.0" name="outer"><ssv:Parameters>'
              '<ssv:Parameter name="tau"><ssv:Real value="0.7"/></ssv:Parameter>'
              '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
              '</ssd:ParameterBinding></ssd:ParameterBindings>')
    path = _mutated(tmp_path, lambda t: t.replace(
        '<ssd:System name="awes">\n', f'<ssd:System name="awes">\n    {inline}\n', 1))
    with ssp.read(SSP_SOURCE / "SystemStructure.ssd", fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        own = {k: p.value for k, p in s.components["winch"].parameters.items()}
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        outer = {k: p.value for k, p in s.components["winch"].parameters.items()}
    assert own["tau"] != 0.7 and outer == {**own, "tau": 0.7}


VENDOR_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
                  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
                  version="1.0" name="vendor">
  <ssv:Parameters>
    <ssv:Parameter name="T_lag"><ssv:Real value="160" unit="ms"/></ssv:Parameter>
    <ssv:Parameter name="v0"><ssv:Real value="1.0" unit="m/s"/></ssv:Parameter>
  </ssv:Parameters>
  <ssv:Units><ssc:Unit name="ms"><ssc:BaseUnit s="1" factor="0.001"/></ssc:Unit></ssv:Units>
</ssv:ParameterSet>
"""
SSM = ('<?xml version="1.0" encoding="UTF-8"?>\n'
       '<ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"'
       ' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">\n'
       '{entries}\n</ssm:ParameterMapping>\n')
WINCH_BINDING = '<ssd:ParameterBinding source="parameters/winch.ssv"/>'


def _vendor_winch(tmp_path: Path, entries: str, inline: bool = False) -> Path:
    """The nominal system with the winch's values from a vendor's set (T_lag in ms, v0) under
    a parameter mapping of ``entries``: in parameters/vendor.ssm, or inline in the .ssd."""
    def edit(t: str) -> str:
        assert WINCH_BINDING in t
        mapping = (SSM.format(entries=entries).split("\n", 1)[1] if inline else "")
        return t.replace(WINCH_BINDING, (
            '<ssd:ParameterBinding source="parameters/vendor.ssv">'
            + (f"<ssd:ParameterMapping>{mapping}</ssd:ParameterMapping>" if inline else
               '<ssd:ParameterMapping source="parameters/vendor.ssm"/>')
            + "</ssd:ParameterBinding>"))

    path = _mutated(tmp_path, edit)
    (path.parent / "parameters" / "vendor.ssv").write_text(VENDOR_SSV)
    (path.parent / "parameters" / "vendor.ssm").write_text(SSM.format(entries=entries))
    return path


def _winch_values(path: Path) -> dict[str, tuple[float, str]]:
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        ssp.check(s, {n: fmpy.read_model_description(str(c.path))
                      for n, c in s.components.items()})
        return {k: (p.value, p.where) for k, p in s.components["winch"].parameters.items()}


@pytest.mark.parametrize("inline", [False, True])
def test_a_parameter_mapping_renames_converts_and_transforms(tmp_path, built, inline):
    """SSP's parameter mapping (.ssm file or inline): T_lag = 160 ms reaches winch.tau as
    0.16 s (unit conversion), v0 = 1 m/s reaches initial_speed as 0.5 v0 + 0.25 = 0.75 m/s
    (the conversion, then the LinearTransformation), and neither is applied under its own name
    (the winch has no such variables); each value names its file and its mapping entry. With
    suppressUnitConversion the transformation alone acts: 160 * 0.001 = 0.16 s. A bundle of
    the system keeps the mapping, and a run's winch starts at 0.75 m/s."""
    from orchestrator.results import load_results
    from orchestrator.simulation import RunOptions, simulate

    entries = ('<ssm:MappingEntry source="T_lag" target="tau"/>'
               '<ssm:MappingEntry source="v0" target="initial_speed">'
               '<ssc:LinearTransformation factor="0.5" offset="0.25"/></ssm:MappingEntry>')
    path = _vendor_winch(tmp_path / "a", entries, inline)
    values = _winch_values(path)
    assert set(values) == {"tau", "initial_speed"}
    assert values["tau"][0] == pytest.approx(0.16, rel=1e-12)
    assert values["initial_speed"][0] == pytest.approx(0.75, rel=1e-12)
    mapped_by = r"SystemStructure\.ssd:\d+" if inline else r"parameters/vendor\.ssm:\d+"
    assert re.fullmatch(rf".*parameters/vendor\.ssv:6 \(mapped by .*{mapped_by}\)",
                        values["tau"][1]), values["tau"][1]
    suppressed = _vendor_winch(tmp_path / "b", (
        '<ssm:MappingEntry source="T_lag" target="tau" suppressUnitConversion="true">'
        '<ssc:LinearTransformation factor="0.001"/></ssm:MappingEntry>'
        '<ssm:MappingEntry source="v0" target="initial_speed"/>'))
    assert _winch_values(suppressed)["tau"][0] == pytest.approx(0.16, rel=1e-12)
    if inline:
        return
    bundled = tmp_path / "bundle.ssp"
    bundled.write_bytes(ssp.bundle(path, [BUILD_DIR / "fmus"]))
    assert {k: v for k, (v, _) in _winch_values(bundled).items()} == {
        k: v for k, (v, _) in values.items()}
    run = simulate(RunOptions(structure=str(path), stop_time=0.05, plots=False,
                              progress=False, out_dir=str(tmp_path / "run")))
    assert run.summary["status"] == "completed"
    speed = load_results(tmp_path / "run" / "results.csv")["winch.speed"]
    assert speed[0] == pytest.approx(0.75, rel=1e-12)


@pytest.mark.parametrize("entries, message", [
    ('<ssm:MappingEntry source="T_lagg" target="tau"/>',
     r"vendor\.ssm:\d+: mapping entry source 'T_lagg' is not a parameter of the binding at "
     r".*SystemStructure\.ssd:\d+"),
    ('<ssm:MappingEntry source="T_lag" target="tau"/><ssm:MappingEntry source="v0" target="tau"/>',
     r"vendor\.ssm:4: target 'tau' is mapped twice \(also at .*vendor\.ssm:3\)"),
    ('<ssm:MappingEntry source="T_lag" target="v0"/>',
     r"vendor\.ssm:3: target 'v0' is also a parameter of the set under its own name "
     r"\(.*vendor\.ssv:7\)"),
    ('<ssm:MappingEntry source="T_lag" target="tau_s"/>'
     '<ssm:MappingEntry source="v0" target="initial_speed"/>',
     r"vendor\.ssv:6 \(mapped by .*vendor\.ssm:3\): parameter 'winch\.tau_s': no such variable"),
    ('<ssm:MappingEntry source="T_lag" target="tau"><ssc:BooleanMappingTransformation>'
     '<ssc:MapEntry source="true" target="false"/></ssc:BooleanMappingTransformation>'
     '</ssm:MappingEntry>',
     r"vendor\.ssm:3: mapping entry 'T_lag': only linear transformations are supported"),
    ('<ssm:MappingEntry source="T_lag" target="tau" bogus="1"/>',
     r"vendor\.ssm:3: schema violation: .*bogus"),
])
def test_a_bad_parameter_mapping_names_the_entry(tmp_path, built, entries, message):
    """Mapping errors are one line naming the mapping file and entry (and the value's file)."""
    path = _vendor_winch(tmp_path, entries.replace("/><", "/>\n<"))
    with pytest.raises(ssp.SystemStructureError) as err:
        _winch_values(path)
    assert "\n" not in str(err.value)
    assert re.search(message, str(err.value)), str(err.value)


def test_a_linear_transformation_is_refused_on_an_integer_parameter(tmp_path, built):
    """A mapping's LinearTransformation onto tether.substeps (Integer): refused, naming it."""
    binding = '<ssd:ParameterBinding source="parameters/tether.ssv"/>'
    path = _mutated(tmp_path, lambda t: t.replace(binding, (
        '<ssd:ParameterBinding source="parameters/tether.ssv"><ssd:ParameterMapping>'
        + SSM.format(entries='<ssm:MappingEntry source="substeps" target="substeps">'
                     '<ssc:LinearTransformation factor="2"/></ssm:MappingEntry>'
                     ).split("\n", 1)[1] + "</ssd:ParameterMapping></ssd:ParameterBinding>")))
    with pytest.raises(ssp.SystemStructureError,
                       match=r"parameter 'tether\.substeps': a linear transformation applies to "
                             r"Real parameters only \(the FMU's variable is Integer\)"):
        _check(path)


@pytest.mark.parametrize("raw, value", [("true", True), ("1", True), ("false", False),
                                        ("0", False)])
def test_a_boolean_parameter_value_may_be_written_as_a_number(tmp_path, built, raw, value):
    """XML Schema's boolean (SSP 1.0 ssv:Boolean) is true, false, 1 or 0."""
    ssv = '<ssv:Parameter name="aftc_enabled"><ssv:Boolean value="{}"/></ssv:Parameter>'
    path = _mutated(tmp_path, lambda t: t)
    file = path.parent / "parameters" / "controller.ssv"
    text = re.sub(r'<ssv:Parameter name="aftc_enabled"[^>]*>.*?</ssv:Parameter>', ssv.format(raw),
                  file.read_text(), flags=re.S)
    assert ssv.format(raw) in text
    file.write_text(text)
    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        assert s.components["controller"].parameters["aftc_enabled"].value is value


def test_a_stop_time_equal_to_the_start_time_is_refused(tmp_path, built):
    """A DefaultExperiment that ends where it starts has nothing to run: file, line, both."""
    path = _mutated(tmp_path, lambda t: t.replace('startTime="0" stopTime="70"',
                                                  'startTime="70" stopTime="70"'))
    with pytest.raises(ssp.SystemStructureError, match=r"SystemStructure\.ssd:\d+: "
                       r"DefaultExperiment stopTime 70 is not after startTime 70$"):
        ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"])


@pytest.mark.parametrize("value, src, dst, converted", [
    (20.0, "degC", "K", 293.15), (300.0, "K", "degC", 26.85), (1.0, "rad", "deg", 57.2957795),
    (-90.0, "deg", "rad", -math.pi / 2)])
def test_a_value_with_a_unit_is_converted_through_si(value, src, dst, converted):
    """ssp.convert (values of parameters and scenario events given in another unit): SI =
    factor x + offset of the source unit, then back through the target's factor and offset."""
    _, _, units = _connection_between("rad", "deg", 1.0, 0.0)
    assert ssp.convert(value, src, dst, units, "test") == pytest.approx(converted, rel=1e-9)


def test_a_value_bound_to_a_connected_input_is_refused(tmp_path, built):
    """A parameter set that gives a connected input a value names its file, line and source."""
    path = _mutated(tmp_path, lambda t: t)
    ssv = path.parent / "parameters" / "winch.ssv"
    ssv.write_text(ssv.read_text().replace(
        "</ssv:Parameters>", '  <ssv:Parameter name="speed_ref"><ssv:Real value="1"/>'
        "</ssv:Parameter>\n  </ssv:Parameters>"))
    with pytest.raises(ssp.SystemStructureError, match=r"winch\.ssv:\d+: winch\.speed_ref is a "
                       r"connected input \(from controller\.reel_speed_ref\)"):
        _check(path)


def test_a_run_of_a_structure_ends_at_its_stop_time(tmp_path, built):
    """A structure's DefaultExperiment stopTime is the run's end when --stop-time is not given;
    the default fault (35 s, no angle given) falls after it, so the run has none; nor has a run
    that starts after it."""
    from orchestrator.simulation import simulate

    path = _mutated(tmp_path, lambda t: t.replace('stopTime="70"', 'stopTime="0.5"'))
    r = simulate(structure=str(path), keep_files=False, plots=False, progress=False)
    assert r.summary["sim_time_s"] == pytest.approx(0.5) and r.results["time"][-1] == 0.5
    assert r.summary["fault"] is None and r.summary["status"] == "completed"
    # a structure whose run starts after the default fault time has none either (it was refused:
    # "the default --fault-time 35: must be at or after the start")
    later = _mutated(tmp_path / "later", lambda t: t.replace('startTime="0" stopTime="70"',
                                                             'startTime="40" stopTime="40.5"'))
    r = simulate(structure=str(later), keep_files=False, plots=False, progress=False)
    assert r.results["time"][0] == 40.0 and r.results["time"][-1] == 40.5
    assert r.summary["fault"] is None and r.summary["status"] == "completed"


def _resolved(path: Path) -> dict[tuple[str, str], tuple]:
    """(component, parameter) -> (value in the FMU's unit, unit, file name, line)."""
    from orchestrator.master import read_description

    with ssp.read(path, fmu_dirs=[BUILD_DIR / "fmus"]) as s:
        ssp.check(s, {n: read_description(c.path) for n, c in s.components.items()})
        return {(c, k): (p.value, p.unit, Path(p.origin.rsplit(":", 1)[0]).name,
                         p.origin.rsplit(":", 1)[1])
                for c, comp in s.components.items() for k, p in comp.parameters.items()}


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_archive_has_every_value_in_its_fmus_unit(built, variant):
    """A tool that reads a parameter's value and not its unit (libcosim) gets the right number
    from the built archive: every Real written with a unit is in its FMU variable's unit there,
    converted from the source's deg and rpm to the same bits this master converts them to, and
    on the same line of the same file as in ssp/parameters (so a message naming it points at
    the source)."""
    from orchestrator.master import read_description

    archive, source = _resolved(built[f"ssp:{variant}"]), _resolved(SSP_SOURCE / f"{variant}.ssd")
    renamed = {f"{variant}.ssd": "SystemStructure.ssd"}  # the archive's name for its structure
    assert archive == {k: (*v[:2], renamed.get(v[2], v[2]), v[3]) for k, v in source.items()}
    converted = 0
    with zipfile.ZipFile(built[f"ssp:{variant}"]) as zf, ssp.read(built[f"ssp:{variant}"]) as s:
        sets = {b: re.findall(r'<ssv:Parameter name="(\w+)"[^>]*><ssv:Real value="[^"]+" '
                              r'unit="([^"]+)"', zf.read(b).decode())
                for b in re.findall(r'ParameterBinding source="([^"]+)"',
                                    zf.read("SystemStructure.ssd").decode())}
        for name, comp in s.components.items():
            units = {v.name: v.unit for v in read_description(comp.path).modelVariables}
            for b, written in sets.items():
                for par, unit in written:
                    if (name, par) in archive and Path(b).name == archive[(name, par)][2]:
                        assert unit == units[par], (name, par)
                        converted += unit in ("rad", "rad/s")
    assert converted >= 12  # the deg, deg/s and rpm values of the source


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_unit_an_archived_parameter_set_uses_is_defined_in_it(built, variant):
    """SSP 1.0: a value's unit references a unit definition in the Units of its own file. The
    archive writes rad and rad/s where the source wrote deg and rpm (and the source leaves SI
    units such as kg to the FMUs); every unit of an archived .ssv is defined there, as its FMU
    variable defines it, and the file still validates."""
    from lxml import etree

    with zipfile.ZipFile(built[f"ssp:{variant}"]) as zf:
        sets = [n for n in zf.namelist() if n.endswith(".ssv")]
        assert sets
        for name in sets:
            root = etree.fromstring(zf.read(name))
            defined = {u.get("name"): u for u in root.iterfind("ssv:Units/ssc:Unit", ssp.NS)}
            used = {r.get("unit") for r in root.iterfind(".//ssv:Real", ssp.NS)} - {None}
            assert used <= set(defined), (name, sorted(used - set(defined)))
            assert ssp._schema("SystemStructureParameterValues.xsd").validate(root), name
        controller = etree.fromstring(zf.read("parameters/controller.ssv"))
    rad_s = controller.find("ssv:Units/ssc:Unit[@name='rad/s']/ssc:BaseUnit", ssp.NS)
    assert dict(rad_s.attrib) == {"rad": "1", "s": "-1"}


def test_every_unit_a_source_file_uses_is_defined_in_it_as_the_fmus_define_it(built):
    """SSP 1.0: a connector's or a parameter value's unit references a unit definition in the
    Units of its own file (.ssd or .ssv); every source file of ssp/ defines each unit it uses,
    with the exponents, factor and offset of the FMUs' definition of that name."""
    from lxml import etree

    from orchestrator.build import SSP_SOURCE
    from orchestrator.master import read_description

    fmu = {}
    for key, path in built.items():
        if key.startswith("fmu:"):
            fmu.update(ssp.fmu_units(read_description(path)))
    files = sorted(SSP_SOURCE.glob("*.ssd")) + sorted(SSP_SOURCE.glob("parameters/*.ssv"))
    assert len(files) >= 8
    for path in files:
        root = etree.parse(str(path)).getroot()
        defined = {u.get("name"): ssp.unit_from_element(u)
                   for u in root.iterfind(".//ssc:Unit", ssp.NS)}
        used = {e.get("unit") for e in root.iter() if e.get("unit")}
        assert used <= set(defined), (path.name, sorted(used - set(defined)))
        for name in used:
            assert name not in fmu or defined[name] == fmu[name], (path.name, name)


def test_the_archive_runs_in_libcosim_as_in_this_masters_jacobi(built):
    """libcosim (DNV / Open Simulation Platform), an FMI master that shares no code with this
    one, runs build/ssp/SystemStructure.ssp with its own SSP loader and fixed-step algorithm.
    That algorithm steps every FMU from the values of the last communication point, as Jacobi
    does: over 3 s of the fault-free system it agrees with this master's Jacobi run to
    round-off, and differs from its Gauss-Seidel run by far more."""
    import json
    import subprocess
    import sys

    pytest.importorskip("libcosimpy")
    from orchestrator import simulate

    columns = ["aircraft.x", "aircraft.y", "aircraft.z", "aircraft.r", "tether.ground_force",
               "winch.speed", "controller.rudder_cmd"]
    archive = built["ssp:SystemStructure"]
    proc = subprocess.run([sys.executable, str(Path(__file__).parent / "fixtures" /
                                               "libcosim_run.py"), str(archive), "0.01", "3",
                           *columns], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(proc.stdout)
    assert len(rows) == 300 and rows[-1]["time"] == pytest.approx(3.0)
    ours = {a: simulate(structure=str(archive), algorithm=a, fault="none", stop_time=3.0,
                        plots=False, progress=False, keep_files=False).results
            for a in ("jacobi", "gauss-seidel")}
    for c in columns:
        theirs = np.array([r[c] for r in rows])
        jacobi, gauss_seidel = ours["jacobi"][c][1:], ours["gauss-seidel"][c][1:]
        scale = max(1.0, float(np.abs(jacobi).max()))
        assert np.abs(theirs - jacobi).max() <= 1e-9 * scale, c
        if c == "tether.ground_force":
            assert np.abs(theirs - gauss_seidel).max() > 1e-3 * scale
