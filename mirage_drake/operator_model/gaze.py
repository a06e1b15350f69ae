"""Head orientation and binocular gaze geometry (pure numpy).

Works in any frame given its "up" vector; the simulated operator uses the headset frame {H}
(Unity: x right, y up, z forward). A head orientation is the matrix whose columns are the head's
right, up and forward axes: for Unity's identity pose that is the identity, and the columns
satisfy right = up x forward algebraically, so the matrix is a proper rotation (det +1) in
either handedness.
"""

from __future__ import annotations

import numpy as np

from mirage_drake.operator_model.vector3 import Cross3


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError("A direction of zero length.")
    return v / n


def LookAtRotation(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Columns [right, up, forward] of a head looking along ``forward`` with ``up`` upward."""
    f = _unit(forward)
    right = _unit(Cross3(up, f))
    return np.column_stack([right, Cross3(f, right), f])


def QuaternionFromRotationMatrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a proper rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q) / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def PerturbDirection(direction: np.ndarray, angles: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``direction`` turned by small angles (rad): ``angles[0]`` sideways (toward up x
    direction) and ``angles[1]`` in the vertical plane through ``direction``."""
    d = _unit(direction)
    horizontal = Cross3(up, d)
    if np.linalg.norm(horizontal) < 1e-9:
        horizontal = Cross3([1.0, 0.0, 0.0], d)
    horizontal = _unit(horizontal)
    vertical = Cross3(d, horizontal)
    return _unit(d + np.tan(angles[0]) * horizontal + np.tan(angles[1]) * vertical)


def EyeRays(
    head_position: np.ndarray,
    head_right: np.ndarray,
    ipd: float,
    fixation: np.ndarray,
    up: np.ndarray,
    left_angles: np.ndarray | None = None,
    right_angles: np.ndarray | None = None,
) -> tuple[np.ndarray, ...]:
    """Both eyes fixating ``fixation``, each off by its own small angles (rad, see
    ``PerturbDirection``).

    Returns:
        (left origin, left direction, right origin, right direction); the eyes sit at the head
        position -+ ipd/2 along the head's right axis.
    """
    head_position = np.asarray(head_position, dtype=float)
    half = 0.5 * ipd * _unit(head_right)
    zero = np.zeros(2)
    left, right = head_position - half, head_position + half
    d_left = PerturbDirection(
        np.asarray(fixation) - left, zero if left_angles is None else left_angles, up
    )
    d_right = PerturbDirection(
        np.asarray(fixation) - right, zero if right_angles is None else right_angles, up
    )
    return left, d_left, right, d_right


def ClosestApproach(
    o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray
) -> tuple[np.ndarray, float]:
    """The midpoint of the shortest segment between two lines and its length (m): the
    vergence point of two gaze rays. Parallel lines give the midpoint of the origins."""
    o1, d1, o2, d2 = (np.asarray(v, dtype=float) for v in (o1, d1, o2, d2))
    w = o1 - o2
    a, b, c = d1 @ d1, d1 @ d2, d2 @ d2
    d, e = d1 @ w, d2 @ w
    denominator = a * c - b * b
    if denominator < 1e-14:
        return 0.5 * (o1 + o2), float(np.linalg.norm(Cross3(w, d1)) / np.sqrt(a))
    s = (b * e - c * d) / denominator
    t = (a * e - b * d) / denominator
    p1, p2 = o1 + s * d1, o2 + t * d2
    return 0.5 * (p1 + p2), float(np.linalg.norm(p1 - p2))


def VergenceDepthError(distance: float, vergence_error_rad: float, ipd: float) -> float:
    """Depth error (m) of a vergence point at ``distance`` for a vergence-angle error:
    about z^2 * dtheta / IPD (small angles)."""
    return distance**2 * vergence_error_rad / ipd
