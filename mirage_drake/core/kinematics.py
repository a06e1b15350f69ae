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

from mirage_drake.core.poses import _pose_entries

__all__ = [
    "UR5E_DH",
    "UR5eDHParameters",
    "ClosestIkSolver",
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

# Solutions whose wrapped joint angles all agree to this are merged (rad).
_DUPLICATE_TOL = 1e-9
# Two wrapped angles whose difference lies strictly between these bounds
# differ modulo 2*pi by more than _DUPLICATE_TOL; the 1e-12 margins exceed the
# rounding of the exact modulo test by far.
_DUPLICATE_LOW = _DUPLICATE_TOL + 1e-12
_DUPLICATE_HIGH = 2.0 * math.pi - _DUPLICATE_TOL - 1e-12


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

# (cos alpha_i, sin alpha_i) of each joint, exact for the UR's 0 and +-pi/2 twists.
_DH_TWISTS = tuple((round(math.cos(alpha), 15), round(math.sin(alpha), 15))
                   for alpha in UR5E_DH.alpha)


def _wrap(angle: float) -> float:
    """Wraps an angle (rad) to the interval (-pi, pi].

    Python's float ``%`` takes the sign of the divisor exactly like ``np.mod``,
    so this matches the array formula ``pi - mod(pi - angle, 2 pi)`` bit for bit.
    """
    return math.pi - (math.pi - angle) % _TWO_PI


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
    if q.ndim == 1:
        return _forward_kinematics_one(q.tolist())
    X = _dh_transforms(q[..., 0], 0)
    for joint in range(1, 6):
        X = X @ _dh_transforms(q[..., joint], joint)
    return X


def _forward_kinematics_one(q: list[float]) -> np.ndarray:
    """``ur5e_forward_kinematics`` of one configuration, in scalar math (the 500 Hz path).

    Each joint right-multiplies the pose (R, p) by Rz(q) Tz(d) Tx(a) Rx(alpha):
    p += R (a cos q, a sin q, d), then R = R Rz(q) Rx(alpha).
    """
    dh = UR5E_DH
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    for angle, d, a, (ca, sa) in zip(q, dh.d, dh.a, _DH_TWISTS, strict=True):
        ct, st = math.cos(angle), math.sin(angle)
        ax, ay = a * ct, a * st
        px += r00 * ax + r01 * ay + r02 * d
        py += r10 * ax + r11 * ay + r12 * d
        pz += r20 * ax + r21 * ay + r22 * d
        # R Rz(q): columns (c x + s y, -s x + c y, z); then Rx(alpha) on the last two.
        x0, x1, x2 = r00 * ct + r01 * st, r10 * ct + r11 * st, r20 * ct + r21 * st
        y0, y1, y2 = r01 * ct - r00 * st, r11 * ct - r10 * st, r21 * ct - r20 * st
        r00, r10, r20 = x0, x1, x2
        r01, r11, r21 = y0 * ca + r02 * sa, y1 * ca + r12 * sa, y2 * ca + r22 * sa
        r02, r12, r22 = r02 * ca - y0 * sa, r12 * ca - y1 * sa, r22 * ca - y2 * sa
    return np.array([[r00, r01, r02, px], [r10, r11, r12, py], [r20, r21, r22, pz],
                     [0.0, 0.0, 0.0, 1.0]])


def _equals_earlier(candidate: list[float], earlier: list[list[float]]) -> bool:
    """True if ``candidate`` agrees with some earlier solution modulo 2*pi.

    Args:
        candidate: Joint angles wrapped to (-pi, pi] (rad).
        earlier: Earlier candidates, wrapped the same way.

    Returns:
        Whether every joint of ``candidate`` is within ``_DUPLICATE_TOL`` of the
        same joint of one of ``earlier``, modulo 2*pi.
    """
    c0, c2, c4 = candidate[0], candidate[2], candidate[4]
    for other in earlier:
        # Wrapped angles differ by less than 2*pi, so a difference well inside
        # (tol, 2*pi - tol) means different modulo 2*pi. Joints 1, 3 and 5 tell
        # the shoulder, elbow and wrist branches apart, so this cheap test
        # settles almost every pair without the modulo below.
        if (
            _DUPLICATE_LOW < abs(c0 - other[0]) < _DUPLICATE_HIGH
            or _DUPLICATE_LOW < abs(c4 - other[4]) < _DUPLICATE_HIGH
            or _DUPLICATE_LOW < abs(c2 - other[2]) < _DUPLICATE_HIGH
        ):
            continue
        if all(abs(_wrap(x - y)) <= _DUPLICATE_TOL for x, y in zip(candidate, other, strict=True)):
            return True
    return False


def _singular_wrist_q6(R: list[list[float]], p5x: float, p5y: float, p5z: float,
                       s1: float, c1: float, q6_reference: float) -> float | None:
    """q6 at the wrist singularity: the reference if the arm can reach the pose with it,
    otherwise the nearest q6 that it can (None if none can).

    With sin(q5) = 0 the flange pose fixes only q2 + q3 + q4 + q6; q6 moves frame 4's origin
    on a circle of radius d5 in the arm's plane, p4 = p5 + d5 (sin q6 x6 + cos q6 y6), so its
    squared distance from the shoulder is D^2 = |P0|^2 + d5^2 + 2 d5 rho cos(q6 - psi) (P0:
    the wrist centre in the plane; x6, y6 lie in the plane, orthonormal). The planar two-link
    chain reaches D only within [|a2| - |a3|, |a2| + |a3|]: near a stretched or folded elbow
    the reference q6 may put D outside it although other values of q6 reach the pose. The
    nearest admissible q6 then lies on the boundary of that arc.
    """
    dh = UR5E_DH
    (r00, r01, _), (r10, r11, _), (r20, r21, _) = R
    p0x, p0y = c1 * p5x + s1 * p5y, p5z - dh.d1
    # Plane components (along x1 = (c1, s1, 0) and y1 = z) of the flange's x and y axes.
    alpha = p0x * (c1 * r00 + s1 * r10) + p0y * r20
    beta = p0x * (c1 * r01 + s1 * r11) + p0y * r21
    rho = math.hypot(alpha, beta)
    base = p0x * p0x + p0y * p0y + dh.d5 * dh.d5
    d_min, d_max = abs(dh.a2) - abs(dh.a3), abs(dh.a2) + abs(dh.a3)
    d_min, d_max = min(abs(d_min), d_max), max(abs(d_min), d_max)

    def reachable(q6: float) -> bool:
        d_squared = base + 2.0 * dh.d5 * (math.sin(q6) * alpha + math.cos(q6) * beta)
        return d_min * d_min * (1.0 - _CLIP_TOL) <= d_squared <= d_max * d_max * (1.0 + _CLIP_TOL)

    if reachable(q6_reference):
        return q6_reference
    if rho < 1e-12:  # D does not depend on q6: no q6 helps.
        return None
    psi = math.atan2(alpha, beta)
    candidates = []
    for bound in (d_min, d_max):
        u = (bound * bound - base) / (2.0 * dh.d5 * rho)
        if -1.0 <= u <= 1.0:
            half_width = math.acos(u)
            candidates += [psi + half_width, psi - half_width]
    candidates = [q6_reference + _wrap(q6 - q6_reference) for q6 in candidates]
    candidates = [q6 for q6 in candidates if reachable(q6)]
    if not candidates:
        return None
    return min(candidates, key=lambda q6: abs(q6 - q6_reference))


def _shoulder_candidates(R: list[list[float]], p: list[float]):
    """Joint 1 of the IK: the wrist centre and the (up to 2) shoulder angles.

    The wrist centre (origin of DH frame 5, d6 behind the flange) lies exactly d4 along the
    joint 2 axis z1 = (sin q1, -cos q1, 0), i.e. r sin(q1 - phi) = d4 in polar coordinates
    (r, phi) of the wrist centre.

    Returns:
        ``(p5, q1s)``: the wrist centre (3 floats) and the shoulder angles (rad, unwrapped);
        no angles if the pose is out of reach.
    """
    px, py, pz = p
    d6 = UR5E_DH.d6
    p5 = (px - d6 * R[0][2], py - d6 * R[1][2], pz - d6 * R[2][2])
    r = math.hypot(p5[0], p5[1])
    if r * (1.0 + _CLIP_TOL) < UR5E_DH.d4:
        return p5, ()
    shoulder_angle = math.acos(min(UR5E_DH.d4 / r, 1.0))
    phi = math.atan2(p5[1], p5[0]) + math.pi / 2
    return p5, (phi + shoulder_angle, phi - shoulder_angle)


def _wrist_candidates(R: list[list[float]], p5, q1: float, q6_reference: float):
    """Joints 5 and 6 for one shoulder angle: ``[(q5, q6), ...]`` for the two wrist signs.

    z1 expressed in the flange frame is (sin q5 cos q6, -sin q5 sin q6, cos q5); the wrist
    sign picks the sign of sin(q5). At the wrist singularity q6 comes from the reference (see
    ``_singular_wrist_q6``); a non-finite reference then drops the branch like an unreachable
    one.
    """
    (r00, r01, r02), (r10, r11, r12), _ = R
    s1, c1 = math.sin(q1), math.cos(q1)
    x_z1 = r00 * s1 - r10 * c1
    y_z1 = r01 * s1 - r11 * c1
    z_z1 = r02 * s1 - r12 * c1
    # hypot (instead of sin(acos(cos q5))) keeps q5 and q6 consistent with each other and
    # needs no clipping.
    sin_q5_abs = math.hypot(x_z1, y_z1)
    if sin_q5_abs < _WRIST_SINGULAR_TOL:
        if not math.isfinite(q6_reference):
            return []
        q6 = _singular_wrist_q6(R, p5[0], p5[1], p5[2], s1, c1, q6_reference)
        if q6 is None:
            return []
        return [(math.atan2(0.0, z_z1), q6)]  # Both wrist signs give this one solution.
    return [(math.atan2(sign * sin_q5_abs, z_z1), math.atan2(-sign * y_z1, sign * x_z1))
            for sign in (1.0, -1.0)]


def _elbow_candidates(R: list[list[float]], p5, q1: float, q5: float, q6: float):
    """Joints 2-4 for known joints 1, 5, 6: ``[(q2, q3, q4), ...]`` for the two elbows.

    With joints 1, 5, 6 known, T14 = T01^-1 X_BE T46^-1 is a planar chain Rz(q2) Tx(a2)
    Rz(q3) Tx(a3) Rz(q4) (+ constant offsets). Written out with x6, y6, z6 the columns of R:
    frame 4's origin is p5 + d5 (s6 x6 + c6 y6) and its x axis is c5 (c6 x6 - s6 y6) - s5 z6;
    T01^-1 then takes the components along x1 = (c1, s1, 0) and y1 = (0, 0, 1), minus d1
    along y1.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    dh = UR5E_DH
    a2, a3, d5 = dh.a2, dh.a3, dh.d5
    s1, c1 = math.sin(q1), math.cos(q1)
    s5, c5 = math.sin(q5), math.cos(q5)
    s6, c6 = math.sin(q6), math.cos(q6)
    p4x = p5[0] + d5 * (s6 * r00 + c6 * r01)
    p4y = p5[1] + d5 * (s6 * r10 + c6 * r11)
    p4z = p5[2] + d5 * (s6 * r20 + c6 * r21)
    x4x = c5 * (c6 * r00 - s6 * r01) - s5 * r02
    x4y = c5 * (c6 * r10 - s6 * r11) - s5 * r12
    x4z = c5 * (c6 * r20 - s6 * r21) - s5 * r22
    planar_x = c1 * p4x + s1 * p4y
    planar_y = p4z - dh.d1
    q234 = math.atan2(x4z, c1 * x4x + s1 * x4y)
    # Products, not ``**``: float ``**`` raises OverflowError on huge (unreachable) poses,
    # whereas * gives inf and the check rejects it.
    cos_q3 = (planar_x * planar_x + planar_y * planar_y - (a2 * a2 + a3 * a3)) / (2.0 * a2 * a3)
    # Written so that NaN is rejected too.
    if not abs(cos_q3) <= 1.0 + _CLIP_TOL:
        return []
    elbow_angle = math.acos(max(-1.0, min(cos_q3, 1.0)))
    # sin is odd and cos even, so the elbow-down branch reuses these.
    a3_s3 = a3 * math.sin(elbow_angle)
    a2_a3_c3 = a2 + a3 * math.cos(elbow_angle)
    planar_angle = math.atan2(planar_y, planar_x)
    elbows = []
    for q3, a3_sin_q3 in ((elbow_angle, a3_s3), (-elbow_angle, -a3_s3)):
        q2 = planar_angle - math.atan2(a3_sin_q3, a2_a3_c3)
        elbows.append((q2, q3, q234 - q2 - q3))
    return elbows


def _solve(R: list[list[float]], p: list[float], q6_reference: float) -> list[list[float]]:
    """Closed-form IK on float inputs; see ``solve_ur5e_ik``.

    Args:
        R: Flange rotation in SO(3), as 3 rows of 3 floats.
        p: Flange position (m), 3 floats.
        q6_reference: q6 (rad) to use at the wrist singularity.

    Returns:
        Up to 8 deduplicated solutions, each a list of 6 joint angles wrapped
        to (-pi, pi] (rad), in ``solve_ur5e_ik``'s order.
    """
    p5, shoulders = _shoulder_candidates(R, p)
    candidates = []  # every reachable candidate, for deduplication
    solutions = []  # the candidates kept
    for q1 in shoulders:
        for q5, q6 in _wrist_candidates(R, p5, q1, q6_reference):
            for q2, q3, q4 in _elbow_candidates(R, p5, q1, q5, q6):
                candidate = [_wrap(q1), _wrap(q2), _wrap(q3), _wrap(q4), _wrap(q5), _wrap(q6)]
                # Keep a candidate unless it equals an earlier one (e.g. both elbow branches
                # of a fully stretched arm); dropped candidates still count as earlier ones.
                if not _equals_earlier(candidate, candidates):
                    solutions.append(candidate)
                candidates.append(candidate)
    return solutions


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
    R, p = _pose_entries(X_BE)
    solutions = _solve(R, p, float(q6_reference))
    return np.array(solutions, dtype=float).reshape(-1, 6)


def _as_joint_list(value: ArrayLike, name: str) -> list[float]:
    """Converts a 6-vector to 6 floats, raising ValueError if it is not one."""
    array = np.asarray(value, dtype=float)
    if array.shape != (6,):
        raise ValueError(f"{name} must have shape (6,), got {array.shape}")
    values = array.tolist()
    v0, v1, v2, v3, v4, v5 = values
    if v0 != v0 or v1 != v1 or v2 != v2 or v3 != v3 or v4 != v4 or v5 != v5:  # NaN only.
        raise ValueError(f"{name} must not contain NaN, got {array}")
    return values


def _ceil(x: float) -> float:
    """``math.ceil`` that passes +-inf through like ``np.ceil``."""
    return float(math.ceil(x)) if math.isfinite(x) else x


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
    if joint_lower is None and joint_upper is None:
        return _UNLIMITED_SOLVER.Solve(X_BE, q_reference)
    return ClosestIkSolver(joint_lower, joint_upper).Solve(X_BE, q_reference)


class ClosestIkSolver:
    """``closest_ik_solution`` with its joint limits checked once (the 500 Hz path).

    Args:
        joint_lower, joint_upper: Optional joint limits (rad), shape ``(6,)``.

    Raises:
        ValueError: If the limits are not 6-vectors or a lower limit exceeds the upper one.
    """

    __slots__ = ("_lower", "_upper")

    def __init__(self, joint_lower: ArrayLike | None = None,
                 joint_upper: ArrayLike | None = None):
        lower = ([-math.inf] * 6 if joint_lower is None
                 else _as_joint_list(joint_lower, "joint_lower"))
        upper = ([math.inf] * 6 if joint_upper is None
                 else _as_joint_list(joint_upper, "joint_upper"))
        if any(lo > hi for lo, hi in zip(lower, upper, strict=True)):
            raise ValueError(f"joint_lower must not exceed joint_upper, got {np.array(lower)} "
                             f"> {np.array(upper)}")
        self._lower, self._upper = lower, upper

    def Solve(self, X_BE: np.ndarray | RigidTransform,
              q_reference: ArrayLike) -> np.ndarray | None:
        """The solution nearest ``q_reference`` (see ``closest_ik_solution``), or None."""
        best = self.SolveList(X_BE, _as_joint_list(q_reference, "q_reference"))
        return None if best is None else np.array(best)

    def SolveList(self, X_BE: np.ndarray | RigidTransform,
                  q_ref: list[float]) -> list[float] | None:
        """``Solve`` with the reference and the solution as lists of six floats (the 500 Hz
        path, which keeps its joints as floats)."""
        if not math.isfinite(sum(q_ref)):  # NaN or an infinite joint.
            raise ValueError(f"q_reference must be finite, got {np.array(q_ref)}")
        R, p = _pose_entries(X_BE)
        lower, upper = self._lower, self._upper
        pi, two_pi = math.pi, _TWO_PI

        def shifted(q, i):
            """The copy of joint i's angle q nearest the reference within the limits, and the
            squared distance to it (None if no copy fits)."""
            q_r = q_ref[i]
            # Nearest 2*pi copy of the joint to the reference (``_wrap`` inlined).
            s = q_r + (pi - (pi - (q - q_r)) % two_pi)
            # If that copy violates a limit, the first copy inside the violated bound is the
            # nearest admissible one (later copies are further).
            lo, hi = lower[i], upper[i]
            if s < lo:
                s += two_pi * _ceil((lo - s) / two_pi)
                if s > hi:
                    return None  # No copy of this joint fits its limits.
            elif s > hi:
                s -= two_pi * _ceil((s - hi) / two_pi)
                if s < lo:
                    return None
            return s, (s - q_r) * (s - q_r)

        # Branch and bound over the solution tree (shoulder, then wrist, then elbow): the
        # squared distance of the joints fixed so far bounds every solution below them, so a
        # branch that already costs more than the best whole solution is never solved. The
        # reference's own branch usually comes first and the others (a half turn away) are
        # cut: about a quarter of the tree is solved, and the result is the argmin of all.
        best, best_squared = None, math.inf
        p5, shoulders = _shoulder_candidates(R, p)
        ordered = []
        for q1 in shoulders:
            j1 = shifted(q1, 0)
            if j1 is not None:
                ordered.append((j1[1], q1, j1[0]))
        ordered.sort()
        for cost1, q1, s1 in ordered:
            if cost1 >= best_squared:
                break
            wrists = []
            for q5, q6 in _wrist_candidates(R, p5, q1, q_ref[5]):
                j5, j6 = shifted(q5, 4), shifted(q6, 5)
                if j5 is not None and j6 is not None:
                    wrists.append((cost1 + j5[1] + j6[1], q5, q6, j5[0], j6[0]))
            wrists.sort()
            for cost156, q5, q6, s5, s6 in wrists:
                if cost156 >= best_squared:
                    break
                for q2, q3, q4 in _elbow_candidates(R, p5, q1, q5, q6):
                    j2, j3, j4 = shifted(q2, 1), shifted(q3, 2), shifted(q4, 3)
                    if j2 is None or j3 is None or j4 is None:
                        continue
                    cost = cost156 + j2[1] + j3[1] + j4[1]
                    if cost < best_squared:
                        best, best_squared = [s1, j2[0], j3[0], j4[0], s5, s6], cost
        return best


_UNLIMITED_SOLVER = ClosestIkSolver()  # closest_ik_solution without limits checks nothing twice.
