"""Headset (Unity, left-handed, y up) to robot base (right-handed, z up) conversion.

Going from a left-handed to a right-handed frame is a mirror: p_R = A p_H + p_offset with
det(A) = -1, and a rotation becomes R_R = A R_H A^T. The quaternion map follows from A; it is
derived here, not hard-coded. The paper's map q_v = diag(1, 1, -1, -1) q_r (w, x, y, z) is
exactly the mirror A = diag(-1, 1, 1); the usual Unity -> ROS mapping (x, y, z) -> (z, -x, y)
is another mirror. Every source that speaks Unity converts through ``HeadsetToRobot``.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from mirage_drake.core.errors import MirageError

# Unity (x right, y up, z forward) to the robot base frame (z up): x_R = z_U, y_R = -x_U,
# z_R = y_U, the usual Unity -> ROS mapping.
UNITY_TO_ROBOT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# The paper's mirror: frames whose y and z axes agree, x flipped.
PAPER_MIRROR = np.diag([-1.0, 1.0, 1.0])
# The default calibration of this project's scene: the operator stands beside the table facing
# the way the robot faces at its start pose (robot +y), so hand forward (Unity +z) moves the
# gripper along robot +y, hand right (Unity +x) along robot +x, hand up (Unity +y) along +z.
OPERATOR_FACING_ROBOT_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


class HeadsetToRobot:
    """The headset-to-robot calibration: a mirror ``A`` (det -1) and an offset (m)."""

    def __init__(self, A: np.ndarray = OPERATOR_FACING_ROBOT_Y,
                 offset: np.ndarray | None = None):
        A = np.asarray(A, dtype=float)
        if A.shape != (3, 3) or not np.allclose(A @ A.T, np.eye(3), atol=1e-9):
            raise MirageError(f"The headset-to-robot matrix must be orthonormal 3x3, got {A}.")
        if np.linalg.det(A) > 0:
            raise MirageError(
                "The headset-to-robot matrix must be a mirror (det = -1): Unity is left-handed "
                f"and the robot frame right-handed; got det = {np.linalg.det(A):.0f}.")
        self.A = A
        self._A_T = A.T.copy()
        self._det = float(np.linalg.det(A))  # -1 for a mirror; kept for the quaternion map.
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)

    def position(self, p_H: np.ndarray) -> np.ndarray:
        """A point in {H} (m) to the robot base frame."""
        return self.A @ np.asarray(p_H, dtype=float) + self.offset

    def vector(self, v_H: np.ndarray) -> np.ndarray:
        """A displacement or direction in {H} to the robot base frame (no offset)."""
        return self.A @ np.asarray(v_H, dtype=float)

    def rotation(self, R_H: np.ndarray) -> np.ndarray:
        """A rotation matrix in {H} to the robot base frame: A R A^T (proper again)."""
        return self.A @ np.asarray(R_H, dtype=float) @ self._A_T

    def quaternion(self, q_H: np.ndarray) -> np.ndarray:
        """A unit quaternion (w, x, y, z) in {H} to the robot base frame.

        The rotation axis is a pseudovector: under a mirror it maps to det(A) A axis, while the
        angle is kept; hence q_R = (w, det(A) A (x, y, z)) = (w, -A (x, y, z)).
        """
        q_H = np.asarray(q_H, dtype=float)
        return np.concatenate([q_H[:1], self._det * (self.A @ q_H[1:])])

    def rotation_matrix(self, q_H: np.ndarray) -> RotationMatrix:
        """The robot-frame orientation of a headset quaternion, as a Drake RotationMatrix."""
        q = self.quaternion(q_H)
        return RotationMatrix(Quaternion(q / np.linalg.norm(q)))
