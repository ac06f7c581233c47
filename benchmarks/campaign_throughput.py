"""Campaign throughput with 1 and 2 Dask workers (LocalCluster) on this machine.

Runs the same small campaign (4 rows: a no-fault run of 70 s each, and its fault run, which
continues the no-fault run from its last state saved before the fault) with 1 and with 2 worker
processes and prints rows per minute and the speed-up.

    python benchmarks/campaign_throughput.py [--runs 4]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from orchestrator.campaign import run_campaign
from orchestrator.simulation import RunOptions, resolve_structure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    args = parser.parse_args()
    resolve_structure(RunOptions())  # build outside the timing
    results = {}
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="awes_campaign_"))
        try:
            t0 = time.perf_counter()
            rows = run_campaign(out, args.runs, workers=workers, seed=11, progress=False)
            wall = time.perf_counter() - t0
        finally:
            shutil.rmtree(out, ignore_errors=True)
        ok = sum(r["status"] == "completed" for r in rows)
        results[workers] = wall
        print(f"{workers} worker{'s' if workers > 1 else ' '}: {args.runs} rows ({ok} completed)"
              f" in {wall:6.1f} s = {60 * args.runs / wall:5.2f} rows/min "
              "(no-fault runs of 70 s, fault runs branched from them)")
    print(f"speed-up with 2 workers: {results[1] / results[2]:.2f}x")


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
