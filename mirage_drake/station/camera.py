"""Where the operator looks from: the camera pose from a look-at, the camera matrix of
``camera.sensor`` (Drake's CameraConfig), and Meshcat opened on that view.

Shared by the simulated station, the hardware station and the ArUco perception.
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraConfig

from mirage_drake.scenario import Scenario


def SensorCameraMatrix(sensor: CameraConfig, size: tuple[int, int] | None = None) -> np.ndarray:
    """The 3x3 pinhole matrix Drake renders ``sensor`` with (its MakeCameras), at ``size``
    (width, height) pixels if given: the same focal specification at another resolution."""
    if size is not None:
        sensor = copy.copy(sensor)
        sensor.width, sensor.height = int(size[0]), int(size[1])
    color, _ = sensor.MakeCameras()
    return color.core().intrinsics().intrinsic_matrix()


def CameraPoseFromLookAt(eye: np.ndarray, target: np.ndarray) -> RigidTransform:
    """The camera pose X_WC looking from ``eye`` at ``target`` with world z up.

    Drake's camera frame: +z along the view, +x to the right of the image, +y down.
    """
    eye, target = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # Looking straight down or up: any right vector will do.
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


def ShowOperatorView(meshcat: Meshcat, scenario: Scenario) -> None:
    """Opens the Meshcat page on the operator's view (from a little behind the eyes, so the
    whole robot is in view), with Meshcat's grid on the floor rather than the table top."""
    meshcat.SetTransform("/Grid", RigidTransform([0, 0, -scenario.table.height]))
    eye = np.asarray(scenario.camera.eye_position, dtype=float)
    target = np.asarray(scenario.camera.target_position, dtype=float)
    meshcat.SetCameraPose(eye + 0.4 * (eye - target), target)
