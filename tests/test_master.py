"""The master algorithm: initialization, Gauss-Seidel and Jacobi stepping, scenarios."""

from __future__ import annotations

import itertools
import math
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator import scenario, ssp
from orchestrator.master import Master, MasterOptions, SimulationError, Slave, stepping_order
from orchestrator.simulation import open_system, simulate

FIXTURES = Path(__file__).parent / "fixtures"
SYSTEM = np.array([[-1.0, 0.8], [-1.5, -3.0]])  # x' = -x + 0.8 z, z' = -3 z - 1.5 x


@pytest.fixture(scope="module")
def lag_system(tmp_path_factory) -> Path:
    """two_lags.ssd beside resources/lag.fmu, a plain pythonfmu FMU built here."""
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("two_lags")
    FmuBuilder.build_FMU(FIXTURES / "lag_fmu.py", dest=folder / "resources" / "lag.fmu")
    shutil.copy(FIXTURES / "two_lags.ssd", folder / "two_lags.ssd")
    return folder / "two_lags.ssd"


@pytest.fixture(scope="module")
def discrete_system(tmp_path_factory) -> Path:
    """discrete.ssd beside resources/counter.fmu and resources/probe.fmu (plain pythonfmu)."""
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("discrete")
    for name in ("counter", "probe"):
        built = FmuBuilder.build_FMU(FIXTURES / f"{name}_fmu.py", dest=folder / "build")
        (folder / "resources").mkdir(exist_ok=True)
        shutil.move(built, folder / "resources" / f"{name}.fmu")
    shutil.copy(FIXTURES / "discrete.ssd", folder / "discrete.ssd")
    return folder / "discrete.ssd"


def exact(t: float) -> np.ndarray:
    """Closed-form state of the coupled lags at t, from x(0) = 1, z(0) = 0."""
    w, v = np.linalg.eig(SYSTEM)
    return np.real(v @ np.diag(np.exp(w * t)) @ np.linalg.solve(v, [1.0, 0.0]))


def run(ssd: Path, algorithm: str, step: float, stop: float = 2.0, events=()):
    structure = ssp.read(ssd)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = None
    try:
        ssp.check(structure, {n: s.md for n, s in slaves.items()})
        master = Master(structure, slaves, MasterOptions(step=step, stop_time=stop,
                                                          algorithm=algorithm))
        params = {n: {k: p.value for k, p in c.parameters.items()}
                  for n, c in structure.components.items()}
        runner = scenario.ScenarioRunner(list(events), master, structure.units)
        master.initialize(params)
        rows = [(master.time, *master.values)]
        for _ in range(master.n_steps):
            runner.apply(master.time, step)
            master.step()
            rows.append((master.time, *master.values))
        cols = ["time", *master.columns]
        return {c: np.array([r[i] for r in rows]) for i, c in enumerate(cols)}
    finally:
        (master.close() if master else [s.close() for s in slaves.values()])
        structure.close()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_coupled_lags_converge_to_the_exact_response(lag_system, algorithm):
    """The error at t = 2 s against the closed form falls like the step (first order: the
    coupling holds each input over a step) for both algorithms."""
    errors = []
    for h in (0.1, 0.05, 0.025, 0.0125):
        r = run(lag_system, algorithm, h)
        errors.append(float(np.hypot(r["A.y"][-1] - exact(2.0)[0], r["B.y"][-1] - exact(2.0)[1])))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 1.7) and np.all(ratios < 2.3), (errors, ratios)
    assert errors[-1] < 2e-3


def test_gauss_seidel_is_more_accurate_than_jacobi_here(lag_system):
    """Gauss-Seidel uses the first FMU's new output at once: its error is smaller."""
    gs = run(lag_system, "gauss-seidel", 0.05)
    jac = run(lag_system, "jacobi", 0.05)
    e = exact(2.0)
    err_gs = np.hypot(gs["A.y"][-1] - e[0], gs["B.y"][-1] - e[1])
    err_j = np.hypot(jac["A.y"][-1] - e[0], jac["B.y"][-1] - e[1])
    assert err_gs < err_j


def test_initial_values_and_the_whole_trajectory(lag_system):
    """Outputs start at the initial states and follow the closed form all the way."""
    r = run(lag_system, "gauss-seidel", 0.01)
    assert r["A.y"][0] == 1.0 and r["B.y"][0] == 0.0
    ref = np.array([exact(t) for t in r["time"]])
    assert np.max(np.abs(r["A.y"] - ref[:, 0])) < 5e-3
    assert np.max(np.abs(r["B.y"] - ref[:, 1])) < 5e-3


def test_hold_event_overrides_a_connected_input(lag_system):
    """Holding B.u at 0 from t = 1 s decouples B: it then decays freely, z ~ exp(-3 (t - 1))."""
    events = [scenario.Event(1.0, "B", "u", "hold", 0.0)]
    r = run(lag_system, "gauss-seidel", 0.01, events=events)
    i1 = int(np.searchsorted(r["time"], 1.0))
    tail = r["time"] >= 1.0 + 1e-9
    expected = r["B.y"][i1] * np.exp(-3.0 * (r["time"][tail] - r["time"][i1]))
    assert np.allclose(r["B.y"][tail], expected, rtol=1e-9, atol=1e-12)


def test_a_set_on_a_connected_input_acts_for_one_step_only(lag_system):
    """'set' on a connected input (B.u = 0 at 1 s) overrides the connection for the step from
    1 s alone: over it B decays freely, over the next it is driven by A again (Gauss-Seidel: A
    steps first, so B's input is A's output at the end of that step)."""
    r = run(lag_system, "gauss-seidel", 0.01, events=[scenario.Event(1.0, "B", "u", "set", 0.0)])
    i = int(np.searchsorted(r["time"], 1.0 - 1e-9))
    b = math.exp(-3.0 * 0.01)
    assert r["B.y"][i + 1] == pytest.approx(b * r["B.y"][i], rel=1e-12)
    assert r["B.y"][i + 2] == pytest.approx(b * r["B.y"][i + 1] + (1 - b) * -0.5
                                            * r["A.y"][i + 2], rel=1e-12)


def test_events_act_in_time_order_whatever_order_they_are_given_in(lag_system):
    """A release at 1 s listed before the hold at 0.5 s it ends: B is held at 0 from 0.5 s to
    1 s (free decay) and driven by A again after."""
    events = [scenario.Event(1.0, "B", "u", "release", None),
              scenario.Event(0.5, "B", "u", "hold", 0.0)]
    r = run(lag_system, "gauss-seidel", 0.01, events=events)
    t = r["time"]
    i0, i1 = (int(np.searchsorted(t, x - 1e-9)) for x in (0.5, 1.0))
    held = np.arange(i0, i1 + 1)
    assert np.allclose(r["B.y"][held], r["B.y"][i0] * np.exp(-3.0 * (t[held] - t[i0])),
                       rtol=1e-9, atol=1e-12)
    b = math.exp(-3.0 * 0.01)
    assert r["B.y"][i1 + 1] == pytest.approx(b * r["B.y"][i1] + (1 - b) * -0.5
                                             * r["A.y"][i1 + 1], rel=1e-12)


def test_a_hold_on_an_unconnected_input_or_parameter_is_a_set(lag_system):
    """'hold' needs a connection to override; on a tunable parameter or an unconnected input
    it is a 'set' (the value stays, as nothing else sets it), and a fixed parameter cannot be
    changed during a run at all."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    try:
        a = slaves["A"].variables["a"]
        for variability in ("tunable", "fixed"):
            a.variability = variability  # the lag's parameters are fixed; as if tunable
            events = [scenario.Event(0.5, "A", "a", "hold", 2.0)]
            if variability == "fixed":
                with pytest.raises(scenario.ScenarioError, match=r"A\.a: is a fixed parameter; "
                                   "only inputs and tunable parameters change during a run"):
                    scenario.ScenarioRunner(events, master, structure.units)
            else:
                runner = scenario.ScenarioRunner(events, master, structure.units)
                assert [e.action for e in runner.events] == ["set"]
    finally:
        master.close()
        structure.close()


def test_events_on_outputs_and_unknown_variables_are_refused(lag_system):
    """A scenario may only change inputs and tunable parameters, and names must exist."""
    with pytest.raises(scenario.ScenarioError, match=r"A\.y.*only inputs"):
        run(lag_system, "jacobi", 0.1, events=[scenario.Event(0.5, "A", "y", "set", 1.0)])
    with pytest.raises(scenario.ScenarioError, match="no such variable"):
        run(lag_system, "jacobi", 0.1, events=[scenario.Event(0.5, "A", "nope", "set", 1.0)])


@pytest.mark.parametrize("step", [0.0, -0.01, float("nan")])
def test_a_master_refuses_a_step_that_is_not_positive(lag_system: Path, step: float) -> None:
    """A zero, negative or NaN step (no communication points to count) is a
    one-line SimulationError when the master is made, before any FMU is instantiated."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    try:
        with pytest.raises(SimulationError, match=rf"^step must be positive, got {step}$"):
            Master(structure, slaves, MasterOptions(step=step, stop_time=1.0))
        assert not any(s.instantiated for s in slaves.values())
    finally:
        for s in slaves.values():
            s.close()
        structure.close()


def test_step_order_puts_direct_feedthrough_sources_first(lag_system):
    """Without declared feedthrough the preferred order stands; an unknown algorithm fails."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    try:
        assert stepping_order(structure, slaves, ["B", "A"]) == ["B", "A"]
        assert stepping_order(structure, slaves, None) == ["A", "B"]
        with pytest.raises(SimulationError, match="algorithm"):
            Master(structure, slaves, MasterOptions(algorithm="newton"))
    finally:
        for s in slaves.values():
            s.close()


def test_a_stop_time_off_the_step_grid_ends_with_a_shorter_step(lag_system):
    """stop 2.0 s with h = 0.3 s: points k h up to 1.8 s, then one 0.2 s step ending exactly at
    the stop time (not 2.1 s, not 1.8 s); the last step integrates 0.2 s, so the state at 2.0 s
    is the 1.8 s state carried 0.2 s further by the exact lag responses with held inputs."""
    r = run(lag_system, "gauss-seidel", 0.3, stop=2.0)
    assert r["time"].tolist() == [0.0, 0.3, 0.6, 0.8999999999999999, 1.2, 1.5,
                                  1.7999999999999998, 2.0]
    x, z = r["A.y"][-2], r["B.y"][-2]
    a = math.exp(-1.0 * 0.2)
    x_end = a * x + (1 - a) * 0.8 * z  # A: a 1, k 0.8, input z held (Gauss-Seidel: A first)
    b = math.exp(-3.0 * 0.2)
    assert r["A.y"][-1] == pytest.approx(x_end, rel=1e-12)
    assert r["B.y"][-1] == pytest.approx(b * z + (1 - b) * -1.5 / 3.0 * x_end, rel=1e-12)
    j = run(lag_system, "jacobi", 0.3, stop=2.0)  # both from the 1.8 s values, 0.2 s on
    x, z = j["A.y"][-2], j["B.y"][-2]
    assert j["time"][-1] == 2.0
    assert j["A.y"][-1] == pytest.approx(a * x + (1 - a) * 0.8 * z, rel=1e-12)
    assert j["B.y"][-1] == pytest.approx(b * z + (1 - b) * -0.5 * x, rel=1e-12)
    long = run(lag_system, "gauss-seidel", 0.01, stop=100.0)
    assert long["time"][-1] == 100.0 and len(long["time"]) == 10001
    # a stop time just past a grid point: one more, tiny step, not a stretched last one
    assert run(lag_system, "gauss-seidel", 0.1, stop=0.2 + 1e-8)["time"].tolist() == [
        0.0, 0.1, 0.2, 0.2 + 1e-8]
    # and one a rounding error past it (0.07 / 0.01 = 7.000000000000001) is on it: 7 steps
    grid = MasterOptions(step=0.01, stop_time=0.07)
    assert 0.07 / 0.01 > 7 and grid.n_steps == 7 and grid.uniform and grid.point(7) == 0.07


@pytest.mark.parametrize("stage, status, expected", [
    ("instantiated", None, {"A": ["free"], "B": ["free"]}),
    ("initialized", None, {"A": ["terminate", "free"], "B": ["terminate", "free"]}),
    ("initialized", 3, {"A": ["free"], "B": ["terminate", "free"]}),
    ("initialized", 4, {"A": [], "B": []}),  # B is an instance of the same FMU
])
def test_closing_follows_the_fmi_state_machine(lag_system, stage, status, expected):
    """fmi2Terminate only after initialization and not after fmi2Error; after fmi2Fatal no call
    at all to any instance of that FMU (FMI 2.0, 2.1.3 and 4.2.4)."""
    from fmpy.fmi1 import FMICallException

    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    calls: dict[str, list[str]] = {n: [] for n in slaves}
    try:
        if stage == "instantiated":
            for n, sl in slaves.items():
                master._call(n, "instantiate", sl.instantiate)
        else:
            master.initialize({n: {k: p.value for k, p in c.parameters.items()}
                               for n, c in structure.components.items()})
        if status is not None:
            def fail():
                raise FMICallException("fmi2DoStep", status)

            with pytest.raises(SimulationError, match="A: doStep failed"):
                master._call("A", "doStep", fail)
            # at once, not only when closing: no other call (freeing a state) may reach B
            assert slaves["B"].failed_status == (4 if status == 4 else None)
        for n, sl in slaves.items():
            real_terminate, real_free = sl.fmu.terminate, sl.fmu.fmi2FreeInstance
            sl.fmu.terminate = lambda n=n, f=real_terminate: (calls[n].append("terminate"), f())
            sl.fmu.fmi2FreeInstance = lambda c, n=n, f=real_free: (calls[n].append("free"), f(c))
        master.close()
        master.close()  # a second close calls nothing
        assert calls == expected
    finally:
        for sl in slaves.values():
            if sl.instantiated and sl.failed_status == 4:  # free what the test kept alive
                sl.failed_status = None
                sl.close()
        structure.close()


def test_a_failed_instantiation_names_the_component_and_the_fmus_message(lag_system):
    """fmpy raises a bare Exception when fmi2Instantiate returns NULL; the master's error names
    the component and carries the FMU's last logged error."""
    structure = ssp.read(lag_system)
    sl = Slave("A", structure.components["A"].path)

    def refuse(**_):
        sl.receive(3, "licence server not reachable")
        raise Exception("Failed to instantiate model")

    sl.fmu.instantiate = refuse
    with pytest.raises(SimulationError, match=r"^A: fmi2Instantiate failed: licence server not "
                       "reachable$"):
        sl.instantiate()
    sl.close()
    structure.close()


@pytest.mark.parametrize("status, says", [
    (2, "A: doStep failed (fmi2Discard) at t = 0.300 s: step rejected: Newton iteration failed"),
    (3, "A: doStep failed at t = 0.300 s: step rejected: Newton iteration failed"),
    (5, "A: doStep failed (fmi2Pending: this master does not run asynchronous steps) at "
        "t = 0.300 s: step rejected: Newton iteration failed"),
])
def test_a_failed_step_is_named_by_what_the_fmu_logged_during_it(lag_system, status, says):
    """The error of a failed doStep carries the failing message the FMU logged during that
    call, not a warning it logged earlier or during it nor an info after it, and the returned
    status unless it is fmi2Error. After
    fmi2Discard the FMU is still terminated and freed (FMI 2.0, 4.2.2); after fmi2Pending the
    step is cancelled with fmi2CancelStep (only fmi2GetStatus and fmi2CancelStep may follow
    it) and the FMU freed, not terminated (stepCanceled allows fmi2FreeInstance only: 4.2.4,
    the FMU SDK's MASK_fmi2Terminate)."""
    from fmpy.fmi1 import FMICallException

    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    a, calls = slaves["A"], []
    try:
        master.initialize({n: {k: p.value for k, p in c.parameters.items()}
                           for n, c in structure.components.items()})
        a.receive(1, "input u near its limit")
        real_step = a.fmu.fmi2DoStep

        def do_step(c, t, h, final):
            if master.k == 3:
                a.receive(1, "step size reduced to 1e-6 s")
                a.receive(status if status != 5 else 3,
                          "step rejected: Newton iteration failed")
                a.receive(0, "restoring the last accepted state")
                raise FMICallException("fmi2DoStep", status)
            return real_step(c, t, h, final)

        a.fmu.fmi2DoStep, a.fmu.cancelStep = do_step, lambda: calls.append("cancel")
        real_terminate = a.fmu.terminate
        a.fmu.terminate = lambda: (calls.append("terminate"), real_terminate())
        with pytest.raises(SimulationError) as err:
            for _ in range(5):
                master.step()
        assert str(err.value) == says
    finally:
        master.close()
        structure.close()
    assert calls == {2: ["terminate"], 3: [], 5: ["cancel"]}[status]


@pytest.mark.parametrize("step, stop", [(0.1, 0.3), (0.1, 0.7), (0.25, 1.0), (0.3, 1.0)])
def test_no_step_passes_the_declared_stop_time(lag_system, monkeypatch, step, stop):
    """FMI 2.0, 2.1.6: an FMU may refuse to step past the stopTime of fmi2SetupExperiment. With
    0.1 s steps to 0.3 s the last step ends at 0.1 + 0.1 + 0.1 = 0.30000000000000004: the
    declared stopTime is that end (the stop time itself where the grid meets it, and for a
    shorter last step), and no doStep ends past it."""
    import fmpy.fmi2

    declared, ends = [], []
    real_setup, real_step = fmpy.fmi2.FMU2Slave.setupExperiment, Slave.do_step
    monkeypatch.setattr(fmpy.fmi2.FMU2Slave, "setupExperiment",
                        lambda self, tol, start, stop_time: (declared.append(stop_time),
                                                            real_setup(self, tol, start,
                                                                       stop_time))[1])
    monkeypatch.setattr(Slave, "do_step", lambda self, t, h, final: (
        ends.append(t + h), real_step(self, t, h, final))[1])
    run(lag_system, "gauss-seidel", step, stop=stop)
    assert len(set(declared)) == 1 and max(ends) <= declared[0]
    assert declared[0] == pytest.approx(stop, abs=1e-12) and declared[0] >= stop


def test_an_fmu_that_ends_the_simulation_completes_the_run(built, tmp_path, monkeypatch):
    """A doStep returning fmi2Discard with fmi2GetBooleanStatus(fmi2Terminated) true (FMI 2.0,
    4.2.3; a Modelica terminate()): the run is completed at that step's start, the summary
    names the component, the time and its message, and every FMU is terminated and freed. A
    Discard without it (the FMU cannot tell) stays a failure."""
    import fmpy.fmi2
    from fmpy.fmi1 import FMICallException


    real_instantiate, terminated = Slave.instantiate, []

    def instantiate(self):
        real_instantiate(self)
        if self.name == "wind":
            real_step = self.fmu.fmi2DoStep

            def do_step(c, t, h, final):
                if t >= 1.0 - 1e-9:
                    self.receive(2, "wind record ends")
                    raise FMICallException("fmi2DoStep", 2)
                return real_step(c, t, h, final)

            self.fmu.fmi2DoStep = do_step
            self.fmu.getBooleanStatus = lambda kind: kind == fmpy.fmi2.fmi2Terminated and ends

    real_terminate = fmpy.fmi2.FMU2Slave.terminate
    monkeypatch.setattr(Slave, "instantiate", instantiate)
    monkeypatch.setattr(fmpy.fmi2.FMU2Slave, "terminate", lambda self: (
        terminated.append(self.instanceName), real_terminate(self))[1])
    for ends in (True, False):
        terminated.clear()
        r = simulate(fault="none", stop_time=3.0, plots=False, progress=False,
                     out_dir=str(tmp_path / f"r{ends}"))
        assert r.results["time"][-1] == pytest.approx(1.0)
        if ends:
            assert (r.summary["status"], r.summary["error"]) == ("completed", None)
            assert r.summary["ended_by"] == {"component": "wind", "time_s": pytest.approx(1.0),
                                             "message": "wind record ends"}
            assert len(terminated) == 5, terminated
        else:
            assert r.summary["status"] == "failed" and r.summary["ended_by"] is None
            assert "wind: doStep failed (fmi2Discard) at t = 1.000 s: wind record ends" == \
                r.summary["error"]


def test_a_failed_step_of_a_pythonfmu_fmu_fails_the_run_though_it_says_terminated(built,
                                                                                    tmp_path):
    """pythonfmu 0.7 sets fmi2Terminated after every doStep that returns fmi2Discard, also when
    the step failed: the aircraft diverging under a held 1e9 N tether force logs an error and
    returns False. The run is failed with that message (exit code 1), not completed as ended
    by the aircraft, and keeps its results."""
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text('[[event]]\ntime = 1.0\nvariable = "aircraft.tether_force_z"\n'
                             'action = "hold"\nvalue = 1e9\n')
    r = simulate(fault="none", stop_time=2.0, scenario_file=str(scenario_file), plots=False,
                 progress=False, out_dir=str(tmp_path / "r"))
    assert (r.summary["status"], r.summary["ended_by"]) == ("failed", None)
    assert r.summary["error"].startswith("aircraft: doStep failed (fmi2Discard) at t = 1.000 s: "
                                         "aircraft state diverged at t = 1.010 s")
    assert r.results["time"][-1] == pytest.approx(1.0)
    assert len((tmp_path / "r" / "results.csv").read_text().splitlines()) == 1 + 101


def test_the_log_of_an_fmu_is_bounded_and_its_warnings_counted(lag_system):
    """An FMU that logs at every step keeps the last MESSAGES_KEPT messages in memory, counts
    them all, and counts its warnings with the first one's text."""
    from orchestrator.master import MESSAGES_KEPT

    structure = ssp.read(lag_system)
    sl = Slave("A", structure.components["A"].path)
    try:
        for k in range(5 * MESSAGES_KEPT):
            sl.receive(1 if k % 2 else 0, f"message {k}\nsecond line {k}")
        assert len(sl.messages) == MESSAGES_KEPT and sl.received == 5 * MESSAGES_KEPT
        assert sl.warnings == 5 * MESSAGES_KEPT // 2 and sl.first_warning == "second line 1"
        assert sl.last_error() == f"second line {5 * MESSAGES_KEPT - 1}"  # the last warning
    finally:
        sl.close()
        structure.close()


def test_an_fmus_warnings_reach_the_user(lag_system, tmp_path):
    """FMI 2.0 (2.1.3): the master is expected to show an fmi2Warning's message to the user.
    B warns at each step its input exceeds u_limit: the run completes, says so on stderr with
    the count and the first message, and keeps both in summary.json."""
    import json
    import subprocess
    import sys

    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(lag_system),
                           "--stop-time", "1", "--step", "0.1", "--set", "B.u_limit=0.5",
                           "--quiet", "--no-plots", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    r = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    # B's input over each step is A's output: after A's step when Gauss-Seidel steps A first
    u = r["Ay"][1:] if summary["order"][0] == "A" else r["Ay"][:-1]
    warned = np.flatnonzero(np.abs(u) > 0.5)
    first = f"input u = {u[warned[0]]:.3g} beyond u_limit at t = {r['time'][warned[0]]:.3g} s"
    assert summary["fmu_warnings"] == {"B": {"count": len(warned), "first": first}}
    assert 0 < len(warned) < len(u)
    assert proc.stderr.strip() == (f"awes-cosim: warning: B logged {len(warned)} warnings (the "
                                   f"first: {first})")


def test_a_step_that_returns_a_warning_without_a_message_is_counted(lag_system):
    """fmi2Warning returned by fmi2DoStep with nothing logged (an FMU whose logging categories
    filter it) is counted as a warning, with the time; one that logged is counted once."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    params = {n: {k: p.value for k, p in c.parameters.items()}
              for n, c in structure.components.items()}
    b = slaves["B"]
    try:
        real = b.fmu.fmi2DoStep

        def do_step(c, t, h, final):
            status = real(c, t, h, final)
            if master.k == 3:  # a warning it logs
                b.receive(1, "logged")
            return 1 if master.k in (3, 5) else status

        b.fmu.fmi2DoStep = do_step
        master.initialize(params)
        while master.k < master.n_steps:
            master.step()
        assert b.warnings == 2 and b.first_warning == "logged"
        assert b.messages[-1][1:] == (1, "fmi2DoStep returned fmi2Warning at t = 0.500 s "
                                         "without a message")
        assert slaves["A"].warnings == 0
    finally:
        master.close()
        structure.close()


def test_every_step_is_the_step_size_and_says_whether_a_state_may_come_back(built):
    """doStep gets the step size itself, bit for bit, at every point (0.1 s steps to 0.7 s:
    the differences of the points k h are not all 0.1), and noSetFMUStatePriorToCurrentPoint
    true unless a saved state may still be restored (FMI 2.0, 4.2.2): false from a save until
    it is freed."""
    with open_system(fault="none", stop_time=0.7, step=0.01) as (master, params):
        master.initialize(params)
        calls = []
        for name, s in master.slaves.items():
            def do_step(c, t, h, final, real=s.fmu.fmi2DoStep, name=name):
                calls.append((master.k, name, h, final))
                return real(c, t, h, final)

            s.fmu.fmi2DoStep = do_step
        points = [master.point(k) for k in range(master.n_steps + 1)]
        assert len({b - a for a, b in itertools.pairwise(points)}) > 1  # why h is not end - t
        for _ in range(20):
            master.step()
        saved = master.save_state()
        for _ in range(20):
            master.step()
        master.free_state(saved)
        while master.k < master.n_steps:
            master.step()
    assert len(calls) == 70 * len(master.slaves)
    assert {h for _, _, h, _ in calls} == {0.01}
    assert all(final == (not 20 <= k < 40) for k, _, _, final in calls)


def test_an_output_not_a_number_until_initialization_ends_does_not_stall_it(lag_system):
    """An output an FMU leaves NaN in Initialization Mode (as some tools do until
    fmi2ExitInitializationMode) is no change from sweep to sweep: the fixed point converges
    in as many sweeps as without it, and the output takes its value after initialization."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    params = {n: {k: p.value for k, p in c.parameters.items()}
              for n, c in structure.components.items()}
    try:
        b, real_get = slaves["B"], slaves["B"].get_outputs

        def get_outputs():
            real_get()
            if not b.initialized:
                b.out_values[:] = np.nan

        b.get_outputs = get_outputs
        sweeps = master.initialize(params)
        assert sweeps <= 3 and master.values[master.columns.index("B.y")] == 0.0
    finally:
        master.close()
        structure.close()


@pytest.mark.parametrize("gain, limit", [(0.5, 100), (2.0, 5)])
def test_initialization_iterates_connected_values_to_their_fixed_point(lag_system: Path,
                                                                       gain: float,
                                                                       limit: int) -> None:
    """Lags whose outputs follow their inputs in Initialization Mode, A.y = g A.u + 1 and
    B.y = g B.u, coupled in a loop: with g = 0.5 the sweeps reach the fixed point
    A.y = 1 / (1 - g^2) = 4/3, B.y = 2/3, each Gauss-Seidel sweep (B fed A's new value)
    shrinking the error fourfold down to init_tolerance 1e-10; with g = 2 there is none to
    reach and the run is refused after init_max_iterations."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0,
                                                     init_max_iterations=limit))
    params = {n: {k: p.value for k, p in c.parameters.items()}
              for n, c in structure.components.items()}
    try:
        for name, bias in (("A", 1.0), ("B", 0.0)):
            s = slaves[name]
            s.get_outputs = lambda s=s, bias=bias: s.out_values.__setitem__(
                slice(None), gain * s.in_values[0] + bias)
        if gain > 1.0:
            with pytest.raises(SimulationError, match=r"^initialization did not converge in 5 "
                               r"sweeps \(largest change in [AB]\.y\)$"):
                master.initialize(params)
            return
        sweeps = master.initialize(params)
        y = dict(zip(master.columns, master.values, strict=True))
        assert y["A.y"] == pytest.approx(4.0 / 3.0, abs=1e-9)
        assert y["B.y"] == pytest.approx(2.0 / 3.0, abs=1e-9)
        assert 15 <= sweeps <= 20  # 1e-10 = 4^-16.6; Jacobi sweeps (2^-n) would take ~33
    finally:
        master.close()
        structure.close()


def test_declared_feedthrough_orders_the_sweep_and_a_true_loop_is_refused(lag_system):
    """ModelStructure dependencies (edited in the loaded descriptions): A.y depending on A.u puts
    A first whatever the preference; a dependency on a state is not feedthrough; both outputs
    depending on their inputs close an algebraic loop, named variable by variable."""
    from types import SimpleNamespace

    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}

    def depend(name: str, *on) -> None:
        slaves[name].md.outputs[0].dependencies = list(on)

    def var(name: str, comp: str):
        return slaves[comp].variables[name]

    try:
        state = SimpleNamespace(name="der_x", causality="local")
        depend("A", state)
        depend("B", state)
        assert stepping_order(structure, slaves, ["B", "A"]) == ["B", "A"]
        depend("A", var("u", "A"))
        assert stepping_order(structure, slaves, ["B", "A"]) == ["A", "B"]
        depend("B", var("u", "B"))
        with pytest.raises(SimulationError, match=r"algebraic loop through direct feedthrough: "
                           r"(A\.y -> B\.u -> B\.y -> A\.u -> A\.y|"
                           r"A\.u -> A\.y -> B\.u -> B\.y -> A\.u)"):
            stepping_order(structure, slaves, None)
    finally:
        for s in slaves.values():
            s.close()


@pytest.fixture(scope="module")
def unitless_system(tmp_path_factory) -> Path:
    """unitless.ssd beside resources/gain.fmu, a plain pythonfmu FMU without units."""
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("unitless")
    built = FmuBuilder.build_FMU(FIXTURES / "gain_fmu.py", dest=folder / "build")
    (folder / "resources").mkdir()
    shutil.move(built, folder / "resources" / "gain.fmu")
    shutil.copy(FIXTURES / "unitless.ssd", folder / "unitless.ssd")
    return folder / "unitless.ssd"


def test_connector_units_convert_between_fmus_that_declare_none(unitless_system):
    """SSP 1.0: a connector's unit is its variable's, the FMU's own only where the connector
    gives none. FMUs without units joined by connectors in deg and rad, degC and K: 90 deg
    arrives as pi/2 rad and 20 degC as 293.15 K, from initialization on; a parameter bound
    in deg to a connector in rad, 180 deg, as pi."""
    r = run(unitless_system, "gauss-seidel", 0.05, stop=0.1)
    assert np.allclose(r["A.y"], 90.0) and np.allclose(r["C.y"], 20.0)
    assert np.allclose(r["B.y"], math.pi / 2.0 + math.pi, rtol=1e-15)
    assert np.allclose(r["D.y"], 293.15, rtol=1e-15)


@pytest.mark.parametrize("algorithm, lag", [("gauss-seidel", 0), ("jacobi", 1)])
def test_integer_and_boolean_connections_carry_their_values(discrete_system, algorithm, lag):
    """A counter's Integer and Boolean outputs reach the probe's inputs as the numbers they are
    (after the counter's step with Gauss-Seidel, one step late with Jacobi), next to a Real
    connection with a linear transformation; the Integer output is recorded as a column."""
    r = run(discrete_system, algorithm, 0.01, stop=0.1)
    k = np.arange(len(r["time"]))
    assert np.array_equal(r["counter.ticks"], k)
    assert np.array_equal(r["counter.odd"], k % 2)
    seen = np.maximum(k - lag, 0)[1:]
    assert np.array_equal(r["probe.count_seen"][1:], seen)
    assert np.array_equal(r["probe.flag_seen"][1:], seen % 2)
    assert np.array_equal(r["probe.twice"][1:], 2 * seen)
    assert np.allclose(r["probe.scaled"][1:], (0.5 * seen + 1.0) * seen)  # gain = 0.5 level + 1


def test_a_release_of_an_input_nothing_holds_is_refused(lag_system):
    """A 'release' with no 'hold' before it (or after a release already gave the input back)
    would change nothing: refused, naming the event, instead of recorded as applied."""
    for events in ([scenario.Event(1.0, "B", "u", "release", None, origin="s.toml: event 1")],
                   [scenario.Event(0.5, "B", "u", "hold", 0.0),
                    scenario.Event(0.7, "B", "u", "release", None),
                    scenario.Event(0.9, "B", "u", "release", None, origin="s.toml: event 3")]):
        with pytest.raises(scenario.ScenarioError, match=r"^s\.toml: event \d: B\.u: 'release' "
                           r"at 0?\.?\d+ s, but no 'hold' event holds it before$"):
            run(lag_system, "gauss-seidel", 0.01, events=events)


def test_a_not_a_number_time_or_a_fractional_integer_is_refused(discrete_system: Path,
                                                                  tmp_path: Path) -> None:
    """A scenario's time = nan (valid TOML) would never be due and would unsort the events
    after it; 2.5 for the Integer probe.count would act as 2: both refused, naming the event."""
    path = tmp_path / "s.toml"
    path.write_text('[[event]]\ntime = nan\nvariable = "probe.gain"\nvalue = 1.0\n')
    structure = ssp.read(discrete_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.01, stop_time=0.1))
    try:
        with pytest.raises(scenario.ScenarioError, match=rf"^{re.escape(str(path))}: event 1: "
                           r"time nan s: must be at or after the start of the run, 0 s$"):
            scenario.ScenarioRunner(scenario.load(path), master, structure.units)
        for action in ("set", "hold"):
            with pytest.raises(scenario.ScenarioError,
                               match=r"probe\.count: value 2\.5 is not a Integer$"):
                scenario.ScenarioRunner([scenario.Event(0.05, "probe", "count", action, 2.5)],
                                        master, structure.units)
        runner = scenario.ScenarioRunner([scenario.Event(0.05, "probe", "count", "hold", 3.0)],
                                         master, structure.units)
        assert runner.events[0].value == 3 and isinstance(runner.events[0].value, int)
    finally:
        master.close()
        structure.close()


def test_a_connected_boolean_input_can_be_held_and_released(discrete_system):
    """hold probe.flag = true from 0.045 s, release at 0.075 s: the probe sees true in between
    whatever the counter says, and the counter's value again after."""
    events = [scenario.Event(0.045, "probe", "flag", "hold", True),
              scenario.Event(0.075, "probe", "flag", "release", None)]
    r = run(discrete_system, "gauss-seidel", 0.01, stop=0.1, events=events)
    t, k = r["time"], np.arange(len(r["time"]))
    held = (t > 0.045) & (t < 0.075 + 1e-9)
    assert np.array_equal(r["probe.flag_seen"][held], np.ones(held.sum()))
    free = (t > 0.0) & ~held
    assert np.array_equal(r["probe.flag_seen"][free], k[free] % 2)


def test_an_fmu_allowed_once_per_process_is_not_used_twice(lag_system):
    """Both lags run one FMU; were it flagged canBeInstantiatedOnlyOncePerProcess, the check
    names the two components instead of instantiating it twice."""
    import fmpy

    with ssp.read(lag_system) as structure:
        mds = {n: fmpy.read_model_description(str(c.path))
               for n, c in structure.components.items()}
        ssp.check(structure, mds)  # as built: several instances allowed
        for md in mds.values():
            md.coSimulation.canBeInstantiatedOnlyOncePerProcess = True
        with pytest.raises(ssp.SystemStructureError,
                           match=r"components 'A' and 'B' use one FMU .*lag\.fmu.* only once"):
            ssp.check(structure, mds)


def test_a_saved_state_replays_the_closed_loop_bit_for_bit(built):
    """Master.save_state at 30 s, then the rudder sticks at 31 s and 3 s more are run; restored,
    the same 3 s give the same values bit for bit (every FMU's integrators, filters, detector,
    sampled controller clock and wind generator, and the master's connection values, are in the
    state). Restored once more (a state is reusable) and run without the fault, they differ."""
    with open_system(fault="none", stop_time=34.0) as (master, params):
        master.initialize(params)
        while master.time < 30.0 - 1e-9:
            master.step()
        saved = master.save_state()

        def branch(events) -> np.ndarray:
            runner = scenario.ScenarioRunner(events, master, master.structure.units)
            rows = []
            while master.k < master.n_steps:
                runner.apply(master.time, 0.01)
                master.step()
                rows.append(master.values.copy())
            return np.array(rows)

        first = branch(scenario.rudder_fault(31.0, 5.0))
        master.restore_state(saved)
        assert master.time == 30.0 and master.k == 3000
        again = branch(scenario.rudder_fault(31.0, 5.0))
        master.restore_state(saved)
        healthy = branch([])
        master.free_state(saved)
        master.free_state(saved)  # freeing twice is harmless
    assert first.shape == (400, len(master.columns)) and np.isfinite(first).all()
    assert np.array_equal(first, again)
    rudder = master.columns.index("aircraft.rudder")
    assert np.abs(first[-1] - healthy[-1]).max() > 0.0
    assert not np.array_equal(first[:, rudder], healthy[:, rudder])


SOURCE = """from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Source(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = {value}
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
"""


def test_two_vendors_scripts_of_one_name_each_run_their_own_code(tmp_path):
    """Two plain pythonfmu FMUs, each from a script model.py with a class Source (y = 1 and
    y = 42): pythonfmu's wrapper imports the entry module by name, yet in one system, and in a
    later run in the same process, each runs its own code."""
    import subprocess
    import sys

    components = []
    for name, value in (("one", 1.0), ("answer", 42.0)):
        script = tmp_path / name / "model.py"
        script.parent.mkdir()
        script.write_text(SOURCE.format(value=value))
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d",
                        str(tmp_path / "resources")], check=True, capture_output=True)
        (tmp_path / "resources" / "Source.fmu").rename(tmp_path / "resources" / f"{name}.fmu")
        components.append(
            f'<ssd:Component name="{name}" source="resources/{name}.fmu"><ssd:Connectors>'
            '<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
            "</ssd:Connectors></ssd:Component>")
    text = (FIXTURES / "two_lags.ssd").read_text()
    head = text[:text.index("<ssd:Elements>") + len("<ssd:Elements>")]
    for names in (("one", "answer"), ("answer",)):
        ssd = tmp_path / f"{'_'.join(names)}.ssd"
        ssd.write_text(head + "".join(c for c in components if any(f'"{n}"' in c for n in names))
                       + "</ssd:Elements></ssd:System></ssd:SystemStructureDescription>")
        r = run(ssd, "gauss-seidel", 0.1, stop=0.2)
        assert {n: r[f"{n}.y"].tolist() for n in names} == {
            n: [{"one": 1.0, "answer": 42.0}[n]] * 3 for n in names}


def test_a_saved_state_holds_the_overrides_of_its_point(built):
    """The master's part of a state: an input held after the save is not held once the state
    is restored, and a one-step override pending at the save acts again after each restore;
    so the same steps from the state give the same values, bit for bit."""
    with open_system(fault="none", stop_time=0.5) as (master, params):
        master.initialize(params)
        for _ in range(5):
            master.step()

        def steps(n: int) -> np.ndarray:
            rows = []
            for _ in range(n):
                master.step()
                rows.append(master.values.copy())
            return np.array(rows)

        saved = master.save_state()
        master.hold("aircraft", "wind_x", 5.0)
        held = steps(5)
        master.restore_state(saved)
        assert np.isnan(master.routes["aircraft"].held).all()
        plain = steps(5)
        master.restore_state(saved)
        assert np.array_equal(steps(5), plain) and not np.array_equal(held, plain)
        master.free_state(saved)

        master.override_once("aircraft", "wind_x", 5.0)
        saved = master.save_state()
        first = steps(3)
        master.restore_state(saved)
        again = steps(3)
        master.free_state(saved)
    assert np.array_equal(first, again)


def test_saved_states_are_freed_after_an_fmi2error(built):
    """After fmi2Error an FMU may still be set to, or freed of, a state it gave (FMI 2.0,
    2.1.3: only fmi2Fatal forbids every further call): free_state frees every FMU's state."""
    from fmpy.fmi1 import FMICallException

    with open_system(fault="none", stop_time=0.5) as (master, params):
        master.initialize(params)
        saved = master.save_state()
        freed = []
        for name, s in master.slaves.items():
            real = s.fmu.freeFMUstate
            s.fmu.freeFMUstate = lambda state, name=name, real=real: (freed.append(name),
                                                                       real(state))

        def fail():
            raise FMICallException("fmi2DoStep", 3)

        with pytest.raises(SimulationError, match="winch: doStep failed"):
            master._call("winch", "doStep", fail)
        master.free_state(saved)
    assert sorted(freed) == sorted(master.slaves)


def test_a_state_is_refused_for_an_fmu_that_cannot_save_one(lag_system):
    """The plain pythonfmu lag FMU declares canGetAndSetFMUstate="false": one message naming
    the component, before any FMU is asked."""
    structure = ssp.read(lag_system)
    slaves = {n: Slave(n, c.path) for n, c in structure.components.items()}
    master = Master(structure, slaves, MasterOptions(step=0.1, stop_time=1.0))
    try:
        master.initialize({n: {k: p.value for k, p in c.parameters.items()}
                           for n, c in structure.components.items()})
        with pytest.raises(SimulationError, match="A: its FMU cannot save its state"):
            master.save_state()
    finally:
        master.close()
        structure.close()


def test_a_run_past_its_timeout_stops_between_steps_and_keeps_its_results(lag_system, tmp_path):
    """--timeout: a run whose wall-clock time passes the limit (0.5 s for 1e5 s of the lags,
    which take minutes) stops at the next communication point, failed, with its results so
    far written, and its FMUs closed as usual."""
    t0 = time.monotonic()
    r = simulate(structure=str(lag_system), fault="none", stop_time=1e5, step=0.1, timeout=0.5,
                 plots=False, progress=False, out_dir=str(tmp_path / "r"))
    assert time.monotonic() - t0 < 5.0
    assert r.summary["status"] == "failed"
    assert re.fullmatch(r"timed out: more than --timeout 0.5 s of wall-clock time \(at t = "
                        r"[0-9.]+ s\)", r.summary["error"]), r.summary["error"]
    assert 0.0 < r.summary["sim_time_s"] < 1e5
    rows = np.genfromtxt(tmp_path / "r" / "results.csv", delimiter=",", names=True)
    assert rows["time"][-1] == pytest.approx(r.summary["sim_time_s"])


def test_an_fmu_call_stuck_past_the_timeout_is_interrupted(lag_system, tmp_path, monkeypatch):
    """An FMU whose doStep never returns (B from 0.5 s on): STUCK_GRACE s after the timeout
    the watchdog interrupts the call inside the FMU's Python code, the run ends failed saying
    so, with its results to 0.5 s, and the next run in this process runs as usual (no
    interrupt left over). Off the main thread too, as in a Dask worker."""
    import threading

    import orchestrator.simulation as sim

    monkeypatch.setattr(sim, "STUCK_GRACE", 0.5)
    results = {}

    def run(name: str, **kw):
        results[name] = simulate(structure=str(lag_system), stop_time=2.0, step=0.1,
                                 plots=False, progress=False, out_dir=str(tmp_path / name), **kw)

    t0 = time.monotonic()
    run("stuck", timeout=1.0, overrides=["B.hang_after=0.5"])
    assert time.monotonic() - t0 < 10.0
    r = results["stuck"]
    assert r.summary["status"] == "failed"
    assert r.summary["error"].startswith("timed out: more than --timeout 1 s of wall-clock "
                                         "time (stuck in an FMU call, interrupted) (at t = 0.50 s")
    assert r.summary["sim_time_s"] == pytest.approx(0.5)
    worker = threading.Thread(target=run, args=("thread",),
                              kwargs={"timeout": 1.0, "overrides": ["A.hang_after=0.3"]})
    worker.start()
    worker.join(timeout=30)
    assert not worker.is_alive()
    assert results["thread"].summary["status"] == "failed"
    assert "stuck in an FMU call, interrupted" in results["thread"].summary["error"]
    time.sleep(0.7)  # past any watchdog of the runs above
    run("after", timeout=30.0)
    assert (results["after"].summary["status"], results["after"].summary["error"]) == (
        "completed", None)


STUCK_THEN_PROFILED = """
import os, sys
import orchestrator.simulation as sim
from orchestrator import simulate
sim.STUCK_GRACE = 0.5
r = simulate(structure=sys.argv[1], stop_time=2.0, step=0.1, plots=False, progress=False,
             out_dir=sys.argv[2], timeout=3.0, overrides=["B.hang_after=0.5"])
print(r.summary["error"], flush=True)
sys.setprofile(lambda frame, event, arg: None)  # as cProfile, coverage or a debugger would
print(sum(len(str(i)) for i in range(1000)), flush=True)
os._exit(0)  # pythonfmu's native library may corrupt the heap in a full teardown
"""


def test_after_a_stuck_call_was_interrupted_a_profiled_interpreter_runs_on(lag_system, tmp_path):
    """The watchdog's exception is taken in the run's thread, not withdrawn with
    PyThreadState_SetAsyncExc(thread, NULL), which leaves CPython 3.11's eval breaker set: the
    next Python call under a profile or trace function then never returns (measured: the
    process spun until killed, deaf to SIGTERM)."""
    import subprocess
    import sys

    script = tmp_path / "stuck.py"
    script.write_text(STUCK_THEN_PROFILED)
    # the script ends with os._exit, which skips the removal of the FMU's extraction folder at
    # exit: extract it under tmp_path
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    done = subprocess.run([sys.executable, str(script), str(lag_system), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60, env=env)
    lines = done.stdout.splitlines()
    assert done.returncode == 0, done.stderr[-2000:]
    assert "stuck in an FMU call, interrupted" in lines[0]
    assert lines[1] == "2890"


def test_a_watchdog_firing_as_the_run_closes_still_closes_every_fmu(lag_system, tmp_path):
    """The watchdog's RunTimeout lands at the next Python call of the run's thread: if that is
    disarm itself (the run's last step done, its FMUs not yet closed), the FMUs are still
    terminated and freed and the run keeps its results. The moment is made exact with a
    trace function that fires the watchdog on the line that calls disarm."""
    import inspect
    import sys

    import orchestrator.master as master_module
    import orchestrator.simulation as sim

    source, first = inspect.getsourcelines(sim.simulate)
    calls = [first + k for k, line in enumerate(source) if line.strip() == "stop.disarm()"]
    assert len(calls) == 1
    fired = []

    def on_simulate(frame, event, arg):
        if event == "line" and frame.f_lineno == calls[0] and not fired:
            fired.append(frame.f_locals["stop"])
            fired[0]._interrupt()  # its RunTimeout is raised on this line, before the call
        return on_simulate

    def tracer(frame, event, arg):
        return on_simulate if frame.f_code is sim.simulate.__code__ else None

    open_before = set(master_module._INSTANCES)
    previous = sys.gettrace()
    sys.settrace(tracer)
    try:
        r = simulate(structure=str(lag_system), fault="none", stop_time=1.0, step=0.1,
                     timeout=600.0, plots=False, progress=False, out_dir=str(tmp_path / "r"))
    finally:
        sys.settrace(previous)
    assert len(fired) == 1 and fired[0].timed_out
    assert set(master_module._INSTANCES) == open_before  # every FMU of the run freed
    assert r.summary["status"] == "completed"
    rows = np.genfromtxt(tmp_path / "r" / "results.csv", delimiter=",", names=True)
    assert rows["time"][-1] == pytest.approx(1.0)


def test_an_output_passed_on_as_nan_or_inf_fails_the_run_where_it_started(lag_system, tmp_path):
    """A's lag made unstable and uncoupled (a = -1000 1/s, k = 0: y = e^(100 n) after n steps
    of 0.1 s from x0 = 1) overflows to inf in its doStep ending at 0.8 s (e^800 > 1.8e308).
    FMI has no status for it, so without a check the inf reaches B the step after and the run
    "completes" with inf and NaN columns. The run fails there, naming the output, the time and
    the input it feeds, with its results up to the step before, all finite. Each algorithm
    checks it."""
    for algorithm in ("jacobi", "gauss-seidel"):
        out = tmp_path / algorithm
        r = simulate(structure=str(lag_system), fault="none", stop_time=3.0, step=0.1,
                     algorithm=algorithm, overrides=["A.a=-1000", "A.k=0", "A.x0=1"], plots=False,
                     progress=False, out_dir=str(out))
        assert r.summary["status"] == "failed", algorithm
        assert r.summary["error"] == "A.y is inf at t = 0.800 s, an output passed to B.u"
        rows = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
        assert rows["time"][-1] == pytest.approx(0.7)
        assert np.isfinite(rows["Ay"]).all()
        assert rows["Ay"][-1] == pytest.approx(math.exp(700.0))
