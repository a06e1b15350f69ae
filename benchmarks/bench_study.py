"""Wall time of a study with 1 and 2 local workers and on a local Ray cluster; runs per minute.

The same study (same seed, so the same runs) is run three times side by side in one process,
each into a fresh folder: in this process (--workers 1), in a pool of two processes, and on a
local Ray cluster (--ray auto, if Ray is installed). It prints the wall time, runs per minute
and the speed-up over one worker, and the wall time the full study (16 participants x 4
conditions x 10 blocks) would take at the measured rate. The tables must be equal: the three
paths run the same code.

The estimate keeps a run's two costs apart: its blocks (the simulation's wall time, which each
run's ``runs/*.json`` records) scale with the blocks per run; the rest (a worker's start-up,
building the diagram, loading MMIPN, writing the row) is paid once per run. Scaling a
one-block run's whole time by ten would count that start-up ten times.

The full study takes hours on a laptop; the default here is small (the rate scales with the
number of runs, about linearly in the blocks per run). Run the full one with
``--participants 16 --blocks 10``.

Run: python benchmarks/bench_study.py [--participants N] [--blocks N] [--operator P]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import pandas as pd

from mirage_drake.scenario import LoadScenario
from mirage_drake.study.runner import RunStudy

FULL_STUDY_RUNS, FULL_STUDY_BLOCKS_PER_RUN = 16 * 4, 10  # participant x condition; blocks


def FullStudyHours(wall_s: float, workers: int, out: Path, blocks: int) -> tuple[float, float]:
    """(hours the full study would take, start-up seconds per run) from a measured study.

    Each run's simulation time (wall) is in its ``runs/*.json``; what the workers spent
    besides, spread over the runs, is the per-run start-up."""
    simulated = [json.loads(path.read_text())["wall_time_s"]
                 for path in sorted((out / "runs").glob("*.json"))]
    if not simulated:
        raise SystemExit(f"No run records (runs/*.json) in {out}: the study ran nothing to "
                         "time; see its errors above.")
    per_block = sum(simulated) / (len(simulated) * blocks)
    startup = max(0.0, (wall_s * workers - sum(simulated)) / len(simulated))
    full = FULL_STUDY_RUNS * (startup + FULL_STUDY_BLOCKS_PER_RUN * per_block) / workers
    return full / 3600, startup


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=2)
    parser.add_argument("--blocks", type=int, default=1)
    parser.add_argument("--operator", default="expert")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    setups = [("1 worker (in process)", {"workers": 1}), ("2 workers (pool)", {"workers": 2})]
    try:
        import ray  # noqa: F401

        setups.append(("Ray, local cluster", {"workers": 2, "ray": "auto"}))
    except ImportError:
        print("(Ray is not installed: pip install 'mirage-drake[ray]' to time it too)")
    runs = args.participants * 4
    rows, tables = [], []
    with tempfile.TemporaryDirectory() as root:
        for name, execution in setups:
            out = Path(root) / name.split()[0]
            start = time.perf_counter()
            tables.append(RunStudy(LoadScenario(), str(out),
                                   participants=args.participants, blocks=args.blocks,
                                   seed=args.seed, operator=args.operator,
                                   show_progress=False, **execution))
            wall = time.perf_counter() - start
            rows.append((name, wall, *FullStudyHours(wall, execution["workers"], out,
                                                     args.blocks)))
    for table in tables[1:]:
        pd.testing.assert_frame_equal(tables[0].drop(columns="recording"),
                                      table.drop(columns="recording"))
    print(f"study benchmark: {args.participants} participants x 4 conditions x {args.blocks} "
          f"block(s) = {runs} runs, operator {args.operator}, {os.cpu_count()} cores; the "
          "tables are equal")
    print(f"{'execution':24s} {'wall s':>8s} {'runs/min':>9s} {'speed-up':>9s} "
          f"{'start-up s/run':>15s} {'full study (est.)':>18s}")
    for name, wall, hours, startup in rows:
        print(f"{name:24s} {wall:8.1f} {60 * runs / wall:9.2f} {rows[0][1] / wall:9.2f} "
              f"{startup:15.1f} {hours:16.1f} h")
    print(f"(full study: {FULL_STUDY_RUNS} runs x {FULL_STUDY_BLOCKS_PER_RUN} blocks; each "
          "run's start-up counted once, its blocks at the measured time per block)")


if __name__ == "__main__":
    main()
