"""The simulated operator's model of a person: profile, perception, reach, gaze.

The pure-numpy cores (``perception``, ``reach``, ``gaze``) are testable without Drake; the Drake
system that uses them is ``mirage_drake.systems.simulated_operator.SimulatedOperator``.
"""

from mirage_drake.operator_model.profile import (
    AvailableOperatorProfiles,
    GazeProfile,
    HandProfile,
    HeadProfile,
    LoadOperatorProfile,
    LoadOperatorProfileFromText,
    OperatorProfile,
    ParticipantProfile,
    PerceptionProfile,
    ReachProfile,
    TimingProfile,
    ValidateOperatorProfile,
)

__all__ = [
    "AvailableOperatorProfiles",
    "GazeProfile",
    "HandProfile",
    "HeadProfile",
    "LoadOperatorProfile",
    "LoadOperatorProfileFromText",
    "OperatorProfile",
    "ParticipantProfile",
    "PerceptionProfile",
    "ReachProfile",
    "TimingProfile",
    "ValidateOperatorProfile",
]
