"""The closed loop against the tether's number of lumped masses N_t (the paper's 10 the default).

Flies the reference system (12 m/s, the paper's perturbation, seed 1) for 70 s without a fault
and with the rudder stuck at 35 s (AFTC on) at each N_t, and prints the fault-free flight's loop
figures (from the end of the first loop), how far its aircraft is from the N_t = 40 run's at
35 s and at 70 s, the AFTC run's distance to its own fault-free run over one loop period from
the fault (the paper's measure), and the wall time of the two runs. The tether's statics converge
to the elastic catenary at second order in N_t (tests/test_tether.py); this is what N_t does to
the system.

    python benchmarks/tether_nodes.py [--nodes 1,2,3,5,10,20,40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from orchestrator import simulate
from orchestrator.summary import distance_to_reference


def pair(n: int) -> tuple[dict, np.ndarray, dict, float]:
    """The fault-free and AFTC runs at N_t = ``n``: the fault-free summary and results, the
    AFTC run's distance figures to it, and the wall time of both."""
    t0 = time.perf_counter()
    sets = [f"tether.n_nodes={n}"]
    free = simulate(fault="none", overrides=sets, plots=False, progress=False, keep_files=False)
    fault = simulate(overrides=sets, plots=False, progress=False, keep_files=False)
    wall = time.perf_counter() - t0
    for r in (free, fault):
        if r.summary["status"] != "completed":
            raise SystemExit(f"N_t = {n}: a run ended {r.summary['status']}: "
                             f"{r.summary.get('error')}")
    s = free.summary
    avg, mx = distance_to_reference(fault.results, free.results, 35.0, s["loop_period_s"])
    return s, free.results, {"avg": avg, "max": mx,
                             "delay": fault.summary["detection_delay_s"]}, wall


def position(res: np.ndarray, t: float) -> np.ndarray:
    """The aircraft's position (m, frame A) at time ``t``."""
    i = int(np.argmin(np.abs(res["time"] - t)))
    return np.array([res[f"aircraft.{a}"][i] for a in "xyz"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", default="1,2,3,5,10,20,40",
                        help="N_t values, comma separated; the largest is the reference")
    nodes = sorted(int(n) for n in parser.parse_args().nodes.split(","))
    runs = {n: pair(n) for n in nodes}
    finest = runs[nodes[-1]][1]
    print(f"fault-free flight, 70 s (loop figures from the end of the first loop); distance to "
          f"the N_t = {nodes[-1]} run's aircraft; AFTC run (rudder stuck at 35 s) against its own "
          "fault-free run over one loop period")
    print(f"{'N_t':>4s} {'period':>7s} {'radius':>7s} {'force':>6s} {'reel-out':>8s} "
          f"{'power':>6s} {'dist 35 s':>9s} {'dist 70 s':>9s} {'delay':>6s} {'AFTC avg/max':>13s} "
          f"{'wall':>6s}")
    print(f"{'':>4s} {'(s)':>7s} {'(m)':>7s} {'(N)':>6s} {'(m/s)':>8s} {'(W)':>6s} {'(m)':>9s} "
          f"{'(m)':>9s} {'(s)':>6s} {'(m)':>13s} {'(s)':>6s}")
    for n in nodes:
        s, res, aftc, wall = runs[n]
        d35, d70 = (float(np.linalg.norm(position(res, t) - position(finest, t)))
                    for t in (35.0, 70.0))
        print(f"{n:4d} {s['loop_period_s']:7.2f} {s['mean_radius_m']:7.1f} "
              f"{s['mean_ground_tether_force_N']:6.0f} {s['mean_reel_out_speed_mps']:8.2f} "
              f"{s['mean_mechanical_power_W']:6.0f} {d35:9.2f} {d70:9.2f} {aftc['delay']:6.2f} "
              f"{aftc['avg']:6.1f}/{aftc['max']:<6.1f} {wall:6.1f}", flush=True)


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
