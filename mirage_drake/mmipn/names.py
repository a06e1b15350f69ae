"""MMIPN's vocabulary, importable without torch (the command line declares its flags from it)."""

from pathlib import Path

MODALITIES = ("image", "robot", "objects", "gaze")
VARIANTS = ("mmipn", "select")
SPLITS = ("sample", "subject")
DEFAULT_CHECKPOINT = Path(__file__).with_name("default_mmipn.pt")
# Checkpoints shipped in the package, by the name a scenario or `--model` may give instead of a
# path; how each was made is in the README ("The packaged checkpoints").
PACKAGED_CHECKPOINTS = {
    # 60 expert decisions, four cubes: the one the committed studies ran with.
    "default": DEFAULT_CHECKPOINT,
    # Trained on 8 novice_poor_depth participants in clutter8 (the same data and split):
    # MMIPN-select with its selection loss, sharper where the hand misleads, and
    "clutter_select": Path(__file__).with_name("clutter_select_mmipn.pt"),
    # the regression MMIPN, nearest the right cube in 98-100 % for every population tried.
    "clutter_mmipn": Path(__file__).with_name("clutter_mmipn.pt"),
    # MMIPN-select on 16 participants of three populations in clutter8 (the eight above, four
    # novice_eyehand, four expert): as good as or better than every rule on each population.
    "clutter_mix": Path(__file__).with_name("clutter_mix_select.pt"),
    # The same recipe at the paper's 125 decisions per participant: 12 participants in clutter8
    # (four novice_poor_depth, four novice_eyehand, four expert_eyehand), 1500 decisions.
    "clutter_mix_12x125": Path(__file__).with_name("clutter_mix_12x125_select.pt"),
    # The same data and recipe with object cues (`mirage train --object-cues`): each cube also
    # gets its distances to the gripper and to the gaze rays (the README's evaluation: it beats
    # every rule pooled over the eight sets of new participants, not on every one of them).
    "clutter_cues": Path(__file__).with_name("clutter_cues_select.pt"),
}


def ResolveCheckpoint(checkpoint: str | Path | None) -> Path:
    """The file of ``checkpoint``: a packaged checkpoint's name (``PACKAGED_CHECKPOINTS``), a
    path, or None / "" for the default one.

    Raises:
        CheckpointNotFoundError: neither a packaged name nor an existing file (the message
            lists the names), or a packaged file missing (a broken install).
    """
    from mirage_drake.errors import CheckpointNotFoundError

    name = "default" if checkpoint is None or str(checkpoint) == "" else str(checkpoint)
    if name in PACKAGED_CHECKPOINTS:
        path = PACKAGED_CHECKPOINTS[name]
        if not path.is_file():
            raise CheckpointNotFoundError(
                f"No packaged MMIPN checkpoint at {path}. Train one with `mirage train --data "
                f"DIR --out {path}` or give the path of yours (--model MODEL.pt).")
        return path
    path = Path(checkpoint)
    if not path.is_file():
        raise CheckpointNotFoundError(
            f"No MMIPN checkpoint {name!r}: not a file, and not one of the packaged ones "
            f"({', '.join(PACKAGED_CHECKPOINTS)}). Make one with `mirage dataset` and "
            "`mirage train` (see the README), or give the path of yours.")
    return path
