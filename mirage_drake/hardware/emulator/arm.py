"""The emulated UR5e arm (``_ArmModel``: servoJ, speedJ and braking, one 2 ms cycle a step) and
its flange pose; ``emulator``'s docstring describes the model."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.math import RotationMatrix

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.ur5e import (
    UR5E_POSITION_LOWER,
    UR5E_POSITION_UPPER,
    UR5E_VELOCITY_LIMIT,
)

# Joint acceleration limit of the arm model (rad/s^2): ur-rtde clamps joint accelerations to
# 40 rad/s^2 (its UR_JOINT_ACCELERATION_MAX); ``mirage_drake.models.ur5e`` has no such limit.
JOINT_ACCELERATION_LIMIT = 40.0
_PROGRAM_STOP_DECELERATION = 10.0  # rad/s^2, when the program ends while the arm moves.
_SERVO_TAU_MIN = 0.004  # s; the servo lag never goes below two control cycles.


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def _flange_pose(q: np.ndarray) -> np.ndarray:
    X = ur5e_forward_kinematics(q)
    return np.concatenate([X[:3, 3], _rotation_vector(X[:3, :3])])


class _ArmModel:
    """Joint positions and velocities under servo, speed and braking commands (one cycle a step).

    Not thread-safe: the emulator calls it with its lock held.
    """

    def __init__(self, q: np.ndarray):
        self.q = q.copy()
        self.qd = np.zeros(6)
        self.target_q = q.copy()
        self.mode = "hold"  # hold, servo, speed or brake.
        self.tau = 0.1
        self.target_qd = np.zeros(6)
        self.acceleration = JOINT_ACCELERATION_LIMIT
        self.deceleration = JOINT_ACCELERATION_LIMIT

    def servo(self, q: Sequence[float], lookahead_time: float, gain: float) -> None:
        self.target_q = np.asarray(q, dtype=float)
        lookahead = min(max(float(lookahead_time), 0.03), 0.2)
        gain = min(max(float(gain), 100.0), 2000.0)
        self.tau = max(_SERVO_TAU_MIN, lookahead * 300.0 / gain)
        self.mode = "servo"

    def speed(self, qd: Sequence[float], acceleration: float) -> None:
        self.target_qd = np.clip(np.asarray(qd, dtype=float), -UR5E_VELOCITY_LIMIT,
                                 UR5E_VELOCITY_LIMIT)
        self.acceleration = self._rate(acceleration)
        self.mode = "speed"

    def brake(self, deceleration: float) -> None:
        self.deceleration = self._rate(deceleration)
        self.mode = "brake"

    def halt(self) -> None:
        """Stops the arm within the cycle (protective and emergency stops)."""
        self.qd = np.zeros(6)
        self.target_q = self.q.copy()
        self.mode = "hold"

    @staticmethod
    def _rate(value: float) -> float:
        value = float(value)
        if not math.isfinite(value) or value <= 0:
            return JOINT_ACCELERATION_LIMIT
        return min(value, JOINT_ACCELERATION_LIMIT)

    def step(self, dt: float) -> bool:
        """Advances by dt seconds; returns whether the joints moved."""
        if self.mode == "servo":
            error = self.target_q - self.q
            braking = np.sqrt(2.0 * JOINT_ACCELERATION_LIMIT * np.abs(error))
            limit = np.minimum(UR5E_VELOCITY_LIMIT, braking)
            wanted = np.clip(error / max(self.tau, dt), -limit, limit)
            accel = JOINT_ACCELERATION_LIMIT
        elif self.mode == "speed":
            wanted, accel = self.target_qd, self.acceleration
        else:
            wanted = np.zeros(6)
            accel = self.deceleration if self.mode == "brake" else JOINT_ACCELERATION_LIMIT
        if not self.qd.any() and not wanted.any():
            if self.mode == "brake":
                self.mode = "hold"
            return False
        step = accel * dt
        qd = self.qd + np.clip(wanted - self.qd, -step, step)
        q = self.q + 0.5 * (self.qd + qd) * dt
        if self.mode == "servo":  # Never step past the target within one cycle.
            error = self.target_q - self.q
            overshoot = (np.sign(self.target_q - q) != np.sign(error)) & (error != 0)
            q = np.where(overshoot, self.target_q, q)
        at_limit = (q <= UR5E_POSITION_LOWER) | (q >= UR5E_POSITION_UPPER)
        q = np.clip(q, UR5E_POSITION_LOWER, UR5E_POSITION_UPPER)
        qd = np.where(at_limit, 0.0, qd)
        qd[np.abs(qd) < 1e-9] = 0.0
        self.q, self.qd = q, qd
        return True
