"""Energy of the aircraft-tether coupling across the communication step (DESIGN.md pitfall).

With gravity, aerodynamics and rotors off, the aircraft orbits the ground station at 35 m/s on
its 200 m tether (the tension gives the centripetal force), in still air, with the tether's
damping and drag off and the winch held (K_winch = 0): the continuous system conserves energy,
so any drift is the co-simulation's. Compares holding the aircraft end still
over a step (zero-order hold) with moving it along the aircraft's velocity, for Gauss-Seidel and
Jacobi, at 10 ms and 5 ms; then the extrapolated Gauss-Seidel coupling at 10 to 1.25 ms with the
tether's own sub-step held, to show the drift converging with the step; then the tether's mean
force over the step (tether.average_force) at 10 ms by sub-step. Prints the energy change over
60 s relative to the initial kinetic energy of the aircraft (about 2 min in all). ``--case``
runs one Gauss-Seidel, end-extrapolated case instead: the step and the tether sub-steps.

    python benchmarks/coupling_energy.py [--case STEP_MS,SUBSTEPS]
"""

from __future__ import annotations

import argparse

import numpy as np

from orchestrator import simulate

OVERRIDES = ["aircraft.aero_enabled=false", "aircraft.rotors_enabled=false", "aircraft.g=0",
             "tether.g=0", "tether.drag_enabled=false", "tether.damping=0",
             "tether.initial_tension=29", "controller.k_winch=0",
             "controller.aftc_enabled=false", "wind.mean_speed=0", "wind.turbulence=0"]
SUBSTEP = 0.000625  # s, the tether's ROS2 step in the convergence table


def total_energy(res: np.ndarray) -> np.ndarray:
    v2 = res["aircraft.vx"] ** 2 + res["aircraft.vy"] ** 2 + res["aircraft.vz"] ** 2
    return 0.5 * 4.778 * v2 + res["tether.energy"]


def drift(step: float, algorithm: str = "gauss-seidel", extrapolate: bool = True,
          substeps: int = 1, average: bool = False) -> tuple[float, float]:
    """Energy change over the 60 s and its largest excursion, relative to the initial kinetic
    energy of the aircraft."""
    r = simulate(fault="none", stop_time=60.0, stop_on_ground=False, step=step,
                 algorithm=algorithm,
                 overrides=[*OVERRIDES, f"tether.extrapolate_end={extrapolate}",
                            f"tether.substeps={substeps}", f"tether.average_force={average}"],
                 plots=False, progress=False, keep_files=False)
    res = r.results
    e = total_energy(res)
    ke0 = 0.5 * 4.778 * (res["aircraft.vx"][0] ** 2 + res["aircraft.vy"][0] ** 2
                         + res["aircraft.vz"][0] ** 2)
    return (e[-1] - e[0]) / ke0, np.abs(e - e[0]).max() / ke0


def _case(text: str) -> tuple[float, int]:
    step_ms, _, substeps = text.partition(",")
    try:
        step, n = float(step_ms) / 1000.0, int(substeps or 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected STEP_MS,SUBSTEPS") from None
    if not (step > 0.0 and n >= 1):
        raise argparse.ArgumentTypeError(f"{text!r}: the step must be above 0, substeps >= 1")
    return step, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=_case, metavar="STEP_MS,SUBSTEPS",
                        help="one Gauss-Seidel, end-extrapolated run, e.g. 1.25,8")
    args = parser.parse_args()
    if args.case is not None:
        step, n = args.case
        de, worst = drift(step, substeps=n)
        print(f"gauss-seidel, end extrapolated, {step * 1000:g} ms, {n} tether sub-step"
              f"{'s' * (n > 1)} ({step * 1000 / n:.4g} ms): dE(60 s)/KE0 {de:+.2e}, "
              f"max |dE|/KE0 {worst:.2e}")
        return
    print("aircraft end held or extrapolated, one tether sub-step per communication step (the "
          "system's)")
    print(f"{'algorithm':13s} {'end motion':12s} {'step':>6s} {'dE(60 s)/KE0':>13s} "
          f"{'max |dE|/KE0':>13s}")
    for algorithm in ("gauss-seidel", "jacobi"):
        for extrapolate in (True, False):
            for step in (0.01, 0.005):
                de, worst = drift(step, algorithm, extrapolate)
                print(f"{algorithm:13s} {'extrapolated' if extrapolate else 'held (ZOH)':12s} "
                      f"{step * 1000:4.0f}ms {de:+13.2e} {worst:13.2e}")
    print("\nconvergence with the communication step: Gauss-Seidel, end extrapolated, the "
          f"tether's sub-step held at {SUBSTEP * 1000:g} ms")
    print(f"{'step':>7s} {'substeps':>8s} {'dE(60 s)/KE0':>13s} {'change':>10s}")
    before = None
    for step in (0.01, 0.005, 0.0025, 0.00125):
        n = round(step / SUBSTEP)
        de, _ = drift(step, substeps=n)
        change = "" if before is None else f"{de - before:+10.2e}"
        print(f"{step * 1000:5.2f}ms {n:8d} {de:+13.2e} {change}")
        before = de
    print("\nthe tether's mean force over the step (tether.average_force), 10 ms, by sub-step")
    print(f"{'substeps':>8s} {'sub-step':>9s} {'dE(60 s)/KE0':>13s}")
    for n in (1, 2, 4, 8):
        de, _ = drift(0.01, substeps=n, average=True)
        print(f"{n:8d} {10 / n:7.2f}ms {de:+13.2e}")


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
