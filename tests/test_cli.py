"""The command line as a user meets it: help, short runs, one-line errors, inspect."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator import __version__
from orchestrator.observers import Observer
from orchestrator.simulation import simulate


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback_before_or_after_the_command(where):
    """--debug works where `run --help` lists it, after the command, as before it."""
    args = ["run", "--set", "nope.x=1"]
    out = cli("--debug", *args) if where == "before" else cli(*args, "--debug")
    assert out.returncode != 0
    assert "Traceback" in out.stderr and "UsageError: --set nope.x=1" in out.stderr
    assert "--debug" in cli("run", "--help").stdout
    assert "Traceback" not in cli(*args).stderr


def test_help_lists_the_commands_and_run_options():
    """--help of the program and of `run` name every command and the issue's options."""
    top = cli("--help")
    assert top.returncode == 0
    for command in ("build", "run", "inspect", "paper", "campaign"):
        assert command in top.stdout
    run = cli("run", "--help")
    for option in ("--variant", "--wind", "--turbulence", "--seed", "--stop-time", "--step",
                   "--fault", "--fault-time", "--fault-value", "--no-aftc", "--set",
                   "--scenario", "--out", "--no-plots", "--reference"):
        assert option in run.stdout


def test_a_study_whose_no_failure_run_timed_out_says_so_in_one_line(built, tmp_path):
    """paper --timeout 1: the no-failure run stops at the limit and the study ends with one
    line saying why, exit 1 (it named a RuntimeError and pointed at --debug)."""
    out = cli("paper", "--no-variants", "--timeout", "1", "--workers", "1", "--out",
              str(tmp_path / "p"))
    assert out.returncode == 1
    assert re.fullmatch(r"awes-cosim: error: the no-failure run did not fly: timed out: more "
                        r"than --timeout 1 s of wall-clock time( \(at t = [0-9.]+ s\))?",
                        out.stderr.strip().splitlines()[-1]), out.stderr


@pytest.mark.parametrize("command", ["paper", "campaign"])
def test_local_workers_and_a_cluster_are_one_or_the_other(tmp_path, command):
    """--workers N with --scheduler (or --scheduler-file) is refused: the workers are the
    cluster's (it was ignored)."""
    out = cli(command, "--workers", "3", "--scheduler", "tcp://127.0.0.1:1", "--out",
              str(tmp_path / "o"))
    assert out.returncode == 2
    assert "argument --scheduler: not allowed with argument --workers" in out.stderr


@pytest.mark.parametrize("command", ["run", "build", "paper", "campaign"])
def test_an_out_that_is_a_file_is_one_line(tmp_path, command):
    """--out naming a file: one line naming --out, exit 2, from every command that writes
    (campaign and paper said 'File exists' without naming the option)."""
    afile = tmp_path / "afile"
    afile.write_text("mine")
    out = cli(command, "--out", str(afile))
    assert (out.returncode, out.stderr.strip()) == (
        2, f"awes-cosim: error: --out {afile}: exists and is not a folder")
    assert afile.read_text() == "mine"


@pytest.mark.parametrize("command", [["build"], ["paper", "--no-variants", "--workers", "1"],
                                     ["campaign", "--runs", "1", "--workers", "1"]])
def test_an_out_that_cannot_be_made_is_one_line(built, command):
    """--out where no folder can be made: one line naming --out and the reason, exit 2, as
    from run (build, paper and campaign gave the bare OSError, without the option)."""
    out = cli(*command, "--out", "/proc/awes-cosim-test")
    assert (out.returncode, out.stderr.strip().splitlines()[-1]) == (
        2, "awes-cosim: error: --out /proc/awes-cosim-test: cannot make the folder (No such "
           "file or directory)")


@pytest.mark.parametrize("command", [["run", "--stop-time", "0.1"], ["build"],
                                     ["paper", "--no-variants", "--workers", "1"],
                                     ["campaign", "--runs", "1", "--workers", "1"]])
def test_an_out_folder_that_cannot_be_written_is_one_line_before_any_work(built, command):
    """--out an existing folder nothing can be written in (/sys: no permission, or read-only,
    also for root): one line naming --out, exit 2, before any run. paper flew the whole
    study and then failed on table.json; run named summary.json or trajectory.png, not --out
    (found with a read-only bind mount as --out)."""
    out = cli(*command, "--out", "/sys")
    assert out.returncode == 2, out.stderr
    assert re.fullmatch(r"awes-cosim: error: --out /sys: cannot write in the folder "
                        r"\((Permission denied|Read-only file system)\)",
                        out.stderr.strip().splitlines()[-1]), out.stderr
    assert "no-failure run" not in out.stdout  # the study did not start


@pytest.mark.parametrize("args, message", [
    (["--set", "nonsense"], "--set 'nonsense': expected component.parameter=value"),
    (["--set", "controller.nope=1"], "--set controller.nope=1: controller has no variable 'nope'"),
    (["--set", "aircraft.Mass=5"], "--set aircraft.Mass=5: aircraft has no variable 'Mass' (did "
     "you mean mass?)"),
    (["--set", "controller.k_c=abc"], "--set controller.k_c=abc: 'abc' is not a valid Real"),
    (["--set", "pilot.k_c=1"], "--set pilot.k_c=1: no component 'pilot'"),
    (["--variant", "bogus"], "--variant bogus: no such variant"),
    (["--variant", ""], "--variant : no such variant"),  # ran the default system, as unset
    (["--order", ""], "--order : no component ''"),  # ran the structure's order, as unset
    (["--scenario", "missing.toml"], "missing.toml: cannot read scenario"),
    (["missing.ssp"], "missing.ssp: no such file"),
    (["--set", "controller.elevator_trim=-4", "deg"],  # the shell split '-4 deg' in two
     "deg: no such file, taken as SSP_OR_SSD; a --set value with a space is one argument in "
     "quotes: --set 'controller.elevator_trim=-4 deg'"),
    (["--set", "controller.elevator_trim=-5m"], "unit 'm' cannot be converted to 'rad'"),
    (["--set", "controller.elevator_trim=-4grad"], "--set controller.elevator_trim=-4grad: unit "
     "'grad' is not defined (defined units convertible to rad: deg, rad)"),
    (["--set", "tether.n_nodes=0"],
     "--set tether.n_nodes=0: 0 is below the minimum of n_nodes, 1"),
    (["--set", "controller.elevation=100deg"],
     "1.74533 rad is above the maximum of elevation, 1.5708 rad"),
    (["--wind", "-5"], "--wind -5.0: -5 m/s is below the minimum of mean_speed, 0 m/s"),
    (["--turbulence", "2"], "--turbulence 2.0: 2 is above the maximum of turbulence, 1"),
    (["--step", "5"], "--step 5: must be above 0 and at most the simulated time, 0.1 s"),
    (["--set", "aircraft.wind_x=5"], "--set aircraft.wind_x=5: aircraft.wind_x is connected "
     "(from wind.wind_x) and set by the master at every step"),
    (["--fault-value", "90"], "--fault-value 90: the rudder cannot stick at 90 deg, beyond its "
     "travel aircraft.rudder_limit = 25 deg"),
    (["--set", "winch.tau=0"], "--set winch.tau=0: 0 s: tau must be above 0"),
    (["--set", "controller.saturation_mode=bogus"],
     "--set controller.saturation_mode=bogus: 'bogus' is not one of scaled, offset"),
    (["--out", "/proc/awes-cosim-test"],
     "--out /proc/awes-cosim-test: cannot make the folder (No such file or directory)"),
    (["--fault", "none", "--fault-time", "40"],
     "--fault-time 40: the run has no fault (--fault none)"),
    (["--fault-time", "5"], "--fault-time 5: the run ends at 0.1 s, before the fault at 5 s; "
     "give an earlier --fault-time or --fault none"),
    (["--set", "wind.mean_speed=10", "--wind", "12"],
     "--set wind.mean_speed=10: --wind 12.0 sets wind.mean_speed too; give one of them"),
    (["--set", "winch.tau=1", "--set", "winch.tau=2"],
     "--set winch.tau=2: --set winch.tau=1 sets winch.tau too; give one of them"),
    (["--no-aftc", "--set", "controller.aftc_enabled=true"],  # a flag: no "--no-aftc False"
     "--set controller.aftc_enabled=true: --no-aftc sets controller.aftc_enabled too; give one "
     "of them"),
    (["--step", "1e-9"], "--step 1e-09: 1e+08 communication steps for 0.1 s, more than 2e+06"),
    (["build/ssp/SystemStructure.ssp", "--variant", "no_aftc"],
     "--variant no_aftc: a structure file is given too (build/ssp/SystemStructure.ssp)"),
    (["build/ssp/no_aftc.ssp", "--variant", "SystemStructure"],
     "--variant SystemStructure: a structure file is given too (build/ssp/no_aftc.ssp)"),
    (["--order", "controller,tether,winch,plane,wind"], "--order controller,tether,winch,"
     "plane,wind: no component 'plane'; aircraft missing (name every component once: "
     "controller, tether, winch, aircraft, wind)"),
    (["--order", "wind, wind,controller,tether,winch,aircraft"], "--order wind,wind,controller,"
     "tether,winch,aircraft: wind named twice (name every component once: controller, "
     "tether, winch, aircraft, wind)"),
    (["--order", "controller,tether,winch,aircraft,wind", "--algorithm", "jacobi"],
     "--order controller,tether,winch,aircraft,wind: an order of Gauss-Seidel; the algorithm "
     "is jacobi, which steps every component from the same point"),
    (["--stop-time", "5", "--fault-value", "3"], "--fault-value 3 at the default --fault-time "
     "35: the run ends at 5 s, before the fault at 35 s; give an earlier --fault-time"),
    (["--replace", "winch=build/fmus/winch.fmu", "--replace", "winch=build/fmus/tether.fmu"],
     "--replace winch=build/fmus/tether.fmu: winch is replaced twice"),
    (["--fault-value", "nan"], "--fault-value nan: aircraft.rudder_stuck_angle: value nan is "
     "not finite"),
    (["--fault-time", "-3"], "--fault-time -3: time -3 s: must be at or after the start of the "
     "run, 0 s"),
    (["--fault-time", "nan"], "--fault-time nan: time nan s: must be at or after the start"),
    (["--step", "0.02"], "--step 0.02: longer than the controller's sample period, "
     "controller.period = 0.01 s"),
    (["--stop-time", "inf"], "--stop-time inf: must be a finite time after the start time"),
    (["--seed", "-1"], "--seed -1: -1 is below the minimum of seed, 0"),
    (["--seed", "99999999999999"], "--seed 99999999999999: 99999999999999 is outside the range "
     "of seed, a 32-bit Integer (-2147483648 to 2147483647)"),  # was run with another seed
    (["--set", "wind.seed=2147483648"], "--set wind.seed=2147483648: 2147483648 is outside the "
     "range of seed, a 32-bit Integer"),
    (["--wind", "inf"], "--wind inf: inf is not a finite value for mean_speed"),
    (["--set", "wind.mean_speed=1e400"], "--set wind.mean_speed=1e400: inf is not a finite "
     "value for mean_speed"),
    (["build/fmus/winch.fmu"], "winch.fmu: an FMU, not a system structure (.ssp or .ssd)"),
    (["--reference", "nowhere"], "--reference nowhere: not a run folder with results.csv and "
     "summary.json"),
    (["--set", "controller.period=0.005"], "SystemStructure.ssp: communication step 0.01 s: "
     "longer than the controller's sample period, controller.period = 0.005 s"),
    (["--fault", "none", "--set", "aircraft.rudder_stuck=true", "--set",
      "aircraft.rudder_stuck_angle=40deg"], "--set aircraft.rudder_stuck_angle=40deg: the rudder "
     "cannot stick at 40 deg, beyond its travel aircraft.rudder_limit = 25 deg"),
])
def test_bad_input_gets_one_clear_line_and_exit_code_2(built, tmp_path, args, message):
    """No traceback, one line on stderr naming the option and value, exit code 2."""
    out = cli("run", "--stop-time", "0.1", "--out", str(tmp_path / "r"), *args)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("awes-cosim: error: "), out.stderr
    assert message in lines[0]
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("args, message", [
    (["run", "--step", "0"], "argument --step: must be above 0, got 0"),
    (["run", "--fault-value", "-1e-3"], "argument --fault-value: expected one argument (a value "
     "starting with '-' is given as --fault-value=VALUE)"),  # argparse takes -1e-3 for an option
    (["campaign", "--runs", "0"], "argument --runs: must be above 0, got 0"),
    (["paper", "--workers", "0"], "argument --workers: must be above 0, got 0"),
    (["campaign", "--runs", "1", "--fault-after", "80"],
     "--fault-after 80.0: must be in [0, --stop-time 70.0)"),
    (["campaign", "--runs", "1", "--replace", "winch=nowhere.fmu"],
     "--replace winch=nowhere.fmu: nowhere.fmu: no such file"),
    (["paper", "--structure", "nowhere.ssp"], "nowhere.ssp: no such file"),
    (["paper", "--set", "controller.nonexistent=1"],
     "--set controller.nonexistent=1: controller has no variable 'nonexistent'"),
    (["paper", "--set", "wind.seed=3"], "--set wind.seed=3: the study sets wind.seed itself"),
    (["campaign", "--runs", "1", "--set", "tether.n_nodes=0"],
     "--set tether.n_nodes=0: 0 is below the minimum of n_nodes, 1"),
    (["campaign", "--runs", "1", "--set", "wind.mean_speed=9"],
     "the study sets wind.mean_speed itself (drawn in --wind-min..--wind-max)"),
    (["campaign", "--runs", "1", "--seed", "-1"], "--seed -1: must be at least 0"),
    (["campaign", "--runs", "1", "--wind-min", "0"],
     "--wind-min 0.0 --wind-max 14.0: need 0 < min <= max"),
    (["campaign", "--runs", "1", "--fault-value-max", "95"],
     "--fault-value-max 95.0: must be in [0, 90) deg"),
    (["campaign", "--runs", "1", "--fault-value-max", "40"],
     "--fault-value-max 40: the rudder cannot stick at -40 deg, beyond its travel "
     "aircraft.rudder_limit = 25 deg"),
    (["campaign", "--runs", "1", "--stop-time", "25"],
     "--fault-after 30.0: must be in [0, --stop-time 25.0)"),
])
def test_bad_counts_and_times_are_refused_before_any_work(built, tmp_path, args, message):
    """Zero or negative steps, runs and workers, a fault after the end, a missing system or
    FMU, a parameter value a study's runs would refuse: exit code 2, the option named, nothing
    written, no worker started."""
    out = cli(*args, "--out", str(tmp_path / "o"))
    assert out.returncode == 2, out.stderr
    assert message in out.stderr.splitlines()[-1]
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", [["run", "--stop-time", "0.1"], ["paper"],
                                     ["campaign", "--runs", "1"], ["build"]])
def test_an_empty_out_is_refused_not_the_current_folder(tmp_path, command):
    """--out "" (a shell variable not set): one line, exit code 2, nothing written in the
    current folder, where paper and campaign wrote their files (saying 'in /') and run and
    build used their default folder."""
    out = cli(*command, "--out", "", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip() == ("awes-cosim: error: --out : an empty folder name (the default "
                                  "is used only when --out is not given)")
    assert list(tmp_path.iterdir()) == []


def test_replace_runs_the_system_with_another_fmu(built, ideal_winch, tmp_path):
    """--replace winch=variant.fmu: the variant's code runs in the closed loop (the reel-out
    speed equals its reference after every step, where the built winch lags it by tau_w)."""
    speeds = {}
    for name, replace in (("built", []), ("variant", [f"winch={ideal_winch}"])):
        r = simulate(stop_time=3.0, replace=replace, plots=False, progress=False,
                     out_dir=str(tmp_path / name))
        assert r.summary["status"] == "completed"
        gap = r.results["winch.speed"] - r.results["controller.reel_speed_ref"]
        speeds[name] = np.abs(gap[1:])  # from the first step on (both start at rest)
    assert speeds["variant"].max() < 1e-9
    assert speeds["built"].max() > 1e-3


def test_the_summary_records_which_fmus_and_parameter_values_ran(built, ideal_winch, tmp_path):
    """summary.json's provenance: each component's FMU (a --replace one by its path) with the
    guid of its model description, every parameter's starting value whether --set, bound by the
    parameter set (k_c 1.0 where the FMU says 0.6) or the FMU's own start value, and the
    packages a study checks its workers against."""
    from fmpy import read_model_description

    from orchestrator.parallel import environment

    r = simulate(stop_time=0.1, replace=[f"winch={ideal_winch}"], overrides=["controller.k_r=-0.5"],
                 plots=False, progress=False, out_dir=str(tmp_path / "r"))
    p = json.loads((tmp_path / "r" / "summary.json").read_text())["provenance"]
    assert p == r.summary["provenance"]
    winch, aircraft = p["components"]["winch"], p["components"]["aircraft"]
    assert winch["source"] == str(ideal_winch)
    assert winch["guid"] == read_model_description(str(ideal_winch)).guid
    assert aircraft["guid"] == read_model_description(str(built["fmu:aircraft"])).guid
    assert aircraft["source"] == "resources/aircraft.fmu"  # in the archive
    controller = p["components"]["controller"]["parameters"]
    start = {v.name: v.start for v in read_model_description(
        str(built["fmu:controller"])).modelVariables if v.causality == "parameter"}
    assert set(controller) == set(start)
    assert controller["k_r"] == -0.5 and float(start["k_r"]) != -0.5
    assert controller["k_c"] == 1.0 and float(start["k_c"]) == 0.6
    assert controller["Jxx"] == float(start["Jxx"])
    assert {k: p[k] for k in environment()} == environment()
    assert p["awes-cosim"] == __version__


def test_an_fmu_that_cannot_vary_its_step_gets_no_shorter_last_step(edited_fmu, tmp_path):
    """A winch declaring canHandleVariableCommunicationStepSize="false" (FMI 2.0: stepped with
    one step size throughout) runs to a stop time on the step grid; one off it, which would end
    with a shorter step, is refused before the run, and before a campaign's workers start."""
    winch = edited_fmu("winch", b'canHandleVariableCommunicationStepSize="true"',
                       b'canHandleVariableCommunicationStepSize="false"')
    r = simulate(stop_time=0.1, replace=[f"winch={winch}"], keep_files=False, plots=False,
                 progress=False)
    assert r.summary["status"] == "completed" and r.results["time"][-1] == pytest.approx(0.1)
    for command in (["run", "--stop-time", "0.105"], ["campaign", "--runs", "1",
                                                       "--stop-time", "40.005"]):
        out = cli(*command, "--replace", f"winch={winch}", "--out", str(tmp_path / "r"))
        assert out.returncode == 2 and out.stderr.strip() == (
            f"awes-cosim: error: --stop-time {command[-1]}: not a whole number of 0.01 s steps "
            f"from 0 s, and winch ({winch}) cannot take a shorter last step "
            "(canHandleVariableCommunicationStepSize is false)"), out.stderr
        assert not (tmp_path / "r").exists()


def test_a_replacement_in_other_units_gives_the_summary_in_si_units(built, tmp_path):
    """A winch that speaks km/h (speed_ref and speed in km/h, reeled_out in a unit of 1/3.6 m,
    its own UnitDefinitions; the code the project's): the master converts on the connections,
    so the system flies as with the built winch, and summary.json, which is in SI units, gives
    the same reel-out speed and power, while results.csv keeps the FMU's own km/h."""
    import zipfile

    kmh = tmp_path / "winch_kmh.fmu"
    with zipfile.ZipFile(built["fmu:winch"]) as src, zipfile.ZipFile(kmh, "w") as dst:
        for item in src.infolist():
            data = src.read(item).decode("latin-1")
            if item.filename == "modelDescription.xml":
                data = data.replace("<UnitDefinitions>", (
                    '<UnitDefinitions><Unit name="km/h"><BaseUnit m="1" s="-1" '
                    'factor="0.2777777777777778"/></Unit><Unit name="m/3.6"><BaseUnit m="1" '
                    'factor="0.2777777777777778"/></Unit>'))
                for name, unit in (("speed_ref", "km/h"), ("speed", "km/h"),
                                   ("reeled_out", "m/3.6")):
                    data, n = re.subn(rf'(<ScalarVariable name="{name}"[^>]*>\s*<Real[^>]*?)'
                                      r'unit="m(/s)?"', rf'\1unit="{unit}"', data)
                    assert n == 1, name
            dst.writestr(item, data.encode("latin-1"))
    runs = {}
    for name, replace in (("built", []), ("kmh", [f"winch={kmh}"])):
        runs[name] = simulate(stop_time=25.0, fault="none", replace=replace, plots=False,
                              progress=False, out_dir=str(tmp_path / name))
    built_run, kmh_run = runs["built"], runs["kmh"]
    assert kmh_run.summary["status"] == "completed"
    assert np.allclose(kmh_run.results["winch.speed"], 3.6 * built_run.results["winch.speed"],
                       atol=1e-6)  # the results are the FMU's, in km/h
    for key in ("mean_reel_out_speed_mps", "mean_mechanical_power_W",
                "mean_ground_tether_force_N"):
        assert kmh_run.summary[key] == pytest.approx(built_run.summary[key], rel=1e-6), key
    assert kmh_run.summary["non_si_columns"]["winch.speed"] == {
        "unit": "km/h", "factor": pytest.approx(1 / 3.6), "offset": 0.0}
    assert np.allclose(kmh_run.in_si()["winch.speed"], built_run.results["winch.speed"],
                       atol=1e-9)  # what the studies compare


@pytest.mark.parametrize("item, message", [
    ("pilot={fmu}", "--replace pilot={fmu}: no component 'pilot'"),
    ("tether={fmu}", "connector 'tether.aircraft_x': no such variable in {fmu}"),
])
@pytest.mark.parametrize("command", [["run", "--stop-time", "0.1"], ["paper"],
                                     ["campaign", "--runs", "1"]])
def test_a_replacement_that_does_not_fit_is_named(built, ideal_winch, tmp_path, item,
                                                  message, command):
    """A component that does not exist, or an FMU without the component's connectors: one line,
    exit code 2, from a run and, before any worker starts, from the studies."""
    item, message = item.format(fmu=ideal_winch), message.format(fmu=ideal_winch)
    out = cli(*command, "--out", str(tmp_path / "r"), "--replace", item)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], out.stderr
    assert command[0] == "run" or not (tmp_path / "r").exists()


def test_a_reference_that_does_not_cover_the_window_is_refused_before_the_run(built, tmp_path):
    """--reference to a 20 s run for a fault at 35 s: exit 2 before any step, naming the
    reference's end and the window (the fault plus its loop period); a reference of the wrong
    system or without rows is refused by what it lacks."""
    ref = tmp_path / "ref"
    assert cli("run", "--stop-time", "20", "--no-plots", "--quiet", "--fault", "none", "--out",
               str(ref)).returncode == 0
    out = cli("run", "--stop-time", "50", "--out", str(tmp_path / "r"), "--reference", str(ref))
    assert out.returncode == 2, out.stderr
    assert re.fullmatch(rf"awes-cosim: error: --reference {re.escape(str(ref))}: its results "
                        r"end at 20 s, before the end of the comparison window 35-4\d\.\d\d s "
                        r"\(from the fault, one reference loop period\)", out.stderr.strip()), \
        out.stderr
    assert not (tmp_path / "r").exists()  # refused before any step, nothing written
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "summary.json").write_text('{"loop_period_s": 11.8}')
    (bad / "results.csv").write_text("time,aircraft.x,aircraft.z\n0,1,2\n")
    out = cli("run", "--stop-time", "50", "--out", str(tmp_path / "r"), "--reference", str(bad))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"awes-cosim: error: --reference {bad}: not a run of this system's aircraft "
        "(results.csv lacks aircraft.y)"), out.stderr
    (bad / "results.csv").write_text("time,aircraft.x,aircraft.y,aircraft.z\n")  # stopped early
    out = cli("run", "--stop-time", "50", "--out", str(tmp_path / "r"), "--reference", str(bad))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"awes-cosim: error: --reference {bad}: its results.csv has no rows"), out.stderr


def test_a_run_with_a_reference_plots_the_distance_to_it(built, tmp_path):
    """--reference: the run's folder gets reference.png (and its trajectory the reference's
    path) with the summary's distances; a later run into the folder without a reference
    removes that plot, as it is not this run's."""
    simulate(fault="none", stop_time=26.0, plots=False, progress=False,
             out_dir=str(tmp_path / "ref"))
    out = tmp_path / "r"
    run = simulate(fault="rudder-stuck", fault_time=14.0, stop_time=26.0, progress=False,
                   reference=str(tmp_path / "ref"), out_dir=str(out))
    s = run.summary
    assert s["reference_window_s"][0] == 14.0 and s["max_distance_to_reference_m"] > 0.0
    assert (out / "reference.png").stat().st_size > 10_000
    simulate(fault="rudder-stuck", fault_time=14.0, stop_time=26.0, progress=False,
             out_dir=str(out))
    assert (out / "trajectory.png").exists() and not (out / "reference.png").exists()


def test_a_reference_in_other_units_is_compared_in_si(built, tmp_path):
    """A reference whose aircraft wrote its position in km (results.csv in km, summary.json's
    non_si_columns saying so, as a run of such an aircraft writes them) gives the distances
    the same reference in metres does, not the distance between metres and kilometres."""
    import shutil

    from orchestrator.results import load_results

    simulate(fault="none", stop_time=26.0, plots=False, progress=False,
             out_dir=str(tmp_path / "ref"))
    km = tmp_path / "ref_km"
    shutil.copytree(tmp_path / "ref", km)
    res = load_results(km / "results.csv")
    names = list(res.dtype.names)
    columns = ("aircraft.x", "aircraft.y", "aircraft.z")
    for c in columns:
        res[c] = res[c] / 1000.0
    np.savetxt(km / "results.csv", np.column_stack([res[n] for n in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.17g")
    summary = json.loads((km / "summary.json").read_text())
    assert summary["non_si_columns"] == {}  # the built system is in SI
    summary["non_si_columns"] = {c: {"unit": "km", "factor": 1000.0, "offset": 0.0}
                                 for c in columns}
    (km / "summary.json").write_text(json.dumps(summary))
    runs = {name: simulate(fault="rudder-stuck", fault_time=14.0, stop_time=26.0, plots=False,
                           progress=False, reference=str(tmp_path / name),
                           out_dir=str(tmp_path / f"run_{name}")).summary
            for name in ("ref", "ref_km")}
    for key in ("avg_distance_to_reference_m", "max_distance_to_reference_m"):
        assert 0.0 < runs["ref"][key] < 50.0
        assert runs["ref_km"][key] == pytest.approx(runs["ref"][key], rel=1e-9, abs=1e-9), key
    summary["non_si_columns"] = ["aircraft.x"]
    (km / "summary.json").write_text(json.dumps(summary))
    out = cli("run", "--stop-time", "26", "--fault-time", "14", "--out", str(tmp_path / "r"),
              "--reference", str(km))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"awes-cosim: error: --reference {km}: summary.json's non_si_columns is not a map of "
        "column to unit, factor and offset"), out.stderr


def _refused_scenario(tmp_path: Path, scenario: Path) -> str:
    """The one stderr line of a 2 s run refusing ``scenario`` before it starts (exit code 2,
    no run folder made)."""
    out = cli("run", "--stop-time", "2", "--out", str(tmp_path / "r"), "--scenario",
              str(scenario))
    assert out.returncode == 2, out.stderr
    assert not (tmp_path / "r").exists()
    return out.stderr.strip()


@pytest.mark.parametrize("event, message", [
    ('variable = "controller.force_ref"\nvalue = -5.0\n',
     "controller.force_ref: -5 N is below the minimum of force_ref, 0 N"),
    ('variable = "aircraft.rudder_stuck_angle"\nvalue = 3.0\nunit = "kg"\n',
     "aircraft.rudder_stuck_angle: unit 'kg' cannot be converted to 'rad'"),
    ('variable = "aircraft.rudder_stuck_angle"\nvalue = 60\nunit = "deg"\n',  # after no fault
     "the rudder cannot stick at 60 deg, beyond its travel aircraft.rudder_limit = 25 deg"),
    ('variable = "aircraft.rudder_stuck"\nvalue = 5\n',
     "aircraft.rudder_stuck: value 5 is not a Boolean"),
    ('variable = "aircraft.rudder_stuck"\nvalue = true\nunit = "deg"\n',
     "aircraft.rudder_stuck: a unit ('deg') on a Boolean value"),
    ('variable = "controller.force_ref"\nvalue = true\n',
     "controller.force_ref: value True is not a Real"),
    ('variable = "aircraft.rudder_stuck_angle"\nvalue = "-3 deg"\n',
     "aircraft.rudder_stuck_angle: value '-3 deg' is a string, not a Real (give the number "
     "without quotes and its unit in 'unit')"),
    ('variable = "aircraft.ruder_stuck"\nvalue = true\n',
     "aircraft.ruder_stuck: no such variable in aircraft (did you mean aircraft.rudder_stuck?)"),
    ('variable = "controller.force_ref"\nvalue = "500"\n',
     "controller.force_ref: value '500' is a string, not a Real (give the number without "
     "quotes and its unit in 'unit')"),
])
def test_a_bad_scenario_event_is_refused_before_the_run(built, tmp_path, event, message):
    """An event at 1 s setting the force set point to -5 N, a stuck angle in kg or beyond the
    rudder's travel, a Boolean that is 5 or has a unit, a Real that is true or a string (as
    the time is refused as one), a misspelt variable: refused before the run, naming the file,
    the event and the bound, the unit, the type or the name meant (as --set does)."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"[[event]]\ntime = 1.0\n{event}")
    line = _refused_scenario(tmp_path, scenario)
    assert line == f"awes-cosim: error: {scenario}: event 1: {message}", line


def test_two_changes_of_one_variable_at_one_communication_point_are_refused(built, tmp_path):
    """Two events for one variable that act at one point (1.0 and 1.004 s in 10 ms steps), or
    a scenario event where --fault-time sticks the rudder: the later would silently undo the
    earlier, so the run is refused naming both; at the next point (1.006 s) both act."""
    from orchestrator.scenario import ScenarioError

    scenario = tmp_path / "s.toml"
    event = '[[event]]\ntime = {}\nvariable = "controller.force_ref"\nvalue = {}\n'
    scenario.write_text(event.format(1.0, 500.0) + event.format(1.004, 600.0))
    assert _refused_scenario(tmp_path, scenario) == (
        f"awes-cosim: error: {scenario}: event 2: controller.force_ref at 1.004 s: {scenario}: "
        "event 1 changes it at the same communication point (1 s), where the later change "
        "would undo the earlier; give one of them")
    kw = {"stop_time": 1.5, "keep_files": False, "plots": False, "progress": False}
    scenario.write_text('[[event]]\ntime = 1.0\nvariable = "aircraft.rudder_stuck_angle"\n'
                        'value = -3.0\nunit = "deg"\n')
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(scenario))}: event 1: aircraft"
                                            r"\.rudder_stuck_angle at 1 s: the default "
                                            r"--fault-value 0 "):
        simulate(fault_time=1.0, scenario_file=str(scenario), **kw)
    scenario.write_text(event.format(1.0, 500.0) + event.format(1.006, 600.0))
    r = simulate(fault="none", scenario_file=str(scenario), **kw)
    assert [e["time_s"] for e in r.summary["scenario"]] == [1.0, pytest.approx(1.01)]


@pytest.mark.parametrize("time, acts_at", [(1.994, 1.99), (1.996, None), (2.0, None),
                                           (3.0, None)])
def test_an_event_acts_at_the_last_point_or_is_refused_as_too_late(built, tmp_path, time,
                                                                    acts_at):
    """A run to 2 s in 0.01 s steps: its last step starts at 1.99 s, and an event acts at the
    point within half a step of it. One at 1.994 s acts at 1.99 s; one later (1.996 s, the stop
    time, after it) would never act and is refused before the run, not dropped."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'[[event]]\ntime = {time}\nvariable = "controller.force_ref"\n'
                        "value = 500.0\n")
    if acts_at is not None:
        r = simulate(fault="none", scenario_file=str(scenario), stop_time=2.0,
                     keep_files=False, plots=False, progress=False)
        assert [e["time_s"] for e in r.summary["scenario"]] == [pytest.approx(acts_at)]
        return
    assert _refused_scenario(tmp_path, scenario) == (
        f"awes-cosim: error: {scenario}: event 1: time {time:g} s: the run ends at 2 s, so the "
        "event would never act (the last step starts at 1.99 s)")


def test_a_scenario_that_is_not_a_table_of_events_is_named(built, tmp_path):
    """A JSON scenario whose top level is a list: one line, exit code 2, nothing written."""
    scenario = tmp_path / "s.json"
    scenario.write_text('[{"time": 1, "variable": "wind.mean_speed", "value": 9}]')
    assert _refused_scenario(tmp_path, scenario) == (
        f"awes-cosim: error: {scenario}: expected [[event]] tables (TOML) or "
        '{"events": [...]} (JSON)')


@pytest.mark.parametrize("name, text, message", [
    ("s.toml", '[[event]]\ntime = 1.0\nvariable = "wind.mean_speed"\nvalue = 9.0\n\n'
     '[[events]]\ntime = 2.0\nvariable = "wind.mean_speed"\nvalue = 8.0\n',
     "both 'event' and 'events': give the events once"),
    ("s.json", '{"events": [{"time": 1, "variable": "wind.mean_speed", "value": 9}], "extra": 1}',
     "unknown key(s) extra beside the events"),
    ("s.toml", '[[event]]\ntime = 1.0\nvariable = "aircraft.wind_x"\naction = "release"\n'
     "value = 3.0\n", "event 1: 'release' takes no value"),
    ("s.toml", '[[event]]\ntime = true\nvariable = "wind.mean_speed"\nvalue = 9.0\n',
     "event 1: time True: must be a number of s"),
    ("s.json", '{"events": [{"time": "10 s", "variable": "wind.mean_speed", "value": 9}]}',
     "event 1: time '10 s': must be a number of s (10, not \"10 s\")"),
    ("s.json", '{"events": [{"variable": "wind.mean_speed", "value": 9}]}',
     "event 1: needs 'time' (a number of s) and 'variable' ('component.variable'); no time"),
    ("s.ssp", b"PK\x03\x04\x96\xff", "not a scenario: not UTF-8 text"),  # UnicodeDecodeError
])
def test_scenario_input_that_would_be_ignored_is_refused(tmp_path, name, text, message):
    """What a scenario file says but a run would not do is refused, naming it: events given
    twice over, keys beside the events, a value on 'release', a time that is not a number
    (true was taken as 1 s); a file that is not text (an .ssp given as the scenario)."""
    from orchestrator import scenario

    path = tmp_path / name
    path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)
    with pytest.raises(scenario.ScenarioError) as err:
        scenario.load(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)


def test_a_fault_event_off_the_step_grid_acts_and_is_timed_at_a_communication_point(
        built, tmp_path):
    """A scenario's rudder fault at 1.005 s acts at the communication point 1.00 s: the
    summary's fault time (from which the detection delay counts) is that point's, and says
    when the event was scheduled."""
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[event]]\ntime = 1.005\nvariable = "aircraft.rudder_stuck"\n'
                        "value = true\n")
    r = simulate(fault="none", scenario_file=str(scenario), stop_time=1.5, keep_files=False,
                 plots=False, progress=False)
    assert r.summary["fault"]["time_s"] == 1.0
    assert r.summary["fault"]["scheduled_time_s"] == 1.005
    assert [e["time_s"] for e in r.summary["scenario"]] == [1.0]


@pytest.mark.parametrize("options, message", [
    ({"aftc": "no"}, "RunOptions.aftc = 'no': expected True or False or None"),
    ({"seed": 1.7}, "RunOptions.seed = 1.7: expected an integer or None"),
    ({"wind": "12"}, "RunOptions.wind = '12': expected a number or None"),
    ({"overrides": "wind.seed=3"}, "RunOptions.overrides = 'wind.seed=3': expected a list of "
     "strings"),
    ({"fault": "aileron-stuck"}, "--fault aileron-stuck: expected rudder-stuck or none"),
    ({"fault": "none", "fault_time": 3.0}, "--fault-time 3: the run has no fault (--fault none)"),
    ({"step": 0.0}, "--step 0: must be above 0 and at most the simulated time"),
])
def test_the_python_api_refuses_options_of_the_wrong_kind(options, message):
    """simulate() and RunOptions name the field and the value; nothing is coerced (bool('no')
    would be True) and a zero step is not taken for 'the structure's'."""
    from orchestrator.simulation import UsageError

    with pytest.raises(UsageError, match=re.escape(message)):
        simulate(**options, stop_time=1.0, keep_files=False, plots=False, progress=False)


def test_paths_given_as_path_objects_reach_summary_json_as_text(built, tmp_path):
    """RunOptions takes a path as a str or a pathlib.Path; a Path out_dir or scenario_file
    made the run end in 'Object of type PosixPath is not JSON serializable', after it had run,
    with no summary.json."""
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text('[[event]]\ntime = 0.2\nvariable = "controller.force_ref"\n'
                             "value = 500.0\n")
    out = tmp_path / "r"
    r = simulate(fault="none", stop_time=0.5, plots=False, progress=False, out_dir=out,
                 scenario_file=scenario_file)
    options = json.loads((out / "summary.json").read_text())["options"]
    assert options["out_dir"] == str(out) and options["scenario_file"] == str(scenario_file)
    assert r.summary["options"] == options and r.out_dir == out


def test_the_python_api_refuses_arguments_of_the_wrong_kind_before_loading(built, tmp_path):
    """A structure's path given first (as to ``awes-cosim run``), an observer not in a list or
    without an observer's methods, a plan function instead of Branches, a misspelt option: a
    UsageError naming the argument, not an AttributeError or TypeError, and no failed run
    folder."""
    from orchestrator.observers import Recorder
    from orchestrator.simulation import Branches, UsageError, open_system

    out = tmp_path / "out"
    kw = {"fault": "none", "stop_time": 1.0, "out_dir": str(out), "plots": False,
          "progress": False}
    for call, message in (
            (lambda: simulate("x.ssp"), r"simulate\(options='x.ssp'\): expected a RunOptions"),
            (lambda: simulate("x.ssp", stop_time=1.0), r"simulate\(options='x.ssp'\)"),
            (lambda: open_system("x.ssp").__enter__(), r"open_system\(options='x.ssp'\)"),
            (lambda: simulate(**kw, observers=Recorder()), r"expected a list of observers"),
            (lambda: simulate(**kw, observers=[object()]),
             r"<object object at .*> is not an observer \(it has no start, update, finish"),
            (lambda: simulate(**kw, branches=lambda r: []), r"expected a Branches"),
            (lambda: simulate(windd=12.0), r"simulate\(windd=\.\.\.\): no such option \(did "
             r"you mean wind\?\); the options are the fields of RunOptions"),
            (lambda: open_system(xyz=1).__enter__(), r"open_system\(xyz=\.\.\.\): no such "
             r"option; the options"),
            (lambda: simulate(**kw, branches=Branches(lambda r: []), keep_files=False),
             None)):
        if message is None:  # a Branches is taken
            assert call().summary["status"] == "completed"
            continue
        with pytest.raises(UsageError, match=message):
            call()
    assert not out.exists()


def test_a_branches_plan_must_return_a_list_of_run_options(built):
    """A plan returning one RunOptions or a dict is one line saying what it must return."""
    from dataclasses import replace

    from orchestrator.simulation import Branches, UsageError

    kw = {"fault": "none", "stop_time": 0.5, "keep_files": False, "plots": False,
          "progress": False}
    for plan, returned in ((lambda r: replace(r.options, fault="rudder-stuck",
                                              fault_time=0.2), "RunOptions"),
                           (lambda r: [{"fault_time": 0.2}], "dict")):
        with pytest.raises(UsageError, match=rf"a Branches plan returns a list of RunOptions, "
                                             rf"not (one holding )?{returned}"):
            simulate(**kw, branches=Branches(plan))


def test_a_flag_before_the_fault_is_a_false_alarm_not_a_detection(built):
    """A detector armed at 0.5 s with a threshold far below the residual's noise flags at
    once, before the rudder sticks at 2 s: a false alarm, no detection delay (not a negative
    one), and the report says so."""
    from orchestrator.cli import report

    r = simulate(overrides=["controller.arm_time=0.5", "controller.residual_threshold=0.001"],
                 fault_time=2.0, stop_time=3.0, keep_files=False, plots=False, progress=False)
    s = r.summary
    assert s["false_alarm"] is True and s["fault_detected_time_s"] < 2.0
    assert s["detection_delay_s"] is None
    assert f"false alarm at {s['fault_detected_time_s']:.2f} s, before the fault" in report(
        s, Path("."))


def test_a_file_that_is_not_an_fmu_is_named(built, tmp_path):
    """A replacement or an inspected file that is not a zip archive: one line naming it, exit 2,
    from run and from inspect alike."""
    bad = tmp_path / "broken.fmu"
    bad.write_text("not a zip archive")
    for args in (["run", "--stop-time", "0.1", "--out", str(tmp_path / "r"), "--replace",
                  f"winch={bad}"], ["inspect", str(bad)]):
        out = cli(*args)
        assert out.returncode == 2, out.stderr
        assert out.stderr.strip() == (f"awes-cosim: error: {bad}: not a readable FMU "
                                      "(BadZipFile: File is not a zip file)"), out.stderr


@pytest.mark.parametrize("name, message", [
    ("winch.ssv", "a parameter set (.ssv), not a system structure (.ssp or .ssd); an .ssd's "
                  "ParameterBinding applies it"),
    ("notes.md", "not a system structure (an .ssp archive or an .ssd file)"),
    ("folder", "a folder, not a system structure (.ssp or .ssd); it holds a.ssd")])
def test_a_file_that_is_not_a_system_is_named_for_what_it_is(tmp_path, name, message):
    """run and inspect of a parameter set, another file or a folder: one line saying what it
    is (they were parsed as .ssd XML: 'schema violation', 'not well-formed XML', 'Is a
    directory'), exit 2."""
    path = tmp_path / name
    if name == "folder":
        path.mkdir()
        (path / "a.ssd").write_text("<x/>")
    else:
        path.write_text("<ssv:ParameterSet/>\n")
    for args in (["run", str(path), "--out", str(tmp_path / "r")], ["inspect", str(path)]):
        out = cli(*args)
        assert (out.returncode, out.stderr.strip()) == (
            2, f"awes-cosim: error: {path}: {message}"), out.stderr
    assert not (tmp_path / "r").exists()


def test_a_failing_fmu_is_reported_in_one_line_and_summary(built, tmp_path):
    """An FMU error names the component, the FMI call, the status it returned (pythonfmu turns
    an exception into fmi2Fatal) and the FMU's own message (exit 1), and the run folder says
    status failed."""
    out = cli("run", "--stop-time", "1", "--out", str(tmp_path / "r"), "--set",
              "aircraft.aero_data=missing.json")
    assert out.returncode == 1
    line = out.stderr.strip()
    assert "\n" not in line
    assert line.endswith("aircraft: enterInitializationMode failed (fmi2Fatal) at t = 0.000 s: "
                         "aero_data = 'missing.json': no such file (an absolute path, or one of "
                         "the FMU's data files: aero_body_axes.json, aero_default.json)"), line
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["status"] == "failed"
    debug = cli("--debug", "run", "--stop-time", "1", "--out", str(tmp_path / "d"), "--set",
                "aircraft.aero_data=missing.json")
    assert "Traceback" in debug.stderr


def test_a_short_run_writes_results_and_summary(built, tmp_path):
    """results.csv has time and component.variable columns (aircraft.x/y/z in frame A),
    summary.json the figures, the report names the folder, and --no-plots makes no plot."""
    out = cli("run", "--stop-time", "2", "--fault", "none", "--no-plots", "--out",
              str(tmp_path / "r"))
    assert out.returncode == 0, out.stderr
    assert str(tmp_path / "r") in out.stdout
    with (tmp_path / "r" / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {"time", "aircraft.x", "aircraft.y", "aircraft.z", "tether.ground_force"} <= set(rows[0])
    assert float(rows[-1]["time"]) == pytest.approx(2.0)
    assert float(rows[0]["aircraft.z"]) < -100.0  # Z down: the aircraft starts above 100 m
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    for key in ("status", "sim_time_s", "wall_time_s", "real_time_factor", "wind_mean_mps",
                "seed", "fault", "aftc_enabled", "fault_detected_time_s", "loops_completed",
                "loop_period_s", "radius_setpoint_m", "mean_radius_m", "radius_rms_error_m",
                "h_min_m", "min_altitude_m", "min_altitude_after_first_loop_m",
                "force_setpoint_N", "mean_ground_tether_force_N", "mean_reel_out_speed_mps",
                "mean_mechanical_power_W", "max_rotor_speed_before_detection_rpm"):
        assert key in s
    assert s["status"] == "completed" and s["fault"] is None
    assert list((tmp_path / "r").glob("*.png")) == []
    assert "(results.csv, summary.json)" in out.stdout


def test_inspect_lists_components_connections_parameters_and_variables(built):
    """inspect of the .ssp and of one .fmu."""
    out = cli("inspect", str(built["ssp:SystemStructure"]))
    assert out.returncode == 0, out.stderr
    for text in ("components:", "aircraft.x", "-> tether.aircraft_x", "controller.k_c",
                 "parameters/controller.ssv", "rudder_stuck"):
        assert text in out.stdout
    fmu = cli("inspect", str(built["fmu:winch"]))
    assert "speed_ref" in fmu.stdout and "input" in fmu.stdout and "m/s" in fmu.stdout
    assert re.search(r"^  tau +parameter +fixed +Real +s ", fmu.stdout, re.M), fmu.stdout
    assert re.search(r"^\S+ 0\.1\.0\+\w+ \(FMI 2\.0", fmu.stdout), fmu.stdout  # its version
    tunable = cli("inspect", str(built["fmu:controller"])).stdout
    assert re.search(r"^  force_ref +parameter +tunable +Real +N ", tunable, re.M), tunable
    assert "co-simulation: variable step yes, saves its state yes, serializes it yes" in fmu.stdout


def test_inspect_counts_each_components_inputs_and_outputs(built):
    """The components lines of inspect count inputs and outputs, not parameters: the winch
    declares 1 input and 2 outputs, the wind 0 inputs and 3 outputs."""
    from orchestrator.inspect import inspect_path

    text = inspect_path(built["ssp:SystemStructure"])
    block = text.split("components:\n", 1)[1].split("\n\n", 1)[0]
    rows = {ln.split()[0]: ln for ln in block.splitlines()}
    assert rows["winch"].endswith("(1 input, 2 outputs)"), rows["winch"]
    assert rows["wind"].endswith("(0 inputs, 3 outputs)"), rows["wind"]


def test_inspect_gives_the_connectors_unit_to_a_variable_without_one(tmp_path):
    """FMUs without units (gain.fmu) in unitless.ssd, whose connectors give them: inspect lists
    the connection A.y -> B.u in A.y's deg and B.b, bound as 180 deg to a connector in rad, as
    3.14159 rad, the units the master converts with, not as bare numbers."""
    import shutil

    from pythonfmu.builder import FmuBuilder

    from orchestrator.inspect import inspect_path

    fixtures = Path(__file__).parent / "fixtures"
    built = FmuBuilder.build_FMU(fixtures / "gain_fmu.py", dest=tmp_path / "build")
    (tmp_path / "resources").mkdir()
    shutil.move(built, tmp_path / "resources" / "gain.fmu")
    shutil.copy(fixtures / "unitless.ssd", tmp_path / "unitless.ssd")
    text = inspect_path(tmp_path / "unitless.ssd")
    assert re.search(r"^  A\.y +-> B\.u +deg$", text, re.M), text
    assert re.search(r"^  C\.y +-> D\.u +degC$", text, re.M), text
    assert re.search(r"^  B\.b += 3\.141592654 +rad ", text, re.M), text


class _Interrupt(Observer):
    def update(self, t, values):
        if t >= 1.0:
            raise KeyboardInterrupt


def test_an_interrupted_run_keeps_its_results_and_frees_the_fmus(built, tmp_path):
    """Ctrl-C mid-run: status interrupted, results.csv readable up to the interruption."""
    r = simulate(stop_time=5.0, fault="none", out_dir=str(tmp_path / "r"), plots=False,
                 progress=False, observers=[_Interrupt()])
    assert r.summary["status"] == "interrupted"
    assert r.summary["sim_time_s"] == pytest.approx(1.0)
    with (tmp_path / "r" / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == pytest.approx(1.0)
    again = simulate(stop_time=0.5, fault="none", out_dir=str(tmp_path / "s"), plots=False,
                     progress=False)
    assert again.summary["status"] == "completed"


def _signal_when(proc: subprocess.Popen, ready, sig: int, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert proc.poll() is None, "the command ended before the signal"
    proc.send_signal(sig)


@pytest.mark.parametrize("sig, code, error, twice", [
    (signal.SIGINT, 130, "interrupted (SIGINT)", False),
    (signal.SIGTERM, 143, "terminated (SIGTERM)", False),
    (signal.SIGTERM, 143, "terminated (SIGTERM)", True),
])
def test_a_signal_stops_a_run_between_steps_with_its_results(built, tmp_path, sig, code, error,
                                                             twice):
    """Ctrl-C or SIGTERM to `awes-cosim run` while the FMUs step (the real path: the signal
    arrives while FMU code runs in the interpreter): the run stops between two steps as
    interrupted, not as an FMU failure, with results.csv up to the time in summary.json. A
    second signal at once (which raises where it lands, for an FMU that hangs) still ends it as
    interrupted."""
    out = tmp_path / "r"
    # SIGINT at its default in the child, as in a terminal: a test run started as a background
    # job (`pytest &`) has it ignored, and the run rightly keeps an ignored SIGINT ignored
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "--stop-time",
                             "60", "--quiet", "--no-plots", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    results = out / "results.csv"
    _signal_when(proc, lambda: results.exists() and results.stat().st_size > 100_000, sig)
    if twice:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert "failed" not in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["error"] == error
    assert 0.0 < summary["sim_time_s"] < 60.0
    with results.open() as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == pytest.approx(summary["sim_time_s"], abs=1e-9)


def test_a_stopped_campaign_keeps_its_rows_and_leaves_no_files(built, tmp_path):
    """SIGTERM to a campaign while its Dask workers run tasks (they are killed, so no exit handler
    runs in them): exit 143, the finished rows kept with campaign_summary.json and campaign.png
    describing them, and no system copy or extracted FMU left in the temporary folder (they live in
    the workers' Dask directories). 50 s runs, so that one loop period from any fault after 20 s
    ends within them (else the row says so)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "campaign", "--runs", "8",
                             "--stop-time", "50", "--fault-after", "20", "--out", str(out)],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmp)})
    table = out / "campaign.csv"
    _signal_when(proc, lambda: table.exists() and len(table.read_text().splitlines()) >= 2,
                 signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    with table.open() as f:
        rows = list(csv.DictReader(f))
    assert stderr.strip().splitlines()[-1] == (
        f"awes-cosim: terminated (SIGTERM): {len(rows)} row{'s' * (len(rows) != 1)} in "
        f"{table}; the same command again resumes the campaign")
    assert 1 <= len(rows) < 8 and all(r["status"] == "completed" for r in rows)
    summary = json.loads((out / "campaign_summary.json").read_text())  # of the rows so far
    assert (summary["rows"], summary["completed"]) == (len(rows), len(rows))
    assert (out / "campaign.png").stat().st_size > 10_000
    assert not list(out.glob("*.tmp"))
    time.sleep(2.0)  # the nannies remove their workers' folders as they stop
    left = [p.relative_to(tmp) for p in tmp.rglob("*") if p.name.startswith("awes_")]
    assert (tmp / "dask-scratch-space").exists()  # the workers did use this folder
    assert left == []


def test_a_campaign_with_rows_that_did_not_complete_says_so_on_stderr(built, tmp_path):
    """Exit code 1 when a row did not complete comes with one line saying how many and why
    (the command exited 1 with nothing on stderr: a batch job's log said only '1 rows: 0
    completed'). A fault after 40 s leaves no whole loop to compare before 45 s."""
    out = cli("campaign", "--runs", "1", "--workers", "1", "--stop-time", "45",
              "--fault-after", "40", "--out", str(tmp_path / "c"))
    assert out.returncode == 1, out.stderr
    assert re.fullmatch(r"awes-cosim: error: 1 of 1 rows did not complete \(the first, run 0: "
                        r".+\); campaign_summary\.json lists them",
                        out.stderr.strip().splitlines()[-1]), out.stderr
    summary = json.loads((tmp_path / "c" / "campaign_summary.json").read_text())
    assert summary["failed"] == 1 and summary["not_completed"][0]["run"] == 0


def test_a_scenario_that_moves_the_rudder_after_the_fault_gets_a_note(built, tmp_path):
    """The README's stuck.toml without --fault none: the default fault at 35 s comes first and
    is what summary.json describes; a note on stderr says the scenario changes the rudder
    later, and how to leave the fault to it. With --fault none there is no note."""
    scenario = tmp_path / "stuck.toml"
    scenario.write_text('[[event]]\ntime = 36.0\nvariable = "aircraft.rudder_stuck_angle"\n'
                        'value = -3.0\nunit = "deg"\n')
    common = ["run", "--scenario", str(scenario), "--stop-time", "36.5", "--quiet",
              "--no-plots"]
    out = cli(*common, "--out", str(tmp_path / "a"))
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip() == (
        "awes-cosim: note: aircraft.rudder_stuck_angle changes at 36 s, after the fault "
        "summary.json describes, at 35 s (the default --fault-time 35), from which the "
        "detection and distances count; --fault none leaves the fault to the scenario")
    quiet = cli(*common, "--fault", "none", "--out", str(tmp_path / "b"))
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr


def test_scenario_file_events_and_command_line_fault(built, tmp_path):
    """A TOML scenario sticks the rudder at 3 deg at 1 s; the applied rudder holds 3 deg."""
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[event]]\ntime = 1.0\nvariable = "aircraft.rudder_stuck_angle"\n'
                        'value = 3.0\nunit = "deg"\n\n[[event]]\ntime = 1.0\n'
                        'variable = "aircraft.rudder_stuck"\nvalue = true\n')
    r = simulate(stop_time=2.0, fault="none", scenario_file=str(scenario), plots=False,
                 progress=False, out_dir=str(tmp_path / "r"))
    t = r.results["time"]
    rudder = r.results["aircraft.rudder"][t > 1.01]
    assert rudder == pytest.approx(3.0 * 3.141592653589793 / 180, rel=1e-12)
    assert [e["variable"] for e in r.summary["scenario"]] == ["aircraft.rudder_stuck_angle",
                                                               "aircraft.rudder_stuck"]
    # the scenario's fault is the run's fault: a detection after it is no false alarm
    fault = r.summary["fault"]
    assert (fault["time_s"], fault["value"]) == (1.0, 3.0)
    assert fault["origin"] == f"{scenario}: event 2"
    assert r.summary["false_alarm"] is False


def test_a_run_that_fails_before_its_first_step_leaves_no_older_results(built, tmp_path):
    """A run that fails in initialization (an FMU refuses a value) into a folder that holds an
    earlier run's results.csv and plots: the folder then holds its failed summary.json only, not
    results and plots that read as this run's."""
    from orchestrator.master import SimulationError

    out = tmp_path / "r"
    simulate(fault="none", stop_time=15.0, progress=False, out_dir=str(out))
    assert (out / "results.csv").exists() and (out / "altitude.png").exists()
    with pytest.raises(SimulationError, match=r"aero_data = 'nofile\.json': no such file"):
        simulate(fault="none", stop_time=15.0, progress=False, out_dir=str(out),
                 overrides=["aircraft.aero_data=nofile.json"])
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert json.loads((out / "summary.json").read_text())["status"] == "failed"


def test_a_failing_scenario_set_ends_the_run_as_a_failed_call(built, tmp_path, monkeypatch):
    """An fmi2SetReal of a scenario event that returns fmi2Error: the run is 'failed' with one
    line naming the component, the call and the time, its results up to then are written, and
    that FMU is freed without fmi2Terminate (FMI 2.0, 2.1.3), the others terminated."""
    import fmpy.fmi2
    from fmpy.fmi1 import FMICallException

    from orchestrator import master

    real_set, terminated = master.Slave.set_value, []

    def set_value(self, name, value):
        if self.initialized and name == "rudder_stuck_angle":
            self.receive(3, "rudder_stuck_angle cannot change now")
            raise FMICallException("fmi2SetReal", 3)
        real_set(self, name, value)

    real_terminate = fmpy.fmi2.FMU2Slave.terminate
    monkeypatch.setattr(master.Slave, "set_value", set_value)
    monkeypatch.setattr(fmpy.fmi2.FMU2Slave, "terminate", lambda self: (
        terminated.append(self.instanceName), real_terminate(self))[1])
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[event]]\ntime = 1.0\nvariable = "aircraft.rudder_stuck_angle"\n'
                        'value = 3.0\nunit = "deg"\n')
    r = simulate(stop_time=2.0, fault="none", scenario_file=str(scenario), plots=False,
                 progress=False, out_dir=str(tmp_path / "r"))
    assert r.summary["status"] == "failed"
    assert r.summary["error"] == ("aircraft: setting rudder_stuck_angle failed at t = 1.000 s: "
                                  "rudder_stuck_angle cannot change now")
    assert r.results["time"][-1] == pytest.approx(1.0)
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["status"] == "failed"
    assert not any(n.startswith("aircraft") for n in terminated), terminated
    assert len(terminated) == 4, terminated


@pytest.mark.parametrize("fault", ["none", "rudder-stuck"])
def test_a_rudder_stuck_from_the_start_is_the_runs_fault(built, tmp_path, fault):
    """--set aircraft.rudder_stuck=true (the input's value from the start) at -2 deg, with
    --fault none or the default --fault: the summary's fault is at the start time, at the stuck
    angle, and names the option; the default fault does not set the angle to 0 deg at 35 s (the
    rudder holds -2 deg to the end of a 36 s run, flown on past its ground contact, which the
    summary times at the first crossing); a --fault-time or --fault-value given with it is
    refused in one line."""
    from orchestrator.simulation import UsageError

    sets = ["aircraft.rudder_stuck=true", "aircraft.rudder_stuck_angle=-2deg"]
    r = simulate(stop_time=36.0, fault=fault, overrides=sets, plots=False, progress=False,
                 stop_on_ground=False, out_dir=str(tmp_path / "r"))  # it crashes at 13.7 s
    assert r.results["time"][-1] == 36.0
    first_below = r.results["time"][np.flatnonzero(r.results["aircraft.altitude"] < 0.0)[0]]
    assert r.summary["ground_contact_time_s"] == first_below < 35.0  # not the run's end
    assert r.summary["fault"]["time_s"] == 0.0 and r.summary["fault"]["value"] == -2.0
    assert r.summary["fault"]["origin"] == "--set aircraft.rudder_stuck=true"
    assert r.summary["options"]["overrides"] == sets and r.summary["scenario"] == []
    assert r.results["aircraft.rudder"][-1] == pytest.approx(math.radians(-2.0), rel=1e-12)
    if fault != "none":
        for kw, given in (({"fault_time": 0.3}, "--fault-time 0.3"),
                          ({"fault_value_deg": 1.0}, "--fault-value 1")):
            with pytest.raises(UsageError, match=rf"^{given}: the rudder is stuck from the "
                                                 r"start \(aircraft.rudder_stuck is true\)"):
                simulate(stop_time=1.0, fault=fault, overrides=sets, progress=False,
                         keep_files=False, **kw)


def test_the_report_says_what_the_run_did(tmp_path):
    """A fault after the end is 'not injected' (not 'not detected'); a system that flies no
    loops gets no loop or tether line; the loop line names its window (from the end of the
    first loop to the fault, or to the end); plots are named only when the folder has them."""
    from orchestrator.cli import report

    base = {"status": "completed", "sim_time_s": 20.0, "wall_time_s": 2.0,
            "real_time_factor": 10.0, "aftc_enabled": True, "false_alarm": False,
            "fault": {"type": "rudder-stuck", "time_s": 35.0, "value": 0.0},
            "fault_detected_time_s": None, "detection_delay_s": None}
    text = report(base, tmp_path)
    assert "rudder stuck at 35 s, after the end of the run: not injected" in text
    cut = report({**base, "status": "failed", "sim_time_s": 29.6}, tmp_path)  # a --timeout
    assert "rudder stuck at 35 s, not reached: the run stopped at 29.6 s (failed)" in cut
    assert "not detected" not in text and "loops" not in text and "tether force" not in text
    assert text.endswith("(results.csv, summary.json)")
    (tmp_path / "altitude.png").write_bytes(b"")
    flown = {**base, "sim_time_s": 70.0, "fault_detected_time_s": 35.66,
             "detection_delay_s": 0.66, "loops_completed": 1, "loop_window_s": [13.21, 34.99],
             "loop_period_s": 11.77, "mean_ground_tether_force_N": 738.0,
             "min_altitude_m": 47.0, "min_altitude_after_fault_m": 66.7}
    text = report(flown, tmp_path)
    assert "detected at 35.66 s (0.66 s later); AFTC on" in text
    assert "lowest altitude 0.0 m" in report({**flown, "min_altitude_m": -0.04}, tmp_path)
    assert ("from the end of the first loop (13.2 s) to the fault (35.0 s): 1 full loop "
            "(period 11.77 s)") in text and "tether force 738 N" in text
    assert "lowest altitude 47.0 m (66.7 m after the fault)" in text
    assert text.endswith("(results.csv, summary.json, plots)")
    free = report({**flown, "fault": None, "loops_completed": 4, "loop_window_s": [13.21, 70.0]},
                  tmp_path)
    assert "to the end (70.0 s): 4 full loops" in free
    none = report({**flown, "loops_completed": 0, "loop_window_s": None}, tmp_path)
    assert "no full loop after the first before the fault" in none
    assert "tether force" not in none


def test_a_run_that_fails_while_stepping_exits_1_with_its_results(
        built: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture) -> None:
    """`awes-cosim run` whose FMU fails a call at 0.05 s (after the first step, so the run
    ends as failed with a summary rather than raising): exit code 1, not 0, one error line
    naming the call, and results.csv up to 0.05 s."""
    from fmpy.fmi1 import FMICallException

    from orchestrator import master
    from orchestrator.cli import main

    real_set = master.Slave.set_value

    def set_value(self: master.Slave, name: str, value: object) -> None:
        if self.initialized and name == "rudder_stuck_angle":
            self.receive(3, "rudder_stuck_angle cannot change now")
            raise FMICallException("fmi2SetReal", 3)
        real_set(self, name, value)

    monkeypatch.setattr(master.Slave, "set_value", set_value)
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[event]]\ntime = 0.05\nvariable = "aircraft.rudder_stuck_angle"\n'
                        'value = 3.0\nunit = "deg"\n')
    out = tmp_path / "r"
    code = main(["run", "--stop-time", "0.1", "--fault", "none", "--scenario", str(scenario),
                 "--no-plots", "--quiet", "--out", str(out)])
    assert code == 1
    assert capsys.readouterr().err.strip() == (
        "awes-cosim: error: aircraft: setting rudder_stuck_angle failed at t = 0.050 s: "
        "rudder_stuck_angle cannot change now")
    assert json.loads((out / "summary.json").read_text())["status"] == "failed"
    with (out / "results.csv").open() as f:
        assert float(list(csv.DictReader(f))[-1]["time"]) == pytest.approx(0.05)


def test_no_aftc_keeps_the_rotors_still_after_a_detection(built: dict, tmp_path: Path) -> None:
    """`run --no-aftc`: a detector armed at 0.5 s with a threshold far below the residual's
    noise flags at once; the recovery spins the rotors up, and --no-aftc keeps them at 0 rpm
    (the summary says AFTC off)."""
    spin = {}
    for name, flag in (("on", []), ("off", ["--no-aftc"])):
        out = cli("run", "--stop-time", "1", "--fault", "none", "--set", "controller.arm_time=0.5",
                  "--set", "controller.residual_threshold=0.001", "--no-plots", "--quiet",
                  "--out", str(tmp_path / name), *flag)
        assert out.returncode == 0, out.stderr
        with (tmp_path / name / "results.csv").open() as f:
            spin[name] = max(abs(float(r["aircraft.rotor_1_speed"])) for r in csv.DictReader(f))
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["fault_detected_time_s"] == pytest.approx(0.5, abs=0.05)
        assert summary["aftc_enabled"] is (name == "on")
    assert spin["on"] > 10.0 and spin["off"] == 0.0


def test_a_run_without_out_never_takes_an_earlier_runs_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs started within the same second (a script's loop) get runs/run-<date>-<time>,
    then -2, -3: never a folder an earlier run wrote."""
    import time as time_module

    from orchestrator.simulation import _default_out

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(time_module, "strftime", lambda fmt: "run-20260101-120000")
    assert _default_out() == Path("runs/run-20260101-120000")
    (tmp_path / "runs" / "run-20260101-120000").mkdir(parents=True)
    (tmp_path / "runs" / "run-20260101-120000-2").mkdir()
    assert _default_out() == Path("runs/run-20260101-120000-3")


class _FullDisk(Observer):
    def update(self, t: float, values: np.ndarray) -> None:
        if t >= 0.5:
            raise OSError(28, "No space left on device")


def test_an_observer_error_mid_run_keeps_the_results_written(built: dict, tmp_path: Path) -> None:
    """An observer that fails at 0.5 s (a full disk): simulate raises it, and the folder keeps
    results.csv up to then beside a failed summary.json naming the error."""
    out = tmp_path / "r"
    with pytest.raises(OSError, match="No space left"):
        simulate(stop_time=2.0, fault="none", out_dir=str(out), plots=False, progress=False,
                 observers=[_FullDisk()])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "No space left on device" in summary["error"]
    with (out / "results.csv").open() as f:
        assert float(list(csv.DictReader(f))[-1]["time"]) == pytest.approx(0.5)

    class Lookup(Observer):  # an error whose text alone says little: its type is kept
        def update(self, t: float, values: np.ndarray) -> None:
            raise KeyError("aircraft.height")

    with pytest.raises(KeyError):
        simulate(stop_time=2.0, fault="none", out_dir=str(out), plots=False, progress=False,
                 observers=[Lookup()])
    assert json.loads((out / "summary.json").read_text())["error"] == "KeyError: 'aircraft.height'"


def test_an_observer_error_at_start_finishes_the_observers_started(
        built: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An observer whose start fails: simulate raises it, and the observers started before
    it (results.csv's writer among them) are finished, so no file is left open."""
    from orchestrator import simulation
    from orchestrator.observers import CsvWriter

    writers: list[CsvWriter] = []

    class Writer(CsvWriter):
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)
            writers.append(self)

    class Broken(Observer):
        def start(self, columns: list[str], t0: float, t1: float) -> None:
            raise RuntimeError("no display")

    monkeypatch.setattr(simulation, "CsvWriter", Writer)
    with pytest.raises(RuntimeError, match="no display"):
        simulate(stop_time=1.0, fault="none", out_dir=str(tmp_path / "r"), plots=False,
                 progress=False, observers=[Broken()])
    assert len(writers) == 1 and writers[0]._file is None  # finished: closed
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"] == "RuntimeError: no display"


def test_a_run_refused_after_loading_its_fmus_frees_them(
        built: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """A --set value out of range is found once the FMUs are loaded, before the Master is
    made: every component's FMU is still closed."""
    from orchestrator import master
    from orchestrator.simulation import UsageError

    real_close, closed = master.Slave.close, []
    monkeypatch.setattr(master.Slave, "close",
                        lambda self: (closed.append(self.name), real_close(self))[1])
    with pytest.raises(UsageError, match="0 is below the minimum of n_nodes"):
        simulate(overrides=["tether.n_nodes=0"], stop_time=0.1, keep_files=False,
                 progress=False)
    assert sorted(closed) == ["aircraft", "controller", "tether", "winch", "wind"]


def test_a_run_ending_at_the_default_fault_time_is_fault_free(built: dict) -> None:
    """--stop-time 35: no step starts at the default fault time, so the run has no fault and
    is not refused as ending before it, as it is with --fault-time 35 given (checked from the
    model descriptions, no FMU run)."""
    from orchestrator import ssp
    from orchestrator.build import BUILD_DIR
    from orchestrator.simulation import RunOptions, UsageError, check_options

    with ssp.read(built["ssp:SystemStructure"], [BUILD_DIR / "fmus"]) as structure:
        check_options(structure, [RunOptions(stop_time=35.0)])
        with pytest.raises(UsageError, match=r"^--fault-time 35: the run ends at 35 s, before "
                                             r"the fault at 35 s"):
            check_options(structure, [RunOptions(stop_time=35.0, fault_time=35.0)])
