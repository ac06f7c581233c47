"""Convergence of the closed loop with the communication step.

Flies the reference system without a fault (12 m/s, the paper's perturbation, seed 1) for
--stop-time seconds at communication steps of 10, 5, 2.5, 1.25 and 0.625 ms, with the tether's
ROS2 sub-step held at 0.625 ms and the controller at its own 10 ms sample period in every run,
so what changes is the coupling alone: how long each FMU holds its inputs. Prints, at the end of
the run, how far the aircraft's position and the ground tether force move when the step is
halved, and the ratio of successive changes (2 for first order), for the aircraft end of the
tether extrapolated (the system's setting) and held, and for the tether publishing the mean force
over the step (tether.average_force) instead of its value at the end of the step.
``--converged`` prints instead how far the aircraft ends from a converged run (mean force,
0.3125 ms, one tether sub-step per step) in the system's own settings (one sub-step per
communication step) and a few others (about 2 min).

    python benchmarks/step_convergence.py [--stop-time 20] [--converged]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from orchestrator import simulate

STEPS = (0.01, 0.005, 0.0025, 0.00125, 0.000625)
SUBSTEP = 0.000625  # s, the tether's ROS2 step in every run


def final_state(step: float, stop_time: float, extrapolate: bool, average: bool,
                substeps: int | None = None) -> tuple[np.ndarray, float]:
    """Aircraft position (m, frame A) and ground tether force (N) at ``stop_time``; the
    tether's sub-step held at SUBSTEP unless ``substeps`` is given."""
    n = max(1, round(step / SUBSTEP)) if substeps is None else substeps
    r = simulate(fault="none", stop_time=stop_time, step=step,
                 overrides=[f"tether.substeps={n}",
                            f"tether.extrapolate_end={extrapolate}",
                            f"tether.average_force={average}"],
                 plots=False, progress=False, keep_files=False)
    res = r.results
    if r.summary["status"] != "completed" or abs(res["time"][-1] - stop_time) > 1e-9:
        raise SystemExit(f"the run at {step * 1000:g} ms ended at {res['time'][-1]:g} s: "
                         f"{r.summary.get('error')}")
    return (np.array([res[f"aircraft.{a}"][-1] for a in "xyz"]),
            float(res["tether.ground_force"][-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=20.0)
    parser.add_argument("--converged", action="store_true",
                        help="distances from a converged run instead of the halving tables")
    args = parser.parse_args()
    if args.converged:
        converged(args.stop_time)
        return
    for extrapolate, average in ((True, False), (False, False), (True, True)):
        print(f"\naircraft end {'extrapolated' if extrapolate else 'held (ZOH)'}, force "
              f"{'mean over the step' if average else 'at the end of the step'}, "
              f"{args.stop_time:g} s, change when the step is halved")
        print(f"{'step':>8s} {'position (m)':>13s} {'ratio':>6s} {'force (N)':>10s} "
              f"{'ratio':>6s} {'wall (s)':>9s}")
        before, changes = None, None
        for step in STEPS:
            t0 = time.perf_counter()
            now = final_state(step, args.stop_time, extrapolate, average)
            wall = time.perf_counter() - t0
            row = f"{step * 1000:6.3f}ms"
            if before is None:
                row += f" {'':>13s} {'':>6s} {'':>10s} {'':>6s}"
            else:
                dp = float(np.linalg.norm(now[0] - before[0]))
                df = abs(now[1] - before[1])
                rp = f"{changes[0] / dp:6.2f}" if changes else ""
                rf = f"{changes[1] / df:6.2f}" if changes else ""
                row += f" {dp:13.4f} {rp:>6s} {df:10.3f} {rf:>6s}"
                changes = (dp, df)
            print(f"{row} {wall:9.1f}", flush=True)
            before = now


def converged(stop_time: float) -> None:
    """Distance of the aircraft's position at ``stop_time`` from a converged run."""
    ref = final_state(0.0003125, stop_time, True, True, substeps=1)[0]
    print(f"aircraft position after {stop_time:g} s: distance from a converged run (mean force, "
          "0.3125 ms, one tether sub-step)")
    print(f"{'tether output':>22s} {'step':>7s} {'substeps':>8s} {'distance (m)':>13s}")
    for average, step, n in ((False, 0.01, 1), (False, 0.01, 4), (False, 0.005, 1),
                             (True, 0.01, 1), (True, 0.01, 4), (True, 0.000625, 1)):
        d = float(np.linalg.norm(final_state(step, stop_time, True, average, substeps=n)[0]
                                 - ref))
        output = "mean over the step" if average else "end of the step"
        print(f"{output:>22s} {step * 1000:5.3g}ms {n:8d} {d:13.4f}", flush=True)


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
