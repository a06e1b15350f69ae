"""The headset's frame in the robot's, from the scenario: computed here once per diagram and
passed down to every System that needs it (the mapping, the planner, the sources)."""

from __future__ import annotations

import numpy as np

from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.scenario import Scenario

__all__ = ["HeadsetCalibration"]


def HeadsetCalibration(scenario: Scenario) -> HeadsetToRobot:
    """The scenario's headset-to-robot calibration (``teleop.mapping.headset_to_robot`` and
    ``headset_to_robot_offset``)."""
    mapping = scenario.teleop.mapping
    return HeadsetToRobot(np.reshape(mapping.headset_to_robot, (3, 3)),
                          mapping.headset_to_robot_offset)
