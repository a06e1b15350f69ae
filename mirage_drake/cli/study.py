"""The study with simulated participants: ``mirage study`` (the paper's 2x2 study, its table for
``mirage analyze``) and ``mirage sweep`` (one scenario or operator choice at several values, a
small study each, one table of effects). Both resume an interrupted run from the runs they
kept."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirage_drake.cli.common import add_execution_arguments, execution, load_scenario
from mirage_drake.core.conditions import CONDITIONS


def _add_population_arguments(parser: argparse.ArgumentParser, *, participants: int,
                              blocks: int, helps: dict[str, str]) -> None:
    """--participants, --blocks, --seed and --operator, as the study and the sweep both take
    them; ``helps``: each flag's help, in the command's own words."""
    parser.add_argument("--participants", type=int, default=participants,
                        help=helps["participants"])
    parser.add_argument("--blocks", type=int, default=blocks, help=helps["blocks"])
    parser.add_argument("--seed", type=int, default=0, help=helps["seed"])
    parser.add_argument("--operator", default="novice", help=helps["operator"])


def _add_scenario_file_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario YAML file (default: packaged)")


def _resumable(command: str, kept: Path, work):
    """What ``work()`` returns; None after a Ctrl-C, having said where the finished runs are
    and that the same command resumes."""
    try:
        return work()
    except KeyboardInterrupt:
        print(f"\nmirage {command}: interrupted; the finished runs are kept in {kept}: the same "
              f"command resumes the {command}.", file=sys.stderr)
        return None


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    _add_population_arguments(parser, participants=16, blocks=10, helps={
        "participants": "default 16 (the paper)",
        "blocks": "blocks of four trials per condition (default 10, the paper)",
        "seed": "the study's seed: the same seed gives the same table (default 0)",
        "operator": "operator population: novice, expert, or a YAML file (default novice: the "
                    "paper's participants were mostly new to VR teleoperation)"})
    parser.add_argument("--out", type=Path, required=True,
                        help="study folder; an existing one is resumed")
    _add_scenario_file_argument(parser)
    parser.add_argument("--reuse-runs-from", type=Path, metavar="DIR",
                        help="another study folder: take its finished runs that are this study's "
                             "(the same runs and scenario, or baseline and va with only "
                             "teleop.mmipn changed) instead of running them")
    add_execution_arguments(parser)


def run_study(args) -> int:
    from mirage_drake.study.runner import STUDY_TABLE, RunStudy

    scenario = load_scenario(args)
    print(f"mirage study: {args.participants} participants x 4 conditions x {args.blocks} "
          f"block(s), operator {args.operator}, seed {args.seed} -> {args.out}", file=sys.stderr)
    table = _resumable("study", args.out / "runs", lambda: RunStudy(
        scenario, args.out, participants=args.participants, blocks=args.blocks,
        seed=args.seed, operator=args.operator, reuse_runs_from=args.reuse_runs_from,
        **execution(args)))
    if table is None:
        return 130
    means = table.groupby("condition", sort=False)[
        ["success_rate", "mean_grasp_time_s", "hand_path_length_m"]].mean()
    print(means.reindex([c for c in CONDITIONS if c in means.index]).to_string(
        float_format=lambda x: f"{x:.3f}"))
    print(f"wrote {args.out / STUDY_TABLE}; analyse it with: mirage analyze {args.out}",
          file=sys.stderr)
    return 0


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", required=True, metavar="PATH=V1,V2,...",
                        help="a scenario field (teleop.admittance.stiffness=30,60,120) or an "
                        "operator profile field (operator.reach.height_tolerance=0.01,0.02)")
    _add_population_arguments(parser, participants=8, blocks=2, helps={
        "participants": "per value (default 8)",
        "blocks": "blocks per condition (default 2)",
        "seed": "the seed of every value's study (default 0)",
        "operator": "operator population: a profile name or a YAML file (default novice)"})
    _add_scenario_file_argument(parser)
    parser.add_argument("--out", type=Path, required=True,
                        help="sweep folder; an existing one is resumed")
    add_execution_arguments(parser)


def run_sweep(args) -> int:
    from mirage_drake.study.sweep import SWEEP_TABLE, ParseSetting, RunSweep

    path, values = ParseSetting(args.set)
    print(f"mirage sweep: {path} over {values}, {args.participants} participants x 4 "
          f"conditions x {args.blocks} block(s) each, operator {args.operator}, seed "
          f"{args.seed} -> {args.out}", file=sys.stderr)
    table = _resumable("sweep", args.out, lambda: RunSweep(
        path, values, args.out, scenario_file=args.scenario, participants=args.participants,
        blocks=args.blocks, seed=args.seed, operator=args.operator, **execution(args)))
    if table is None:
        return 130
    significant = table[table["significant"]].groupby("value", sort=False).size()
    print(f"wrote {args.out / SWEEP_TABLE}: significant effects per value: "
          + ", ".join(f"{value}: {significant.get(value, 0)}" for value in values))
    return 0
