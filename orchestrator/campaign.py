"""``awes-cosim campaign``: many paired fault runs, in parallel, on Dask.

Run i draws, from a generator seeded by (campaign seed, i): a mean wind uniform in [wind_min,
wind_max], a wind seed, a phase on the loop and, with ``--fault-value-max``, a stuck angle uniform
in +/- that bound. Its paired no-fault run flies first; the rudder then sticks (at 0 deg unless the
angle is drawn) at the first time after ``fault_after`` that the no-fault run passes that phase,
with AFTC on (and, with ``--no-aftc-too``, off). Each pair is one task, so a row is complete when it
lands in campaign.csv; an interrupted campaign restarted with the same folder skips the rows it
already has; a task that raised (a lost worker, say) leaves a row with status "task failed: ..." and
the campaign goes on, and a resumed campaign computes those rows again. Every row carries the
commands that replay it alone (:func:`row_replays`). ``min_altitude_m`` is the lowest altitude after
the fault (the run summary's ``min_altitude_after_fault_m``, so a replay prints the same number).
campaign_summary.json and campaign.png describe every row campaign.csv holds, also rows beyond a
smaller ``--runs`` of a later call.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .build import replacing
from .cli import add_cluster_options, add_study_options, add_timeout_option, positive
from .parallel import (
    ClusterError,
    ClusterLost,
    EnvironmentMismatch,
    SystemRef,
    check_environment,
    dask_client,
    environment,
    environment_difference,
    finished,
    run_one,
    share_system,
    system_archive,
)
from .simulation import TIMED_OUT, Branches
from .ssp import content_digest, parse_replacements
from .summary import Columns, distance_to_reference

if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterator
    from typing import TextIO

    from distributed import Future

    from .simulation import RunResult

FIELDS = ["run", "wind_mps", "seed", "fault_time_s", "fault_phase_deg", "fault_position",
          "fault_value_deg",
          "status", "detected", "detection_delay_s", "false_alarm", "avg_distance_m",
          "max_distance_m", "min_altitude_m", "ground_contact_time_s", "loop_period_s",
          "no_aftc_avg_distance_m", "no_aftc_max_distance_m", "no_aftc_min_altitude_m",
          "no_aftc_ground_contact_time_s", "replay_reference", "replay_fault",
          "replay_no_aftc"]
COLUMNS = ("time", "aircraft.x", "aircraft.y", "aircraft.z", "controller.pos_L",
           "controller.pos_M")
POSITIONS = (("top", 0.0), ("descending", 90.0), ("bottom", 180.0), ("ascending", 270.0))


def draw(campaign_seed: int, index: int, wind_min: float, wind_max: float,
         fault_value_max: float = 0.0) -> dict:
    """The random choices of run ``index`` (reproducible from the two seeds): mean wind, wind
    seed, loop phase of the fault and the angle the rudder sticks at, uniform in
    +/-``fault_value_max`` deg (drawn last, so the other draws do not depend on it)."""
    rng = np.random.default_rng([campaign_seed, index])
    return {"wind_mps": round(float(rng.uniform(wind_min, wind_max)), 3),
            "seed": int(rng.integers(1, 2**31 - 1)),
            "fault_phase_deg": round(float(rng.uniform(0.0, 360.0)), 2),
            "fault_value_deg": round(float(rng.uniform(-1.0, 1.0)) * fault_value_max, 2) + 0.0}


def phase_time(res: Columns, phase_deg: float, after: float) -> float | None:
    """First time after ``after`` at which the loop phase atan2(M, L) passes ``phase_deg``."""
    t = res["time"]
    phase = np.arctan2(res["controller.pos_M"], res["controller.pos_L"])
    d = np.angle(np.exp(1j * (phase - math.radians(phase_deg))))
    idx = np.flatnonzero((d[:-1] < 0) & (d[1:] >= 0) & (np.abs(d[:-1]) < 1.0) & (t[1:] > after))
    return float(t[idx[0] + 1]) if len(idx) else None


def nearest_position(phase_deg: float) -> str:
    """bottom, ascending, top or descending: the nearest of the four points of Figs 14-17."""
    return min(POSITIONS, key=lambda p: abs((phase_deg - p[1] + 180.0) % 360.0 - 180.0))[0]


def replay_commands(row: dict, stop_time: float, out: str, system: str = "",
                    aftc_on: bool = True) -> tuple[str, str]:
    """The two `awes-cosim run` commands that recompute a row alone (``system``: the structure
    and --replace arguments of a campaign on another system): the no-fault run, and the fault
    run with AFTC, or without it (``aftc_on`` false: the no_aftc_ figures of --no-aftc-too)."""
    common = (f"{system + ' ' if system else ''}--wind {row['wind_mps']} --seed {row['seed']} "
              f"--stop-time {stop_time:.17g} --no-plots")  # a stop time's every digit
    ref = shlex.quote(f"{out}/replay_{row['run']}_no_fault")
    fault_out = shlex.quote(f"{out}/replay_{row['run']}_{'fault' if aftc_on else 'no_aftc'}")
    aftc = ("--set=controller.aftc_enabled=true " if row.get("aftc_forced") else ""
            ) if aftc_on else "--no-aftc "
    return (f"awes-cosim run {common} --fault none --out {ref}",
            f"awes-cosim run {common} {aftc}--fault rudder-stuck "
            f"--fault-time {row.get('fault_time_s')} "
            f"--fault-value {float(row.get('fault_value_deg') or 0.0):g} "
            f"--reference {ref} --out {fault_out}")


def row_replays(row: dict, stop_time: float, out: str, system: str = "",
                no_aftc_too: bool = False) -> dict[str, str]:
    """A table row's replay commands (:func:`replay_commands`): the no-fault run for every row
    with its wind and seed (also one that failed before its fault: it replays that failure),
    and the fault runs for a row with a fault time whose comparison window, one loop from the
    fault, ends by ``stop_time`` (past it, --reference refuses the command; the status says
    so)."""
    if row.get("wind_mps") is None or row.get("seed") is None:
        return {}
    ref, fault = replay_commands(row, stop_time, out, system)
    out_row = {"replay_reference": ref}
    tf, period = row.get("fault_time_s"), row.get("loop_period_s")
    if tf is None or period is None or tf + period > stop_time + 1e-6:
        return out_row
    out_row["replay_fault"] = fault
    if no_aftc_too:
        out_row["replay_no_aftc"] = replay_commands(row, stop_time, out, system, aftc_on=False)[1]
    return out_row


OWNED = {"wind.mean_speed": "drawn in --wind-min..--wind-max", "wind.seed": "drawn from --seed",
         "controller.aftc_enabled": "on, and off too with --no-aftc-too",
         "aircraft.rudder_stuck": "the fault it injects",
         "aircraft.rudder_stuck_angle": "the fault it injects"}  # what every row sets itself


def pair_task(archive: bytes | SystemRef, run: int, choice: dict, stop_time: float,
              fault_after: float, no_aftc_too: bool, overrides: tuple[str, ...] = (),
              expected: dict[str, str] | None = None, timeout: float | None = None) -> dict:
    """Worker task: the no-fault run, then the fault run(s) of one campaign row (on a worker
    whose environment is ``expected``, or it raises and the row is a 'task failed' row);
    ``timeout``: each run's wall-clock limit (the no-fault run with its AFTC branch is one)."""
    check_environment(expected)
    common = {"wind": choice["wind_mps"], "seed": choice["seed"], "stop_time": stop_time,
              "plots": False, "keep_files": False, "overrides": list(overrides),
              "timeout": timeout}
    row = {"run": run, **choice}
    fault = {"fault": "rudder-stuck", "fault_value_deg": choice.get("fault_value_deg", 0.0)}

    def plan(trunk: RunResult) -> list:  # the AFTC fault run continues the no-fault run (Branches)
        tf = phase_time(trunk.in_si(), choice["fault_phase_deg"], fault_after)
        if trunk.summary.get("loop_period_s") is None or tf is None \
                or not trunk.summary["aftc_enabled"]:  # a system without AFTC: from the start
            return []
        return [replace(trunk.options, fault_time=tf, **fault)]

    ref = run_one(archive, {**common, "fault": "none"}, COLUMNS,
                  branches=Branches(plan, after=fault_after))
    rs = ref["summary"]
    row["false_alarm"] = rs.get("false_alarm")
    row["loop_period_s"] = rs.get("loop_period_s")
    row["aftc_forced"] = rs.get("aftc_enabled") is False  # the fault run's AFTC is on (replay)
    if rs["status"] != "completed" or rs.get("loop_period_s") is None:
        return {**row, "status": f"no-fault run {rs['status']}: {rs.get('error') or 'no loops'}"}
    tf = phase_time(ref["columns"], choice["fault_phase_deg"], fault_after)
    if tf is None:
        return {**row, "status": "no-fault run never reached the fault phase"}
    row.update(fault_time_s=tf, fault_position=nearest_position(choice["fault_phase_deg"]))
    period = rs["loop_period_s"]
    for aftc, prefix in ((True, ""), (False, "no_aftc_")) if no_aftc_too else ((True, ""),):
        if aftc and ref["branches"]:
            run_ = ref["branches"][0]
        else:  # without AFTC (another parameter from the start), or not branched: on its own
            run_ = run_one(archive, {**common, "fault_time": tf, "aftc": aftc, **fault},
                           COLUMNS)
        s, cols = run_["summary"], run_["columns"]
        if s["status"] == "failed" or not cols:  # or ended before its first step
            return {**row, "status": f"fault run {s['status']}: {s.get('error')}"}
        if tf + period > float(ref["columns"]["time"][-1]) + 1e-6:  # as --reference refuses it
            return {**row, "status": f"the comparison window {tf:.2f}-{tf + period:.2f} s ends "
                                     f"after --stop-time {stop_time:g} s"}
        avg, mx = distance_to_reference(cols, ref["columns"], tf, period)
        row[f"{prefix}avg_distance_m"] = avg
        row[f"{prefix}max_distance_m"] = mx
        row[f"{prefix}min_altitude_m"] = s["min_altitude_after_fault_m"]
        row[f"{prefix}ground_contact_time_s"] = s.get("ground_contact_time_s")
        if aftc:
            row["detected"] = s["detection_delay_s"] is not None  # at or after the fault
            row["detection_delay_s"] = s["detection_delay_s"]
            row["status"] = s["status"]
    return row


TASK_FAILED = "task failed"  # status of a row whose Dask task raised (a lost worker, say)


def _recompute(status: str) -> bool:
    """Whether a resumed campaign computes a row of this status again: its task raised, or one
    of its runs timed out (the machine's speed, not the row's physics)."""
    return status.startswith(TASK_FAILED) or f": {TIMED_OUT}: " in status


def _row_run(r: dict) -> int | None:
    """A table row's run number, or None for a row that is not whole: cut off (a field missing
    or the file's last line without its newline: a full disk, a killed job), or with extra
    fields."""
    if None in r or any(v is None for v in r.values()):
        return None
    try:
        return int(r["run"])
    except (KeyError, TypeError, ValueError):
        return None


def _read_done(path: Path, rewrite: bool = True) -> dict[int, dict]:
    """The rows campaign.csv holds; rows whose task failed, and rows that are not whole (see
    :func:`_row_run`), are left out and, with ``rewrite``, dropped from the file (rewritten
    atomically) so that a resumed campaign computes them again."""
    if not path.exists():
        return {}
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    cut = bool(lines) and not lines[-1].endswith("\n")  # the last row was cut off
    reader = csv.DictReader(lines[:-1] if cut else lines)
    rows = list(reader)
    whole = {i: r for r in rows if (i := _row_run(r)) is not None}
    kept = {i: r for i, r in whole.items() if not _recompute(r.get("status", ""))}
    for r in kept.values():
        r.setdefault("fault_value_deg", "0")  # a table of a version that stuck it at 0 only
    if rewrite and (len(kept) < len(rows) or cut or reader.fieldnames != FIELDS):
        with replacing(path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(kept[i] for i in sorted(kept))
    return kept


def task_row(future: Future, run: int, choice: dict) -> dict:
    """The row of a finished task; a task that raised gives a row with status 'task failed: ...'
    (recomputed on resume) instead of ending the campaign."""
    try:
        return future.result()
    except Exception as err:
        text = " ".join(str(err).split()) or "no message"
        return {"run": run, **choice, "status": f"{TASK_FAILED}: {type(err).__name__}: {text}"}


SETTING_OPTIONS = {"seed": "--seed", "wind_min": "--wind-min", "wind_max": "--wind-max",
                   "stop_time": "--stop-time", "fault_after": "--fault-after",
                   "fault_value_max": "--fault-value-max"}


def _value_text(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _system_text(args: list[str]) -> str:
    """campaign.json's "system" (structure path, --replace=...) as the options that give it."""
    if not args:
        return "the built reference system"
    return " ".join(a if a.startswith("--") else f"--structure {a}" for a in args)


def settings_differences(before: dict, now: dict) -> list[str]:
    """One phrase per setting of ``now`` that differs from the campaign's recorded ``before``,
    named by its option, e.g. '--stop-time 45 differs from the 70 this campaign was started
    with' (the system digest has its own message)."""
    out = []
    for key in [*now, *(k for k in before if k not in now)]:
        new, old = now.get(key), before.get(key)
        if key in ("system_digest", "environment") or new == old:
            continue
        if key == "no_aftc_too":
            out.append("--no-aftc-too is given but this campaign was started without it" if new
                       else "--no-aftc-too is missing but this campaign was started with it")
        elif key == "system":
            out.append(f"the system ({_system_text(new or [])}) differs from the one this "
                       f"campaign was started with ({_system_text(old or [])})")
        elif key == "overrides":
            out.append(f"--set ({' '.join(new or []) or 'none'}) differs from the one this "
                       f"campaign was started with ({' '.join(old or []) or 'none'})")
        else:
            out.append(f"{SETTING_OPTIONS.get(key, f'setting {key}')} {_value_text(new)} "
                       f"differs from the {_value_text(old)} this campaign was started with")
    return out


def _cell(v: object) -> str:
    """A row's value as campaign.csv holds it (so fresh and resumed rows compare equal)."""
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v)


def run_campaign(out: Path, runs: int, workers: int = 2, scheduler: str | None = None,
                 seed: int = 2026, wind_min: float = 8.0, wind_max: float = 14.0,
                 stop_time: float = 70.0, fault_after: float = 30.0,
                 no_aftc_too: bool = False, progress: bool = True, structure: str | None = None,
                 replace: tuple[str, ...] = (), overrides: tuple[str, ...] = (),
                 fault_value_max: float = 0.0, scheduler_file: str | None = None,
                 log: Callable[[str], None] = print, timeout: float | None = None
                 ) -> list[dict]:
    """Run (or resume) a campaign; rows stream into ``out/campaign.csv``. Returns every row the
    table holds (also rows beyond ``runs`` from an earlier, larger call), as the summary and plot
    describe them; a resume is announced through ``log``.

    ``scheduler`` (an address) or ``scheduler_file`` run it on a Dask cluster, else on a
    LocalCluster of ``workers``. ``structure`` and ``replace`` run it on another system than
    the built reference one;
    ``overrides`` (--set COMPONENT.PARAMETER=VALUE) apply to every run; the rudder sticks at
    an angle drawn uniform in +/-``fault_value_max`` deg (0: at 0 deg, the paper's fault).
    ``timeout``: each run's wall-clock limit; a row one of whose runs timed out is computed
    again on resume.
    """
    from .simulation import UsageError, check_out_dir, refuse_owned

    check_out_dir(out)
    if runs < 1:
        raise UsageError(f"--runs {runs}: must be at least 1")
    if seed < 0:  # numpy's seed sequence takes none below 0, nor does a row's draw
        raise UsageError(f"--seed {seed}: must be at least 0")
    if not 0 < wind_min <= wind_max:
        raise UsageError(f"--wind-min {wind_min} --wind-max {wind_max}: need 0 < min <= max")
    if not 0 <= fault_after < stop_time:
        raise UsageError(f"--fault-after {fault_after}: must be in [0, --stop-time {stop_time})")
    if not 0 <= fault_value_max < 90:
        raise UsageError(f"--fault-value-max {fault_value_max}: must be in [0, 90) deg")
    overrides = tuple(overrides)
    refuse_owned(overrides, OWNED)
    # the system, and every value a row can set, checked before any output
    try:
        archive = system_archive(structure, replace, tuple(
            {"overrides": list(overrides), "wind": w, "fault": "rudder-stuck", "aftc": aftc,
             "stop_time": stop_time, "fault_time": fault_after, "fault_value_deg": angle}
            for w in (wind_min, wind_max) for aftc in (True, False)
            for angle in {-fault_value_max, fault_value_max}))
    except UsageError as err:  # the extremes of the drawn angle: say which option they are
        if not str(err).startswith("--fault-value "):
            raise
        raise UsageError(f"--fault-value-max {fault_value_max:g}: "
                         f"{str(err).split(': ', 1)[1]}") from None
    system = [str(Path(structure).resolve())] if structure else []
    system += [f"--replace={name}={fmu}" for name, fmu in parse_replacements(replace).items()]
    table = out / "campaign.csv"
    settings = {"seed": seed, "wind_min": wind_min, "wind_max": wind_max,
                "stop_time": stop_time, "fault_after": fault_after, "no_aftc_too": no_aftc_too,
                "system": system, "overrides": list(overrides),
                "fault_value_max": fault_value_max, "system_digest": content_digest(archive),
                "environment": environment()}
    settings_file = out / "campaign.json"
    if settings_file.exists() and table.exists():
        try:
            recorded = json.loads(settings_file.read_text())
            if not isinstance(recorded, dict):
                raise ValueError("not a JSON object")
        except ValueError as err:
            raise UsageError(f"{settings_file}: not a campaign's settings ({err}); use another "
                             "--out") from None
        before = {"system": [], "overrides": [], "fault_value_max": 0.0,
                  "system_digest": settings["system_digest"],  # older folders lack them
                  "environment": settings["environment"], **recorded}
        if before["system_digest"] != settings["system_digest"]:
            raise UsageError(f"{out}: its rows were computed with another system (digest "
                             f"{before['system_digest']}, now {settings['system_digest']}: the "
                             "FMUs, parameter sets or structure changed); use another --out")
        changed = environment_difference(settings["environment"], before["environment"])
        if changed:
            key, old, now = changed
            raise UsageError(f"{out}: its rows were computed with {key} {old} (now {now}), so "
                             "they would not replay here; use another --out, or the packages "
                             "it was run with")
        if "system_digest" in recorded:  # the same system by content, however it is named
            before["system"] = settings["system"]
        differences = settings_differences(before, settings)
        if differences:
            raise UsageError(f"{out}: " + "; ".join(differences) + "; use another --out")
    done = _read_done(table, rewrite=False)  # to plan: read again under the lock below
    todo = [i for i in range(runs) if i not in done]
    # the cluster first: a scheduler that cannot be reached leaves --out as it was
    with (dask_client(workers, scheduler, scheduler_file) if todo
          else contextlib.nullcontext()) as client, _only_campaign_in(out):
        new_file = not table.exists()
        done = _read_done(table)
        todo = [i for i in range(runs) if i not in done]
        if not new_file:  # said once this campaign holds the folder
            log(resume_line(table, runs, done))
        with replacing(settings_file) as tmp:
            tmp.write_text(json.dumps(settings, indent=2) + "\n")
        bar = _Bar(len(todo), enabled=progress)

        def describe() -> list[dict]:  # campaign_summary.json and campaign.png of the table
            rows = [done[i] for i in sorted(done)]  # what campaign.csv holds, beyond --runs too
            with replacing(out / "campaign_summary.json") as tmp:
                tmp.write_text(json.dumps(summarize_campaign(
                    rows, wind_min, wind_max, fault_value_max=fault_value_max), indent=2) + "\n")
            plot_campaign(rows, out, no_aftc_too, (wind_min, wind_max), fault_value_max)
            return rows

        with table.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
            if new_file:
                writer.writeheader()
                f.flush()
            if todo:
                shared = share_system(client, archive)  # on every worker, late ones too
                choices = {i: draw(seed, i, wind_min, wind_max, fault_value_max) for i in todo}
                given = shlex.join(system + [f"--set={o}" for o in overrides])  # for replays
                futures = {client.submit(pair_task, shared, i, choices[i], stop_time,
                                         fault_after, no_aftc_too, overrides, environment(),
                                         timeout, pure=False): i
                           for i in todo}
                try:
                    for fut in finished(client, futures):
                        run = futures.pop(fut)  # a finished row's result is not kept on the cluster
                        if fut.status == "error" and isinstance(fut.exception(),
                                                                EnvironmentMismatch):
                            # or it fails every row it gets
                            raise ClusterError(str(fut.exception()))
                        row = task_row(fut, run, choices[run])
                        row.update(row_replays(row, stop_time, str(out), given, no_aftc_too))
                        writer.writerow({k: _cell(row.get(k)) for k in FIELDS})
                        f.flush()
                        done[row["run"]] = {k: _cell(row.get(k)) for k in FIELDS}
                        bar.step()
                except (ClusterLost, KeyboardInterrupt) as err:  # Ctrl-C, a batch job's
                    bar.close()  # SIGTERM, a lost cluster: the rows so far are described
                    describe()
                    if isinstance(err, ClusterLost):  # and said
                        have = sum(i < runs for i in done)
                        raise ClusterLost(f"{err}; {have} of {runs} rows done in {table}: the "
                                          "same command resumes the campaign on a cluster with "
                                          "workers") from None
                    raise
        bar.close()
        return describe()


@contextlib.contextmanager
def _only_campaign_in(out: Path) -> Iterator[None]:
    """Make ``out`` and hold a lock on out/.campaign.lock while the campaign reads and writes
    it: a second campaign on the same folder (a requeued batch job that overlaps the first) is
    one line, not the same rows computed twice into one table. An flock (fcntl),
    which Linux's NFS client turns into a POSIX lock; without fcntl there is no lock."""
    from .simulation import UsageError, make_out_dir

    make_out_dir(out)
    try:
        import fcntl
    except ImportError:
        yield
        return
    with (out / ".campaign.lock").open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UsageError(f"{out}: another campaign is running in this folder (it holds "
                             f"{out / '.campaign.lock'}); wait for it or use another --out"
                             ) from None
        yield


def resume_line(table: Path, runs: int, done: dict[int, dict]) -> str:
    """What a resumed campaign finds: 'resuming: 3 of 5 rows done in DIR/campaign.csv', and the
    rows beyond ``runs`` it keeps (and summarises) when a smaller --runs is asked for."""
    have = sum(i < runs for i in done)
    line = f"resuming: {have} of {runs} rows done in {table}"
    beyond = len(done) - have
    if beyond:
        line += (f"; it also holds {beyond} row{'s' * (beyond != 1)} beyond --runs {runs}, kept "
                 "in campaign_summary.json and campaign.png")
    if have == runs:
        line += "; nothing left to compute"
    return line


def _stats(values: np.ndarray, low: bool = False) -> dict | None:
    """Median, 90th percentile and maximum; with ``low`` (an altitude, whose worst case is the
    lowest) minimum, 10th percentile and median."""
    v = values[np.isfinite(values)]
    if not len(v):
        return None
    if low:
        return {"min": round(float(v.min()), 4), "p10": round(float(np.percentile(v, 10)), 4),
                "median": round(float(np.median(v)), 4)}
    return {"median": round(float(np.median(v)), 4), "p90": round(float(np.percentile(v, 90)), 4),
            "max": round(float(v.max()), 4)}


def _figure_stats(rows: list[dict], key: str) -> dict | None:
    return _stats(_num(rows, key), low=key.endswith("altitude_m"))


def summarize_campaign(rows: list[dict], wind_min: float, wind_max: float,
                       bins: int = 3, fault_value_max: float = 0.0) -> dict:
    """Counts and statistics of the row figures (median / 90th percentile / maximum; for the
    lowest altitude after the fault minimum / 10th percentile / median), overall, in ``bins``
    equal wind bins and, when the stuck angle was drawn, in ``bins`` equal bins of its
    magnitude; the rows with the largest distance and with the lowest altitude
    (campaign_summary.json). Ground contacts count completed rows with AFTC."""
    ok = [r for r in rows if r.get("status") == "completed"]
    period = _num(ok, "loop_period_s")
    out = {"rows": len(rows), "completed": len(ok), "failed": len(rows) - len(ok),
           "detected": sum(r.get("detected") == "True" for r in ok),
           "false_alarms": sum(r.get("false_alarm") == "True" for r in rows),
           "ground_contacts_with_aftc": int(sum(bool(r.get("ground_contact_time_s"))
                                                for r in ok))}
    figures = ("detection_delay_s", "avg_distance_m", "max_distance_m", "min_altitude_m",
               "no_aftc_avg_distance_m", "no_aftc_max_distance_m", "no_aftc_min_altitude_m")
    for key in figures:
        out[key] = _figure_stats(ok, key)
    out["detection_delay_loops"] = _stats(_num(ok, "detection_delay_s") / period)

    def binned(values: np.ndarray, lo: float, hi: float, name: str) -> list[dict]:
        edges = np.linspace(lo, hi, bins + 1)
        table = []
        for a, b in itertools.pairwise(edges):
            inside = [r for r, v in zip(ok, values, strict=True)
                      if a <= v < b or (b == edges[-1] and v == b)]
            table.append({name: [round(float(a), 3), round(float(b), 3)],
                          "completed": len(inside),
                          "ground_contacts_with_aftc": sum(
                              bool(r.get("ground_contact_time_s")) for r in inside),
                          **{k: _figure_stats(inside, k) for k in figures[:4]}})
        return table

    def worst(key: str, lowest: bool) -> list[dict]:  # the rows to look at first, to replay
        v = _num(ok, key)
        order = np.argsort(np.nan_to_num(v, nan=np.inf) if lowest
                           else -np.nan_to_num(v, nan=-np.inf), kind="stable")
        return [{"run": _run_id(ok[i]), "fault_position": ok[i].get("fault_position"),
                 **{k: _number(ok[i].get(k)) for k in (
                     "wind_mps", "fault_value_deg", "max_distance_m", "min_altitude_m",
                     "ground_contact_time_s")},
                 "replay_fault": ok[i].get("replay_fault")}
                for i in order[:5] if np.isfinite(v[i])]

    out["largest_max_distance"] = worst("max_distance_m", lowest=False)
    out["lowest_min_altitude"] = worst("min_altitude_m", lowest=True)
    out["not_completed"] = [{"run": _run_id(r), "status": r.get("status"),
                             "replay_reference": r.get("replay_reference") or None}
                            for r in rows if r.get("status") != "completed"][:20]
    out["by_wind"] = binned(_num(ok, "wind_mps"), wind_min, wind_max, "wind_mps")
    if fault_value_max > 0:
        out["by_fault_value"] = binned(np.abs(_num(ok, "fault_value_deg")), 0.0,
                                       fault_value_max, "abs_fault_value_deg")
    return out


class _Bar:
    """Progress on stderr: a bar on a terminal; in a log (a batch job, say) one line per 5 % of
    the rows, with the time so far and an estimate of the time left."""

    def __init__(self, total: int, enabled: bool, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.total, self.n = total, 0
        self.enabled = enabled and total > 0
        self.tty = self.stream.isatty()
        self.every = max(1, math.ceil(total / 20))
        self.t0 = time.perf_counter()
        if self.tty:
            self.step(0)

    def step(self, k: int = 1) -> None:
        self.n += k
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        if self.tty:
            frac = self.n / self.total
            self.stream.write(f"\r[{'#' * int(30 * frac):30s}] {self.n}/{self.total} runs "
                              f"({elapsed:.0f} s)")
        elif self.n % self.every == 0 or self.n == self.total:
            left = elapsed / self.n * (self.total - self.n)
            self.stream.write(f"campaign: {self.n}/{self.total} rows in {elapsed:.0f} s, about "
                              f"{left:.0f} s left\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")


def _number(v: str | float | None) -> float | None:
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _run_id(row: dict) -> int | None:
    return int(row["run"]) if str(row.get("run", "")).strip() else None


def _num(rows: list[dict], key: str) -> np.ndarray:
    out = []
    for r in rows:
        try:
            out.append(float(r[key]))
        except (KeyError, TypeError, ValueError):
            out.append(math.nan)
    return np.array(out)


def plot_campaign(rows: list[dict], out: Path, no_aftc_too: bool,
                  wind_range: tuple[float, float] | None = None,
                  fault_value_max: float = 0.0) -> None:
    """Detection delay and maximum distance against wind speed over the campaign's
    ``wind_range`` (coloured by the stuck angle on +/-``fault_value_max`` deg when it was drawn;
    rows whose AFTC run reached the ground ringed). With the runs without AFTC the distance axis
    is logarithmic, so the AFTC rows stay readable beside distances ten times theirs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    if not rows:
        return
    wind = _num(rows, "wind_mps")
    angle = np.nan_to_num(_num(rows, "fault_value_deg"))
    distance = _num(rows, "max_distance_m")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    limit = fault_value_max if fault_value_max > 0 else float(np.abs(angle).max())
    coloured = limit > 0  # by the angle, on the scale of the draw rather than of the angles drawn
    # legend markers in a neutral grey when the colour is the angle's
    marker_color, cross_color = ("0.35", "0.35") if coloured else ("tab:blue", "tab:red")

    def style(color: str, cross: bool = False) -> dict:
        """clip_on: a row at the edge of the wind range shows whole; a dark rim (a heavier
        cross): a marker near 0 deg, light grey on the colour map, stays visible."""
        return {"s": 20 if cross else 16, "clip_on": False,
                **({"linewidths": 1.3} if cross else {"edgecolors": "0.25", "linewidths": 0.4}),
                **({"c": angle, "cmap": "coolwarm", "vmin": -limit, "vmax": limit} if coloured
                   else {"color": color})}

    points = axes[0].scatter(wind, _num(rows, "detection_delay_s"), **style(marker_color))
    axes[0].set(xlabel="mean wind (m/s)", ylabel="detection delay (s)",
                title="Rudder fault detection delay")
    axes[0].set_ylim(bottom=0.0)
    axes[1].scatter(wind, distance, **style(marker_color))
    handles = [Line2D([], [], ls="", marker="o", ms=4, color=marker_color, label="AFTC")]
    crashed = np.array([bool(r.get("ground_contact_time_s")) for r in rows])
    if crashed.any():
        axes[1].scatter(wind[crashed], distance[crashed], s=60, facecolors="none",
                        edgecolors="k", clip_on=False)
        handles.append(Line2D([], [], ls="", marker="o", ms=8, mfc="none", mec="k",
                              label="AFTC: ground contact"))
    if coloured:
        fig.colorbar(points, ax=axes, label="stuck rudder angle (deg)", shrink=0.9)
    ylabel = "max distance over one loop (m)"
    if no_aftc_too:
        axes[1].scatter(wind, _num(rows, "no_aftc_max_distance_m"), marker="x",
                        **style(cross_color, cross=True))
        handles.append(Line2D([], [], ls="", marker="x", ms=4, color=cross_color,
                              label="no AFTC"))
        axes[1].set_yscale("log")
        axes[1].yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axes[1].yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axes[1].yaxis.set_minor_formatter(NullFormatter())
        ylabel = "max distance over one loop (m, log scale)"
    else:
        axes[1].set_ylim(bottom=0.0)
    axes[1].set(xlabel="mean wind (m/s)", ylabel=ylabel, title="Distance to the no-fault path")
    if wind_range is not None:
        lo, hi = wind_range
        pad = 0.0 if hi > lo else 0.5  # a campaign at one wind speed
        for ax in axes:
            ax.set_xlim(lo - pad, hi + pad)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(handles=handles, fontsize=8)
    try:  # written whole or not at all, also when a signal lands meanwhile
        with replacing(out / "campaign.png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `campaign` subcommand."""
    p = sub.add_parser(
        "campaign", help="paired no-fault/fault runs at random wind and fault phase, in "
                         "parallel (Dask)",
        description="Paired no-fault/fault runs at random wind and fault phase, in parallel "
                    "(Dask). Rows stream into DIR/campaign.csv; min_altitude_m (and "
                    "no_aftc_min_altitude_m) is the lowest altitude after the fault. "
                    "campaign_summary.json and campaign.png describe every row the table holds; "
                    "rerun with the same settings and --out to resume.")
    p.add_argument("--runs", type=positive(int), default=40, metavar="N", help="rows (default 40)")
    add_cluster_options(p)
    p.add_argument("--out", default="campaign", metavar="DIR",
                   help="output folder (default campaign/); rerun with the same folder to "
                        "resume")
    p.add_argument("--seed", type=int, default=2026, help="campaign seed (default 2026)")
    p.add_argument("--wind-min", type=float, default=8.0, metavar="M_PER_S",
                   help="lowest mean wind of the uniform draw (default %(default)s m/s)")
    p.add_argument("--wind-max", type=float, default=14.0, metavar="M_PER_S",
                   help="highest mean wind of the uniform draw (default %(default)s m/s)")
    p.add_argument("--stop-time", type=positive(float), default=70.0, metavar="S",
                   help="simulated time of every run (default %(default)s s)")
    p.add_argument("--fault-after", type=float, default=30.0, metavar="S",
                   help="earliest fault time (default 30 s, after the start-up transient)")
    p.add_argument("--no-aftc-too", action="store_true",
                   help="also run every fault without AFTC")
    p.add_argument("--fault-value-max", type=float, default=0.0, metavar="DEG",
                   help="the rudder sticks at an angle drawn uniform in +/-DEG (default 0: "
                        "stuck at 0 deg, the paper's fault)")
    add_timeout_option(p, "each run (a row's no-fault run with its AFTC branch is one; a row "
                          "one of whose runs timed out is computed again on resume)")
    add_study_options(p, "every run of the campaign")


def run_command(args: argparse.Namespace) -> int:
    """Handler of `awes-cosim campaign`."""
    run_campaign(Path(args.out), args.runs, args.workers, args.scheduler, args.seed,
                 args.wind_min, args.wind_max, args.stop_time, args.fault_after,
                 args.no_aftc_too, progress=True, structure=args.structure,
                 replace=tuple(args.replace), overrides=tuple(args.overrides),
                 fault_value_max=args.fault_value_max,
                 scheduler_file=args.scheduler_file, timeout=args.timeout)
    summary = json.loads((Path(args.out) / "campaign_summary.json").read_text())  # as written

    def fig(key: str, unit: str, worst: str = "max") -> str:
        st = summary[key]
        if st is None:
            return "-"
        return f"median {st['median']:.2f} {unit}, {worst} {st[worst]:.2f} {unit}"

    print(f"{summary['rows']} rows: {summary['completed']} completed, {summary['detected']} "
          f"detected, {summary['false_alarms']} false alarms; detection delay "
          f"{fig('detection_delay_s', 's')}; max distance {fig('max_distance_m', 'm')}; lowest "
          f"altitude after the fault {fig('min_altitude_m', 'm', 'min')}")
    if args.no_aftc_too:
        print(f"without AFTC: max distance {fig('no_aftc_max_distance_m', 'm')}; lowest "
              f"altitude after the fault {fig('no_aftc_min_altitude_m', 'm', 'min')}")
    print(f"results in {args.out}/ (campaign.csv, campaign_summary.json, campaign.png)")
    if summary["failed"]:  # exit code 1: say why, where a batch job's log shows it
        first = summary["not_completed"][0]
        print(f"awes-cosim: error: {summary['failed']} of {summary['rows']} rows did not "
              f"complete (the first, run {first['run']}: {first['status']}); "
              "campaign_summary.json lists them", file=sys.stderr)
        return 1
    return 0
