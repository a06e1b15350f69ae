"""What a grasp planner is given: ``GraspRequest``, and the history window it covers.

The planners are Systems (``mirage_drake.systems.grasp_planner_system``): at a grasp request
the ModeSwitcher evaluates the planner's ``grasp_target`` output, which gathers a
``GraspRequest`` from the planner's input ports.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform


@dataclass
class GraspRequest:
    """What a planner may use, all in the robot base frame unless said otherwise.

    Attributes:
        time: When the grasp button was pressed (s).
        X_RT: The TCP pose then.
        objects_positions: (n, 3) object centres (m).
        robot_positions: (T, 3) recent TCP positions (m), oldest first, at the headset rate.
        gaze: (T, 12) recent binocular gaze (headset frame), oldest first.
        camera_image: Returns the operator's view as an (H, W, 3) uint8 array; it renders on
            call, so only planners that need the image pay for it.
    """

    time: float
    X_RT: RigidTransform
    objects_positions: np.ndarray
    robot_positions: np.ndarray
    gaze: np.ndarray
    camera_image: Callable[[], np.ndarray] | None = None


TIME_WINDOW = 3  # Frames of history MMIPN takes (T).


def last_frames(history: np.ndarray, width: int, count: int = TIME_WINDOW) -> np.ndarray:
    """The last ``count`` frames of a history, the oldest repeated when it is shorter (at the
    start of a run), so a planner always gets a full (count, width) window."""
    history = np.asarray(history, dtype=float).reshape(-1, width)
    if len(history) == 0:
        return np.full((count, width), np.nan)
    pad = np.repeat(history[:1], max(0, count - len(history)), axis=0)
    return np.concatenate([pad, history])[-count:]
