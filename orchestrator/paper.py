"""``awes-cosim paper``: section 4 of the paper reproduced with this co-simulation.

* Three scenarios at 12 m/s with the fault at the bottom of the loop near 35 s (no failure,
  failure without AFTC, failure with AFTC): Figs 8-13.
* The four fault points of Figs 14-17 (bottom I, ascending II, top III, descending IV), found from
  the aircraft's phase on the loop in the no-failure run (the bottom crossing nearest 35 s, then
  the next ascending, top and descending crossings), each with and without AFTC: Figs 14-17 and
  table.csv / table.json. Distances are |p(t) - p_ref(t)| at equal times over one loop period of
  the no-failure run, from the fault.
* The same four points for each reading of the printed equations that the controller corrects
  (errata.csv / errata.json), so a reader sees what each correction is worth.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .cli import add_cluster_options, add_study_options, add_timeout_option
from .master import SimulationError
from .parallel import (
    TRAJECTORY,
    dask_client,
    environment,
    finished,
    run_one,
    share_system,
    system_archive,
)
from .simulation import Branches
from .ssp import content_digest
from .summary import Columns, distance_to_reference

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable

    from distributed import Future

    from .simulation import RunResult

POINTS = (("I", "bottom", math.pi), ("II", "ascending", 1.5 * math.pi), ("III", "top", 0.0),
          ("IV", "descending", 0.5 * math.pi))
FIGURE_COLUMNS = (
    *TRAJECTORY, "aircraft.rudder", "controller.residual_filtered", "controller.residual_norm",
    "controller.fault_detected", "controller.pos_L", "controller.pos_M",
    *(f"{g}_{a}" for g in ("aircraft.surface_moment", "controller.desired_moment",
                           "aircraft.rotor_moment") for a in "xyz"))


@dataclass(frozen=True)
class Variant:
    """A reading of the printed equations, as controller parameter overrides."""

    name: str
    label: str
    overrides: tuple[str, ...]
    fault_runs: bool = True


VARIANTS = (
    Variant("offset_saturation", "eq (16): moment-preserving reading (offset, not K_u)",
            ("controller.saturation_mode=offset",)),
    Variant("elevator_at_trim", "recovery keeps the elevator at delta_e,T",
            ("controller.zero_elevator_on_recovery=false",)),
    Variant("trim_in_moment", "eq (13) as printed: trim elevator inside M_d",
            ("controller.include_trim_in_moment=true",)),
    Variant("literal_allocation", "eq (15) as printed: lever arms swapped, unsigned c_i",
            ("controller.literal_allocation=true",)),
    Variant("literal_yaw_residual", "R_z as printed: + c2 r",
            ("controller.literal_yaw_residual=true",)),
    Variant("fully_literal", "eqs (13), (15), R_z as printed together",
            ("controller.include_trim_in_moment=true", "controller.literal_allocation=true",
             "controller.literal_yaw_residual=true")),
    Variant("table3_gains", "K_c 0.6, K_v 1.5 of Table 3 (with R_t of this project)",
            ("controller.k_c=0.6", "controller.k_v=1.5")),
    Variant("literal_rotation", "frame B rotated by theta_h + pi as printed",
            ("controller.literal_rotation=true",), fault_runs=False),
)


OWNED = {"wind.mean_speed": "use --wind", "wind.seed": "use --seed",
         "controller.aftc_enabled": "it runs both", "aircraft.rudder_stuck": "the fault it injects",
         "aircraft.rudder_stuck_angle": "the fault it injects"}  # what the study sets itself


EARLIEST = 25.0  # s: no fault point before (the start-up and the detector's arming)


def fault_points(ref: Columns, near: float = 35.0, earliest: float = EARLIEST) -> dict[str, float]:
    """Fault times at the four points of the loop, from a no-failure run's phase: the bottom
    crossing nearest ``near`` (not before ``earliest``, after the start-up and the detector's
    arming), then the next ascending, top and descending crossings."""
    t = ref["time"]
    phase = np.mod(np.arctan2(ref["controller.pos_M"], ref["controller.pos_L"]), 2 * math.pi)

    def crossings(target: float) -> np.ndarray:
        d = np.angle(np.exp(1j * (phase - target)))
        idx = np.flatnonzero((d[:-1] < 0) & (d[1:] >= 0) & (np.abs(d[:-1]) < 1.0))
        return t[idx + 1]

    bottoms = crossings(math.pi)
    bottoms = bottoms[bottoms >= earliest]
    if not len(bottoms):
        raise SimulationError("the no-failure run never passes the bottom of the loop")
    bottom = float(bottoms[np.argmin(np.abs(bottoms - near))])
    out = {"bottom": bottom}
    after = bottom
    for _, name, target in POINTS[1:]:
        later = crossings(target)
        later = later[later > after]
        if not len(later):
            raise SimulationError(f"the no-failure run ends before the {name} point after "
                               f"{after:.1f} s")
        out[name] = after = float(later[0])
    return out


def _flown(summary: dict) -> bool:
    """A no-failure run that completed and flew loops (else the study has no loop period)."""
    return summary["status"] == "completed" and summary.get("loop_period_s") is not None


def _kept_up(summary: dict) -> bool:
    """A run that did not reach the ground (a variant's no-failure run must not, to compare)."""
    return summary.get("ground_contact_time_s") is None


class AftcAtFaultPoints:
    """Branches' plan: the AFTC fault runs at the four fault points of a no-failure run that
    flies (none for one that fails, has no loop or reaches the ground)."""

    def __call__(self, trunk: RunResult) -> list:
        from dataclasses import replace

        s = trunk.summary
        if not (_flown(s) and _kept_up(s)) or not s["aftc_enabled"]:
            return []  # no fault runs, or (AFTC off in the system) runs from the start
        try:
            points = fault_points(trunk.in_si())
        except RuntimeError:
            return []
        return [replace(trunk.options, fault="rudder-stuck", fault_time=points[name])
                for _, name, _ in POINTS]


def _row(point: str, label: str, aftc: bool, tf: float, run: dict, ref: dict,
         period: float) -> dict:
    s, cols = run["summary"], run["columns"]
    row = {"point": label, "position": point, "aftc": aftc, "fault_time_s": round(tf, 3),
           "status": s["status"]}
    if s["status"] == "failed" or not cols:
        return {**row, "error": s.get("error")}
    avg, mx = distance_to_reference(cols, ref, tf, period)
    row.update(detected=s["detection_delay_s"] is not None,  # at or after the fault
               detection_delay_s=s["detection_delay_s"], false_alarm=s["false_alarm"],
               avg_distance_m=avg, max_distance_m=mx,
               min_altitude_m=s["min_altitude_after_fault_m"],
               ground_contact_time_s=s.get("ground_contact_time_s"))
    return row


def reproduce(out: Path, workers: int = 2, scheduler: str | None = None, wind: float = 12.0,
              seed: int = 1, variants: bool = True, overrides: tuple[str, ...] = (),
              keep_runs: bool = False, structure: str | None = None,
              replace: tuple[str, ...] = (), scheduler_file: str | None = None,
              log: Callable[[str], None] = print, timeout: float | None = None) -> dict:
    """Run the study and write its figures and tables into ``out``; returns the tables. It runs
    on the Dask scheduler at ``scheduler`` or the one that wrote ``scheduler_file``, else on a
    LocalCluster of ``workers``.

    Every variant is a study of its own: its own no-failure run, fault points and distances, so
    a variant that changes the nominal flight (or raises a false alarm) is judged on its own path.
    """
    from .simulation import check_out_dir, make_out_dir, refuse_owned

    check_out_dir(out)
    refuse_owned(overrides, OWNED)
    # the system and the study's option sets, checked before any output
    archive = system_archive(structure, replace, tuple(
        {"overrides": [*overrides, *changes], "wind": wind, "seed": seed, "aftc": aftc}
        for changes in ((), *(v.overrides for v in VARIANTS if variants))
        for aftc in (True, False)))
    base = {"wind": wind, "seed": seed, "stop_time": 70.0, "plots": keep_runs,
            "keep_files": keep_runs, "timeout": timeout}
    studies = {"project": tuple(overrides)}
    if variants:
        studies.update({v.name: (*overrides, *v.overrides) for v in VARIANTS})
    flies = {"project": True, **{v.name: v.fault_runs for v in VARIANTS}}
    wall0 = time.perf_counter()
    with dask_client(workers, scheduler, scheduler_file) as client:
        make_out_dir(out)  # the cluster first: if unreachable, no --out
        if keep_runs and (scheduler or scheduler_file):
            log(f"note: --keep-runs: the workers write each run's files into "
                f"{out.resolve() / 'runs'}, which must be a folder they all see")
        shared = share_system(client, archive)  # on every worker, late ones too

        def submit(name: str, changes: tuple[str, ...], branches: Branches | None = None,
                   **kw: object) -> Future:
            opts = {**base, **kw, "overrides": list(changes),
                    "out_dir": str(out.resolve() / "runs" / name)}  # written by the worker
            return client.submit(run_one, shared, opts, FIGURE_COLUMNS, environment(),
                                 branches, pure=False)

        # the AFTC fault runs continue their no-failure run from its saved states, unless
        # every run is kept on disk (then each is a run of its own)
        branched = set() if keep_runs else {k for k in studies if flies[k]}
        log(f"{len(studies)} no-failure run{'s' * (len(studies) > 1)}" + (
            ", the AFTC fault runs continuing them" if branched else "") + " ...")
        trunks = {k: submit(f"{k}_no_failure", ch, fault="none", branches=Branches(
            AftcAtFaultPoints(), after=EARLIEST) if k in branched else None)
            for k, ch in studies.items()}
        names = {f: k for k, f in trunks.items()}
        refs, points, jobs, done = {}, {}, {}, {}
        for f in finished(client, list(trunks.values())):  # fault runs start when they can
            k = names[f]
            ref = refs[k] = f.result()
            rs = ref["summary"]
            log(f"  {k}: no-failure run {rs['status']}"
                + (f" with {len(ref['branches'])} AFTC fault runs" if ref["branches"] else "")
                + f" ({len(refs)}/{len(trunks)}, {time.perf_counter() - wall0:.0f} s)")
            flown = _flown(rs)
            if k == "project" and not flown:
                raise SimulationError("the no-failure run did not fly: "
                                   f"{rs.get('error', rs['status'])}")
            if not flies[k] or not flown or not _kept_up(rs):
                continue  # the variant does not fly without a fault: nothing to compare
            try:
                points[k] = fault_points(ref["columns"])
            except RuntimeError as err:
                if k == "project":
                    raise
                log(f"{k}: {err}")
                continue
            done.update({(k, label, name, True): run for (label, name, _), run in
                         zip(POINTS, ref["branches"], strict=False)})
            for label, name, _ in POINTS:
                for aftc in ((True, False) if k == "project" else (True,)):
                    if (k, label, name, aftc) in done:
                        continue
                    tag = f"{k}_{name}_{'aftc' if aftc else 'no_aftc'}"
                    jobs[(k, label, name, aftc)] = submit(tag, studies[k], fault="rudder-stuck",
                                                          fault_time=points[k][name], aftc=aftc)
            if k == "project":
                log("fault points: " + ", ".join(f"{n} {t:.2f} s" for n, t in points[k].items()))
        project = refs["project"]
        already = sum(f.done() for f in jobs.values())  # while the no-failure runs flew
        log(f"{len(jobs)} more fault runs on "
            f"{'the cluster' if scheduler or scheduler_file else f'{workers} workers'}"
            + (f", {already} of them done already" if already else ""))
        keys = {f: key for key, f in jobs.items()}
        for n, f in enumerate(finished(client, list(jobs.values())), 1):
            done[keys[f]] = f.result()
            if n % max(1, len(jobs) // 4) == 0 and already < n < len(jobs):
                log(f"  {n}/{len(jobs)} fault runs done ({time.perf_counter() - wall0:.0f} s "
                    "into the study)")

    def rows(k: str, settings: tuple[bool, ...] = (False, True)) -> list[dict]:
        ref = refs[k]
        return [_row(name, label, aftc, points[k][name], done[(k, label, name, aftc)],
                     ref["columns"], ref["summary"]["loop_period_s"])
                for label, name, _ in POINTS for aftc in settings]

    table = rows("project")
    errata = []
    for v in VARIANTS if variants else ():
        nominal = refs[v.name]["summary"]
        entry = {"variant": v.name, "description": v.label, "overrides": list(v.overrides),
                 "no_fault_status": nominal["status"],
                 "no_fault_error": nominal.get("error"),
                 "no_fault_false_alarm_time_s": nominal.get("fault_detected_time_s"),
                 "no_fault_loops": nominal.get("loops_completed"),
                 "no_fault_mean_radius_m": nominal.get("mean_radius_m"),
                 "no_fault_min_altitude_after_first_loop_m":
                     nominal.get("min_altitude_after_first_loop_m"),
                 "no_fault_ground_contact_time_s": nominal.get("ground_contact_time_s"),
                 "fault_points_s": points.get(v.name)}
        if v.name in points:
            for r in rows(v.name, (True,)):
                entry[r["position"]] = {k: r.get(k) for k in (
                    "fault_time_s", "detection_delay_s", "avg_distance_m", "max_distance_m",
                    "min_altitude_m", "ground_contact_time_s", "status")}
        errata.append(entry)
    summary = project["summary"]
    tables = {"wind_mps": wind, "seed": seed, "overrides": list(overrides),
              "system_digest": content_digest(archive),
              "loop_period_s": summary["loop_period_s"], "fault_points_s": points["project"],
              "no_failure": {k: summary[k] for k in (
                  "false_alarm", "max_residual_filtered_before_fault", "loops_completed",
                  "max_residual_filtered_armed", "mean_radius_m", "radius_rms_error_m",
                  "mean_ground_tether_force_N", "mean_reel_out_speed_mps",
                  "mean_mechanical_power_W", "min_altitude_m",
                  "min_altitude_after_first_loop_m")},
              "rows": table, "errata": errata, "wall_time_s": time.perf_counter() - wall0,
              "provenance": summary.get("provenance")}  # the no-failure run's: FMUs, packages
    _write_tables(out, tables)
    from .paper_figures import draw_all

    runs = {key: v["columns"] for key, v in done.items() if v["columns"]}
    draw_all(out, project["columns"], runs, table, points["project"],
             summary["loop_period_s"], {key: v["summary"] for key, v in done.items()})
    return tables


def _write_tables(out: Path, tables: dict) -> None:
    from .simulation import _jsonable

    (out / "table.json").write_text(json.dumps(_jsonable(
        {k: v for k, v in tables.items() if k != "errata"}), indent=2) + "\n")
    fields = ["point", "position", "aftc", "fault_time_s", "detected", "detection_delay_s",
              "avg_distance_m", "max_distance_m", "min_altitude_m", "ground_contact_time_s",
              "false_alarm", "status"]
    with (out / "table.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in tables["rows"]:
            w.writerow({k: _fmt(r.get(k)) for k in fields})
    for name in ("errata.json", "errata.csv"):  # an earlier study's, with --no-variants now
        (out / name).unlink(missing_ok=True)
    if tables["errata"]:
        (out / "errata.json").write_text(json.dumps(_jsonable(tables["errata"]), indent=2) + "\n")
        with (out / "errata.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["variant", "no_fault_false_alarm_time_s", *(
                f"{p}_{m}" for _, p, _ in POINTS for m in ("delay_s", "avg_m", "max_m"))])
            for e in tables["errata"]:
                cells = [e["variant"], _fmt(e["no_fault_false_alarm_time_s"])]
                for _, p, _ in POINTS:
                    d = e.get(p, {})
                    cells += [_fmt(d.get("detection_delay_s")), _fmt(d.get("avg_distance_m")),
                              _fmt(d.get("max_distance_m"))]
                w.writerow(cells)


def _fmt(v: object) -> object:
    if isinstance(v, float):
        return f"{v:.3f}"
    return "" if v is None else v


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `paper` subcommand."""
    p = sub.add_parser("paper", help="reproduce section 4 of the paper: Figs 8-17, table.csv")
    p.add_argument("--out", default="paper", metavar="DIR", help="output folder (default paper/)")
    add_cluster_options(p)
    p.add_argument("--no-variants", action="store_true",
                   help="skip the runs of the printed equations' readings (errata table)")
    p.add_argument("--wind", type=float, default=12.0, metavar="M_PER_S",
                   help="mean wind (default %(default)s m/s)")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="wind seed (default 1)")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep every run's results.csv, summary.json and plots in DIR/runs/ "
                        "(about 9 MB per run)")
    add_timeout_option(p, "each run (a no-failure run with its AFTC branches is one)")
    add_study_options(p, "every run of the study")


def run_command(args: argparse.Namespace) -> int:
    """Handler of `awes-cosim paper`."""
    tables = reproduce(Path(args.out), args.workers, args.scheduler, wind=args.wind,
                       seed=args.seed, variants=not args.no_variants,
                       overrides=tuple(args.overrides), keep_runs=args.keep_runs,
                       structure=args.structure, replace=tuple(args.replace),
                       scheduler_file=args.scheduler_file, timeout=args.timeout)
    for r in tables["rows"]:
        print(f"  {r['point']:>3} {r['position']:10s} AFTC {'on ' if r['aftc'] else 'off'}: "
              f"delay {_fmt(r.get('detection_delay_s')) or '-':>6} s, distance avg "
              f"{_fmt(r.get('avg_distance_m'))} m, max {_fmt(r.get('max_distance_m'))} m, "
              f"min altitude {_fmt(r.get('min_altitude_m'))} m")
    print(f"figures and tables in {args.out}/ ({tables['wall_time_s']:.0f} s)")
    return 0
