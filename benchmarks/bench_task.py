"""Wall time per simulated block of the task, per condition, and the real-time factor.

Runs one block per condition with the same seed and operator, side by side in one process, and
prints the wall time per block, the process's CPU time per block (on a shared machine the wall
time includes waiting for a core; the CPU time does not), the simulated time, their ratio (the
real-time factor; the paper's participants needed real time, 1.0) and the task outcome. The
MMIPN conditions use the packaged checkpoint.

Run: python benchmarks/bench_task.py [--blocks N] [--operator expert|novice]
                                   [--conditions baseline va ...]
"""

from __future__ import annotations

import argparse
import time

from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.sim import RunTask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=1)
    parser.add_argument("--operator", default="expert")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS),
                        help="which conditions (default: all four)")
    args = parser.parse_args()
    rows = []
    for condition in args.conditions:
        scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}")
        cpu = time.process_time()
        run = RunTask(scenario, blocks=args.blocks, operator=args.operator, seed=args.seed)
        cpu = time.process_time() - cpu
        s = run.summary
        rows.append((condition, s["wall_time_s"] / args.blocks, cpu / args.blocks,
                     s["sim_time_s"] / args.blocks, s["sim_time_s"] / s["wall_time_s"],
                     s["successes"], s["attempts"]))
    print(f"task benchmark: {args.blocks} block(s) per condition, operator {args.operator}, "
          f"seed {args.seed}")
    print(f"{'condition':10s} {'wall s/block':>13s} {'CPU s/block':>12s} {'sim s/block':>12s} "
          f"{'real-time factor':>17s} {'grasps':>10s}")
    for condition, wall, cpu, sim, rtf, successes, attempts in rows:
        print(f"{condition:10s} {wall:13.1f} {cpu:12.1f} {sim:12.1f} {rtf:17.2f} "
              f"{successes:>4d} of {attempts}")
    print(f"{'real time':10s} {'':13s} {'':12s} {'':12s} {1.0:17.2f}")
    print(f"{'target':10s} {15.0:13.1f}   (issue 12: one baseline block, expert, seed 0)")


if __name__ == "__main__":
    main()
