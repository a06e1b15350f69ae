"""MMIPN's vocabulary, importable without torch (the command line declares its flags from it)."""

from pathlib import Path

MODALITIES = ("image", "robot", "objects", "gaze")
VARIANTS = ("mmipn", "select")
SPLITS = ("sample", "subject")
DEFAULT_CHECKPOINT = Path(__file__).with_name("default_mmipn.pt")
