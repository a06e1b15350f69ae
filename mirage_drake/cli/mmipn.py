"""``mirage train``, ``mirage ablation`` and ``mirage evaluate``: their flags, without torch.

The command line declares every command's flags at start-up; torch (over a second to import) is
loaded only when one of these commands runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mirage_drake.mmipn.names import (
    DEFAULT_CHECKPOINT_NAME,
    MODALITIES,
    PACKAGED_CHECKPOINTS,
    SPLITS,
    VARIANTS,
)

__all__ = ["add_ablation_parser", "add_evaluate_parser", "add_train_parser"]


def _run(module: str, function: str):
    """A ``run`` hook that imports ``module`` (and so torch) only when the command runs."""
    def run(args: argparse.Namespace) -> int:
        import importlib

        return getattr(importlib.import_module(module), function)(args)
    return run


def _add_early_stopping_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--patience", type=int, default=10, metavar="N",
                        help="early stopping: keep the epoch with the lowest validation MAE, "
                        "stop after N epochs without a lower one (0: train every epoch, keep "
                        "the last; default 10)")
    parser.add_argument("--validation-fraction", type=float, default=0.2,
                        help="with --patience: the share of the training samples (or "
                        "training subjects, with --split subject) carved out for validation")
    parser.add_argument("--restarts", type=int, default=1, metavar="N",
                        help="with --patience: train N times on the same split (each its own "
                        "initial weights and batch order) and keep the lowest validation MAE "
                        "(default 1)")


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``mirage train`` to an argparse subparsers object."""
    parser = subparsers.add_parser("train", help="train MMIPN on a grasp-intention dataset")
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint to write (.pt)")
    parser.add_argument("--drop", choices=MODALITIES, help="leave one modality out")
    parser.add_argument("--variant", choices=VARIANTS, default="mmipn",
                        help="the paper's regression, or attention over the objects")
    parser.add_argument("--selection-loss-weight", type=float, default=0.0, metavar="W",
                        help="select variant: weight of a cross-entropy term on the target "
                        "cube beside the L1 loss (0: L1 only; 1 sharpens the choice among close "
                        "cubes, see the README)")
    parser.add_argument("--object-cues", action="store_true",
                        help="give each object its distances to the gripper and to the gaze "
                        "rays (robot frame) beside its position, so the network can learn when "
                        "to trust which (see the README)")
    parser.add_argument("--epochs", type=int, default=100, help="passes over the training set")
    parser.add_argument("--batch", type=int, default=8, help="samples per gradient step")
    parser.add_argument("--lr", type=float, default=0.005, help="Adam's learning rate")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the split, the weights and the batch order")
    parser.add_argument("--split", choices=SPLITS, default="sample",
                        help="held-out part by sample or by subject")
    parser.add_argument("--val-fraction", type=float, default=0.2,
                        help="the share of samples (or subjects) held out (tested, never used "
                        "to choose)")
    _add_early_stopping_arguments(parser)
    parser.add_argument("--plot", type=Path, metavar="FILE.png",
                        help="draw the training, validation and held-out curves into FILE.png")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=_run("mirage_drake.mmipn.train", "run_train"))
    return parser


def add_ablation_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``mirage ablation``."""
    parser = subparsers.add_parser("ablation", help="the MMIPN modality ablation (Table 1)")
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--epochs", type=int, default=100,
                        help="passes over the training set, for each model")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the split and the training, the same for every model")
    parser.add_argument("--split", choices=SPLITS, default="sample",
                        help="held-out part by sample or by subject")
    _add_early_stopping_arguments(parser)
    parser.add_argument("--no-select", action="store_true", help="skip the select variant")
    parser.add_argument("--object-cues", action="store_true",
                        help="every model that keeps the objects gets each object's distances "
                        "to the gripper and to the gaze rays (as mirage train --object-cues)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(run=_run("mirage_drake.mmipn.evaluate", "run_ablation"))
    return parser


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``mirage evaluate``."""
    parser = subparsers.add_parser("evaluate", help="an MMIPN checkpoint against the baselines")
    parser.add_argument("--data", type=Path, nargs="+", required=True,
                        help="dataset directory; several: a row each and the pooled figures")
    parser.add_argument("--model", nargs="+",
                        help="checkpoint file, or a packaged one by name ("
                        f"{', '.join(PACKAGED_CHECKPOINTS)}; default: {DEFAULT_CHECKPOINT_NAME}); "
                        "several: a column each, with whether each beats every rule per set")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(run=_run("mirage_drake.mmipn.evaluate", "run_evaluate"))
    return parser
