"""Wall time per simulated block of the task, per condition, and the real-time factor.

Runs one block per condition with the same seed and operator, side by side in one process, and
prints the wall time per block, the process's CPU time per block (on a shared machine the wall
time includes waiting for a core; the CPU time does not), the simulated time, their ratio (the
real-time factor; the paper's participants needed real time, 1.0) and the task outcome. The
MMIPN conditions use the packaged checkpoint. Each condition also runs with the plant stepping
at the 2 ms control period (``--no-compare`` leaves it out), the default before issue 12 split
the plant's step from the control period, so the speed-up is measured in the same run.

Run: python benchmarks/bench_task.py [--blocks N] [--operator expert|novice]
                                   [--conditions baseline va ...] [--no-compare]
"""

from __future__ import annotations

import argparse
import time

from bench_station import NEW_2MS  # The plant at the 2 ms control period.

from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.task.grasp_demo import GraspDemo
from mirage_drake.task.runner import RunTask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=1)
    parser.add_argument("--operator", default="expert")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS),
                        help="which conditions (default: all four)")
    parser.add_argument("--no-compare", action="store_true",
                        help="leave out the runs with the plant stepping at 2 ms")
    args = parser.parse_args()
    physics = [("", "")] if args.no_compare else [("", ""), (", 2 ms", NEW_2MS)]
    # Warm-up, not timed: the first station of a process parses and caches the models.
    GraspDemo(LoadScenario(), hold_seconds=0.5).Run()
    rows = []
    for condition in args.conditions:
        for suffix, extra in physics:
            scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}\n{extra}")
            cpu = time.process_time()
            run = RunTask(scenario, blocks=args.blocks, operator=args.operator, seed=args.seed)
            cpu = time.process_time() - cpu
            s = run.summary
            rows.append((condition + suffix, s["wall_time_s"] / args.blocks, cpu / args.blocks,
                         s["sim_time_s"] / args.blocks, s["sim_time_s"] / s["wall_time_s"],
                         s["successes"], s["attempts"]))
    print(f"task benchmark: {args.blocks} block(s) per condition, operator {args.operator}, "
          f"seed {args.seed}")
    if not args.no_compare:
        print("(CONDITION, 2 ms: the plant stepping at the 2 ms control period)")
    print(f"{'condition':16s} {'wall s/block':>13s} {'CPU s/block':>12s} {'sim s/block':>12s} "
          f"{'real-time factor':>17s} {'grasps':>10s}")
    for condition, wall, cpu, sim, rtf, successes, attempts in rows:
        print(f"{condition:16s} {wall:13.1f} {cpu:12.1f} {sim:12.1f} {rtf:17.2f} "
              f"{successes:>4d} of {attempts}")
    print(f"{'real time':16s} {'':13s} {'':12s} {'':12s} {1.0:17.2f}")
    print(f"{'target':16s} {15.0:13.1f}   (issue 12: one baseline block, expert, seed 0)")


if __name__ == "__main__":
    main()
