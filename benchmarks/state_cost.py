"""What saving and restoring the whole system costs (Master.save_state / restore_state).

Flies the reference system (no fault) to 35 s, then times save_state, restore_state and
free_state (median of --repeat), and prints each FMU's serialized state size
(fmi2SerializeFMUstate) and the time of the 35 s it replaces, which a branched fault run saves.

    python benchmarks/state_cost.py [--repeat 50]
"""

from __future__ import annotations

import argparse
import statistics
import time

from orchestrator.simulation import open_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args()
    with open_system(fault="none") as (master, params):
        master.initialize(params)
        t0 = time.perf_counter()
        while master.time < 35.0 - 1e-9:
            master.step()
        flown = time.perf_counter() - t0
        save, restore, free = [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            state = master.save_state()
            t1 = time.perf_counter()
            master.restore_state(state)
            t2 = time.perf_counter()
            master.free_state(state)
            save.append(t1 - t0)
            restore.append(t2 - t1)
            free.append(time.perf_counter() - t2)
        state = master.save_state()
        sizes = {n: len(bytes(master.slaves[n].fmu.serializeFMUstate(state.fmus[n])))
                 for n in master.order}
        master.free_state(state)
    ms = 1e3
    print(f"whole system at 35 s, median of {args.repeat}:")
    print(f"  save_state    {ms * statistics.median(save):6.2f} ms")
    print(f"  restore_state {ms * statistics.median(restore):6.2f} ms")
    print(f"  free_state    {ms * statistics.median(free):6.2f} ms")
    print(f"  flying the 35 s it replaces: {flown:.2f} s")
    print("serialized state (fmi2SerializeFMUstate):")
    for n, size in sizes.items():
        print(f"  {n:11s} {size / 1e3:7.1f} kB")
    print(f"  {'all':11s} {sum(sizes.values()) / 1e3:7.1f} kB")


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
