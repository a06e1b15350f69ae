"""MMIPN's vocabulary, importable without torch (the command line declares its flags from it)."""

from pathlib import Path

MODALITIES = ("image", "robot", "objects", "gaze")
VARIANTS = ("mmipn", "select")
SPLITS = ("sample", "subject")
# The packaged checkpoint every scenario, the planner and `mirage evaluate` use unless told.
DEFAULT_CHECKPOINT_NAME = "clutter_cues"
# Checkpoints shipped in the package, by the name a scenario or `--model` may give instead of a
# path; how each was made is on the MMIPN page of the docs ("The packaged checkpoints").
PACKAGED_CHECKPOINTS = {
    # MMIPN-select with object cues (`mirage train --object-cues`): each cube also gets its
    # distances to the gripper and to the gaze rays. 12 participants in clutter8 (four
    # novice_poor_depth, four novice_eyehand, four expert_eyehand), 125 decisions each.
    "clutter_cues": Path(__file__).with_name("clutter_cues_select.pt"),
    # The paper's network: the four-modality regression of the grasp position, trained on 8
    # novice_poor_depth participants in clutter8; kept to compare the paper's method with ours.
    "clutter_mmipn": Path(__file__).with_name("clutter_mmipn.pt"),
}
DEFAULT_CHECKPOINT = PACKAGED_CHECKPOINTS[DEFAULT_CHECKPOINT_NAME]


def ResolveCheckpoint(checkpoint: str | Path | None) -> Path:
    """The file of ``checkpoint``: a packaged checkpoint's name (``PACKAGED_CHECKPOINTS``), a
    path, or None / "" for the default one (``DEFAULT_CHECKPOINT_NAME``).

    Raises:
        CheckpointNotFoundError: neither a packaged name nor an existing file (the message
            lists the names), or a packaged file missing (a broken install).
    """
    from mirage_drake.errors import CheckpointNotFoundError

    name = (DEFAULT_CHECKPOINT_NAME if checkpoint is None or str(checkpoint) == ""
            else str(checkpoint))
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
