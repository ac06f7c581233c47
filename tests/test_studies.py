"""The paper study and the fault campaign, through the Dask path (a LocalCluster)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.campaign import draw, run_campaign
from orchestrator.paper import reproduce
from orchestrator.results import load_results
from orchestrator.summary import distance_to_reference

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def paper(built, tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce(out, workers=2, variants=False, log=lambda *a: None)


def test_paper_writes_every_figure_and_the_table(paper):
    """Figs 8-17 and table.csv/json, one row per fault point and AFTC setting; table.json also
    says which FMUs and packages computed it."""
    out, tables = paper
    for name in ("fig08_rudder", "fig09_trajectory_no_aftc", "fig10_altitude", "fig11_residual",
                 "fig12_trajectory_aftc", "fig13_moments", "fig14_altitude_no_aftc",
                 "fig15_altitude_aftc", "fig16_distance_no_aftc", "fig17_distance_aftc"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    with (out / "table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {(r["position"], r["aftc"]) for r in rows} == {
        (p, a) for p in ("bottom", "ascending", "top", "descending") for a in ("True", "False")}
    written = json.loads((out / "table.json").read_text())
    assert written["rows"] == json.loads(json.dumps(tables["rows"]))
    provenance = written["provenance"]  # the no-failure run's, from its worker
    assert set(provenance["components"]) == {"aircraft", "tether", "winch", "controller", "wind"}
    assert provenance["numpy"] == np.__version__


def test_a_study_without_variants_leaves_no_earlier_errata_beside_its_table(tmp_path):
    """paper --no-variants into a folder holding an earlier study's errata.csv/json: they are
    removed, not left beside a table they were not computed with."""
    from orchestrator.paper import _write_tables

    for name in ("errata.csv", "errata.json", "notes.txt"):
        (tmp_path / name).write_text("earlier")
    _write_tables(tmp_path, {"rows": [], "errata": []})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "table.csv", "table.json"]


def test_paper_faults_are_detected_and_aftc_keeps_the_path(paper):
    """Every fault detected within one loop (the bottom within 1 s), no flag without a fault,
    and at every point AFTC at least halves the average distance to the no-fault path, keeps
    the aircraft above h_min/2, and never lets it touch the ground."""
    _, tables = paper
    assert tables["no_failure"]["false_alarm"] is False
    period = tables["loop_period_s"]
    by = {(r["position"], r["aftc"]): r for r in tables["rows"]}
    assert by[("bottom", True)]["detection_delay_s"] < 1.0
    for position in ("bottom", "ascending", "top", "descending"):
        on, off = by[(position, True)], by[(position, False)]
        assert on["detected"] and 0.0 < on["detection_delay_s"] < period
        assert on["avg_distance_m"] < 0.5 * off["avg_distance_m"]
        assert on["ground_contact_time_s"] is None and on["min_altitude_m"] > 25.0
        assert off["max_distance_m"] > 60.0  # without recovery the path is lost


def test_the_paper_still_writes_the_documented_table(paper):
    """The study run here gives docs/figures/table.csv, the table docs/results.md prints
    (tests/test_docs.py), to its three decimals: a change to the physics, the controller or the
    study that moves a documented number fails here until `awes-cosim paper --out
    docs/figures` is rerun and the page updated."""
    _, tables = paper
    with (Path(__file__).resolve().parents[1] / "docs" / "figures" / "table.csv").open() as f:
        documented = {(r["position"], r["aftc"] == "True"): r for r in csv.DictReader(f)}
    assert len(tables["rows"]) == len(documented)
    for row in tables["rows"]:
        doc = documented[row["position"], row["aftc"]]
        for key in ("detected", "false_alarm", "status"):
            assert str(row[key]) == doc[key], (row["position"], row["aftc"], key)
        for key in ("fault_time_s", "detection_delay_s", "avg_distance_m", "max_distance_m",
                    "min_altitude_m", "ground_contact_time_s"):
            expected = float(doc[key]) if doc[key] else None
            assert (row[key] is None) == (expected is None), (row["position"], key)
            if expected is not None:
                assert row[key] == pytest.approx(expected, abs=2e-3), (
                    row["position"], row["aftc"], key)


@contextlib.contextmanager
def dask_cluster_processes(tmp_path):
    """A Dask cluster as a user starts one: `dask scheduler` and a `dask worker`, as processes."""
    file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
           "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir(exist_ok=True)
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--scheduler-file", str(file), "--port", "0",
                               "--dashboard-address", ":0"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(file),
             "--nworkers", "1", "--nthreads", "1", "--no-dashboard"], env=env, cwd=tmp_path,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield file  # the study waits for the worker (parallel.WORKER_TIMEOUT), not for ever
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=30)


@contextlib.contextmanager
def dask_nodes(tmp_path, workers: int):
    """A `dask scheduler` (with a scheduler file) and ``workers`` `dask worker --no-nanny`
    processes, each started in a folder of its own with its own TMPDIR, as nodes without a
    shared file system: killing one (kill -9) is a node lost. Yields the file and the
    processes, the scheduler first."""
    file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--scheduler-file", str(file), "--port", "0",
                               "--dashboard-address", ":0"], env=env, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        for n in range(workers):
            node = tmp_path / f"node{n}"
            (node / "tmp").mkdir(parents=True)
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                 str(file), "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                env={**env, "TMPDIR": str(node / "tmp")}, cwd=node,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(json.loads(file.read_text())["address"], timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)  # all there before the study starts
        yield file, procs
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)


def _in_thread(fn, *args, **kwargs):
    """Run ``fn`` in a daemon thread (a hang is then a failed join, not a hung test run);
    returns the thread and a dict that gets its "value" or "error"."""
    import threading

    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as err:  # handed to the test
            box["error"] = err

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, box


def _rows_in(table: Path, n: int, limit: float = 240.0) -> None:
    """Wait until ``table`` holds ``n`` rows besides its header (``n`` 0: until it exists)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        if table.exists() and table.read_text().count("\n") > n:
            return
        time.sleep(0.2)
    raise AssertionError(f"{table}: not {n} rows within {limit:g} s")


def test_lost_workers_are_said_and_a_campaign_without_any_stops_keeping_its_rows(
        built, tmp_path, monkeypatch, capsys):
    """Two `dask worker` nodes, one killed (kill -9) in the middle of the rows: Dask runs its
    row again on the other, and the campaign says the worker left; then the last one killed:
    the campaign said nothing and waited for ever (Dask holds the tasks for a worker that
    never comes). Now it says no worker is connected, and after WORKER_TIMEOUT s stops with
    one line (ClusterError, exit code 1) saying how many rows it kept; the table holds the
    finished row, and a resume computes only the other."""
    from orchestrator import parallel
    from orchestrator.cli import classify

    monkeypatch.setattr(parallel, "WORKER_TIMEOUT", 5.0)
    out = tmp_path / "c"
    kw = {"seed": 7, "stop_time": 40.0, "fault_after": 20.0, "progress": False,
          "log": lambda _: None}
    with dask_nodes(tmp_path, workers=2) as (file, procs):
        thread, box = _in_thread(run_campaign, out, 2, scheduler_file=str(file), **kw)
        _rows_in(out / "campaign.csv", 0)  # the rows are submitted: both workers run one
        time.sleep(4.0)
        procs[1].kill()
        _rows_in(out / "campaign.csv", 1)  # the other worker's first row
        procs[2].kill()
        thread.join(timeout=120)
        assert not thread.is_alive(), "the campaign waits for ever without workers"
    err = capsys.readouterr().err
    assert re.search(r"worker tcp://\S+ left tcp://\S+; Dask runs its tasks again on the 1 "
                     "still connected", err), err
    assert "and no worker is connected now; waiting 5 s for one" in err, err
    error = box.get("error")
    assert isinstance(error, parallel.ClusterError), box
    assert re.fullmatch(r"tcp://\S+: no worker connected for 5 s \(start some with: dask "
                        rf"worker --scheduler-file {re.escape(str(file))} --nthreads 1\); 1 of "
                        rf"2 rows done in {re.escape(str(out / 'campaign.csv'))}: the same "
                        "command resumes the campaign on a cluster with workers",
                        str(error)), str(error)
    assert classify(error)[0] == 1
    with (out / "campaign.csv").open() as f:
        kept = list(csv.DictReader(f))
    assert len(kept) == 1 and kept[0]["status"] == "completed", kept
    logs: list[str] = []
    rows = run_campaign(out, 2, workers=1, **{**kw, "log": logs.append})
    assert logs[0].startswith("resuming: 1 of 2 rows done")
    assert [r["run"] for r in rows] == ["0", "1"] and rows[int(kept[0]["run"])] == kept[0]


def test_a_campaign_whose_scheduler_is_lost_stops_in_one_line_keeping_its_rows(
        built, tmp_path):
    """The scheduler killed (kill -9) while a row runs: the campaign wrote every row still to
    run as 'task failed: FutureCancelledError ... scheduler-connection-lost', counted them in
    its summary as rows that did not complete and ended with a progress line of all rows
    done, after Dask's log of its failed reconnection. Now it stops at once with one line
    saying the scheduler was lost and how many rows it kept, Dask's log of the reconnection
    it cuts short left out; the table holds only the finished row, and the summary describes
    it alone; a resume on a new scheduler computes only the other."""
    import logging

    from orchestrator import parallel
    from orchestrator.cli import classify

    out = tmp_path / "c"
    with dask_nodes(tmp_path, workers=1) as (file, procs):
        address = json.loads(file.read_text())["address"]
        thread, box = _in_thread(run_campaign, out, 2, scheduler=address, seed=7,
                                 stop_time=40.0, fault_after=20.0, progress=False,
                                 log=lambda _: None)
        _rows_in(out / "campaign.csv", 1)  # one row done, the other running
        logged: list[str] = []
        handler = logging.Handler()
        handler.emit = lambda record: logged.append(record.getMessage())
        logging.getLogger("distributed.client").addHandler(handler)
        try:
            procs[0].kill()
            thread.join(timeout=120)
        finally:
            logging.getLogger("distributed.client").removeHandler(handler)
        assert not thread.is_alive()
    assert not logged, logged  # Dask's own log of the reconnection
    error = box.get("error")
    assert isinstance(error, parallel.ClusterError), box
    assert str(error) == (f"lost the connection to the Dask scheduler at {address}; 1 of 2 "
                          f"rows done in {out / 'campaign.csv'}: the same command resumes the "
                          "campaign on a cluster with workers")
    assert classify(error)[0] == 1
    with (out / "campaign.csv").open() as f:
        kept = list(csv.DictReader(f))
    assert [r["status"] for r in kept] == ["completed"]
    summary = json.loads((out / "campaign_summary.json").read_text())  # of the kept row alone
    assert (summary["rows"], summary["completed"], summary["failed"]) == (1, 1, 0)
    logs: list[str] = []  # on a new scheduler (a LocalCluster's): only the other row
    rows = run_campaign(out, 2, workers=1, seed=7, stop_time=40.0, fault_after=20.0,
                        progress=False, log=logs.append)
    assert logs[0].startswith("resuming: 1 of 2 rows done")
    assert [r["run"] for r in rows] == ["0", "1"] and rows[int(kept[0]["run"])] == kept[0]


@pytest.fixture(scope="module")
def campaign(built, tmp_path_factory):
    """Two rows on a LocalCluster, then resumed to three on a scheduler given by the scheduler
    file it wrote (as a batch job starts one), then called again with --runs 1; every run with
    half the paper's wind perturbation (--set), the rudder stuck within +/-2 deg. The last item:
    what each call logged, the rows of the --runs 1 call and whether it rewrote campaign.png
    alike."""
    out = tmp_path_factory.mktemp("campaign")
    kw = {"workers": 2, "seed": 7, "stop_time": 50.0, "fault_after": 20.0, "progress": False,
          "overrides": ("wind.turbulence=0.05",), "fault_value_max": 2.0}
    logs: dict[str, list[str]] = {"first": [], "more": [], "again": []}
    first = run_campaign(out, 2, **kw, log=logs["first"].append)
    cluster = tmp_path_factory.mktemp("cluster")
    with dask_cluster_processes(cluster) as file:
        more = run_campaign(out, 3, **{**kw, "scheduler_file": str(file)},
                            log=logs["more"].append)
    plot = (out / "campaign.png").read_bytes()
    again = run_campaign(out, 1, **kw, log=logs["again"].append)
    resumed = {"logs": logs, "again": again,
               "same_plot": (out / "campaign.png").read_bytes() == plot}
    return out, first, more, kw, sorted(os.listdir(cluster / "tmp")), resumed


def test_campaign_streams_rows_and_resumes(campaign):
    """Two rows, then a third: the resumed campaign (on a `dask scheduler` / `dask worker`
    cluster reached through its scheduler file, the --scheduler-file path, which then connects
    as --scheduler does) computes only the missing row."""
    out, first, more, *_ = campaign
    assert [r["run"] for r in first] == ["0", "1"]
    assert [r["run"] for r in more] == ["0", "1", "2"]
    with (out / "campaign.csv").open() as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 3 and sorted(r["run"] for r in lines) == ["0", "1", "2"]
    for r in more:
        assert r["status"] == "completed", r
        assert r["detected"] == "True" and r["false_alarm"] == "False"
        assert 8.0 <= float(r["wind_mps"]) <= 14.0
    assert (out / "campaign.png").exists()
    summary = json.loads((out / "campaign_summary.json").read_text())
    assert (summary["rows"], summary["completed"], summary["detected"],
            summary["false_alarms"], summary["failed"]) == (3, 3, 3, 0, 0)
    delays = sorted(float(r["detection_delay_s"]) for r in lines)
    assert summary["detection_delay_s"]["median"] == pytest.approx(delays[1], abs=1e-4)
    assert summary["detection_delay_s"]["max"] == pytest.approx(delays[2], abs=1e-4)
    assert sum(b["completed"] for b in summary["by_wind"]) == 3


def test_a_resumed_campaign_says_how_many_rows_were_done(campaign):
    """A fresh campaign logs no resume line; resuming two rows to three says so, naming the
    table; the resume line counts rows within --runs and those beyond it apart."""
    from orchestrator.campaign import resume_line

    out, *_, resumed = campaign
    assert resumed["logs"]["first"] == []
    assert resumed["logs"]["more"] == [f"resuming: 2 of 3 rows done in {out / 'campaign.csv'}"]
    table = Path("c/campaign.csv")
    assert resume_line(table, 2, {0: {}, 3: {}, 4: {}}) == (  # an interrupted --runs 5
        "resuming: 1 of 2 rows done in c/campaign.csv; it also holds 2 rows beyond --runs 2, "
        "kept in campaign_summary.json and campaign.png")


def test_a_smaller_runs_keeps_every_row_in_the_summary_and_plot(campaign):
    """--runs 1 on a folder of three rows: nothing is computed, the output says so, and the
    summary, the plot and the returned rows still describe all three rows of campaign.csv."""
    out, _, more, *_, resumed = campaign
    assert resumed["logs"]["again"] == [
        f"resuming: 1 of 1 rows done in {out / 'campaign.csv'}; it also holds 2 rows beyond "
        "--runs 1, kept in campaign_summary.json and campaign.png; nothing left to compute"]
    assert resumed["again"] == more
    assert resumed["same_plot"]
    summary = json.loads((out / "campaign_summary.json").read_text())
    assert summary["rows"] == 3 and sum(b["completed"] for b in summary["by_wind"]) == 3


def test_a_resume_with_other_settings_names_only_those(campaign):
    """Other --stop-time, --no-aftc-too and --set than the campaign was started with: one line
    naming those three with the old and new value (not the other settings), and the folder
    untouched."""
    from orchestrator.campaign import settings_differences
    from orchestrator.simulation import UsageError

    out, _, _, kw, *_ = campaign
    files = {n: (out / n).read_bytes() for n in ("campaign.json", "campaign.csv")}
    with pytest.raises(UsageError) as err:
        run_campaign(out, 3, **{**kw, "stop_time": 45.0, "no_aftc_too": True, "overrides": ()})
    assert str(err.value) == (
        f"{out}: --stop-time 45 differs from the 50 this campaign was started with; "
        "--no-aftc-too is given but this campaign was started without it; --set (none) differs "
        "from the one this campaign was started with (wind.turbulence=0.05); use another --out")
    assert {n: (out / n).read_bytes() for n in files} == files
    assert settings_differences(
        {"system": [], "no_aftc_too": True, "seed": 1, "gone": 3},
        {"system": ["/s.ssp", "--replace=winch=w.fmu"], "no_aftc_too": False, "seed": 1}) == [
        "the system (--structure /s.ssp --replace=winch=w.fmu) differs from the one this "
        "campaign was started with (the built reference system)",
        "--no-aftc-too is missing but this campaign was started with it",
        "setting gone None differs from the 3 this campaign was started with"]


def test_a_resume_may_name_the_same_system_otherwise(campaign):
    """The built reference system given as --structure build/ssp/SystemStructure.ssp: the same
    content digest as the default, so the campaign resumes (nothing left to compute) and keeps
    its rows; another system is still refused."""
    from orchestrator.build import BUILD_DIR
    from orchestrator.simulation import UsageError

    out, _, more, kw, *_ = campaign
    built_ssp = BUILD_DIR / "ssp"
    rows = run_campaign(out, 3, **{**kw, "structure": str(built_ssp / "SystemStructure.ssp")})
    assert rows == more
    with pytest.raises(UsageError, match="its rows were computed with another system"):
        run_campaign(out, 3, **{**kw, "structure": str(built_ssp / "no_aftc.ssp")})


def test_a_resume_with_other_packages_is_refused(campaign, tmp_path):
    """campaign.json records the packages and master code the rows were computed with: a
    resume under another numpy is refused in one line naming it, the folder untouched; a folder
    from before they were recorded resumes (nothing left to compute)."""
    from orchestrator.parallel import environment
    from orchestrator.simulation import UsageError

    src, _, more, kw, *_ = campaign
    out = tmp_path / "c"
    shutil.copytree(src, out)
    settings = json.loads((out / "campaign.json").read_text())
    assert settings["environment"] == environment()
    settings["environment"]["numpy"] = "0.0"
    (out / "campaign.json").write_text(json.dumps(settings))
    files = {n: (out / n).read_bytes() for n in ("campaign.json", "campaign.csv")}
    with pytest.raises(UsageError) as err:
        run_campaign(out, 3, **kw)
    assert str(err.value) == (
        f"{out}: its rows were computed with numpy 0.0 (now {environment()['numpy']}), so they "
        "would not replay here; use another --out, or the packages it was run with")
    assert {n: (out / n).read_bytes() for n in files} == files
    del settings["environment"]
    (out / "campaign.json").write_text(json.dumps(settings))
    assert run_campaign(out, 3, **kw) == more
    assert json.loads((out / "campaign.json").read_text())["environment"] == environment()


@pytest.mark.parametrize("given", ["address", "file"])
def test_an_unreachable_scheduler_is_one_line_and_exit_code_2(built, tmp_path, monkeypatch,
                                                              capsys, given):
    """--scheduler at a port nothing listens on, or a --scheduler-file naming it (left by a
    scheduler that has stopped): one line naming the address (and the file) and the reason
    the OS gives, the same every time (Dask's retries sometimes hid it: 'no answer'), exit
    code 2, after the studies' connect timeout rather than Dask's 30 s."""
    import re
    import socket

    from orchestrator import parallel
    from orchestrator.cli import main

    with socket.socket() as sock:  # a port that was free a moment ago
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    file = tmp_path / "scheduler.json"
    file.write_text(json.dumps({"type": "Scheduler", "address": address}))
    option = ["--scheduler", address] if given == "address" else ["--scheduler-file", str(file)]
    source = "" if given == "address" else f" \\(read from {re.escape(str(file))}\\)"
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 2.0)
    for command in (["campaign", "--runs", "1"], ["paper", "--no-variants"]):
        t0 = time.monotonic()
        code = main([*command, *option, "--out", str(tmp_path / "c")])
        elapsed = time.monotonic() - t0
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err and "OSError" not in err, (command, err)
        errors = [line for line in err.splitlines() if line.startswith("awes-cosim: error:")]
        assert len(errors) == 1, err
        assert re.fullmatch(rf"awes-cosim: error: cannot reach the Dask scheduler at {address}"
                            rf"{source}: "
                            r"Connection refused \(tried for 2 s\)",
                            errors[0]), errors[0]
        assert elapsed < 15.0
        assert not (tmp_path / "c").exists(), command  # the cluster first, then --out


@pytest.mark.parametrize("service, why", [
    ("silent", r"no handshake within 12 s"),  # as a dashboard's HTTP server: waits for a request
    ("http", r"it closed the connection|its reply: \w+"),  # answers, in its own protocol
])
def test_a_scheduler_address_where_another_service_listens_is_one_line(tmp_path, service, why):
    """--scheduler at a port where something else accepts connections (the dashboard's 8787
    for the scheduler's 8786): one line naming the address and what answered, exit code 2,
    within the connect timeout and a little (the study waited for ever: Dask's connect does not
    bound the handshake; or, given a reply, it read it as a frame length: MemoryError)."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    held = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                conn, _ = server.accept()
                held.append(conn)
                if service == "http":
                    conn.recv(1024)
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                    conn.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", "--runs", "1",
                              "--scheduler", address, "--out", str(tmp_path / "c")],
                             capture_output=True, text=True, timeout=60)
        elapsed = time.monotonic() - t0
    finally:
        server.close()
        for conn in held:
            conn.close()
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert re.fullmatch(rf"awes-cosim: error: cannot reach the Dask scheduler at {address}: "
                        rf"something accepts connections there but does not answer as a Dask "
                        rf"scheduler \(({why}); the address is the one `dask scheduler` prints "
                        r"as 'Scheduler at', not its dashboard's\)",
                        out.stderr.strip()), out.stderr
    assert elapsed < 30.0
    assert not (tmp_path / "c").exists()


def test_a_failed_task_is_a_row_and_is_recomputed_on_resume(tmp_path):
    """A task that raised gives a 'task failed' row; reading the table back for a resume drops
    it from campaign.csv (rewritten) and from the finished rows, keeping the others."""
    from orchestrator.campaign import FIELDS, _read_done, task_row

    class Lost:
        def result(self):
            raise RuntimeError("worker tcp://10.0.0.7:4000\n lost")

    class Done:
        def result(self):
            return {"run": 0, "status": "completed"}

    choice = {"wind_mps": 9.5, "seed": 3, "fault_phase_deg": 10.0}
    failed = task_row(Lost(), 1, choice)
    assert failed["status"] == "task failed: RuntimeError: worker tcp://10.0.0.7:4000 lost"
    assert failed["run"] == 1 and failed["wind_mps"] == 9.5
    table = tmp_path / "campaign.csv"
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows([task_row(Done(), 0, choice), failed,
                     {"run": 2, "status": "fault run failed: diverged"}])
    done = _read_done(table)
    assert sorted(done) == [0, 2]  # a physical failure is a result; a lost task is not
    with table.open() as f:
        assert [r["run"] for r in csv.DictReader(f)] == ["0", "2"]


class _Finished:
    """What a campaign reads of a Dask future, its task run at once."""

    def __init__(self, fn, *args) -> None:
        self.value, self.error, self.status = None, None, "finished"
        try:
            self.value = fn(*args)
        except Exception as err:
            self.error, self.status = err, "error"

    def result(self) -> dict:
        if self.error is not None:
            raise self.error
        return self.value

    def exception(self) -> Exception | None:
        return self.error


class _Client:
    def submit(self, fn, *args, pure: bool = True) -> _Finished:
        return _Finished(fn, *args)


def test_a_resumed_campaign_computes_the_missing_rows_as_an_uninterrupted_one(
        tmp_path, monkeypatch):
    """Two rows with the first one's task lost, then resumed to four: the resume computes rows
    0, 2 and 3 only (not row 1, which it has), each from its own draw, and its table holds
    the rows of a campaign of four computed at once (here on a stand-in cluster whose tasks
    finish last first, and rows made from their draws)."""
    from orchestrator import campaign

    computed: list[int] = []
    lost = {0}

    def pair_task(archive, run, choice, stop_time, fault_after, *_):
        if run in lost:
            raise RuntimeError("worker lost")
        computed.append(run)
        return {"run": run, **choice, "status": "completed",
                "fault_time_s": fault_after + choice["fault_phase_deg"] / 100.0,
                "max_distance_m": 2.0 * choice["wind_mps"], "loop_period_s": 6.3}

    monkeypatch.setattr(campaign, "pair_task", pair_task)
    monkeypatch.setattr(campaign, "system_archive", lambda *_: b"system")
    monkeypatch.setattr(campaign, "content_digest", lambda _: "digest")
    monkeypatch.setattr(campaign, "share_system", lambda client, archive: archive)
    monkeypatch.setattr(campaign, "dask_client", lambda *_: contextlib.nullcontext(_Client()))
    monkeypatch.setattr(campaign, "finished", lambda client, futures: list(futures)[::-1])

    def table(out: Path) -> list[dict]:
        with (out / "campaign.csv").open() as f:
            return sorted(({k: v.replace(str(out), "OUT") for k, v in r.items()}
                           for r in csv.DictReader(f)), key=lambda r: int(r["run"]))

    kw = {"seed": 11, "progress": False, "log": lambda _: None}
    first = run_campaign(tmp_path / "resumed", 2, **kw)
    assert [r["status"].split(":")[0] for r in first] == ["task failed", "completed"]
    lost.clear()
    computed.clear()
    run_campaign(tmp_path / "resumed", 4, **kw)
    assert sorted(computed) == [0, 2, 3]
    run_campaign(tmp_path / "whole", 4, **kw)
    resumed, whole = table(tmp_path / "resumed"), table(tmp_path / "whole")
    assert resumed == whole and [r["run"] for r in whole] == ["0", "1", "2", "3"]
    for r in whole:
        drawn = draw(11, int(r["run"]), 8.0, 14.0)
        assert (float(r["wind_mps"]), int(r["seed"])) == (drawn["wind_mps"], drawn["seed"])


def test_a_table_cut_off_mid_row_resumes_without_the_cut_row(tmp_path):
    """A full disk or a killed job can leave campaign.csv's last row cut off (no newline, some
    fields missing or the last one short) and a row with fields missing: reading the table for
    a resume leaves both out and rewrites the file whole, ending in a newline, so the next row
    starts its own line; to plan (rewrite=False) the file is not touched."""
    from orchestrator.campaign import FIELDS, _read_done

    table = tmp_path / "campaign.csv"
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows([{"run": 0, "status": "completed"}, {"run": 1, "status": "completed"}])
    whole = table.read_text()
    for cut, kept in ((whole + "2,9.1,77,", [0, 1]),  # row 2 cut off
                      (whole[:-3], [0]),  # row 1 cut inside its last field: not half-kept
                      (whole.replace("\n1,", "\n1,,", 1) + "3,8.2\n", [0])):  # malformed
        table.write_text(cut)
        assert sorted(_read_done(table, rewrite=False)) == kept
        assert table.read_text() == cut
        assert sorted(_read_done(table)) == kept
        text = table.read_text()
        assert text.endswith("\n")
        assert [int(r["run"]) for r in csv.DictReader(text.splitlines())] == kept


def test_replay_commands_quote_the_folder_and_keep_the_stop_time(tmp_path):
    """A --out with a space stays one argument in both replay commands, and the stop time
    keeps its every digit (12345.75, not 12345.8)."""
    import shlex

    from orchestrator.campaign import replay_commands

    row = {"run": 4, "wind_mps": 9.5, "seed": 3, "fault_time_s": 41.27, "fault_value_deg": 0.0}
    ref, fault = (shlex.split(c) for c in replay_commands(row, 12345.75, "/tmp/my runs"))
    assert ref[ref.index("--out") + 1] == "/tmp/my runs/replay_4_no_fault"
    assert fault[fault.index("--reference") + 1] == "/tmp/my runs/replay_4_no_fault"
    assert fault[fault.index("--out") + 1] == "/tmp/my runs/replay_4_fault"
    assert ref[ref.index("--stop-time") + 1] == "12345.75"
    assert shlex.split(replay_commands(row, 70.0, "c")[0])[6:8] == ["--stop-time", "70"]


def test_one_campaign_at_a_time_in_a_folder(tmp_path):
    """While a campaign holds its folder's lock, a second one on it is one line (a requeued
    batch job overlapping the first), before it reads or writes the table."""
    from orchestrator.campaign import _only_campaign_in
    from orchestrator.simulation import UsageError

    out = tmp_path / "c"
    with _only_campaign_in(out):
        with pytest.raises(UsageError, match=rf"^{re.escape(str(out))}: another campaign is "
                                             r"running in this folder"):
            with _only_campaign_in(out):
                pass
    with _only_campaign_in(out):  # released when the first one ends
        pass
    # and across processes, as two batch jobs are: another process holds the lock
    import subprocess
    import sys

    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, pathlib\n"
         "from orchestrator.campaign import _only_campaign_in\n"
         "with _only_campaign_in(pathlib.Path(sys.argv[1])):\n"
         "    print('held', flush=True); sys.stdin.readline()", str(out)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(UsageError, match="another campaign is running in this folder"):
            with _only_campaign_in(out):
                pass
    finally:
        holder.communicate("\n", timeout=30)
    with _only_campaign_in(out):  # the other process ended, and its lock with it
        pass


def test_a_campaign_stops_at_a_worker_with_other_code(built, tmp_path, monkeypatch):
    """Tasks on a worker whose code differs from the study's (one that joined after the start
    check) raise EnvironmentMismatch: the campaign stops with that one line, exit code 1,
    instead of turning every row the worker takes into a 'task failed' row."""
    from orchestrator import campaign, parallel
    from orchestrator.cli import classify

    real = parallel.environment()
    monkeypatch.setattr(campaign, "environment", lambda: {**real, "numpy": "0.0"})
    out = tmp_path / "c"
    with pytest.raises(parallel.ClusterError) as err:
        run_campaign(out, 3, workers=1, stop_time=40.0, fault_after=20.0, progress=False,
                     log=lambda _: None)
    assert re.fullmatch(r"worker tcp://\S+ runs numpy \S+, the study 0\.0: install the same "
                        r"awes-cosim and packages on every worker, or its rows would not "
                        r"replay here", str(err.value)), str(err.value)
    assert classify(err.value) == (1, str(err.value))
    assert (out / "campaign.csv").read_text().count("\n") == 1  # the header, no failed rows


def test_a_row_whose_window_passes_the_stop_time_says_so(built):
    """--stop-time 40 with a fault after 30 s: one loop period from the fault ends after the
    runs do, so the row has no distances (they would cover part of a loop) but a status that
    says why, and no replay that --reference would refuse."""
    from orchestrator.campaign import pair_task, row_replays
    from orchestrator.parallel import system_archive

    row = pair_task(system_archive(), 0, draw(7, 0, 8.0, 14.0), 40.0, 30.0, False)
    assert re.fullmatch(r"the comparison window 3\d\.\d\d-4\d\.\d\d s ends after --stop-time "
                        r"40 s", row["status"]), row
    assert row.get("avg_distance_m") is None and row["fault_time_s"] > 30.0
    assert set(row_replays(row, 40.0, "out", no_aftc_too=True)) == {"replay_reference"}


def test_every_row_replays_its_no_fault_run_and_a_whole_window_its_fault_runs():
    """A row that failed before its fault still replays its no-fault run (that failure); a row
    whose window fits the stop time replays its fault runs too, against that no-fault run."""
    from orchestrator.campaign import row_replays

    base = {"run": 3, "wind_mps": 9.5, "seed": 11}
    failed = {**base, "status": "no-fault run never reached the fault phase"}
    assert list(row_replays(failed, 70.0, "c")) == ["replay_reference"]
    ref = shlex.split(row_replays(failed, 70.0, "c")["replay_reference"])
    assert ref[ref.index("--wind") + 1] == "9.5" and ref[ref.index("--seed") + 1] == "11"
    assert ref[ref.index("--fault") + 1] == "none"
    whole = {**base, "fault_time_s": 40.0, "loop_period_s": 11.8}
    cmds = row_replays(whole, 70.0, "c", no_aftc_too=True)
    assert set(cmds) == {"replay_reference", "replay_fault", "replay_no_aftc"}
    assert "--no-aftc" in shlex.split(cmds["replay_no_aftc"])
    assert set(row_replays(whole, 51.0, "c")) == {"replay_reference"}  # 40 + 11.8 > 51
    assert row_replays({"run": 1, "status": "task failed: x"}, 70.0, "c") == {}


def test_a_row_whose_run_timed_out_is_computed_again_on_resume(built, tmp_path):
    """campaign --timeout: a row whose no-fault run passes the limit says so in its status,
    and a resumed campaign computes it again (the machine's speed, not the row's physics),
    keeping a row that failed on its own."""
    from orchestrator.campaign import FIELDS, _read_done, pair_task
    from orchestrator.parallel import system_archive

    row = pair_task(system_archive(), 1, draw(7, 1, 8.0, 14.0), 40.0, 30.0, False, timeout=0.5)
    assert re.fullmatch(r"no-fault run failed: timed out: more than --timeout 0.5 s of "
                        r"wall-clock time( \(at t = [0-9.]+ s\))?", row["status"]), row
    table = tmp_path / "campaign.csv"
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows([{"run": 0, "status": "fault run failed: diverged"}, row])
    assert sorted(_read_done(table)) == [0]


def test_a_no_fault_run_without_loops_says_so(monkeypatch):
    """A no-fault run that completes without a loop (summary error None) gives the row status
    'no-fault run completed: no loops', not '... None', and no fault run."""
    from orchestrator import campaign

    calls = []

    def run_one(archive, options, columns, branches=None):
        calls.append(options["fault"])
        return {"summary": {"status": "completed", "error": None, "loop_period_s": None,
                            "false_alarm": False}, "columns": {}, "branches": []}

    monkeypatch.setattr(campaign, "run_one", run_one)
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, False)
    assert row["status"] == "no-fault run completed: no loops" and calls == ["none"]


def _looping_columns() -> dict[str, np.ndarray]:
    """A no-fault run's columns for a stubbed run_one: 45 s of a loop in the traction frame
    (one radian a second), the aircraft at the origin."""
    ref = {"time": np.linspace(0.0, 45.0, 4501)}
    ref["controller.pos_L"], ref["controller.pos_M"] = np.cos(ref["time"]), np.sin(ref["time"])
    ref.update({c: np.zeros(4501) for c in ("aircraft.x", "aircraft.y", "aircraft.z")})
    return ref


def test_a_fault_run_that_ended_before_its_first_step_is_the_rows_status(monkeypatch):
    """A branched fault run with no columns (interrupted while it was restored, say) gives the
    row status 'fault run interrupted: None', not an error in the distances."""
    from orchestrator import campaign

    ref = _looping_columns()

    def run_one(archive, options, columns, branches=None):
        return {"summary": {"status": "completed", "error": None, "loop_period_s": 6.3,
                            "false_alarm": False}, "columns": ref,
                "branches": [{"summary": {"status": "interrupted", "error": None},
                              "columns": {}}]}

    monkeypatch.setattr(campaign, "run_one", run_one)
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, False)
    assert row["status"] == "fault run interrupted: None"


def test_a_row_of_a_system_without_aftc_replays_with_aftc_on(monkeypatch, built):
    """On a system whose controller has AFTC off (no_aftc.ssp) the row's fault run has it on;
    the row's replay command says so, and that command's --set turns it on."""
    import shlex

    from orchestrator import campaign
    from orchestrator.cli import build_parser
    from orchestrator.simulation import simulate

    ref = _looping_columns()
    options = []

    def run_one(archive, opts, columns, branches=None):
        options.append(opts)
        return {"summary": {"status": "completed", "error": None, "loop_period_s": 6.3,
                            "false_alarm": False, "aftc_enabled": opts.get("aftc", False),
                            "fault_detected_time_s": 40.5, "detection_delay_s": 0.5,
                            "min_altitude_after_fault_m": 50.0}, "columns": ref,
                "branches": []}

    monkeypatch.setattr(campaign, "run_one", run_one)
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, False)
    assert [o.get("aftc") for o in options] == [None, True] and row["aftc_forced"]
    _, fault = campaign.replay_commands(row, 45.0, "out", "no_aftc.ssp")
    args = build_parser().parse_args(shlex.split(fault)[1:])
    assert args.overrides == ["controller.aftc_enabled=true"]
    r = simulate(structure=str(built["ssp:no_aftc"]), overrides=args.overrides,
                 fault="none", stop_time=0.05, keep_files=False, plots=False, progress=False)
    assert r.summary["aftc_enabled"] is True
    row["aftc_forced"] = False  # a system with AFTC on: the command does not set it
    assert "aftc_enabled" not in campaign.replay_commands(row, 45.0, "out")[1]


def test_a_fault_run_whose_flag_rose_before_the_fault_is_not_detected(monkeypatch):
    """A fault run that raised its flag at 36 s, before the fault (a false alarm: a detection
    time but no delay), gives the row detected False and no delay; one flagged after the fault
    gives detected True and its delay."""
    from orchestrator import campaign

    ref = _looping_columns()

    def stub(flag_time, delay):
        def run_one(archive, options, columns, branches=None):
            if options["fault"] == "none":
                return {"summary": {"status": "completed", "error": None, "loop_period_s": 6.3,
                                    "false_alarm": False, "aftc_enabled": True},
                        "columns": ref, "branches": []}
            return {"summary": {"status": "completed", "error": None, "false_alarm": delay is None,
                                "fault_detected_time_s": flag_time, "detection_delay_s": delay,
                                "min_altitude_after_fault_m": 50.0}, "columns": ref}
        return run_one

    monkeypatch.setattr(campaign, "run_one", stub(36.0, None))
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, False)
    assert row["status"] == "completed" and row["fault_time_s"] > 35.0
    assert row["detected"] is False and row["detection_delay_s"] is None
    monkeypatch.setattr(campaign, "run_one", stub(row["fault_time_s"] + 0.5, 0.5))
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, False)
    assert row["detected"] is True and row["detection_delay_s"] == 0.5


def _drifting_from(ref: dict[str, np.ndarray], t0: float) -> dict[str, np.ndarray]:
    """A fault run's columns: the reference's, the aircraft drifting off along x at 1 m/s
    from ``t0``, so that its distance over a window from ``t0`` is known."""
    return {**ref, "aircraft.x": np.maximum(ref["time"] - t0, 0.0)}


def test_a_rows_distances_cover_the_loop_after_the_fault(monkeypatch):
    """A row's distances are over one loop period from the fault: for a fault run drifting off
    at 1 m/s from its fault, the average is half the period and the maximum the period."""
    from orchestrator import campaign

    ref = _looping_columns()

    def run_one(archive, options, columns, branches=None):
        if options["fault"] == "none":
            return {"summary": {"status": "completed", "error": None, "loop_period_s": 6.3,
                                "false_alarm": False, "aftc_enabled": True},
                    "columns": ref, "branches": []}
        return {"summary": {"status": "completed", "error": None, "false_alarm": False,
                            "detection_delay_s": 0.5, "min_altitude_after_fault_m": 50.0},
                "columns": _drifting_from(ref, options["fault_time"])}

    monkeypatch.setattr(campaign, "run_one", run_one)
    row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 20.0, False)
    assert row["status"] == "completed" and 20.0 < row["fault_time_s"] < 27.0
    assert row["avg_distance_m"] == pytest.approx(3.15, abs=1e-6)
    assert row["max_distance_m"] == pytest.approx(6.3, abs=1e-6)


def test_a_paper_rows_distances_cover_the_loop_after_the_fault():
    """The paper's table row: distances over one loop period from the fault, as a fault run
    drifting off at 1 m/s from its fault at 20 s gives them (half the period, the period)."""
    from orchestrator.paper import _row

    ref = _looping_columns()
    run = {"summary": {"status": "completed", "detection_delay_s": 0.4, "false_alarm": False,
                       "min_altitude_after_fault_m": 50.0}, "columns": _drifting_from(ref, 20.0)}
    row = _row("bottom", "I", True, 20.0, run, ref, 6.3)
    assert row["avg_distance_m"] == pytest.approx(3.15, abs=1e-6)
    assert row["max_distance_m"] == pytest.approx(6.3, abs=1e-6)


def _first_sample_after(crossing: float) -> float:
    """The first sample of _looping_columns (every 0.01 s) at or after a time."""
    return math.ceil(crossing * 100.0 - 1e-9) / 100.0


def test_the_fault_phase_time_is_the_first_sample_past_the_crossing():
    """phase_time on a loop of 1 rad/s: the 90 deg crossings are at pi/2 + 2 pi k s; the first
    after 35 s is at 12.5 pi s (39.27 s), and the time is the first sample at or after it; a
    phase of 200 deg after 30 s is crossed at 200 deg + 10 pi (34.91 s)."""
    from orchestrator.campaign import phase_time

    ref = _looping_columns()
    assert phase_time(ref, 90.0, 35.0) == pytest.approx(
        _first_sample_after(12.5 * math.pi), abs=1e-9)
    assert phase_time(ref, 200.0, 30.0) == pytest.approx(
        _first_sample_after(math.radians(200.0) + 10.0 * math.pi), abs=1e-9)
    assert phase_time(ref, 90.0, 44.0) is None  # the next crossing is after the run's end


def test_the_fault_position_is_the_nearest_point_across_zero_degrees():
    """nearest_position: 350 and 10 deg are both next to the top (0 deg), 100 deg to the
    descending point, 190 deg to the bottom, 280 deg to the ascending one."""
    from orchestrator.campaign import nearest_position

    assert [nearest_position(p) for p in (350.0, 10.0, 0.0, 359.9)] == ["top"] * 4
    assert [nearest_position(p) for p in (100.0, 190.0, 280.0)] == [
        "descending", "bottom", "ascending"]


def test_the_fault_phase_is_drawn_around_the_whole_loop():
    """The drawn fault phase covers 0..360 deg: over 200 rows it comes within 20 deg of both
    ends, and stays within them."""
    phases = [draw(5, i, 8.0, 14.0)["fault_phase_deg"] for i in range(200)]
    assert min(phases) < 20.0 and max(phases) > 340.0
    assert all(0.0 <= p <= 360.0 for p in phases)


def test_the_paper_fault_points_on_a_known_loop():
    """fault_points on a loop of 1 rad/s: bottom crossings at pi + 2 pi k s, the one nearest 35 s
    is 11 pi (34.56 s, not the first at 3.14 s, nor 28.27 s); then the ascending point at 11.5 pi,
    the top at 12 pi and the descending point at 12.5 pi, each the first sample past its
    crossing. With near 20 s the bottom is the first one not before 25 s (9 pi)."""
    from orchestrator.paper import fault_points

    ref = _looping_columns()
    expected = {name: _first_sample_after(k * math.pi) for name, k in (
        ("bottom", 11.0), ("ascending", 11.5), ("top", 12.0), ("descending", 12.5))}
    points = fault_points(ref)
    assert list(points) == list(expected)
    assert points == pytest.approx(expected, abs=1e-9)
    early = fault_points(ref, near=20.0)
    assert early == pytest.approx({name: _first_sample_after(k * math.pi) for name, k in (
        ("bottom", 9.0), ("ascending", 9.5), ("top", 10.0), ("descending", 10.5))}, abs=1e-9)


def _stepping_back_columns() -> dict[str, np.ndarray]:
    """_looping_columns whose phase steps back for one sample just past the top at 12 pi s
    (37.70 s): it passes 0 deg, falls 0.003 rad short of it, then goes on (a gust, say)."""
    ref = _looping_columns()
    phase = ref["time"].copy()
    i = int(np.searchsorted(ref["time"], 12.0 * math.pi))  # the first sample past the top
    phase[i + 1] = 12.0 * math.pi - 0.003
    ref["controller.pos_L"], ref["controller.pos_M"] = np.cos(phase), np.sin(phase)
    return ref


def test_a_step_back_at_the_top_is_no_crossing_of_the_bottom():
    """phase_time on a loop whose phase steps back at the top: there the phase relative to the
    bottom jumps from -180 to +180 deg, which is no crossing; the bottom after 35 s is the one
    at 13 pi s (40.84 s), not the top at 37.70 s."""
    from orchestrator.campaign import phase_time

    assert phase_time(_stepping_back_columns(), 180.0, 35.0) == pytest.approx(
        _first_sample_after(13.0 * math.pi), abs=1e-9)


def test_the_paper_bottom_is_not_taken_at_a_step_back_at_the_top():
    """fault_points near 37 s on a loop whose phase steps back at the top (12 pi s, 37.70 s,
    the point opposite the bottom): the bottom is the crossing at 11 pi s (34.56 s), and the
    other points follow it as on a smooth loop."""
    from orchestrator.paper import fault_points

    expected = {name: _first_sample_after(k * math.pi) for name, k in (
        ("bottom", 11.0), ("ascending", 11.5), ("top", 12.0), ("descending", 12.5))}
    assert fault_points(_stepping_back_columns(), near=37.0) == pytest.approx(expected,
                                                                              abs=1e-9)


def test_a_rows_draw_comes_from_the_generator_of_the_campaign_seed_and_the_row():
    """draw(seed, i) takes mean wind, wind seed, phase and angle, in this order, from numpy's
    generator seeded by [seed, i], so a row is known from the two numbers alone; rows of
    neighbouring campaign seeds are not the same rows shifted: (7, 1) is not (8, 0)."""
    rng = np.random.default_rng([7, 1])
    wind, seed = rng.uniform(8.0, 14.0), rng.integers(1, 2**31 - 1)
    phase, angle = rng.uniform(0.0, 360.0), rng.uniform(-5.0, 5.0)
    assert draw(7, 1, 8.0, 14.0, 5.0) == pytest.approx(
        {"wind_mps": wind, "seed": seed, "fault_phase_deg": phase, "fault_value_deg": angle},
        abs=0.01)
    assert draw(7, 1, 8.0, 14.0) != draw(8, 0, 8.0, 14.0)


def test_the_false_alarm_of_a_row_is_its_no_fault_runs(monkeypatch):
    """A row's false_alarm is whether the detector flagged its no-fault run, whatever the fault
    run did: a fault run flagged before its fault (a false alarm of its own, no detection)
    leaves it False, and a flagged no-fault run makes it True though the fault run detected."""
    from orchestrator import campaign

    ref = _looping_columns()

    def stub(ref_alarm: bool, fault_alarm: bool):
        def run_one(archive, options, columns, branches=None):
            if options["fault"] == "none":
                return {"summary": {"status": "completed", "error": None, "loop_period_s": 6.3,
                                    "false_alarm": ref_alarm, "aftc_enabled": True},
                        "columns": ref, "branches": []}
            return {"summary": {"status": "completed", "error": None,
                                "false_alarm": fault_alarm,
                                "detection_delay_s": None if fault_alarm else 0.5,
                                "min_altitude_after_fault_m": 50.0}, "columns": ref}
        return run_one

    for ref_alarm, fault_alarm in ((False, True), (True, False)):
        monkeypatch.setattr(campaign, "run_one", stub(ref_alarm, fault_alarm))
        row = campaign.pair_task(b"", 0, draw(1, 0, 8.0, 14.0), 45.0, 35.0, True)
        assert row["status"] == "completed" and row["detected"] is not fault_alarm
        assert row["false_alarm"] is ref_alarm


def test_local_workers_leave_ctrl_c_to_the_study():
    """A Ctrl-C reaches the whole process group: the LocalCluster's workers (as many as asked
    for, one thread each) ignore SIGINT (the study stops them), and this process's own handler
    is put back."""
    import signal

    from orchestrator.parallel import dask_client

    before = signal.getsignal(signal.SIGINT)
    with dask_client(workers=2) as client:
        assert signal.getsignal(signal.SIGINT) is before
        assert sorted(client.nthreads().values()) == [1, 1]
        ignored = client.run(lambda: signal.getsignal(signal.SIGINT) == signal.SIG_IGN)
    assert list(ignored.values()) == [True, True]


def test_a_run_that_raises_on_a_worker_is_a_failed_run(monkeypatch):
    """run_one: simulate() raising (an option the worker cannot use, say) gives a run with
    status 'failed', its message on one line and no columns, not a completed run."""
    from orchestrator import parallel, simulation

    def simulate(options, branches=None):
        raise ValueError("controller.k_c=x:\n  not a number")

    monkeypatch.setattr(simulation, "simulate", simulate)
    monkeypatch.setattr(parallel, "materialize", lambda archive: "system.ssp")
    assert parallel.run_one(b"an archive", {"fault": "none"}) == {
        "summary": {"status": "failed", "error": "controller.k_c=x: not a number"},
        "columns": {}, "branches": []}


def test_archives_that_differ_only_at_their_end_are_two_systems_on_a_worker(tmp_path):
    """Two systems whose archives share their first kilobytes (another FMU last in the zip,
    say) are two files on a worker, each with its own bytes, under two keys: a worker never
    runs one study's system for another's."""
    from orchestrator.parallel import archive_key, materialize

    first, second = (b"PK\x03\x04" + bytes(8192) + end for end in (b"winch A", b"winch B"))
    assert archive_key(first) != archive_key(second)
    paths = [materialize(a, str(tmp_path)) for a in (first, second)]
    assert paths[0] != paths[1]
    assert [Path(p).read_bytes() for p in paths] == [first, second]


def test_a_worker_sends_no_columns_for_a_branch_that_never_stepped(built):
    """run_one: a branch that failed before its first step comes back with its message and no
    columns (so a study's `not cols` test sees it), beside its fault-free run's."""
    from dataclasses import replace

    from orchestrator.parallel import TRAJECTORY, run_one, system_archive
    from orchestrator.simulation import Branches

    out = run_one(system_archive(None, (), ()),
                  {"fault": "none", "stop_time": 3.0, "plots": False, "keep_files": False},
                  TRAJECTORY, None, Branches(lambda run: [replace(
                      run.options, fault="rudder-stuck", fault_time=2.0, fault_value_deg=40.0)]))
    assert out["summary"]["status"] == "completed" and len(out["columns"]["time"]) == 301
    (branch,) = out["branches"]
    assert branch["columns"] == {} and branch["summary"]["status"] == "failed"
    assert "cannot stick at 40 deg" in branch["summary"]["error"]


def test_the_stuck_angle_is_drawn_last_and_carried_by_the_replay():
    """--fault-value-max: the angle lies within +/-max and leaves the wind, seed and phase of a
    row as they are without it; the fault replay command sticks the rudder at that angle."""
    from orchestrator.campaign import replay_commands

    for i in range(20):
        plain, drawn = draw(3, i, 8.0, 14.0), draw(3, i, 8.0, 14.0, 12.0)
        assert plain["fault_value_deg"] == 0.0
        assert {k: v for k, v in drawn.items() if k != "fault_value_deg"} == {
            k: v for k, v in plain.items() if k != "fault_value_deg"}
        assert abs(drawn["fault_value_deg"]) <= 12.0
    angles = [draw(3, i, 8.0, 14.0, 12.0)["fault_value_deg"] for i in range(200)]
    assert min(angles) < -10.0 and max(angles) > 10.0  # the whole range is drawn
    _, fault = replay_commands({"run": 4, "wind_mps": 9.1, "seed": 5, "fault_time_s": 40.2,
                                "fault_value_deg": -3.25}, 70.0, "out")
    assert "--fault rudder-stuck --fault-time 40.2 --fault-value -3.25 " in fault


def test_a_table_of_an_earlier_version_is_rewritten_with_the_new_columns(tmp_path):
    """campaign.csv written before the stuck-angle column: resuming rewrites it with today's
    header, the earlier rows keep their values and get the 0 deg they were run with."""
    from orchestrator.campaign import FIELDS, _read_done

    table = tmp_path / "campaign.csv"
    old = [f for f in FIELDS if f != "fault_value_deg"]
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old)
        w.writeheader()
        w.writerow({"run": 0, "wind_mps": 9.5, "status": "completed", "max_distance_m": 12.5})
    done = _read_done(table)
    assert done[0]["fault_value_deg"] == "0" and done[0]["max_distance_m"] == "12.5"
    with table.open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == FIELDS
    assert rows[0]["fault_value_deg"] == "0" and rows[0]["wind_mps"] == "9.5"


def test_campaign_summary_statistics_on_known_rows():
    """Median, 90th percentile and maximum over completed rows only; wind bins split the range
    and the top edge belongs to the last bin; delays in loops divide by each row's period."""
    from orchestrator.campaign import summarize_campaign

    rows = [{"status": "completed", "detected": "True", "false_alarm": "False",
             "wind_mps": str(w), "detection_delay_s": str(d), "loop_period_s": "10",
             "max_distance_m": str(m), "avg_distance_m": "1", "min_altitude_m": "50",
             "ground_contact_time_s": ""}
            for w, d, m in ((8.0, 1.0, 10.0), (10.0, 2.0, 20.0), (12.0, 3.0, 30.0),
                            (14.0, 4.0, 40.0))]
    rows.append({"status": "fault run failed: x", "false_alarm": "True", "wind_mps": "9",
                 "max_distance_m": "999", "replay_reference": "awes-cosim run 9"})
    s = summarize_campaign(rows, 8.0, 14.0, bins=3)
    assert (s["rows"], s["completed"], s["failed"], s["detected"], s["false_alarms"]) == (
        5, 4, 1, 4, 1)
    assert s["max_distance_m"] == {"median": 25.0, "p90": 37.0, "max": 40.0}
    assert s["detection_delay_loops"]["max"] == pytest.approx(0.4)
    assert [b["completed"] for b in s["by_wind"]] == [1, 1, 2]
    assert s["by_wind"][2]["max_distance_m"]["max"] == 40.0
    assert s["no_aftc_max_distance_m"] is None
    assert "by_fault_value" not in s
    assert [r["max_distance_m"] for r in s["largest_max_distance"]] == [40.0, 30.0, 20.0, 10.0]
    assert s["largest_max_distance"][0]["wind_mps"] == 14.0
    assert s["not_completed"] == [{"run": None, "status": "fault run failed: x",
                                   "replay_reference": "awes-cosim run 9"}]
    for r, angle in zip(rows, ("-1", "2.5", "-5.5", "6", "0"), strict=True):
        r["fault_value_deg"] = angle
    rows[3]["ground_contact_time_s"] = "61.2"
    by = summarize_campaign(rows, 8.0, 14.0, bins=3, fault_value_max=6.0)["by_fault_value"]
    assert [b["abs_fault_value_deg"] for b in by] == [[0.0, 2.0], [2.0, 4.0], [4.0, 6.0]]
    assert [b["completed"] for b in by] == [1, 1, 2]  # |angle| binned; 6 is in the last bin
    assert [b["ground_contacts_with_aftc"] for b in by] == [0, 0, 1]
    assert by[2]["max_distance_m"]["max"] == 40.0


def test_campaign_summary_takes_the_lowest_altitude_as_the_worst():
    """The lowest altitude after the fault (with and without AFTC) gets minimum, 10th percentile
    and median, overall and per wind bin; the five lowest rows are listed lowest first, and
    the rows of largest distance carry their altitude too."""
    from orchestrator.campaign import summarize_campaign

    rows = [{"run": str(i), "status": "completed", "wind_mps": str(w), "max_distance_m": str(m),
             "min_altitude_m": str(h), "no_aftc_min_altitude_m": str(h - 20),
             "replay_fault": f"awes-cosim run {i}"}
            for i, (w, m, h) in enumerate(((8.0, 10.0, 60.0), (9.0, 40.0, 50.0),
                                           (10.0, 20.0, 30.0), (13.0, 30.0, 70.0),
                                           (14.0, 5.0, 45.0), (11.0, 7.0, 55.0)))]
    rows.append({"run": "6", "status": "fault run failed: x", "wind_mps": "9",
                 "min_altitude_m": "1"})
    s = summarize_campaign(rows, 8.0, 14.0, bins=3)
    assert s["min_altitude_m"] == {"min": 30.0, "p10": 37.5, "median": 52.5}
    assert s["no_aftc_min_altitude_m"] == {"min": 10.0, "p10": 17.5, "median": 32.5}
    assert s["max_distance_m"]["max"] == 40.0 and "min" not in s["max_distance_m"]
    assert [b["min_altitude_m"]["min"] for b in s["by_wind"]] == [50.0, 30.0, 45.0]
    assert [r["run"] for r in s["lowest_min_altitude"]] == [2, 4, 1, 5, 0]
    assert s["lowest_min_altitude"][0]["replay_fault"] == "awes-cosim run 2"
    assert s["largest_max_distance"][0] == {
        "run": 1, "fault_position": None, "wind_mps": 9.0, "fault_value_deg": None,
        "max_distance_m": 40.0, "min_altitude_m": 50.0, "ground_contact_time_s": None,
        "replay_fault": "awes-cosim run 1"}


def test_a_campaign_row_replays_alone(campaign):
    """Run 0's two recorded `awes-cosim run` commands (carrying the campaign's --set and the
    row's stuck angle) give the same detection delay and distances."""
    import shlex

    from orchestrator.cli import main

    out, first, _, kw, *_ = campaign
    row = first[0]
    assert draw(kw["seed"], 0, 8.0, 14.0)["seed"] == int(row["seed"])
    for command in (row["replay_reference"], row["replay_fault"]):
        argv = shlex.split(command)
        assert argv[:2] == ["awes-cosim", "run"] and "--set=wind.turbulence=0.05" in argv
        assert main([*argv[1:], "--quiet"]) == 0
    ref, fault = (json.loads((out / f"replay_0_{k}" / "summary.json").read_text())
                  for k in ("no_fault", "fault"))
    assert ref["turbulence"] == fault["turbulence"] == 0.05
    assert fault["fault"]["value"] == float(row["fault_value_deg"]) != 0.0
    assert fault["detection_delay_s"] == pytest.approx(float(row["detection_delay_s"]), rel=1e-5)
    assert fault["avg_distance_to_reference_m"] == pytest.approx(float(row["avg_distance_m"]),
                                                                 rel=1e-5)
    assert fault["max_distance_to_reference_m"] == pytest.approx(float(row["max_distance_m"]),
                                                                 rel=1e-5)
    assert fault["min_altitude_after_fault_m"] == pytest.approx(float(row["min_altitude_m"]),
                                                                rel=1e-5)
    again = distance_to_reference(load_results(out / "replay_0_fault" / "results.csv"),
                                  load_results(out / "replay_0_no_fault" / "results.csv"),
                                  float(row["fault_time_s"]), float(row["loop_period_s"]))
    assert again[1] == pytest.approx(float(row["max_distance_m"]), rel=1e-5)


def test_a_no_aftc_row_replays_alone_too(built, tmp_path):
    """--no-aftc-too: a row's replay_no_aftc command (with its replay_reference) gives the
    no_aftc_ distances and lowest altitude of the row (they had no replay command)."""
    import shlex

    from orchestrator.cli import main

    out = tmp_path / "c"
    row = run_campaign(out, 1, workers=1, seed=7, stop_time=50.0, fault_after=20.0,
                       no_aftc_too=True, progress=False, log=lambda _: None)[0]
    assert row["status"] == "completed", row
    assert "--no-aftc" not in row["replay_fault"]
    for command in (row["replay_reference"], row["replay_no_aftc"]):
        argv = shlex.split(command)
        assert argv[:2] == ["awes-cosim", "run"]
        assert main([*argv[1:], "--quiet"]) == 0  # on the ground too: a completed run
    s = json.loads((out / "replay_0_no_aftc" / "summary.json").read_text())
    assert s["aftc_enabled"] is False
    for key, figure in (("no_aftc_avg_distance_m", "avg_distance_to_reference_m"),
                        ("no_aftc_max_distance_m", "max_distance_to_reference_m"),
                        ("no_aftc_min_altitude_m", "min_altitude_after_fault_m")):
        assert s[figure] == pytest.approx(float(row[key]), rel=1e-5), key


def test_cluster_workers_leave_no_files_behind(campaign):
    """The `dask worker` process ran with its own temporary folder: after it stops, the copies
    of the system and the extracted FMUs it held are gone (only Dask's scratch space is left)."""
    leftovers = campaign[4]
    assert "dask-scratch-space" in leftovers  # the worker did use this folder
    assert [n for n in leftovers if n != "dask-scratch-space"] == []


def test_a_scheduler_file_is_waited_for_and_read(tmp_path, monkeypatch, capsys):
    """--scheduler-file: the address a scheduler wrote there, also when it writes the file while
    the study waits; no file within the timeout is a ClusterError saying how to start a
    scheduler; a file that is not a scheduler file (or a folder) is a UsageError naming it."""
    import re
    import threading

    from orchestrator import parallel
    from orchestrator.cli import classify
    from orchestrator.simulation import UsageError

    file = tmp_path / "scheduler.json"
    monkeypatch.setattr(parallel, "FILE_TIMEOUT", 5.0)
    writer = threading.Timer(0.5, file.write_text,
                             [json.dumps({"type": "Scheduler", "address": "tcp://10.0.0.7:8786"})])
    writer.start()
    t0 = time.monotonic()
    assert parallel.scheduler_address(file) == "tcp://10.0.0.7:8786"
    assert 0.4 < time.monotonic() - t0 < 4.0
    assert f"waiting for a Dask scheduler to write {file}" in capsys.readouterr().err
    monkeypatch.setattr(parallel, "FILE_TIMEOUT", 0.3)
    with pytest.raises(parallel.ClusterError) as err:
        parallel.scheduler_address(tmp_path / "none.json")
    assert str(err.value) == (
        f"--scheduler-file {tmp_path / 'none.json'}: no scheduler wrote it within 0.3 s (start "
        f"one with: dask scheduler --scheduler-file {tmp_path / 'none.json'})")
    assert classify(err.value)[0] == 1
    for text, why in (("{not json", "not JSON"), ('{"type": "Scheduler"}', "no scheduler "
                      "'address' in it"), ("[1, 2]", "no scheduler 'address' in it")):
        file.write_text(text)
        with pytest.raises(UsageError) as err:
            parallel.scheduler_address(file)
        assert str(err.value) == f"--scheduler-file {file}: not a Dask scheduler file ({why})"
    with pytest.raises(UsageError, match=rf"^--scheduler-file {re.escape(str(tmp_path))}: "):
        parallel.scheduler_address(tmp_path)
    with pytest.raises(UsageError, match="address or its scheduler file, not both"):
        with parallel.dask_client(scheduler="tcp://10.0.0.7:8786", scheduler_file=file):
            pass


def _system_on_this_worker(ref) -> tuple[int, bool]:
    from orchestrator.parallel import materialize

    return os.getpid(), Path(materialize(ref)).stat().st_size > 0


def test_the_system_reaches_workers_that_restart(built):
    """share_system gives every worker the archive through a worker plugin: a worker that
    restarts (a crash its nanny restarts, a pre-empted job's replacement) has it again, where a
    scattered copy would be gone with the worker and every later task cancelled; the plugin
    leaves the scheduler with the study's client."""
    import logging

    from dask.distributed import Client, LocalCluster

    from orchestrator import parallel

    archive = b"an archive, as bytes" * 1000
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        with Client(cluster) as client:
            ref = parallel.share_system(client, archive)
            first = client.submit(_system_on_this_worker, ref, pure=False).result()
            client.restart()  # a new worker process
            second = client.submit(_system_on_this_worker, ref, pure=False).result()
            assert first[1] and second[1] and first[0] != second[0]
            def plugins() -> list[str]:
                return client.run_on_scheduler(
                    lambda dask_scheduler: list(dask_scheduler.worker_plugins))

            assert f"awes-cosim-system-{ref.key}" in plugins()
            parallel._unshare(client)
            assert not [n for n in plugins() if n.startswith("awes-cosim")]


def test_a_scheduler_without_workers_fails_in_one_line(monkeypatch, capsys):
    """No worker connects within the timeout: ClusterError naming the scheduler and how to start
    a worker, instead of waiting for ever; the CLI turns it into one line and exit code 1."""
    import logging

    from dask.distributed import LocalCluster

    from orchestrator import parallel
    from orchestrator.cli import classify

    monkeypatch.setattr(parallel, "WORKER_TIMEOUT", 1.0)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        address = cluster.scheduler_address
        with pytest.raises(parallel.ClusterError) as err:
            with parallel.dask_client(scheduler=address):
                pass
    assert f"{address}: no worker connected within 1 s" in str(err.value)
    assert f"dask worker {address} --nthreads 1" in str(err.value)
    assert classify(err.value) == (1, str(err.value))
    assert "waiting for workers" in capsys.readouterr().err


def test_a_cluster_with_threaded_workers_gets_a_note(capsys):
    """Workers with two threads: dask_client says that one thread per process is faster; with one
    thread it says nothing."""
    import logging

    from dask.distributed import LocalCluster

    from orchestrator.parallel import dask_client

    for threads, noted in ((2, True), (1, False)):
        with LocalCluster(n_workers=1, threads_per_worker=threads, processes=False,
                          dashboard_address=None, silence_logs=logging.ERROR) as cluster:
            with dask_client(scheduler=cluster.scheduler_address) as client:
                assert client.submit(sum, [1, 2]).result() == 3
        err = capsys.readouterr().err
        assert ("--nthreads 1" in err) is noted, err


def test_a_worker_with_other_code_or_packages_is_refused():
    """A worker whose master code or numerical packages differ from this process's: one line
    naming the worker and the difference, at the study's start (dask_client) or in a task of a
    worker that joined later (check_environment), instead of rows that would not replay."""
    from orchestrator import parallel

    here = parallel.environment()
    assert set(here) == {"awes-cosim master", "python", "numpy", "fmpy", "pythonfmu"}
    assert parallel.environment_mismatch(here, {"tcp://a:1": dict(here)}) == ""
    other = {**here, "numpy": "1.26.4"}
    line = parallel.environment_mismatch(here, {"tcp://a:1": dict(here), "tcp://b:2": other})
    assert line.startswith(f"worker tcp://b:2 runs numpy 1.26.4, the study {here['numpy']}")
    parallel.check_environment(here)  # this process runs itself
    parallel.check_environment(None)
    with pytest.raises(RuntimeError, match=r"worker process \d+ runs numpy .*, the study 0.0"):
        parallel.check_environment({**here, "numpy": "0.0"})


def test_a_campaign_does_not_resume_on_another_system(built, tmp_path):
    """A campaign folder whose rows were computed with another system (its recorded digest
    differs: FMUs, parameter sets or structure changed): refused before any work."""
    from orchestrator.campaign import FIELDS
    from orchestrator.simulation import UsageError

    out = tmp_path / "c"
    out.mkdir()
    (out / "campaign.json").write_text(json.dumps({"seed": 2026, "system_digest": "0" * 16}))
    (out / "campaign.csv").write_text(",".join(FIELDS) + "\n")
    with pytest.raises(UsageError, match=r"computed with another system \(digest 0{16}, now "
                                         r"[0-9a-f]{16}: the FMUs, parameter sets or structure"):
        run_campaign(out, 1, progress=False)
    assert json.loads((out / "campaign.json").read_text())["system_digest"] == "0" * 16


@pytest.mark.parametrize("text", ["", "[1, 2]"])
def test_a_campaign_json_that_is_not_settings_is_named(built, tmp_path, text):
    """An empty or foreign campaign.json beside a table: one line naming the file."""
    from orchestrator.campaign import FIELDS
    from orchestrator.simulation import UsageError

    out = tmp_path / "c"
    out.mkdir()
    (out / "campaign.json").write_text(text)
    (out / "campaign.csv").write_text(",".join(FIELDS) + "\n")
    with pytest.raises(UsageError, match=rf"^{re.escape(str(out / 'campaign.json'))}: not a "
                                         r"campaign's settings \(.+\); use another --out$"):
        run_campaign(out, 1, progress=False)


def test_progress_in_a_log_is_one_line_per_twentieth():
    """Not a terminal (a batch job's log): a line every 5 % of the rows and at the end, each
    with the rows done, the time so far and an estimate of the time left; nothing else."""
    import io

    from orchestrator.campaign import _Bar

    log = io.StringIO()
    bar = _Bar(40, enabled=True, stream=log)
    for _ in range(40):
        bar.step()
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 20 and lines[0].startswith("campaign: 2/40 rows in ")
    assert lines[-1].startswith("campaign: 40/40 rows in ") and lines[-1].endswith(
        "about 0 s left")
    quiet = io.StringIO()
    _Bar(40, enabled=False, stream=quiet).step()
    assert quiet.getvalue() == ""


def test_the_system_plugin_writes_the_archive_into_the_workers_own_folder(tmp_path) -> None:
    """SystemPlugin.setup materializes the archive under worker.local_directory (Dask removes
    that folder with the worker, also a killed one), where its SystemRef then finds it."""
    from types import SimpleNamespace

    from orchestrator.parallel import materialize
    from orchestrator.system_plugin import SystemPlugin

    archive = f"an archive of {tmp_path}".encode()  # new bytes: not materialized before
    plugin = SystemPlugin(archive)
    plugin.setup(SimpleNamespace(local_directory=str(tmp_path)))
    path = Path(materialize(plugin.ref))
    assert path.is_relative_to(tmp_path) and path.read_bytes() == archive
