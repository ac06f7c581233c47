"""Every FMU: a valid FMI 2.0 co-simulation FMU that simulates on its own under fmpy."""

from __future__ import annotations

import inspect
import math
import os
import re
import subprocess
import sys

import fmpy
import numpy as np
import pytest

from orchestrator import build
from orchestrator.master import Slave

NAMES = [s.name for s in build.FMUS]


def _initialize(fmu: fmpy.fmi2.FMU2Slave) -> None:
    """setupExperiment at 0 s, then through initialization mode with the values set so far."""
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_reports_no_problem(built, name):
    """`fmpy validate` (the CLI) finds no problem in the model description."""
    out = subprocess.run([sys.executable, "-m", "fmpy.command_line", "validate",
                          str(built[f"fmu:{name}"])], capture_output=True, text=True)
    if out.returncode != 0 and "No module named" in out.stderr:
        out = subprocess.run(["fmpy", "validate", str(built[f"fmu:{name}"])],
                             capture_output=True, text=True)
    assert "No problems found" in out.stdout, out.stdout + out.stderr


@pytest.mark.parametrize("name", NAMES)
def test_variables_carry_units_descriptions_and_initial_unknowns(built, name):
    """Every Real has a declared unit, every variable a description, every output is an
    initial unknown, and parameters are fixed or tunable."""
    md = fmpy.read_model_description(str(built[f"fmu:{name}"]))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
        if v.causality == "parameter":
            assert v.variability in ("fixed", "tunable"), v.name
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert outputs and {u.variable.name for u in md.initialUnknowns} == outputs


@pytest.mark.parametrize("name", NAMES)
def test_outputs_declare_no_direct_feedthrough(built, name: str) -> None:
    """Outputs change only in doStep: each ModelStructure/Outputs/Unknown says so with
    dependencies="" (FMI 2.0, 2.2.8: no attribute means it depends on every input), while the
    InitialUnknowns leave it out (in initialization mode they follow every known)."""
    import zipfile
    from xml.etree import ElementTree

    with zipfile.ZipFile(built[f"fmu:{name}"]) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    outputs = root.findall("ModelStructure/Outputs/Unknown")
    assert outputs and all(u.get("dependencies") == "" for u in outputs)
    assert all("dependencies" not in u.attrib
               for u in root.findall("ModelStructure/InitialUnknowns/Unknown"))


def test_parameter_ranges_are_in_the_model_description(built):
    """Bounded parameters carry min/max (inclusive, FMI 2.0 2.2.7); every start value is inside."""
    bounded = {}
    for name in NAMES:
        for v in fmpy.read_model_description(str(built[f"fmu:{name}"])).modelVariables:
            if v.min is not None or v.max is not None:
                bounded[f"{name}.{v.name}"] = (v.min, v.max)
                start = float(v.start)
                assert v.min is None or start >= float(v.min), v.name
                assert v.max is None or start <= float(v.max), v.name
    assert bounded["tether.n_nodes"] == ("1", None)
    assert bounded["aircraft.mass"] == ("0", None)
    assert bounded["wind.turbulence"] == ("0", "1")
    assert float(bounded["controller.elevation"][1]) == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("name", NAMES)
def test_start_values_are_the_values_the_fmu_has(built, name):
    """Every start value of the model description is the value the FMU has after
    fmi2Instantiate, bit for bit (a master that sets every start value, as many do, runs the
    FMU as one that sets none), and a Real bound reads back as the bound the FMU checks.
    pythonfmu writes Reals with 16 significant digits, which do not round-trip every double:
    controller.omega_min read 104.7197551196598 for 104.71975511965977 rad/s."""
    fmu, _, refs = _instance(built, name, {}, "starts")
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        get = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean,
               "String": fmu.getString}
        parse = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1"),
                 "String": str.encode}
        md = fmpy.read_model_description(str(built[f"fmu:{name}"]))
        for v in md.modelVariables:
            if v.start is not None:
                value = get[v.type]([refs[v.name]])[0]
                assert parse[v.type](v.start) == value, (v.name, v.start, value)
    finally:
        fmu.freeInstance()
    if name == "controller":
        elevation = next(v for v in md.modelVariables if v.name == "elevation")
        assert float(elevation.max) == math.pi / 2  # the FMU accepts pi/2, and no more


def test_what_fmi_cannot_say_of_a_range_is_in_the_vendor_annotations(built):
    """A min="0" that excludes 0 and a String's choices are named in the model description's
    VendorAnnotations (FMI 2.0 section 2.2.6): the master reads them, inspect shows them."""
    from orchestrator import ssp
    from orchestrator.inspect import _range
    from orchestrator.master import read_description

    md = read_description(built["fmu:controller"])
    v = {x.name: x for x in md.modelVariables}
    assert ssp.above_zero(v["period"]) and not ssp.above_zero(v["omega_min"])  # min 0 allowed
    assert ssp.choices(v["saturation_mode"]) == ("scaled", "offset")
    assert (_range(v["period"]), _range(v["omega_min"])) == ("> 0", ">= 0")
    wind = {x.name: x for x in read_description(built["fmu:wind"]).modelVariables}
    assert _range(wind["turbulence"]) == "[0, 1]"  # both bounds inclusive
    assert ssp.out_of_range(v["period"], 0.0) == "0 s: period must be above 0"
    assert ssp.out_of_range(v["period"], 1e-3) == ""
    assert ssp.out_of_range(v["saturation_mode"], "bogus") == "'bogus' is not one of scaled, offset"
    assert ssp.out_of_range(v["saturation_mode"], "offset") == ""
    winch = read_description(built["fmu:winch"])
    assert [x.name for x in winch.modelVariables if ssp.above_zero(x)] == ["tau"]
    plain = fmpy.read_model_description(str(built["fmu:winch"]))  # not read by the master
    assert not any(ssp.above_zero(x) for x in plain.modelVariables)


def test_an_fmu_rejects_an_out_of_range_parameter_in_any_tool(built, tmp_path):
    """Plain fmpy (not our master) setting aircraft.mass = 0: enterInitializationMode fails and
    the FMU's log names the variable. In a subprocess: pythonfmu 0.7 cannot free an instance
    after a fatal error without crashing the host (so fmpy's extraction stays: in tmp_path)."""
    script = (
        "import fmpy\n"
        "log = []\n"
        "try:\n"
        f"    fmpy.simulate_fmu({str(built['fmu:aircraft'])!r}, stop_time=0.1,\n"
        "        start_values={'mass': 0.0}, fmi_type='CoSimulation', debug_logging=True,\n"
        "        logger=lambda *a: log.append(a[-1].decode()))\n"
        "except Exception as err:\n"
        "    print('FAILED', err, log[-1], flush=True)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "TMPDIR": str(tmp_path)})
    assert "FAILED fmi2EnterInitializationMode" in out.stdout, out.stdout + out.stderr
    assert "mass = 0 kg: must be above 0" in out.stdout


def test_the_fmus_run_where_the_project_cannot_be_imported(built, tmp_path):
    """What another tool has: each FMU runs 1 s under plain fmpy in a process where importing
    the project's packages (fmus, orchestrator) fails, from another folder, so the FMUs carry
    every piece of their code and data themselves."""
    fmus = [str(built[f"fmu:{n}"]) for n in NAMES]
    script = (
        "import importlib.abc, sys\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] in ('fmus', 'orchestrator'):\n"
        "            raise ImportError('the FMU imported ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import fmpy\n"
        f"for fmu in {fmus!r}:\n"
        "    res = fmpy.simulate_fmu(fmu, stop_time=1.0, step_size=0.01,\n"
        "                            fmi_type='CoSimulation')\n"
        "    print(fmu.rsplit('/', 1)[-1], len(res), flush=True)\n"
        "import os\n"
        "os._exit(0)\n")  # as orchestrator.cli.exit_now: no teardown (pythonfmu issue #228)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path, env={**os.environ, "TMPDIR": str(tmp_path)})
    assert out.returncode == 0, out.stdout + out.stderr
    lines = [ln.split() for ln in out.stdout.splitlines()]
    assert [ln[0] for ln in lines] == [f"{n}.fmu" for n in NAMES], out.stdout
    assert all(int(ln[1]) > 100 for ln in lines), out.stdout  # 1 s of output points


@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_documents_itself_for_other_tools(built, name):
    """documentation/index.html (FMI 2.0 section 2.3): the docstring of the FMU's module, the
    shared physics it imports, and a row for every variable of its model description."""
    import ast
    import html
    import zipfile

    fmu = built[f"fmu:{name}"]
    with zipfile.ZipFile(fmu) as zf:
        page = zf.read("documentation/index.html").decode()
    md = fmpy.read_model_description(str(fmu))
    for v in md.modelVariables:
        assert f"<tr><td>{html.escape(v.name)}</td><td>{v.causality}</td>" in page, v.name
    source = build.FMU_SOURCE / name / "fmu.py"
    first = ast.get_docstring(ast.parse(source.read_text())).splitlines()[0]
    assert html.escape(first) in page
    if name in ("aircraft", "controller"):
        assert "<h2>common/rotor.py</h2>" in page and "<h2>aero_default.md</h2>" in page
    assert "Python 3.11" in page and "numpy" in page
    assert "fmi2SerializeFMUstate" in page and "a source you trust" in page


@pytest.mark.parametrize("name", NAMES)
def test_the_documented_range_excludes_zero_where_the_fmu_does(built, name):
    """The variable table's min says '0 (excluded)' for a parameter that must be above 0
    (min="0" and VendorAnnotations aboveZero), as the FMU refuses 0 there; every other cell is
    the model description's attribute as written."""
    import html
    import zipfile
    from html.parser import HTMLParser

    from orchestrator import ssp
    from orchestrator.master import read_description

    class Table(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.rows: list[list[str]] = []
            self.cell = False

        def handle_starttag(self, tag: str, attrs: list) -> None:
            if tag == "tr":
                self.rows.append([])
            elif tag == "td":
                self.rows[-1].append("")
            self.cell = tag == "td"

        def handle_endtag(self, tag: str) -> None:
            self.cell = False

        def handle_data(self, data: str) -> None:
            if self.cell:
                self.rows[-1][-1] += data

    fmu = built[f"fmu:{name}"]
    with zipfile.ZipFile(fmu) as zf:
        page = zf.read("documentation/index.html").decode()
    table = Table()
    table.feed(page)
    rows = {r[0]: r for r in table.rows if r}
    md = read_description(fmu)
    assert any(ssp.above_zero(v) for v in md.modelVariables)
    for v in md.modelVariables:
        low = "" if v.min is None else f"{v.min} (excluded)" if ssp.above_zero(v) else v.min
        assert rows[v.name] == [v.name, v.causality, v.variability, v.type, v.unit or "",
                                v.start or "", low, v.max or "", v.description or ""], v.name
    assert "must be above it" in html.unescape(page)


@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_simulates_alone(built, name):
    """fmpy.simulate_fmu runs each FMU for 2 s with its default inputs and parameters."""
    res = fmpy.simulate_fmu(str(built[f"fmu:{name}"]), stop_time=2.0, step_size=0.01,
                            output_interval=0.01, fmi_type="CoSimulation")
    assert len(res) >= 200
    for field in res.dtype.names:
        assert np.all(np.isfinite(res[field])), field


def test_aircraft_fmu_falls_at_g_without_aerodynamics(built):
    """Through the FMU interface: aerodynamics and rotors off, it falls at g."""
    res = fmpy.simulate_fmu(str(built["fmu:aircraft"]), stop_time=2.0, step_size=0.01,
                            output_interval=0.01, fmi_type="CoSimulation",
                            start_values={"aero_enabled": False, "rotors_enabled": False,
                                          "initial_u": 0.0, "initial_w": 0.0},
                            output=["z", "vz"])
    t = res["time"]
    assert np.allclose(res["vz"], 9.80665 * t, atol=1e-9)
    assert np.allclose(res["z"] - res["z"][0], 0.5 * 9.80665 * t**2, atol=1e-9)


def test_aircraft_fmu_wires_rates_step_and_stuck_rudder(built) -> None:
    """Through the FMU interface, aerodynamics and rotors off: the body-rate outputs are the
    initial p, q, r set (each on its own axis); one doStep of 0.05 s falls as free fall over
    0.05 s (vz = g h, dz = g h^2 / 2); a stuck rudder holds its angle against its command."""
    s = Slave("wired_aircraft", built["fmu:aircraft"])
    s.instantiate()
    try:
        for name, value in (("aero_enabled", False), ("rotors_enabled", False),
                            ("initial_u", 0.0), ("initial_w", 0.0), ("initial_p", 0.01),
                            ("initial_q", 0.02), ("initial_r", 0.03), ("rudder_cmd", -0.2),
                            ("rudder_stuck", True), ("rudder_stuck_angle", 0.1)):
            s.set_value(name, value)
        _initialize(s.fmu)
        assert [s.get_value(v) for v in "pqr"] == [0.01, 0.02, 0.03]
        z0 = s.get_value("z")
        s.fmu.doStep(0.0, 0.05)
        g = 9.80665
        assert s.get_value("vz") == pytest.approx(g * 0.05, abs=1e-12)
        assert s.get_value("z") - z0 == pytest.approx(0.5 * g * 0.05**2, abs=1e-12)
        assert s.get_value("rudder") == 0.1
    finally:
        s.close()


def test_controller_fmu_samples_at_its_period_and_refuses_a_longer_step(built) -> None:
    """period = 0.02 s under 0.01 s steps with a new tether force every step: the command is
    held between samples (it changes at 0, 0.02, 0.04 s only); a step longer than the period
    is discarded with a message naming both."""
    from fmpy.fmi1 import FMICallException

    s = Slave("sampled_controller", built["fmu:controller"])
    s.instantiate()
    try:
        s.set_value("period", 0.02)
        _initialize(s.fmu)
        refs = []
        for k in range(6):
            s.set_value("ground_force", 600.0 + 50.0 * k)
            s.fmu.doStep(0.01 * k, 0.01)
            refs.append(s.get_value("reel_speed_ref"))
        assert refs[0] == refs[1] != refs[2] == refs[3] != refs[4] == refs[5], refs
        with pytest.raises(FMICallException, match="discard"):
            s.fmu.doStep(0.06, 0.03)
        assert any("communication step 0.03 s exceeds the control period 0.02 s" in text
                   for _, _, text in s.messages), list(s.messages)
    finally:
        s.close()


def test_winch_fmu_step_response(built):
    """Through the FMU interface: 63.2 % of a speed step at tau_w = 0.16 s."""
    res = fmpy.simulate_fmu(str(built["fmu:winch"]), stop_time=1.0, step_size=0.01,
                            output_interval=0.01, fmi_type="CoSimulation",
                            start_values={"speed_ref": 2.0}, output=["speed"])
    i = int(np.argmin(np.abs(res["time"] - 0.16)))
    assert res["speed"][i] == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-9)


def test_a_tether_reeled_in_to_nothing_ends_the_run_with_a_message(built):
    """Below 1 m of tether the segments' stiffness (N_t+1) EA / l_t has no meaning (1 mm gave
    1e10 N, 0 m a ZeroDivisionError): the tether's doStep is discarded, naming the length."""
    from fmpy.fmi1 import FMICallException

    s = Slave("short_tether", built["fmu:tether"])
    s.instantiate()
    fmu, refs = s.fmu, {v.name: v.valueReference for v in s.md.modelVariables}
    fmu.setReal([refs["aircraft_x"], refs["aircraft_z"]], [100.0, -100.0])
    _initialize(fmu)
    length = fmu.getReal([refs["length"]])[0]
    fmu.doStep(0.0, 0.01)  # 1.5 m left: still a tether
    fmu.setReal([refs["reeled_out"]], [1.5 - length])
    fmu.doStep(0.01, 0.01)
    fmu.setReal([refs["reeled_out"]], [0.5 - length])
    with pytest.raises(FMICallException, match="discard"):
        fmu.doStep(0.02, 0.01)
    assert any("tether length 0.5 m at t = 0.030 s: reeled in below 1 m" in text
               for _, _, text in s.messages), list(s.messages)
    s.close()


@pytest.mark.parametrize("h", [0.0, -0.01])
def test_a_step_that_is_not_above_zero_is_refused(built, h):
    """FMI 2.0 (fmi2DoStep): communicationStepSize > 0. A step of 0 or below is not taken
    (the winch integrated backwards at -0.01 s): discarded, with a message naming it."""
    from fmpy.fmi1 import FMICallException

    s = Slave(f"step_{h}", built["fmu:winch"])
    s.instantiate()
    fmu, refs = s.fmu, {v.name: v.valueReference for v in s.md.modelVariables}
    _initialize(fmu)
    fmu.setReal([refs["speed_ref"]], [2.0])
    fmu.doStep(0.0, 0.01)
    speed = fmu.getReal([refs["speed"], refs["reeled_out"]])
    with pytest.raises(FMICallException, match="discard"):
        fmu.doStep(0.01, h)
    assert any(f"communication step {h!r} s at t = 0.01 s: must be above 0" in text
               for _, _, text in s.messages), list(s.messages)
    assert fmu.getReal([refs["speed"], refs["reeled_out"]]) == speed
    s.close()


def test_an_fmu_instantiates_again_and_again_in_one_process(built):
    """pythonfmu 0.7 over-releases the entry module's namespace at each fmi2Instantiate; the
    FMU compensates, so sequential and simultaneous instances keep working."""
    alive = []
    for k in range(6):
        s = Slave("winch", built["fmu:winch"])
        s.instantiate()
        _initialize(s.fmu)
        s.fmu.doStep(0.0, 0.01)
        if k % 2:
            s.close()
        else:
            alive.append(s)
    for s in alive:
        s.fmu.doStep(0.01, 0.01)
        s.close()


def test_variants_of_one_fmu_run_their_own_code_in_one_process(tmp_path, built, ideal_winch):
    """Two winch FMUs built from different code, loaded together, each run their own code
    (pythonfmu would share the first one's module if their names matched)."""
    spec = next(s for s in build.FMUS if s.name == "winch")
    original = build.build_fmu(spec, tmp_path / "original")
    speeds = {}
    slaves = [Slave("original", original), Slave("variant", ideal_winch)]
    try:
        for s in slaves:
            s.instantiate()
            _initialize(s.fmu)
            s.set_value("speed_ref", 1.0)
            s.fmu.doStep(0.0, 0.01)
            speeds[s.name] = s.get_value("speed")
    finally:
        for s in slaves:
            s.close()
    assert speeds["variant"] == pytest.approx(1.0)  # no lag: its own modified code
    assert speeds["original"] == pytest.approx(1.0 - math.exp(-0.01 / 0.16))


STATE_CASES = {  # a parameter off its default (it must travel in the state), driven inputs
    "wind": ({"seed": 7}, {}), "aircraft": ({"g": 9.0}, {"elevator_cmd": 0.05}),
    "tether": ({"n_nodes": 6}, {"reel_speed": 1.0}), "winch": ({"tau": 0.3}, {"speed_ref": 1.0}),
    "controller": ({"force_ref": 500.0}, {"ground_force": 800.0, "p": 0.2, "airspeed": 35.0})}


def drive_step(fmu, refs: dict, inputs: dict, k: int) -> None:
    """Step k of 0.01 s with each input at its value times 1 + 0.5 sin(0.1 k) (the subprocess
    below runs this same source)."""
    if inputs:
        fmu.setReal([refs[v] for v in inputs],
                    [v * (1.0 + 0.5 * math.sin(0.1 * k)) for v in inputs.values()])
    fmu.doStep(k * 0.01, 0.01)


def _instance(built, name: str, start: dict, label: str):
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(built[f"fmu:{name}"]))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(built[f"fmu:{name}"])),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=label)
    fmu.instantiate()
    refs = {v.name: v.valueReference for v in md.modelVariables}
    for var, value in start.items():
        (fmu.setInteger if isinstance(value, int) else fmu.setReal)([refs[var]], [value])
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    return fmu, outputs, refs


TUNED_INPUTS = {  # inputs under which every tunable parameter has something to act on
    "controller": {"ground_force": 800.0, "x": 211.4, "y": 67.8, "z": -116.9, "vx": -14.9,
                   "vy": -1.1, "vz": -26.2, "r": 0.32, "airspeed": 37.4, "alpha": 0.14}}
# (the reference run's flight state at 20 s: on the loop, rudder within its limit)


@pytest.mark.parametrize("name", NAMES)
def test_a_tunable_parameter_set_during_a_run_acts(built, name):
    """FMI 2.0 (variability tunable): a value set between two doSteps is the one the next steps
    use. Each tunable parameter, set to another value after 0.05 s, changes an output from
    then on, against an instance that keeps the start value (a scenario event or another
    tool's change is otherwise recorded as applied while the FMU computes as before)."""
    md = fmpy.read_model_description(str(built[f"fmu:{name}"]))
    tunable = [v for v in md.modelVariables if v.variability == "tunable" and v.type == "Real"]
    inputs = TUNED_INPUTS.get(name, {})
    assert tunable or name not in TUNED_INPUTS

    def run(change: tuple[str, float] | None) -> np.ndarray:
        fmu, outputs, refs = _instance(built, name, {}, "tuned")
        try:
            _initialize(fmu)
            rows = []
            for k in range(20):
                if change is not None and k == 5:
                    fmu.setReal([refs[change[0]]], [change[1]])
                drive_step(fmu, refs, inputs, k)
                rows.append(fmu.getReal(outputs))
            fmu.terminate()
        finally:
            fmu.freeInstance()
        return np.array(rows)

    before = run(None)
    for v in tunable:
        start = float(v.start)
        after = run((v.name, 1.5 * start if start else 0.1))
        assert np.array_equal(after[:5], before[:5]), v.name
        assert np.abs(after[5:] - before[5:]).max() > 0.0, f"{name}.{v.name} set mid-run acts"


INITIAL_INPUTS = {"winch": {"speed_ref": 1.0}, "wind": {},
                  "aircraft": {"elevator_cmd": 0.05, "wind_x": 10.0, "rotor_1_cmd": 300.0},
                  "tether": {"aircraft_x": 200.0, "wind_x": 8.0}, **TUNED_INPUTS}


@pytest.mark.parametrize("name", NAMES)
def test_outputs_after_initialization_do_not_depend_on_reads_in_it(built, name):
    """The outputs a master reads after fmi2ExitInitializationMode (to set the inputs of the
    others before the first doStep) are those initialization mode showed for the final inputs,
    whether or not the master read any there (plain fmpy, three instances: one reads outputs
    before its inputs are set, one after, one never). The controller kept the outputs of its
    last read in initialization mode: its declared start values (0 m/s reel-out speed
    reference) for a master that does not read there, its commands for one that does."""
    md = fmpy.read_model_description(str(built[f"fmu:{name}"]))
    inputs = INITIAL_INPUTS[name]
    after, shown = {}, None
    for reads in ("before", "after", "never"):
        fmu, outputs, refs = _instance(built, name, {}, f"reads_{reads}")
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            if reads == "before":
                fmu.getReal(outputs)
            if inputs:
                fmu.setReal([refs[v] for v in inputs], list(inputs.values()))
            if reads == "after":
                shown = fmu.getReal(outputs)
            fmu.exitInitializationMode()
            after[reads] = fmu.getReal(outputs)
            fmu.doStep(0.0, 0.01)
            fmu.terminate()
        finally:
            fmu.freeInstance()
    names = [v.name for v in md.modelVariables if v.valueReference in outputs]
    for reads, values in after.items():
        differ = [n for n, a, b in zip(names, values, shown, strict=True) if a != b]
        assert not differ, f"{name}, read {reads} setting inputs in initialization: {differ}"


def test_what_can_be_set_when_follows_fmi(built):
    """FMI 2.0 (3.2.3, 4.2.4): outputs are never set; fixed parameters until initialization
    ends, in any order and out of range on the way (checked when it is entered); after it a
    fixed parameter is refused, as is a tunable one out of range, naming the variable, and a
    String outside its choices when initialization is entered. Each refusal is fatal for its
    instance (pythonfmu 0.7), which is then left alone."""
    from fmpy.fmi1 import FMICallException

    def fresh(name: str):
        s = Slave(f"sets_{name}", built[f"fmu:{name}"])  # keeps the FMU's log messages
        s.instantiate()
        return s, s.fmu, {v.name: v.valueReference for v in s.md.modelVariables}

    def refused(s: Slave, var: str, value: float) -> str:
        with pytest.raises(FMICallException):
            s.fmu.setReal([refs[var]], [value])
        return " ".join(text for _, _, text in s.messages)

    s, fmu, refs = fresh("winch")
    fmu.setReal([refs["tau"]], [-1.0])  # on the way to a valid value: not checked yet
    fmu.setReal([refs["tau"]], [0.3])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([refs["tau"]], [0.2])  # still in initialization
    fmu.exitInitializationMode()
    fmu.setReal([refs["speed_ref"]], [1.0])  # an input: any time
    fmu.doStep(0.0, 0.01)
    assert fmu.getReal([refs["speed"]])[0] == pytest.approx(1.0 - math.exp(-0.01 / 0.2))
    assert "tau is a fixed parameter: it can be set until initialization ends" in refused(
        s, "tau", 0.5)

    s, fmu, refs = fresh("winch")
    assert "speed is an output: it cannot be set" in refused(s, "speed", 5.0)

    s, fmu, refs = fresh("controller")
    _initialize(fmu)
    fmu.setReal([refs["force_ref"]], [650.0])  # tunable, in range
    fmu.doStep(0.0, 0.01)
    assert "force_ref = -5 N: must be at least 0" in refused(s, "force_ref", -5.0)

    s, fmu, refs = fresh("controller")  # a String's choices: when initialization is entered
    fmu.setString([refs["saturation_mode"]], ["bogus"])
    with pytest.raises(FMICallException):
        fmu.enterInitializationMode()
    assert "saturation_mode = 'bogus': must be one of scaled, offset" in " ".join(
        text for _, _, text in s.messages)


def test_each_fmu_saves_restores_and_serializes_its_state(built, tmp_path, ideal_winch):
    """FMI 2.0 2.1.8 under plain fmpy: a state taken after 0.5 s and set again (twice) repeats
    the next second bit for bit; serialized, it continues identically in a fresh instance of
    another process that was never initialized and has the default parameters. A state of
    another FMU is refused with a message naming both, and one of another build of the same
    FMU (a variant with other code, whose pickle would bring the first build's classes back)
    with a message naming both builds."""
    expected = {}
    for name, (params, inputs) in STATE_CASES.items():
        fmu, outputs, refs = _instance(built, name, params, "original")
        _initialize(fmu)
        for k in range(50):
            drive_step(fmu, refs, inputs, k)
        state = fmu.getFMUstate()
        (tmp_path / f"{name}.state").write_bytes(bytes(fmu.serializeFMUstate(state)))
        runs = []
        for _ in range(3):
            rows = []
            for k in range(50, 150):
                drive_step(fmu, refs, inputs, k)
                rows.append(fmu.getReal(outputs))
            runs.append(np.array(rows))
            fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
        fmu.terminate()
        fmu.freeInstance()
        assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2]), name
        assert np.ptp(runs[0], axis=0).max() > 0.0, name  # it moves: the check can fail
        expected[name] = runs[0]
    script = (
        "import math, fmpy, numpy as np\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        + inspect.getsource(drive_step) +
        f"folder = {str(tmp_path)!r}\n"
        f"fmus = {({n: str(built[f'fmu:{n}']) for n in STATE_CASES})!r}\n"
        f"inputs = {({n: c[1] for n, c in STATE_CASES.items()})!r}\n"
        "def instance(name):\n"
        "    md = fmpy.read_model_description(fmus[name])\n"
        "    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(fmus[name]),\n"
        "                    modelIdentifier=md.coSimulation.modelIdentifier,\n"
        "                    instanceName='copy')\n"
        "    fmu.instantiate()\n"
        "    refs = {v.name: v.valueReference for v in md.modelVariables}\n"
        "    return fmu, [v.valueReference for v in md.modelVariables\n"
        "                 if v.causality == 'output' and v.type == 'Real'], refs\n"
        "for name in fmus:\n"
        "    fmu, outputs, refs = instance(name)\n"
        "    blob = open(f'{folder}/{name}.state', 'rb').read()\n"
        "    state = fmu.deSerializeFMUstate(blob)\n"
        "    assert bytes(fmu.serializeFMUstate(state)) == blob  # serialized again as it came\n"
        "    fmu.setFMUstate(state)\n"
        "    rows = []\n"
        "    for k in range(50, 150):\n"
        "        drive_step(fmu, refs, inputs[name], k)\n"
        "        rows.append(fmu.getReal(outputs))\n"
        "    np.save(f'{folder}/{name}.npy', np.array(rows))\n"
        "    fmu.freeFMUstate(state)\n"
        "    fmu.terminate()\n"
        "    fmu.freeInstance()\n"
        "print('RESTORED', flush=True)\n"
        f"fmus['variant'] = {str(ideal_winch)!r}\n"
        "for other, blob in (('variant', 'winch'), ('wind', 'winch')):\n"
        "    md = fmpy.read_model_description(fmus[other])\n"
        "    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(fmus[other]),\n"
        "                    modelIdentifier=md.coSimulation.modelIdentifier,\n"
        "                    instanceName='other')\n"
        "    fmu.instantiate(loggingOn=True)  # fmpy prints the FMU's log messages\n"
        "    try:\n"
        "        fmu.setFMUstate(fmu.deSerializeFMUstate(open(f'{folder}/{blob}.state',\n"
        "                                                     'rb').read()))\n"
        "    except Exception as err:\n"
        "        print('REFUSED', err, flush=True)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path, env={**os.environ, "TMPDIR": str(tmp_path)})
    assert "RESTORED" in out.stdout, out.stdout + out.stderr
    for name, rows in expected.items():
        assert np.array_equal(np.load(tmp_path / f"{name}.npy"), rows), name
    assert "the serialized state is of a Winch FMU, not a Wind" in out.stdout, out.stdout
    assert out.stdout.count("REFUSED") == 2, out.stdout
    assert re.search(r"the serialized state is of another build of this FMU \(winch_\w+, "
                     r"this one is winch_\w+\)", out.stdout), out.stdout
