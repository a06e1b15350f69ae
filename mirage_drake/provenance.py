"""What made a result: the package's version and commit, and a checkpoint by name and content.

A study folder (``study.json``), a dataset (``meta.json``) and a recording's metadata carry
these, so a result can be traced to the code and the network that made it, and a study that
is resumed or re-checked with another network is refused instead of silently mixed.
"""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

__all__ = ["CodeVersion", "CheckpointRecord", "DescribeCheckpoint"]

_PACKAGE_ROOT = Path(__file__).resolve().parent


@functools.cache  # The commit cannot change while this process runs from it.
def CodeVersion() -> dict:
    """``{"version": ..., "commit": ..., "modified": ...}``: the package's version, and the git
    commit of the checkout it runs from with whether ``mirage_drake/`` has uncommitted changes
    (``commit`` "unknown" for an installed copy without its git history)."""
    import mirage_drake

    commit, modified = "unknown", False
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_PACKAGE_ROOT,
                                capture_output=True, text=True, timeout=10,
                                check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--", "."],
                                cwd=_PACKAGE_ROOT, capture_output=True, text=True, timeout=10,
                                check=True).stdout
        modified = any(line.strip() for line in status.splitlines())
    except (OSError, subprocess.SubprocessError):
        pass  # No git, or not a checkout: the version alone says what ran.
    return {"version": mirage_drake.__version__, "commit": commit, "modified": modified}


def CheckpointRecord(checkpoint: str) -> dict:
    """``{"name": ..., "sha256": ...}`` of the MMIPN checkpoint a scenario names: a packaged
    one by its name (an empty name is the packaged default, ``DEFAULT_CHECKPOINT_NAME``), a file
    by its path; the
    hash is of the file's bytes, so a retrained checkpoint under an old name is told apart.

    Raises:
        CheckpointNotFoundError: the checkpoint does not exist.
    """
    from mirage_drake.mmipn.names import (
        DEFAULT_CHECKPOINT_NAME,
        PACKAGED_CHECKPOINTS,
        ResolveCheckpoint,
    )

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
