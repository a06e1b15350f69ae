"""Datasets from the task: ``mirage dataset`` (MMIPN's grasp-intention samples, from the
simulated operator or rebuilt from ``mirage sim`` recordings, or datasets merged) and
``mirage export`` (recordings as a LeRobot dataset, one episode per grasp attempt)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirage_drake.cli.common import add_execution_arguments, execution, load_scenario
from mirage_drake.core.errors import MirageError


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    from mirage_drake.recording import lerobot as lerobot_export

    parser.add_argument("--lerobot", type=Path, required=True, metavar="DIR",
                        help="the LeRobot dataset folder to write (new or empty)")
    parser.add_argument("recordings", type=Path, nargs="+", metavar="RUN.mcap",
                        help="mirage sim --record files; each complete grasp attempt (prompt "
                        "to judged outcome) is one episode, its task 'grasp the red cube'")
    parser.add_argument("--fps", type=int, default=lerobot_export.DEFAULT_FPS,
                        help=f"frames per second (1 to {lerobot_export.MAX_FPS}); each value is "
                        "the latest message at or before its frame")
    parser.add_argument("--vcodec", choices=lerobot_export.VIDEO_CODECS,
                        default=lerobot_export.DEFAULT_VIDEO_CODEC,
                        help="video codec of the operator-view mp4 (libsvtav1: LeRobot's own)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the LeRobot dataset already in DIR")


def run_export(args) -> int:
    from mirage_drake.recording.lerobot import export_lerobot_dataset

    summary = export_lerobot_dataset(
        args.recordings, args.lerobot, fps=args.fps, video_codec=args.vcodec,
        overwrite=args.overwrite, progress=lambda line: print(line, file=sys.stderr))
    print(f"mirage export: wrote {summary.output} (LeRobotDataset v3.0): {summary.episodes} "
          f"episodes, {summary.frames} frames at {summary.fps} fps, {len(summary.tasks)} tasks")
    return 0


def add_dataset_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--subjects", type=int, default=3, help="operator participants")
    parser.add_argument("--samples-per-subject", type=int, default=125,
                        help="grasp decisions per subject (paper: 125)")
    parser.add_argument("--seed", type=int, default=0, help="one seed for everything")
    parser.add_argument("--operator", default="expert",
                        help="profile name (novice, expert) or a YAML file")
    parser.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    parser.add_argument("--scenario", type=Path, help="scenario YAML file, or a packaged one by "
                        "name (clutter6, clutter8)")
    parser.add_argument("--from-recording", type=Path, nargs="+", metavar="FILE.mcap",
                        help="rebuild the samples from mirage sim recordings instead (one "
                        "subject per file)")
    parser.add_argument("--merge", type=Path, nargs="+", metavar="DIR",
                        help="join these datasets into --out instead (subjects renumbered, so "
                        "each stays one subject; e.g. populations or layouts mixed)")
    add_execution_arguments(parser)


def run_dataset(args) -> int:
    from mirage_drake.task.dataset_generation import GenerateDataset

    if args.merge:
        from mirage_drake.mmipn.dataset import MergeDatasets

        merged = MergeDatasets(args.merge, args.out)
        print(f"wrote {args.out}: {merged['samples']} samples of {merged['subjects']} subjects "
              f"from {len(args.merge)} datasets", file=sys.stderr)
        return 0
    if args.from_recording:
        from mirage_drake.mmipn.dataset import DatasetWriter, DefaultMeta
        from mirage_drake.task.dataset_generation import ExtractSamplesFromRecording

        meta = DefaultMeta(creator="mirage dataset --from-recording "
                           + " ".join(str(p) for p in args.from_recording))
        with DatasetWriter(args.out, meta=meta) as writer:
            for subject, path in enumerate(args.from_recording):
                samples = ExtractSamplesFromRecording(path, subject=subject)
                for sample in samples:
                    writer.add(sample)
                print(f"{path}: {len(samples)} samples (subject {subject})", file=sys.stderr)
        return 0
    if args.subjects < 1 or args.samples_per_subject < 1:
        raise MirageError("--subjects and --samples-per-subject must be at least 1.")
    scenario = load_scenario(args)
    try:
        GenerateDataset(scenario, args.out, subjects=args.subjects,
                        samples_per_subject=args.samples_per_subject, seed=args.seed,
                        operator=args.operator,
                        progress=lambda line: print(line, file=sys.stderr, flush=True),
                        **execution(args))
    except KeyboardInterrupt:
        print(f"\nmirage dataset: interrupted; the finished subjects are kept in {args.out}: "
              "the same command resumes the dataset.", file=sys.stderr)
        return 130
    return 0
