"""Errors a user should read: each says what was wrong and what to do."""


class MirageError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(MirageError, ValueError):
    """A scenario file or value is malformed (unknown field, wrong type, bad value)."""


class ModelError(MirageError, RuntimeError):
    """A robot or scene model could not be built (missing assets, unwritable cache)."""


class PlacementError(MirageError, RuntimeError):
    """The cubes could not be placed in the configured region with the required spacing."""


class RecordingError(MirageError, RuntimeError):
    """A session log could not be written or read (missing, not MCAP, closed, no such topic)."""


class NetworkError(MirageError, RuntimeError):
    """A headset connection failed: unreachable server, refused hello, malformed message."""


class StudyError(MirageError, RuntimeError):
    """A study could not be run, resumed or analysed (bad settings, failed runs, bad table)."""


class HardwareError(MirageError, RuntimeError):
    """A robot or gripper link failed: refused connection, timeout, garbled or refused reply."""


class CalibrationError(MirageError, ValueError):
    """A calibration cannot be made from its inputs (board not found, too few or degenerate
    views or points)."""


class CheckpointNotFoundError(MirageError, FileNotFoundError):
    """An MMIPN checkpoint named or given that is not there."""
