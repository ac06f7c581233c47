"""awes-cosim: command line of the co-simulation (a thin layer over ``simulate()``)."""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__

if TYPE_CHECKING:
    from collections.abc import Callable
    from types import FrameType
    from typing import NoReturn

EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_TERMINATED = 1, 2, 130, 143


def positive(kind: type = float) -> Callable[[str], float]:
    """An argparse type: a number of ``kind`` above zero (argparse names the option on error)."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be above 0, got {text}")
        return value
    parse.__name__ = f"positive {kind.__name__}"
    return parse


def add_replace_option(p: argparse.ArgumentParser) -> None:
    """--replace COMPONENT=FMU (repeatable), shared by run, paper and campaign."""
    p.add_argument("--replace", action="append", default=[], metavar="COMPONENT=FMU",
                   help="run the system with another FMU for a component (repeatable); it must "
                        "have the component's connectors and bound parameters")


def add_set_option(p: argparse.ArgumentParser, scope: str = "the run") -> None:
    """--set COMPONENT.PARAMETER=VALUE (repeatable), shared by run, paper and campaign."""
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="COMPONENT.PARAMETER=VALUE",
                   help=f"parameter value for {scope} (repeatable); Real values may carry a "
                        "unit, e.g. controller.elevator_trim=-4deg")


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """--workers, and --scheduler or --scheduler-file, of the studies (paper, campaign)."""
    where = p.add_mutually_exclusive_group()  # local workers, or a cluster's
    where.add_argument("--workers", type=positive(int), default=2, metavar="N",
                       help="local worker processes (default 2)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on this Dask scheduler (tcp://host:8786) instead")
    where.add_argument("--scheduler-file", metavar="FILE",
                       help="run on the Dask scheduler that wrote FILE (dask scheduler "
                            "--scheduler-file FILE, dask-mpi) instead; waited for up to 120 s")


def add_timeout_option(p: argparse.ArgumentParser, scope: str) -> None:
    """--timeout S: the wall-clock limit of each run."""
    p.add_argument("--timeout", type=positive(float), metavar="S",
                   help=f"wall-clock seconds {scope} may take (default: no limit); past it the "
                        "run stops between two steps as failed, keeping its results, and an "
                        "FMU call that has not returned 10 s later is interrupted (Python "
                        "FMUs)")


def add_study_options(p: argparse.ArgumentParser, scope: str) -> None:
    """--set, --structure and --replace of the studies (paper, campaign)."""
    add_set_option(p, scope)
    p.add_argument("--structure", metavar="SSP_OR_SSD",
                   help="system to run (default: the built reference system)")
    add_replace_option(p)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("structure", nargs="?", metavar="SSP_OR_SSD",
                   help="system structure to run (default: the built reference system)")
    p.add_argument("--variant",
                   help="built variant of ssp/ to run instead of a file (SystemStructure, "
                        "no_aftc; default SystemStructure)")
    p.add_argument("--wind", type=float, metavar="M_PER_S",
                   help="mean wind speed (default: the structure's, 12 m/s)")
    p.add_argument("--turbulence", type=float, metavar="FRACTION",
                   help="uniform wind perturbation, fraction of the mean (default: the "
                        "structure's, 0.1 as in the paper)")
    p.add_argument("--seed", type=int, metavar="N",
                   help="seed of the wind perturbation (default: the structure's, 1)")
    p.add_argument("--stop-time", type=positive(float), metavar="S",
                   help="time the run ends (default: the structure's stopTime, 70 s)")
    p.add_argument("--step", type=positive(float), metavar="S",
                   help="communication step, at most the controller's sample period (default: "
                        "the structure's, 0.01 s); a stop time off the step grid ends with a "
                        "shorter step")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                   help="master algorithm (default: the structure's, gauss-seidel)")
    p.add_argument("--order", metavar="A,B,...",
                   help="Gauss-Seidel order, every component once, comma separated")
    p.add_argument("--fault", choices=("rudder-stuck", "none"), default="rudder-stuck",
                   help="actuator fault (default %(default)s)")
    p.add_argument("--fault-time", type=float, metavar="S",
                   help="time the rudder sticks (default 35 s; a run that ends before has no "
                        "fault, and --fault-value without --fault-time is refused there)")
    p.add_argument("--fault-value", type=float, metavar="DEG",
                   help="angle the rudder sticks at (default 0 deg)")
    p.add_argument("--no-aftc", action="store_true",
                   help="switch the rotor recovery off (detection still runs)")
    add_set_option(p)
    add_replace_option(p)
    p.add_argument("--scenario", metavar="FILE", help="TOML or JSON file of timed events")
    p.add_argument("--reference", metavar="DIR",
                   help="a reference run's folder: add the distance to its trajectory over one "
                        "of its loop periods from the fault to summary.json, and plot it")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/run-<date>-<time>)")
    add_timeout_option(p, "the run")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar or report")


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error in one line (and where to read the usage), exit code 2,
    and no abbreviated options (a typo such as --win 12 would run as --wind)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        self._args = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> NoReturn:
        option = re.fullmatch(r"argument (--[\w-]+)(?:/\S+)?: expected one argument", message)
        args = getattr(self, "_args", [])
        if option and option[1] in args[:-1] and args[args.index(option[1]) + 1][:1] == "-":
            # argparse reads a value such as -1e-3 as an option
            message += f" (a value starting with '-' is given as {option[1]}=VALUE)"
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of awes-cosim."""
    parser = _Parser(
        prog="awes-cosim",
        description="FMI co-simulation of a pumping airborne wind energy system in traction, "
                    "with active fault-tolerant flight control.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and FMU logs")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    b = sub.add_parser("build", help="build all FMUs and .ssp archives into build/",
                       description="Build the five FMUs (DIR/fmus/) and an .ssp archive of each "
                       "ssp/*.ssd (DIR/ssp/), with DIR/manifest.json recording what they were "
                       "built from. A folder up to date with its sources is left as it is; run, "
                       "paper and campaign build the default build/ first when it is not.")
    b.add_argument("--out", metavar="DIR", help="build folder (default build/)")
    b.add_argument("--force", action="store_true",
                   help="build even when the folder is up to date with its sources")
    r = sub.add_parser("run", help="run a system structure (default: the reference scenario: "
                                   "12 m/s, rudder stuck at 0 deg at 35 s, AFTC on, 70 s)")
    _add_run_options(r)
    i = sub.add_parser("inspect", help="components, variables, connections and parameters of "
                                       "an .ssp, .ssd or .fmu")
    i.add_argument("path", metavar="SSP_OR_SSD_OR_FMU", help="the file to describe")
    from . import campaign, paper

    paper.add_parser(sub)
    campaign.add_parser(sub)
    for command in sub.choices.values():  # also after the command, where a user types it
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show tracebacks and FMU logs")
    return parser


def _run(args: argparse.Namespace) -> int:
    from .simulation import DEFAULT_VARIANT, RunOptions, UsageError, simulate, variant_with_file

    if args.variant is not None and args.structure:  # also the default variant, named
        raise variant_with_file(args.variant, args.structure)
    if args.structure and not Path(args.structure).exists() and args.overrides \
            and Path(args.structure).suffix.lower() not in (".ssp", ".ssd"):
        raise UsageError(f"{args.structure}: no such file, taken as SSP_OR_SSD; a --set value "
                         "with a space is one argument in quotes: --set "
                         "'controller.elevator_trim=-4 deg'")
    opt = RunOptions(
        structure=args.structure,  # an empty --variant or --order (a shell variable not set)
        variant=DEFAULT_VARIANT if args.variant is None else args.variant,  # is refused
        stop_time=args.stop_time, step=args.step, algorithm=args.algorithm,
        order=None if args.order is None else [n.strip() for n in args.order.split(",")],
        wind=args.wind,
        turbulence=args.turbulence, seed=args.seed, fault=args.fault,
        fault_time=args.fault_time, fault_value_deg=args.fault_value,
        aftc=False if args.no_aftc else None, overrides=args.overrides, replace=args.replace,
        scenario_file=args.scenario, out_dir=args.out, plots=not args.no_plots,
        progress=not args.quiet, reference=args.reference, timeout=args.timeout,
        debug=args.debug)
    result = simulate(opt)
    if not args.quiet:
        print(report(result.summary, result.out_dir))
    fault = result.summary.get("fault")
    later = [e for e in result.summary.get("scenario", []) if fault and e["time_s"] >
             fault["time_s"] and e["variable"].startswith("aircraft.rudder_stuck")]
    if later:  # the README's stuck.toml without --fault none, say
        print(f"awes-cosim: note: {later[0]['variable']} changes at {later[0]['time_s']:g} s, "
              f"after the fault summary.json describes, at {fault['time_s']:g} s "
              f"({fault['origin']}), from which the detection and distances count; "
              "--fault none leaves the fault to the scenario", file=sys.stderr)
    for name, w in result.summary.get("fmu_warnings", {}).items():
        print(f"awes-cosim: warning: {name} logged {w['count']} warning"
              f"{'s' if w['count'] > 1 else ''} (the first: {w['first']})", file=sys.stderr)
    if result.summary["status"] == "failed":
        print(f"awes-cosim: error: {result.summary['error']}", file=sys.stderr)
        return EXIT_FAILED
    if result.summary["status"] == "completed":
        return 0
    terminated = "SIGTERM" in (result.summary.get("error") or "")  # see simulation.Terminated
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def report(s: dict, out_dir: Path) -> str:
    """A few lines a person reads after a run."""
    def f(key: str, fmt: str = "{:.1f}", unit: str = " m") -> str:
        v = s.get(key)
        if v is None:
            return "n/a"
        text = fmt.format(v)
        return (text[1:] if text.startswith("-") and float(text) == 0.0 else text) + unit

    lines = [f"status {s['status']}: {s['sim_time_s']:.6g} s simulated in "
             f"{s['wall_time_s']:.1f} s ({f('real_time_factor', unit='x')} real time, loading "
             "the FMUs included)"]
    fault = s.get("fault")
    if fault and fault["time_s"] > s["sim_time_s"]:
        end = ("after the end of the run: not injected" if s["status"] == "completed" else
               f"not reached: the run stopped at {s['sim_time_s']:.6g} s ({s['status']})")
        lines.append(f"fault: rudder stuck at {fault['time_s']:g} s, {end}" + (
            f"; false alarm at {s['fault_detected_time_s']:.2f} s" if s.get("false_alarm")
            else ""))
    elif fault:
        det = s.get("fault_detected_time_s")
        armed = s.get("detector_armed_s")
        lines.append(f"fault: rudder stuck at {fault['value']:g} deg at {fault['time_s']:g} s; "
                     + (f"false alarm at {det:.2f} s, before the fault" if s.get("false_alarm")
                        else f"detected at {det:.2f} s ({s['detection_delay_s']:.2f} s later)"
                        if det is not None else "not detected")
                     + (f" (the detector is armed from {armed:g} s)"
                        if armed is not None and fault["time_s"] < armed else "")
                     + f"; AFTC {'on' if s['aftc_enabled'] else 'off'}")
    elif s.get("false_alarm"):
        lines.append(f"false alarm at {s['fault_detected_time_s']:.2f} s")
    window = s.get("loop_window_s")
    if window:  # the loop figures' window: from the end of the first loop to the fault (or end)
        to = "the fault" if fault and fault["time_s"] <= s["sim_time_s"] else "the end"
        lines.append(f"from the end of the first loop ({window[0]:.1f} s) to {to} "
                     f"({window[1]:.1f} s): {s['loops_completed']} full loop"
                     f"{'' if s['loops_completed'] == 1 else 's'} (period "
                     f"{f('loop_period_s', '{:.2f}', ' s')}), radius {f('mean_radius_m')} for "
                     f"R_t {f('radius_setpoint_m', '{:g}')} (rms error "
                     f"{f('radius_rms_error_m')}), tether force "
                     f"{f('mean_ground_tether_force_N', '{:.0f}', ' N')}, reel-out "
                     f"{f('mean_reel_out_speed_mps', '{:.2f}', ' m/s')}, power "
                     f"{f('mean_mechanical_power_W', '{:.0f}', ' W')}")
    elif s.get("loops_completed") is not None:  # a system that should loop but did not
        lines.append("no full loop after the first" + (" before the fault" if fault else ""))
    if s.get("min_altitude_m") is not None:
        after = [f"{f(key)} {what}" for key, what in (
            ("min_altitude_after_first_loop_m", "after the first loop"),
            ("min_altitude_after_fault_m", "after the fault")) if s.get(key) is not None]
        lines.append(f"lowest altitude {f('min_altitude_m')}"
                     + (f" ({', '.join(after)})" if after else ""))
    if s.get("ground_contact_time_s") is not None:
        lines.append(f"ground contact at {s['ground_contact_time_s']:.2f} s")
    if s.get("ended_by"):
        e = s["ended_by"]
        lines.append(f"ended by {e['component']} at {e['time_s']:.2f} s (fmi2Terminated): "
                     f"{e['message']}")
    if "avg_distance_to_reference_m" in s:
        lines.append(f"distance to the reference: {f('avg_distance_to_reference_m')} average, "
                     f"{f('max_distance_to_reference_m')} max")
    plots = ", plots" if any(Path(out_dir).glob("*.png")) else ""
    lines.append(f"results in {out_dir}/ (results.csv, summary.json{plots})")
    return "\n".join(lines)


def _build(args: argparse.Namespace) -> int:
    from .build import BUILD_DIR, build_all
    from .simulation import check_out_dir, make_out_dir

    if args.out:
        check_out_dir(args.out)
    folder = Path(args.out) if args.out else BUILD_DIR
    make_out_dir(folder, named=bool(args.out))
    out = build_all(folder, force=args.force)
    if not out.reason:
        print(f"{folder}: up to date with its sources, nothing to build (--force builds again)",
              file=sys.stderr)
    for p in [*out.fmus, *out.ssp]:
        print(p)
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from .inspect import inspect_path

    print(inspect_path(Path(args.path)))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    from . import campaign, paper
    from .simulation import Terminated

    handlers = {"build": _build, "run": _run, "inspect": _inspect, "paper": paper.run_command,
                "campaign": campaign.run_command}
    restore = _on_sigterm(Terminated)
    try:
        if getattr(args, "out", None) is not None and not args.out.strip():  # "$DIR" unset
            from .simulation import UsageError

            raise UsageError("--out : an empty folder name (the default is used only when "
                             "--out is not given)")
        return handlers[args.command](args)
    except BrokenPipeError:  # the reader of a pipe (`| head`) has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as err:
        terminated = isinstance(err, Terminated)
        kept = ""
        table = Path(args.out) / "campaign.csv" if args.command == "campaign" else None
        if table is not None and table.exists():  # what a rerun of the command resumes from
            rows = max(0, sum(1 for _ in table.open()) - 1)
            kept = (f": {rows} row{'s' * (rows != 1)} in {table}; the same command again "
                    "resumes the campaign")
        print(f"awes-cosim: {'terminated (SIGTERM)' if terminated else 'interrupted'}{kept}",
              file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    except Exception as err:
        if args.debug:
            raise
        code, message = classify(err)
        print(f"awes-cosim: error: {message}", file=sys.stderr)
        return code
    finally:
        restore()


def _on_sigterm(exception: type[BaseException]) -> Callable[[], object]:
    """Raise ``exception`` in the main thread on SIGTERM (a batch system's stop, ``kill``), so a
    run stops as on Ctrl-C: results written, FMUs terminated, workers shut down. Returns what
    puts the previous handler back (nothing to do off the main thread, where none is set)."""
    def handler(signum: int, frame: FrameType | None) -> NoReturn:
        raise exception()

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return lambda: None
    return lambda: signal.signal(signal.SIGTERM, previous if previous is not None
                                 else signal.SIG_DFL)


def classify(err: Exception) -> tuple[int, str]:
    """Exit code and one-line message of an error."""
    from .master import FmuError, SimulationError
    from .parallel import ClusterError
    from .scenario import ScenarioError
    from .simulation import UsageError
    from .ssp import SystemStructureError

    text = " ".join(str(err).split()) or type(err).__name__
    if isinstance(err, UsageError | SystemStructureError | ScenarioError | FmuError
                  | FileNotFoundError):
        return EXIT_USAGE, text
    if isinstance(err, SimulationError | ClusterError):
        return EXIT_FAILED, text
    if isinstance(err, json.JSONDecodeError):
        return EXIT_USAGE, f"invalid JSON: {text}"
    if isinstance(err, OSError) and err.filename:  # a path given that cannot be used
        return EXIT_USAGE, f"{err.filename}: {err.strerror or text}"
    return EXIT_FAILED, f"{type(err).__name__}: {text} (run with --debug for the traceback)"


def exit_now(code: int) -> None:
    """End the process with ``code`` without the interpreter's final teardown, after its exit
    handlers (temporary folders, logging) have run. pythonfmu's native library corrupts the
    heap at process exit now and then ("corrupted double-linked list", exit code 134, after
    every result was written; pythonfmu issue #228 reports the same): seen twice in about 45
    runs of the command, and once in a CI run of the tests after all 377 had passed."""
    import atexit

    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        atexit._run_exitfuncs()
        os._exit(code)


def entry() -> None:
    """The ``awes-cosim`` command: :func:`main`, then :func:`exit_now`."""
    exit_now(main())


if __name__ == "__main__":
    entry()
