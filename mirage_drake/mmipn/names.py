"""MMIPN's vocabulary, importable without torch (the command line declares its flags from it),
and how a checkpoint is named in a result: by its name and the sha256 of its bytes."""

import hashlib
from pathlib import Path

from mirage_drake.core.errors import CheckpointNotFoundError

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


def CheckpointRecord(checkpoint: str) -> dict:
    """``{"name": ..., "sha256": ...}`` of the MMIPN checkpoint a scenario names: a packaged
    one by its name (an empty name is the packaged default, ``DEFAULT_CHECKPOINT_NAME``), a file
    by its path; the
    hash is of the file's bytes, so a retrained checkpoint under an old name is told apart.

    Raises:
        CheckpointNotFoundError: the checkpoint does not exist.
    """
    path = ResolveCheckpoint(checkpoint)
    name = str(checkpoint) or DEFAULT_CHECKPOINT_NAME
    if name not in PACKAGED_CHECKPOINTS:
        name = str(Path(checkpoint).resolve())
    return {"name": name, "sha256": _FileSha256(path)}


def _FileSha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def DescribeCheckpoint(record: dict | None) -> str:
    """One readable phrase: ``clutter_cues (sha256 3f2a...)``."""
    if not record:
        return "no checkpoint recorded"
    return f"{record.get('name')} (sha256 {str(record.get('sha256'))[:12]}...)"
