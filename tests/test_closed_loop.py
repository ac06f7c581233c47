"""The closed loop: the helix flies, the fault is detected, AFTC keeps the path (issues 3-5).

These are whole-system runs (about 8 s each on one core); fixtures share them across tests.
"""

from __future__ import annotations

import filecmp
import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fmus.common.aero import AeroData
from orchestrator import simulate
from orchestrator.summary import distance_to_reference, loop_phase

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def nominal(built, tmp_path_factory):
    """12 m/s with the +/-10 % perturbation, no fault, 60 s; run twice with the same seed."""
    out = tmp_path_factory.mktemp("nominal")
    runs = [simulate(fault="none", stop_time=60.0, out_dir=str(out / f"r{k}"), plots=False,
                     progress=False) for k in (1, 2)]
    return runs


@pytest.fixture(scope="module")
def faults(built, tmp_path_factory):
    """The reference scenario (rudder stuck at 0 deg at 35 s, 70 s) with and without AFTC, and
    its no-fault counterpart."""
    out = tmp_path_factory.mktemp("faults")
    kw = {"stop_time": 70.0, "plots": False, "progress": False}
    return {"ref": simulate(fault="none", out_dir=str(out / "ref"), **kw),
            "aftc": simulate(out_dir=str(out / "aftc"), **kw),
            "none": simulate(aftc=False, out_dir=str(out / "none"), **kw)}


def test_the_helix_flies_without_a_fault(nominal):
    """Issue [3]: >= 4 loops after the first, radius within 25 % of R_t and RMS error under 30 %,
    tether force within 10 % of 700 N, altitude above h_min/2 after the first loop (10 m at
    all times), positive reel-out, rotors still, no fault flag."""
    s = nominal[0].summary
    res = nominal[0].results
    assert s["status"] == "completed"
    assert s["loops_completed"] >= 4
    r_t = s["radius_setpoint_m"]
    assert abs(s["mean_radius_m"] - r_t) < 0.25 * r_t
    assert s["radius_rms_error_m"] < 0.30 * r_t
    assert abs(s["mean_ground_tether_force_N"] - 700.0) < 70.0
    assert s["min_altitude_after_first_loop_m"] > s["h_min_m"] / 2
    assert s["min_altitude_m"] > 10.0
    assert s["mean_reel_out_speed_mps"] > 0.0
    assert s["max_rotor_speed_rpm"] == 0.0
    assert s["fault_detected_time_s"] is None and not res["controller.fault_detected"].any()
    # the phase keeps turning one way: the aircraft loops, it does not hover or reverse
    assert np.all(np.diff(loop_phase(res)[res["time"] > 5.0]) > -1e-3)


def test_the_same_seed_gives_the_same_results_file(nominal):
    """Two runs with the same seed write byte-identical results.csv files."""
    a, b = (Path(r.out_dir) / "results.csv" for r in nominal)
    assert filecmp.cmp(a, b, shallow=False)


def test_without_aftc_the_path_is_lost_within_one_loop(faults):
    """Issue [3], paper Figs 9-10: within one loop period of the fault the aircraft is more than
    R_t from where it would have been, and it does not complete the run in the air."""
    ref, none = faults["ref"], faults["none"]
    period = ref.summary["loop_period_s"]
    _, worst = distance_to_reference(none.results, ref.results, 35.0, period)
    assert worst > none.summary["radius_setpoint_m"]
    assert none.summary["ground_contact_time_s"] is not None
    assert none.summary["fault_detected_time_s"] is not None  # detection runs without recovery
    assert none.summary["max_rotor_speed_rpm"] == 0.0


def test_with_aftc_the_fault_is_detected_and_the_loops_go_on(faults):
    """Issue [3]: detected within one loop period; looping on to 70 s, above h_min/2."""
    ref, aftc = faults["ref"], faults["aftc"]
    s = aftc.summary
    assert s["status"] == "completed" and s["ground_contact_time_s"] is None
    assert 0.0 < s["detection_delay_s"] < ref.summary["loop_period_s"]
    assert s["max_rotor_speed_before_detection_rpm"] == 0.0
    assert s["max_rotor_speed_rpm"] > 4000.0
    res = aftc.results
    after = res["time"] >= s["fault_detected_time_s"]
    turned = loop_phase(res)[after]
    assert (turned[-1] - turned[0]) / (2 * math.pi) >= math.floor(
        (70.0 - s["fault_detected_time_s"]) / ref.summary["loop_period_s"]) - 1
    assert float(-res["aircraft.z"][after].max()) > s["h_min_m"] / 2
    avg, _ = distance_to_reference(res, ref.results, 35.0, ref.summary["loop_period_s"])
    _, lost = distance_to_reference(faults["none"].results, ref.results, 35.0,
                                    ref.summary["loop_period_s"])
    assert avg < 0.25 * lost  # the recovery keeps the path far better than no recovery


def test_the_breakdown_moment_terms_add_up_to_the_aircraft_moments(faults, doc_script):
    """docs/aftc_breakdown.py splits the roll and yaw moments into the beta, p and r terms of
    eq (9) plus the surfaces: their sum must be the aerodynamic moment the aircraft FMU applied,
    in nominal flight and on the rotors after recovery; and the recovered rotors must be what
    holds the yaw balance (the rudder is stuck at 0)."""
    breakdown = doc_script("aftc_breakdown")
    aero = AeroData.load()
    terms = {}
    for key in ("ref", "aftc"):
        res = faults[key].results
        sel = (res["time"] >= 40.0) & (res["time"] <= 50.0)
        m = terms[key] = breakdown.moment_terms(res, sel, aero)
        for axis, name in (("x", "l"), ("z", "n")):
            total = sum(m[f"{name}_{k}"] for k in ("beta", "p", "r", "surfaces"))
            applied = float(res[f"aircraft.aero_moment_{axis}"][sel].mean())
            assert total == pytest.approx(applied, rel=1e-3, abs=1e-3)
    assert terms["aftc"]["n_surfaces"] == 0.0 and terms["aftc"]["n_rotors"] > 0.0


@pytest.mark.parametrize("average", [False, True])
def test_the_closed_loop_converges_with_the_communication_step(built, average):
    """Halving the communication step (10, 5, 2.5 ms; the tether's sub-step held at 1.25 ms, the
    controller at its 10 ms period) moves the aircraft less each time: no FMU's dynamics is tied
    to the number of steps. With the tether's end-of-step force (the default) the moves shrink
    more slowly than first order; with its mean over the step (tether.average_force) at least
    at first order and four times smaller (benchmarks/step_convergence.py: the full table)."""
    ends = []
    for step in (0.01, 0.005, 0.0025):
        r = simulate(fault="none", stop_time=3.0, step=step, plots=False, progress=False,
                     keep_files=False,
                     overrides=[f"tether.substeps={round(step / 0.00125)}",
                                f"tether.average_force={str(average).lower()}"])
        res = r.results
        assert res["time"][-1] == pytest.approx(3.0)
        ends.append((np.array([res[f"aircraft.{a}"][-1] for a in "xyz"]),
                     res["tether.ground_force"][-1]))
    moves = [float(np.linalg.norm(a[0] - b[0])) for a, b in itertools.pairwise(ends)]
    forces = [abs(a[1] - b[1]) for a, b in itertools.pairwise(ends)]
    if average:
        assert moves[0] < 0.04 and forces[0] < 0.3, (moves, forces)  # 0.109 m, 0.78 N without
        assert moves[0] > 2.0 * moves[1] > 1e-6, moves
        assert forces[0] > 2.0 * forces[1], forces
    else:
        assert moves[0] < 0.5 and forces[0] < 2.0, (moves, forces)  # 10 ms is close already
        assert moves[0] > 1.4 * moves[1] > 1e-6, moves  # 2 for first order
        assert forces[0] > 1.2 * forces[1], forces


@pytest.mark.parametrize("wind", [8.0, 14.0])
def test_no_false_alarm_at_low_and_high_wind(built, wind):
    """Issue [2]: fault-free runs at 8 and 14 m/s with the +/-10 % perturbation raise no flag
    (12 m/s: test_the_helix_flies_without_a_fault)."""
    r = simulate(fault="none", stop_time=60.0, wind=wind, plots=False, progress=False,
                 keep_files=False)
    res = r.results
    armed = res["time"] >= 15.0
    assert r.summary["fault_detected_time_s"] is None
    assert res["controller.residual_filtered"][armed].max() < 10.0


WALL_KEYS = ("wall_time_s", "real_time_factor", "init_wall_time_s", "fmu_wall_time_s",
             "branched_from_s")


def test_branched_fault_runs_equal_runs_from_the_start(built):
    """Fault runs continued from a fault-free run's saved states (Branches) give the results
    and summary of the same runs from the start, bit for bit but for the wall times; each
    restores the last state saved at least half a step before its fault."""
    from orchestrator.simulation import Branches

    kw = {"stop_time": 44.0, "plots": False, "progress": False, "keep_files": False,
          "seed": 3}
    # on the grid between two saves, on a save, and just over half a step before one (it acts
    # at 39.99 s, so the branch starts from the state saved at 39 s)
    faults = [(38.37, 0.0), (40.0, 5.0), (39.994, -3.0)]
    trunk = simulate(fault="none", branches=Branches(
        lambda run: [replace(run.options, fault="rudder-stuck", fault_time=t,
                             fault_value_deg=v) for t, v in faults], after=36.0), **kw)
    assert [b.summary["branched_from_s"] for b in trunk.branches] == [38.0, 40.0, 39.0]
    for branch, (t, v) in zip(trunk.branches, faults, strict=True):
        alone = simulate(fault="rudder-stuck", fault_time=t, fault_value_deg=v, **kw)
        assert branch.results.dtype == alone.results.dtype
        for name in alone.results.dtype.names:
            assert np.array_equal(branch.results[name], alone.results[name]), (t, name)
        mine = {k: x for k, x in branch.summary.items() if k not in WALL_KEYS}
        theirs = {k: x for k, x in alone.summary.items() if k not in WALL_KEYS}
        assert mine == theirs, t
        assert alone.summary["fault_detected_time_s"] is not None
    assert not np.array_equal(trunk.branches[0].results["aircraft.y"],
                              trunk.branches[1].results["aircraft.y"])


def test_a_branch_counts_the_warnings_of_the_part_it_shares(built, monkeypatch):
    """An fmi2Warning logged at 1 s, before the state a branch continues from (1.5 s): the
    branch's fmu_warnings count it, as the same run from the start does."""
    from orchestrator.master import Slave
    from orchestrator.simulation import Branches

    real_step = Slave.do_step

    def do_step(self, t, h, final):
        if self.name == "wind" and abs(t - 1.0) < 1e-9:
            self.receive(1, "gust table ends")
        real_step(self, t, h, final)

    monkeypatch.setattr(Slave, "do_step", do_step)
    kw = {"stop_time": 2.5, "plots": False, "progress": False, "keep_files": False}
    trunk = simulate(fault="none", branches=Branches(
        lambda run: [replace(run.options, fault="rudder-stuck", fault_time=2.0)], after=1.5),
        **kw)
    alone = simulate(fault="rudder-stuck", fault_time=2.0, **kw)
    assert trunk.branches[0].summary["branched_from_s"] == 1.5
    assert alone.summary["fmu_warnings"] == {"wind": {"count": 1, "first": "gust table ends"}}
    assert trunk.branches[0].summary["fmu_warnings"] == alone.summary["fmu_warnings"]


def test_branches_refuse_what_would_not_equal_a_run_from_the_start(built):
    """A branching run must be fault-free and in memory; a branch may change only the fault."""
    from orchestrator.simulation import Branches, UsageError

    kw = {"stop_time": 2.0, "plots": False, "progress": False, "keep_files": False}
    same = Branches(lambda run: [run.options])
    with pytest.raises(UsageError, match="fault-free run in memory: fault = 'rudder-stuck'"):
        simulate(branches=same, **kw)
    with pytest.raises(UsageError, match="fault-free run in memory: keep_files = True"):
        simulate(fault="none", branches=same, **{**kw, "keep_files": True})
    with pytest.raises(UsageError, match="may change only fault, fault_time, fault_value_deg, "
                                         "not seed, wind"):
        simulate(fault="none", branches=Branches(
            lambda run: [replace(run.options, wind=9.0, seed=4, fault="rudder-stuck",
                                 fault_time=1.0)]), **kw)
    trunk = simulate(fault="none", branches=same, **kw)  # the same run again: the same record
    assert np.array_equal(trunk.branches[0].results, trunk.results)


def test_branches_run_from_the_start_when_an_fmu_cannot_save_its_state(edited_fmu,
                                                                      monkeypatch):
    """A winch whose model description says canGetAndSetFMUstate="false" (as one from another
    tool may): the branches are runs from the start, with the same results; an interrupted one
    ends the branching."""
    from orchestrator.simulation import Branches

    winch = edited_fmu("winch", b'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"')
    kw = {"stop_time": 8.0, "plots": False, "progress": False, "keep_files": False,
          "replace": [f"winch={winch}"]}
    trunk = simulate(fault="none", branches=Branches(
        lambda run: [replace(run.options, fault="rudder-stuck", fault_time=5.0)], after=2.0),
        **kw)
    alone = simulate(fault="rudder-stuck", fault_time=5.0, **kw)
    (branch,) = trunk.branches
    assert "branched_from_s" not in branch.summary
    assert np.array_equal(branch.results, alone.results)

    # Ctrl-C in the first of three such runs stops the others too
    from orchestrator import master as master_module

    masters, real_init, real_step = [], master_module.Master.__init__, master_module.Master.step

    def init(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        masters.append(self)

    def step(self):
        if len(masters) == 2 and self is masters[1] and self.k == 50:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(master_module.Master, "__init__", init)
    monkeypatch.setattr(master_module.Master, "step", step)
    trunk = simulate(fault="none", branches=Branches(lambda run: [
        replace(run.options, fault="rudder-stuck", fault_time=t) for t in (5.0, 6.0, 7.0)],
        after=2.0), **kw)
    assert trunk.summary["status"] == "completed" and len(masters) == 2
    assert [b.summary["status"] for b in trunk.branches] == ["interrupted"]


def test_a_branch_that_cannot_run_fails_alone(built):
    """A branch whose stuck angle is beyond the rudder's travel is a failed branch with the
    message of its run from the start; the fault-free run and the next branch are unaffected.
    A fault just over half a step before a save acts at the point before it, as from the start
    (the save is chosen by the runner's own test)."""
    from orchestrator.simulation import Branches

    kw = {"stop_time": 11.0, "plots": False, "progress": False, "keep_files": False}
    edge = math.nextafter(9.995, math.inf)
    trunk = simulate(fault="none", branches=Branches(lambda run: [
        replace(run.options, fault="rudder-stuck", fault_time=5.0, fault_value_deg=40.0),
        replace(run.options, fault="rudder-stuck", fault_time=edge)], after=9.0), **kw)
    bad, good = trunk.branches
    assert trunk.summary["status"] == "completed"
    assert bad.summary["status"] == "failed"
    assert bad.summary["error"].startswith("--fault-value 40: the rudder cannot stick at 40 deg")
    with pytest.raises(Exception, match="--fault-value 40: the rudder cannot stick"):
        simulate(fault="rudder-stuck", fault_time=5.0, fault_value_deg=40.0, **kw)
    assert good.summary["branched_from_s"] == 9.0
    alone = simulate(fault="rudder-stuck", fault_time=edge, **kw)
    assert np.array_equal(good.results, alone.results)


def test_a_branch_that_leaves_an_fmu_failed_hands_the_rest_to_runs_from_the_start(
        built, monkeypatch):
    """The winch's doStep returns fmi2Fatal in the first branch: that branch fails, no FMU of
    the system is called again, and the second branch runs from the start."""
    from fmpy.fmi1 import FMICallException

    from orchestrator import simulation
    from orchestrator.simulation import Branches

    real, calls = simulation._Run.branch, []

    def branch(self, opt, saves, trunk, origins):
        if not calls:
            def fatal(*args):
                raise FMICallException("fmi2DoStep", 4)

            self.master.slaves["winch"].fmu.fmi2DoStep = fatal
        calls.append(opt.fault_time)
        return real(self, opt, saves, trunk, origins)

    monkeypatch.setattr(simulation._Run, "branch", branch)
    kw = {"stop_time": 8.0, "plots": False, "progress": False, "keep_files": False}
    trunk = simulate(fault="none", branches=Branches(lambda run: [
        replace(run.options, fault="rudder-stuck", fault_time=t) for t in (5.0, 6.0)],
        after=2.0), **kw)
    assert calls == [5.0] and trunk.summary["status"] == "completed"
    first, second = trunk.branches
    assert first.summary["status"] == "failed" and "winch: doStep failed" in first.summary["error"]
    assert second.summary["status"] == "completed" and "branched_from_s" not in second.summary
