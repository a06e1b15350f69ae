"""Headset (left-handed) to robot (right-handed) conversion, written once and checked."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from mirage_drake.core.errors import MirageError
from mirage_drake.core.frames import (
    OPERATOR_FACING_ROBOT_Y,
    PAPER_MIRROR,
    UNITY_TO_ROBOT,
    HeadsetToRobot,
)


def _random_quaternions(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize("A", [UNITY_TO_ROBOT, PAPER_MIRROR, OPERATOR_FACING_ROBOT_Y])
def test_quaternion_map_agrees_with_the_rotation_map(A):
    """The derived quaternion map equals A R A^T on 200 random rotations, for every mirror."""
    calibration = HeadsetToRobot(A)
    for q in _random_quaternions(200):
        R_H = RotationMatrix(Quaternion(q)).matrix()
        R_R = calibration.rotation(R_H)
        np.testing.assert_allclose(calibration.rotation_matrix(q).matrix(), R_R, atol=1e-12)
        assert np.linalg.det(R_R) == pytest.approx(1.0)


def test_paper_mirror_gives_the_papers_quaternion_map():
    """With A = diag(-1, 1, 1), q_R = diag(1, 1, -1, -1) q_H, as the paper writes."""
    calibration = HeadsetToRobot(PAPER_MIRROR)
    for q in _random_quaternions(50, seed=1):
        np.testing.assert_allclose(calibration.quaternion(q), np.diag([1, 1, -1, -1]) @ q)


def test_unity_to_ros_positions_and_handedness():
    """Unity (x, y, z) maps to (z, -x, y); a left-handed triad becomes a right-handed one."""
    calibration = HeadsetToRobot(UNITY_TO_ROBOT)
    np.testing.assert_allclose(calibration.position([1, 2, 3]), [3, -1, 2])
    # Unity's x cross y = z holds in its left-handed frame as x cross y = -z in a right one.
    x, y, z = (calibration.vector(e) for e in np.eye(3))
    np.testing.assert_allclose(np.cross(x, y), -z)


def test_a_yaw_of_the_hand_is_a_yaw_of_the_robot():
    """Turning the hand about Unity's up axis turns the gripper about the robot's z axis."""
    calibration = HeadsetToRobot(OPERATOR_FACING_ROBOT_Y)
    R_H = RotationMatrix.MakeYRotation(0.3).matrix()  # Unity yaw (left-handed: clockwise).
    rpy = RollPitchYaw(RotationMatrix(calibration.rotation(R_H)))
    np.testing.assert_allclose([rpy.roll_angle(), rpy.pitch_angle()], [0, 0], atol=1e-12)
    assert abs(rpy.yaw_angle()) == pytest.approx(0.3)


def test_a_rotation_is_refused_as_calibration():
    """A proper rotation (det +1) cannot convert left- to right-handed: a clear error."""
    with pytest.raises(MirageError, match="mirror"):
        HeadsetToRobot(np.eye(3))
