"""The ArUco perception of the cubes, built from a scenario (``hardware.perception``).

``MakeArucoObjectPositions(scenario)`` gives an ``ArucoObjectPositions`` with the scenario's
markers, camera intrinsics and camera pose; ``PerceptionCamera(scenario)`` resolves the
intrinsics and the pose, falling back to the simulated camera's (``scenario.camera``) where the
perception section leaves them empty.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform

from mirage_drake.scenario import Scenario
from mirage_drake.station.camera import CameraPoseFromLookAt, SensorCameraMatrix
from mirage_drake.systems.aruco_object_positions import ArucoObjectPositions

__all__ = ["PerceptionCamera", "MakeArucoObjectPositions"]


def PerceptionCamera(scenario: Scenario) -> tuple[np.ndarray, tuple[int, int], RigidTransform]:
    """(camera matrix 3x3, the (width, height) it holds at, X_RC) of ``hardware.perception``."""
    per, cam = scenario.hardware.perception, scenario.camera
    size = (tuple(per.calibrated_size) if per.calibrated_size
            else (cam.sensor.width, cam.sensor.height))
    if per.camera_matrix:
        fx, fy, cx, cy = per.camera_matrix
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    else:
        K = SensorCameraMatrix(cam.sensor, size)
    if per.camera_pose:
        x, y, z, qw, qx, qy, qz = per.camera_pose
        q = np.array([qw, qx, qy, qz]) / np.linalg.norm([qw, qx, qy, qz])
        X_RC = RigidTransform(Quaternion(q), [x, y, z])
    else:
        X_RC = CameraPoseFromLookAt(cam.eye_position, cam.target_position)
    return K, (int(size[0]), int(size[1])), X_RC


def MakeArucoObjectPositions(scenario: Scenario, *,
                             worker_thread: bool = False) -> ArucoObjectPositions:
    """The perception System of ``scenario`` (one row per cube of ``cubes.cubes``);
    ``worker_thread``: detect in a thread of its own (the hardware station's choice)."""
    per = scenario.hardware.perception
    K, size, X_RC = PerceptionCamera(scenario)
    return ArucoObjectPositions(
        marker_ids=per.marker_ids, marker_size=per.marker_size, cube_size=scenario.cubes.size,
        camera_matrix=K, calibrated_size=size, X_RC=X_RC, distortion=per.distortion,
        dictionary=per.dictionary, period=per.period, hold_s=per.hold_s, estimate=per.estimate,
        corner_refinement=per.corner_refinement, worker_thread=worker_thread)
