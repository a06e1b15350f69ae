"""What made a result: the package's version and the commit it runs from.

A checkpoint is named by its name and content (``mmipn.names.CheckpointRecord``).

A study folder (``study.json``), a dataset (``meta.json``) and a recording's metadata carry
these, so a result can be traced to the code and the network that made it, and a study that
is resumed or re-checked with another network is refused instead of silently mixed.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

from mirage_drake.core.version import __version__

__all__ = ["CodeVersion"]

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # mirage_drake/


@functools.cache  # The commit cannot change while this process runs from it.
def CodeVersion() -> dict:
    """``{"version": ..., "commit": ..., "modified": ...}``: the package's version, and the git
    commit of the checkout it runs from with whether ``mirage_drake/`` has uncommitted changes
    (``commit`` "unknown" for an installed copy without its git history)."""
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
    return {"version": __version__, "commit": commit, "modified": modified}
