"""MmipnGraspPlanner: the grasp target from MMIPN's estimate of the operator's intention.

The ModeSwitcher evaluates the ``grasp_target`` output once, in its update event at the grasp
request: the operator's view is rendered then, and one inference runs. The supervised executor
then moves above the estimate and descends to it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.core.grasp_planning import GraspRequest, last_frames
from mirage_drake.mmipn.names import DEFAULT_CHECKPOINT, ResolveCheckpoint
from mirage_drake.scenario import GuardConfig, MmipnConfig, SupervisedGraspConfig
from mirage_drake.systems.grasp_planner_system import GraspPlannerSystem


def DefaultCheckpoint() -> Path:
    """The packaged MMIPN checkpoint the planner loads unless told (``clutter_cues``)."""
    return Path(DEFAULT_CHECKPOINT)


class MmipnGraspPlanner(GraspPlannerSystem):
    """Grasps at MMIPN's estimate: (x, y) from the network, z at the grasp height.

    The network estimates the intended cube's centre; the TCP grasps at ``grasp_height`` above
    the table (the pads' middles at a 5 cm cube's middle), like the vertical planner. An
    estimate that is not finite or falls outside ``workspace`` (x, y, m: [x_min, x_max, y_min,
    y_max]; a network asked about inputs unlike its training data can answer anything) is not
    followed: the planner falls back to grasping straight below the gripper and counts it in
    ``fallbacks``.

    ``snap_radius`` (m, beyond the paper): an estimate within it (x, y) of a known object's
    centre grasps that centre, counted in ``snapped``. The network then only has to pick the
    object; where it is comes from ``objects.positions``, which the planner is given anyway.
    0 keeps the paper's behaviour: the grasp goes to the estimate.

    ``headset_to_robot`` (a ``HeadsetToRobot``, the scenario's ``HeadsetCalibration``): the
    frame the gaze history is in, for a checkpoint whose objects are measured against the gaze
    rays (``object_cues``); None keeps the calibration of the checkpoint's training data.

    ``estimates``, ``fallbacks`` and ``snapped`` count each computation of ``grasp_target``
    (in the teleop diagram: each grasp request).

    Ports:
        input ``X_RT_measured`` (RigidTransform), ``objects_positions`` ((n, 3)),
            ``tcp_history`` ((T, 3)), ``gaze_history`` ((T, 12)), and ``camera_image``
            (ImageRgb8U) for a checkpoint that uses the image modality.
        output ``grasp_target`` (3, m).
    """

    def __init__(self, checkpoint: str | Path | None = None, *,
                 grasp_height: float = SupervisedGraspConfig.grasp_height,
                 workspace: tuple[float, float, float, float] | None = None,
                 snap_radius: float = MmipnConfig.snap_radius,
                 headset_to_robot: HeadsetToRobot | None = None):
        """``checkpoint``: a packaged name or a file (None: the packaged default, the
        scenario's ``teleop.mmipn.checkpoint``); ``grasp_height``, ``snap_radius``: the
        scenario's ``teleop.grasp.grasp_height`` and ``teleop.mmipn.snap_radius``;
        ``workspace``: [x_min, x_max, y_min, y_max] where an estimate is followed (None: the
        x, y of ``teleop.guard.workspace``'s default)."""
        # Lazy: torch (over a second to import) loads only when a diagram uses the network.
        from mirage_drake.mmipn.estimator import MmipnEstimator

        estimator = MmipnEstimator(ResolveCheckpoint(checkpoint),
                                   headset_to_robot=headset_to_robot)
        inputs = ("X_RT_measured", "objects_positions", "tcp_history", "gaze_history")
        super().__init__(inputs=inputs + (("camera_image",) if "image" in
                                          estimator.config.modalities else ()))
        self._estimator = estimator
        self._estimator.warmup()
        self._grasp_height = grasp_height
        if workspace is None:
            workspace = GuardConfig().workspace[:4]
        self._workspace = np.asarray(workspace, dtype=float)
        self.estimates: list[np.ndarray] = []  # Every estimate made, for logs and tests.
        self.fallbacks = 0  # Estimates not followed (outside the workspace or non-finite).
        self._snap_radius = float(snap_radius)
        self.snapped = 0  # Estimates replaced by the centre of the object they were near.

    def Plan(self, request: GraspRequest) -> np.ndarray:
        image = None
        if "image" in self._estimator.config.modalities:  # Render only for a model that looks.
            if request.camera_image is None:
                return np.full(3, np.nan)  # Without the view there is no estimate: no grasp.
            image = request.camera_image()
        objects = np.asarray(request.objects_positions, dtype=float).reshape(-1, 3)
        # A cube that perception has lost is a NaN row (ArucoObjectPositions): the network
        # pools over the objects, so it is given the known ones; with none, no estimate.
        objects = objects[np.all(np.isfinite(objects), axis=1)]
        if len(objects):
            estimate = self._estimator.estimate(
                image, last_frames(request.robot_positions, 3), objects,
                last_frames(request.gaze, 12))
            estimate = np.asarray(estimate, dtype=float)
            self.estimates.append(estimate)
        else:
            estimate = np.full(3, np.nan)
        x0, x1, y0, y1 = self._workspace
        if not (np.all(np.isfinite(estimate)) and x0 <= estimate[0] <= x1
                and y0 <= estimate[1] <= y1):
            self.fallbacks += 1
            estimate = request.X_RT.translation()  # Straight below the gripper.
        elif self._snap_radius > 0:
            estimate = self._Snap(estimate, np.asarray(request.objects_positions, dtype=float))
        return np.array([estimate[0], estimate[1], self._grasp_height])

    def _Snap(self, estimate: np.ndarray, objects: np.ndarray) -> np.ndarray:
        """The nearest object's centre if it is within ``snap_radius`` (x, y), else estimate."""
        objects = objects.reshape(-1, 3)
        objects = objects[np.all(np.isfinite(objects), axis=1)]
        if not len(objects):
            return estimate
        distances = np.linalg.norm(objects[:, :2] - estimate[:2], axis=1)
        nearest = int(np.argmin(distances))
        if distances[nearest] > self._snap_radius:
            return estimate
        self.snapped += 1
        return objects[nearest]
