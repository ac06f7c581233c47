"""Speed of the reference run (12 m/s, rudder stuck at 35 s, AFTC on, 70 s) and where it goes.

Prints the real-time factor and the wall time spent in each FMU (the FMI calls: set, doStep,
get), in the master (routing, scenario, observers: results.csv and the in-memory record) and
before the first step (reading the structure, extracting and instantiating the FMUs,
initialization). Run it on an idle machine; it uses one core.

    python benchmarks/reference_run.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import TYPE_CHECKING

from orchestrator import simulate
from orchestrator.observers import Observer

if TYPE_CHECKING:
    import numpy as np


class _Clock(Observer):
    """Marks the wall time of the first and the last communication point."""

    def start(self, columns: list[str], t0: float, t1: float) -> None:
        self.first = None

    def update(self, t: float, values: np.ndarray) -> None:
        now = time.perf_counter()
        if self.first is None:
            self.first = now
        self.last = now


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from orchestrator.simulation import RunOptions, resolve_structure

    resolve_structure(RunOptions())  # build first if the FMUs are stale
    cold = _Clock()
    t0 = time.perf_counter()
    simulate(stop_time=1.0, plots=False, progress=False, keep_files=False, observers=[cold])
    cold_setup = cold.first - t0  # the first run of a process reads the rotor tables
    rows = []
    for _ in range(args.repeat):
        clock = _Clock()
        t0 = time.perf_counter()
        r = simulate(plots=False, progress=False, keep_files=False, observers=[clock])
        total = time.perf_counter() - t0
        s = r.summary
        stepping = clock.last - clock.first
        fmu = s["fmu_wall_time_s"]
        rows.append({"total": total, "setup": clock.first - t0, "stepping": stepping,
                     "master": stepping - sum(fmu.values()), **fmu,
                     "rtf": s["sim_time_s"] / total})
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    print(f"reference run: 70 s simulated, median of {args.repeat} runs")
    print(f"  wall time         {med['total']:6.2f} s   real-time factor {med['rtf']:5.1f}x "
          f"(target >= 10x)")
    print(f"  set-up and init   {med['setup']:6.2f} s   (first run in a process: "
          f"{cold_setup:.2f} s)")
    print(f"  stepping          {med['stepping']:6.2f} s   "
          f"({7000 / med['stepping']:.0f} steps/s)")
    names = [k for k in rows[0] if k not in ("total", "setup", "stepping", "master", "rtf")]
    for name in sorted(names, key=lambda n: -med[n]):
        print(f"    {name:14s}  {med[name]:6.2f} s  {100 * med[name] / med['stepping']:5.1f} %"
              f"   {1e6 * med[name] / 7000:6.0f} us/step")
    print(f"    {'master':14s}  {med['master']:6.2f} s  "
          f"{100 * med['master'] / med['stepping']:5.1f} %   "
          f"{1e6 * med['master'] / 7000:6.0f} us/step (routing, scenario, observers)")


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
