"""Closed-form forward and inverse kinematics of the Universal Robots UR5e.

Conventions:
    * ``B`` is the UR controller's base frame: the frame the teach pendant and
      ur-rtde (``getForwardKinematics`` / ``getActualTCPPose`` with no TCP
      offset) report poses in. Note that the ``base_link`` frame of the ROS
      ``ur_description`` URDF is rotated by pi about z relative to it; the
      URDF's ``base`` frame is the same as ``B``.
    * ``E`` is the tool flange (``tool0``), i.e. DH frame 6, with no TCP offset.
    * Classic (distal) Denavit-Hartenberg parameters, one transform per joint:
      ``T_{i-1,i} = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, no joint offsets,
      so the joint angles are exactly the controller's joint positions.
    * Units are metres and radians throughout. Poses are 4x4 homogeneous
      transforms ``X_BE`` (the pose of ``E`` measured and expressed in ``B``).

The inverse kinematics follows the usual UR decomposition (e.g. K. Hawkins,
"Analytic Inverse Kinematics for the Universal Robots UR-5/UR-10 Arms",
2013): joint 1 from the wrist centre, joints 5 and 6 from the orientation,
then a planar two-link problem for joints 2 and 3 and joint 4 from the
remaining planar rotation. This gives up to 2 (shoulder) x 2 (wrist) x 2
(elbow) = 8 solutions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.math import RigidTransform

__all__ = [
    "UR5E_DH",
    "UR5eDHParameters",
    "closest_ik_solution",
    "solve_ur5e_ik",
    "ur5e_forward_kinematics",
]

_TWO_PI = 2.0 * math.pi

# acos/asin arguments within this distance outside [-1, 1] are treated as
# rounding error and clipped (this is ~1e-10 m of position); anything further
# out means the pose is genuinely out of reach.
_CLIP_TOL = 1e-9

# Below this |sin(q5)| the joint 6 axis is (numerically) parallel to the joint
# 2-4 axes and q6 cannot be recovered from the pose, so it is taken from a
# reference.
# Fixing q6 there moves the flange by at most ~pi * _WRIST_SINGULAR_TOL.
_WRIST_SINGULAR_TOL = 1e-9

# Tolerance on the orthonormality of the input rotation (max abs entry of
# R^T R - I) and on the bottom row of the homogeneous matrix.
_RIGID_TOL = 1e-6

# Solutions whose wrapped joint angles all agree to this are merged (rad).
_DUPLICATE_TOL = 1e-9


@dataclass(frozen=True)
class UR5eDHParameters:
    """Classic Denavit-Hartenberg parameters of the UR5e (published by UR).

    Joint ``i`` contributes ``Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. The
    parameters not listed as fields (d2, d3, a1, a4, a5, a6) are zero.

    Attributes:
        d1: Base to shoulder height, along the base z axis (m).
        a2: Upper-arm length (m); negative in UR's convention.
        a3: Forearm length (m); negative in UR's convention.
        d4: Shoulder offset along the joint 2-4 axes (m).
        d5: Wrist 1 to wrist 2 offset (m).
        d6: Wrist 2 to flange offset (m).
        alpha: Link twists alpha_1..alpha_6 (rad).
    """

    d1: float = 0.1625
    a2: float = -0.425
    a3: float = -0.3922
    d4: float = 0.1333
    d5: float = 0.0997
    d6: float = 0.0996
    alpha: tuple[float, ...] = (
        math.pi / 2,
        0.0,
        0.0,
        math.pi / 2,
        -math.pi / 2,
        0.0,
    )

    @property
    def d(self) -> tuple[float, ...]:
        """Link offsets d_1..d_6 along the previous z axis (m)."""
        return (self.d1, 0.0, 0.0, self.d4, self.d5, self.d6)

    @property
    def a(self) -> tuple[float, ...]:
        """Link lengths a_1..a_6 along the new x axis (m)."""
        return (0.0, self.a2, self.a3, 0.0, 0.0, 0.0)


UR5E_DH = UR5eDHParameters()
"""The standard UR5e DH parameters (``UR5eDHParameters`` defaults)."""


def _wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wraps angles (rad) to the interval (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(angle, dtype=float), _TWO_PI)


def _dh_transforms(theta: np.ndarray, joint: int) -> np.ndarray:
    """DH transforms of one joint for a batch of angles.

    Args:
        theta: Joint angles (rad), any shape ``S``.
        joint: Zero-based joint index (0..5).

    Returns:
        Array of shape ``S + (4, 4)``: ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``.
    """
    d, a, alpha = UR5E_DH.d[joint], UR5E_DH.a[joint], UR5E_DH.alpha[joint]
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    T = np.zeros(np.shape(theta) + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def _inverse_transforms(T: np.ndarray) -> np.ndarray:
    """Inverts a batch of rigid transforms, shape ``(..., 4, 4)``."""
    R_T = np.swapaxes(T[..., :3, :3], -1, -2)
    T_inv = np.zeros_like(T)
    T_inv[..., :3, :3] = R_T
    T_inv[..., :3, 3] = -np.einsum("...ij,...j->...i", R_T, T[..., :3, 3])
    T_inv[..., 3, 3] = 1.0
    return T_inv


def ur5e_forward_kinematics(q: ArrayLike) -> np.ndarray:
    """Computes the flange pose X_BE of the UR5e.

    Args:
        q: Joint angles (rad), shape ``(6,)``, or a batch of shape ``(n, 6)``.

    Returns:
        The flange pose(s) in the controller base frame as homogeneous
        transforms (metres), shape ``(4, 4)`` or ``(n, 4, 4)``.

    Raises:
        ValueError: If the last dimension of ``q`` is not 6.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim not in (1, 2) or q.shape[-1] != 6:
        raise ValueError(f"q must have shape (6,) or (n, 6), got {q.shape}")
    X = _dh_transforms(q[..., 0], 0)
    for joint in range(1, 6):
        X = X @ _dh_transforms(q[..., joint], joint)
    return X


def _as_pose_matrix(X_BE: np.ndarray | RigidTransform) -> np.ndarray:
    """Validates a pose and returns it as a 4x4 matrix with R in SO(3).

    Raises:
        ValueError: If ``X_BE`` is not a 4x4 array or RigidTransform, has
            non-finite entries, or is not a rigid transform.
    """
    if isinstance(X_BE, RigidTransform):
        T = X_BE.GetAsMatrix4()
    elif isinstance(X_BE, np.ndarray):
        try:
            T = X_BE.astype(float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"X_BE must be a numeric array, got dtype {X_BE.dtype}") from err
    else:
        raise ValueError(
            "X_BE must be a 4x4 numpy array or a pydrake.math.RigidTransform, "
            f"got {type(X_BE).__name__}"
        )
    if T.shape != (4, 4):
        raise ValueError(f"X_BE must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"X_BE must be finite (no NaN/inf), got\n{T}")
    if np.max(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0))) > _RIGID_TOL:
        raise ValueError(f"X_BE bottom row must be [0, 0, 0, 1], got {T[3]}")
    R = T[:3, :3]
    orthonormality_error = np.max(np.abs(R.T @ R - np.eye(3)))
    if orthonormality_error > _RIGID_TOL:
        raise ValueError(
            "X_BE rotation is not orthonormal (max |R^T R - I| = "
            f"{orthonormality_error:.3g} > {_RIGID_TOL:g}); X_BE must be rigid"
        )
    if np.linalg.det(R) < 0.0:
        raise ValueError("X_BE rotation is a reflection (det < 0), not rigid")
    # Snap the tiny remaining error onto SO(3) so that all branches of the
    # solver see one consistent rotation.
    U, _, Vt = np.linalg.svd(R)
    T[:3, :3] = U @ Vt
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def _clipped_acos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """acos with rounding tolerance.

    Returns:
        ``(angle, valid)``: the angle (rad; 0 where invalid) and a mask that is
        False where ``|x|`` exceeds 1 by more than the clip tolerance.
    """
    valid = np.abs(x) <= 1.0 + _CLIP_TOL
    return np.arccos(np.clip(x, -1.0, 1.0)), valid


def _deduplicate(solutions: np.ndarray) -> np.ndarray:
    """Drops solutions that equal an earlier one modulo 2*pi."""
    difference = _wrap_angle(solutions[:, None, :] - solutions[None, :, :])
    same = np.all(np.abs(difference) <= _DUPLICATE_TOL, axis=2)
    # Keep row i unless it equals some earlier row j < i.
    duplicate = np.any(np.tril(same, k=-1), axis=1)
    return solutions[~duplicate]


def solve_ur5e_ik(X_BE: np.ndarray | RigidTransform, q6_reference: float = 0.0) -> np.ndarray:
    """Computes all closed-form inverse kinematics solutions of the UR5e.

    Solutions are ordered by shoulder branch, then wrist branch, then elbow
    branch; branches that cannot reach the pose are omitted, as are
    duplicates (e.g. both elbow branches of a fully stretched arm).

    At the wrist singularity (|sin(q5)| below ~1e-9) the joint 6 axis is
    parallel to the joint 2-4 axes and the arm has a one-parameter self-motion
    (q2, q3, q4 and q6 together), so the pose does not determine q6. q6 is
    then set to ``q6_reference`` and q2-q4 are solved for it, which keeps the
    result finite, continuous in the reference and exact in the pose. (Joint
    1 never becomes indeterminate on a UR: the wrist centre always lies at
    least d4 from the base axis; at exactly d4 the two shoulder branches
    merge.)

    Args:
        X_BE: Desired flange pose in the controller base frame (metres), as a
            4x4 homogeneous matrix or a ``pydrake.math.RigidTransform``.
        q6_reference: Value of q6 (rad) to use at the wrist singularity,
            typically the current q6 of the robot.

    Returns:
        Array of shape ``(k, 6)``, ``0 <= k <= 8``, joint angles in (-pi, pi]
        (rad). Shape ``(0, 6)`` if the pose is out of reach.

    Raises:
        ValueError: If ``X_BE`` is not a finite rigid 4x4 transform.
    """
    T = _as_pose_matrix(X_BE)
    R, p = T[:3, :3], T[:3, 3]
    dh = UR5E_DH

    # Joint 1: the wrist centre (origin of DH frame 5, d6 behind the flange)
    # lies exactly d4 along the joint 2 axis z1 = (sin q1, -cos q1, 0), i.e.
    # r sin(q1 - phi) = d4 in polar coordinates (r, phi) of the wrist centre.
    p5 = p - dh.d6 * R[:, 2]
    r = math.hypot(p5[0], p5[1])
    if r * (1.0 + _CLIP_TOL) < dh.d4:
        return np.zeros((0, 6))
    shoulder_angle, _ = _clipped_acos(np.array(dh.d4 / r))
    q1 = math.atan2(p5[1], p5[0]) + math.pi / 2 + np.array([1.0, -1.0]) * shoulder_angle

    # Joints 5 and 6: z1 expressed in the flange frame is
    # (sin q5 cos q6, -sin q5 sin q6, cos q5).
    s1, c1 = np.sin(q1), np.cos(q1)
    x_z1 = R[0, 0] * s1 - R[1, 0] * c1
    y_z1 = R[0, 1] * s1 - R[1, 1] * c1
    z_z1 = R[0, 2] * s1 - R[1, 2] * c1
    # Expand to the 4 (shoulder, wrist) combinations; the wrist sign picks the
    # sign of sin(q5).
    q1 = np.repeat(q1, 2)
    x_z1, y_z1, z_z1 = (np.repeat(v, 2) for v in (x_z1, y_z1, z_z1))
    wrist_sign = np.tile([1.0, -1.0], 2)
    # hypot (instead of sin(acos(cos q5))) keeps q5 and q6 consistent with
    # each other and needs no clipping.
    sin_q5_abs = np.hypot(x_z1, y_z1)
    wrist_singular = sin_q5_abs < _WRIST_SINGULAR_TOL
    q5 = np.arctan2(np.where(wrist_singular, 0.0, wrist_sign * sin_q5_abs), z_z1)
    q6 = np.where(
        wrist_singular,
        q6_reference,
        np.arctan2(-wrist_sign * y_z1, wrist_sign * x_z1),
    )

    # Joints 2-4: with joints 1, 5, 6 known, T14 = T01^-1 X_BE (T45 T56)^-1 is
    # a planar chain Rz(q2) Tx(a2) Rz(q3) Tx(a3) Rz(q4) (+ constant offsets).
    T14 = (
        _inverse_transforms(_dh_transforms(q1, 0))
        @ T
        @ _inverse_transforms(_dh_transforms(q5, 4) @ _dh_transforms(q6, 5))
    )
    px, py = T14[:, 0, 3], T14[:, 1, 3]
    q234 = np.arctan2(T14[:, 1, 0], T14[:, 0, 0])
    cos_q3 = (px**2 + py**2 - dh.a2**2 - dh.a3**2) / (2.0 * dh.a2 * dh.a3)
    elbow_angle, reachable = _clipped_acos(cos_q3)

    # Expand to all 8 combinations (elbow sign innermost).
    q1, q5, q6, px, py, q234, reachable = (
        np.repeat(v, 2) for v in (q1, q5, q6, px, py, q234, reachable)
    )
    q3 = np.tile([1.0, -1.0], 4) * np.repeat(elbow_angle, 2)
    q2 = np.arctan2(py, px) - np.arctan2(dh.a3 * np.sin(q3), dh.a2 + dh.a3 * np.cos(q3))
    q4 = q234 - q2 - q3

    solutions = np.stack([q1, q2, q3, q4, q5, q6], axis=1)[reachable]
    return _deduplicate(_wrap_angle(solutions))


def _as_joint_vector(value: ArrayLike, name: str) -> np.ndarray:
    """Converts to a float array of shape (6,), raising ValueError if not."""
    array = np.asarray(value, dtype=float)
    if array.shape != (6,):
        raise ValueError(f"{name} must have shape (6,), got {array.shape}")
    if np.any(np.isnan(array)):
        raise ValueError(f"{name} must not contain NaN, got {array}")
    return array


def closest_ik_solution(
    X_BE: np.ndarray | RigidTransform,
    q_reference: ArrayLike,
    joint_lower: ArrayLike | None = None,
    joint_upper: ArrayLike | None = None,
) -> np.ndarray | None:
    """Picks the IK solution nearest to a reference configuration.

    This is the shortest-distance rule: every solution of
    ``solve_ur5e_ik`` has each joint shifted by the multiple of 2*pi that
    brings it nearest to ``q_reference`` (so the result is continuous across
    the +-pi wrap and may lie outside (-pi, pi]), and the solution with the
    smallest Euclidean joint-space distance to ``q_reference`` is returned.
    If joint limits are given and the nearest copy of a joint is outside them,
    the nearest copy inside them is used; solutions with a joint that has no
    copy inside its limits are discarded. At the wrist singularity q6 is kept
    at ``q_reference[5]``.

    Args:
        X_BE: Desired flange pose in the controller base frame (metres), as a
            4x4 homogeneous matrix or a ``pydrake.math.RigidTransform``.
        q_reference: Reference joint angles (rad), shape ``(6,)``, usually the
            current or previously commanded configuration.
        joint_lower: Optional lower joint limits (rad), shape ``(6,)``.
        joint_upper: Optional upper joint limits (rad), shape ``(6,)``.

    Returns:
        The chosen joint angles (rad), shape ``(6,)``, or None if the pose is
        out of reach or no solution fits within the joint limits.

    Raises:
        ValueError: If ``X_BE`` is not a finite rigid 4x4 transform, or the
            reference or limits are not 6-vectors, or a lower limit exceeds
            the upper one.
    """
    q_ref = _as_joint_vector(q_reference, "q_reference")
    if not np.all(np.isfinite(q_ref)):
        raise ValueError(f"q_reference must be finite, got {q_ref}")
    lower = (
        np.full(6, -np.inf) if joint_lower is None else _as_joint_vector(joint_lower, "joint_lower")
    )
    upper = (
        np.full(6, np.inf) if joint_upper is None else _as_joint_vector(joint_upper, "joint_upper")
    )
    if np.any(lower > upper):
        raise ValueError(f"joint_lower must not exceed joint_upper, got {lower} > {upper}")

    solutions = solve_ur5e_ik(X_BE, q6_reference=q_ref[5])
    if len(solutions) == 0:
        return None

    # Nearest 2*pi copy of every joint to the reference.
    shifted = q_ref + _wrap_angle(solutions - q_ref)
    # If that copy violates a limit, the first copy inside the violated bound
    # is the nearest admissible one (later copies are further from q_ref).
    with np.errstate(invalid="ignore"):
        raised = shifted + _TWO_PI * np.ceil((lower - shifted) / _TWO_PI)
        lowered = shifted - _TWO_PI * np.ceil((shifted - upper) / _TWO_PI)
    shifted = np.where(shifted < lower, raised, np.where(shifted > upper, lowered, shifted))
    within_limits = np.all((shifted >= lower) & (shifted <= upper), axis=1)
    if not np.any(within_limits):
        return None

    distance = np.linalg.norm(shifted - q_ref, axis=1)
    distance[~within_limits] = np.inf
    return shifted[np.argmin(distance)].copy()
