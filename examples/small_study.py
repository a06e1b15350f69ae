"""A small simulated 2x2 study (VA off/on x MMIPN off/on) and its analysis.

``RunStudy`` runs every participant through the four conditions (baseline, va, mmipn, mirage)
in the participant's row of a balanced Latin square, records every run (MCAP) and writes one
tidy table, ``study.csv``: one row per participant x condition with the paper's metrics. Each
participant is drawn from the operator population with its own seed and sees the same cube
layouts and prompts in all four conditions. ``analyze_table`` then runs the paper's statistics
(Shapiro-Wilk, a two-way repeated-measures ANOVA or the Aligned Rank Transform ANOVA, post-hoc
tests), and ``write_report`` writes ``report.md``, ``statistics.csv`` and ``boxplots.png``.

To stay short the task here has one cube (a block is then one trial, up to six attempts) placed
near the point below the gripper's start, the expert operator, and MMIPN's estimate snapped to
the cube (``teleop.mmipn.snap_radius``); the paper's study is 16 participants x 10 blocks of
four cubes (``mirage study``, hours). Two participants are too few for the ANOVA (the analysis
needs three): the script says so and prints what it can, the per-condition means and each
participant's differences.
``--participants 3`` gives the full analysis.

    .venv/bin/python examples/small_study.py                  # 2 participants, about 23 s (2 cores)
    .venv/bin/python examples/small_study.py --participants 3  # and the ANOVA, with a report
    .venv/bin/python examples/small_study.py --short           # the test's run (the same size)

Nothing is drawn: a study runs headless in worker processes; ``--meshcat`` is accepted and
changes nothing (``mirage sim --meshcat`` shows one run).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from mirage_drake.core.errors import StudyError
from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.study.runner import STUDY_TABLE, RunStudy

# One cube, placed in a 14 cm square centred below the gripper's start (a shorter reach: the
# runs are shorter, the task is the same); the MMIPN planner snaps its estimate to a cube
# within 8 cm (the README's second study): the packaged network was trained on scenes of four
# cubes, and its raw estimate misses a lone cube six times in a row, which would make the
# study four times as long.
SCENARIO = """
cubes:
  cubes: [{name: red, rgba: [0.85, 0.10, 0.10, 1.0]}]
  placement: {region: [-0.20, -0.06, 0.42, 0.56]}
teleop: {mmipn: {snap_radius: 0.08}}
"""
SHOWN = ["attempts", "successes", "success_rate", "mean_grasp_time_s", "hand_path_length_m"]


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true",
                        help="accepted; nothing is drawn (the runs are headless)")
    parser.add_argument("--short", action="store_true",
                        help="the smallest study (CI): 2 participants x 1 one-cube block")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    parser.add_argument("--participants", type=int, default=2)
    parser.add_argument("--operator", default="expert", help="novice, expert or a YAML file")
    parser.add_argument("--workers", type=int, default=2, help="runs at once (processes)")
    return parser.parse_args()


def main() -> int:
    args = ParseArguments()
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_small_study_"))
    if args.meshcat:
        print("--meshcat: nothing to draw, a study runs headless in worker processes")
    scenario = LoadScenario(data=SCENARIO)
    print(f"study: {args.participants} participants x {len(CONDITIONS)} conditions x 1 block "
          f"(one cube near the gripper, MMIPN snapped within 8 cm), operator {args.operator}, "
          f"{args.workers} worker(s) -> {out}")
    table = RunStudy(scenario, out, participants=args.participants, blocks=1, seed=0,
                     operator=args.operator, workers=args.workers, show_progress=False)
    print(f"{STUDY_TABLE} ({len(table)} rows, one per participant x condition):")
    print(table[["participant", "position", "condition", *SHOWN]].to_string(
        index=False, float_format=lambda x: f"{x:.2f}"))

    means = table.groupby("condition")[SHOWN].mean().reindex(list(CONDITIONS))
    print("means per condition:")
    print(means.to_string(float_format=lambda x: f"{x:.2f}"))

    # The analysis is imported here, not at the top: each of the study's worker processes
    # imports this script again (they are spawned) and needs none of it (scipy, matplotlib).
    from mirage_drake.study.report import format_effect, stars, write_report
    from mirage_drake.study.statistics import analyze_table

    try:
        results = analyze_table(table)
    except StudyError as e:
        print(f"no ANOVA: {e}")
        # What two participants do give: each one's within-participant VA effect.
        wide = table.pivot(index="participant", columns="condition", values="hand_path_length_m")
        for participant, row in wide.iterrows():
            print(f"  participant {participant}: VA changes the hand path by "
                  f"{row['va'] - row['baseline']:+.2f} m without MMIPN, "
                  f"{row['mirage'] - row['mmipn']:+.2f} m with it")
        print("run with --participants 3 (or more) for the ANOVA and the report")
        return 0
    report = write_report(results.table, results, out / "report")
    significant = results.statistics[results.statistics["significant"]]
    print(f"analysis of {len(results.metrics)} metrics: {len(significant)} significant effect(s)")
    for row in significant.to_dict("records"):
        print(f"  {row['metric']:<24} {row['effect']:<9} {format_effect(row)} {stars(row['p'])}"
              f"  [{row['test']}]")
    if significant.empty:
        print("  none: a few simulated participants seldom give one (see report.md per test)")
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
