"""The poses the UR5e kinematics (``core/kinematics.py``) accept, checked: a 4x4 homogeneous
matrix or a ``pydrake.math.RigidTransform`` that is finite and rigid (bottom row [0, 0, 0, 1],
rotation orthonormal with det > 0, to ``_RIGID_TOL``), read into Python floats (the solver's
scalar math) and snapped onto SO(3) when it is only nearly orthonormal. ``_pose_entries`` has a
fast path for the already exact poses of the 500 Hz loop; ``is_rigid_pose`` asks the same
question without raising, for the Systems that hold a target when a pose is not one.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform

__all__ = ["is_rigid_pose"]

# Tolerance on the orthonormality of the input rotation (max abs entry of
# R^T R - I) and on the bottom row of the homogeneous matrix.
_RIGID_TOL = 1e-6

# Rotations closer than this to orthonormal (same measure) are used as given;
# only worse ones are snapped onto SO(3) with an SVD. Poses from FK or from a
# RigidTransform are orthonormal to ~1e-15, so the 500 Hz path skips the SVD.
_SNAP_TOL = 1e-12


def _pose_entries(X_BE: np.ndarray | RigidTransform) -> tuple[list[list[float]], list[float]]:
    """``_checked_pose_entries``, with a fast path for what the 500 Hz loop sends.

    A float64 4x4 pose (or a RigidTransform) whose bottom row is exactly [0, 0, 0, 1], whose
    translation is finite and whose rotation is orthonormal to ``_SNAP_TOL`` with det > 0 is
    used as it is (every comparison fails on NaN, so nothing non-finite passes); anything else
    goes through the full checks, which say what is wrong.
    """
    T = X_BE.GetAsMatrix4() if isinstance(X_BE, RigidTransform) else X_BE
    if isinstance(T, np.ndarray) and T.dtype == np.float64 and T.shape == (4, 4):
        (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), bottom = T.tolist()
        if (bottom == [0.0, 0.0, 0.0, 1.0] and math.isfinite(px) and math.isfinite(py)
                and math.isfinite(pz)):
            tol = _SNAP_TOL
            if (abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0) <= tol
                    and abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0) <= tol
                    and abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0) <= tol
                    and abs(r00 * r01 + r10 * r11 + r20 * r21) <= tol
                    and abs(r00 * r02 + r10 * r12 + r20 * r22) <= tol
                    and abs(r01 * r02 + r11 * r12 + r21 * r22) <= tol
                    and r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20)
                    + r02 * (r10 * r21 - r11 * r20) > 0.0):
                return [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]], [px, py, pz]
    return _checked_pose_entries(X_BE)


def _checked_pose_entries(
    X_BE: np.ndarray | RigidTransform,
) -> tuple[list[list[float]], list[float]]:
    """Validates a pose and returns its rotation and translation as floats.

    The solver works on Python floats: for one pose, scalar ``math`` calls are
    several times cheaper than numpy operations on tiny arrays.

    Args:
        X_BE: Pose as a 4x4 homogeneous matrix or a ``RigidTransform``.

    Returns:
        ``(R, p)``: the rotation as 3 rows of 3 floats, in SO(3) (snapped onto
        it if it is more than ``_SNAP_TOL`` from orthonormal), and the
        translation as 3 floats (m).

    Raises:
        ValueError: If ``X_BE`` is not a 4x4 array or RigidTransform, has
            non-finite entries, or is not a rigid transform.
    """
    if isinstance(X_BE, RigidTransform):
        T = X_BE.GetAsMatrix4()
    elif isinstance(X_BE, np.ndarray):
        # A float64 input is only read, never written, so it needs no copy.
        if X_BE.dtype == np.float64:
            T = X_BE
        else:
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
    row0, row1, row2, row3 = T.tolist()
    if not all(map(math.isfinite, row0 + row1 + row2 + row3)):
        raise ValueError(f"X_BE must be finite (no NaN/inf), got\n{T}")
    b0, b1, b2, b3 = row3
    if max(abs(b0), abs(b1), abs(b2), abs(b3 - 1.0)) > _RIGID_TOL:
        raise ValueError(f"X_BE bottom row must be [0, 0, 0, 1], got {T[3]}")

    r00, r01, r02, px = row0
    r10, r11, r12, py = row1
    r20, r21, r22, pz = row2
    # Entries of the symmetric R^T R - I: column dot products.
    orthonormality_error = max(
        abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0),
        abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0),
        abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0),
        abs(r00 * r01 + r10 * r11 + r20 * r21),
        abs(r00 * r02 + r10 * r12 + r20 * r22),
        abs(r01 * r02 + r11 * r12 + r21 * r22),
    )
    if orthonormality_error > _RIGID_TOL:
        raise ValueError(
            "X_BE rotation is not orthonormal (max |R^T R - I| = "
            f"{orthonormality_error:.3g} > {_RIGID_TOL:g}); X_BE must be rigid"
        )
    # Nearly orthonormal here, so det is close to +-1 and its sign is reliable.
    det = (
        r00 * (r11 * r22 - r12 * r21)
        - r01 * (r10 * r22 - r12 * r20)
        + r02 * (r10 * r21 - r11 * r20)
    )
    if det < 0.0:
        raise ValueError("X_BE rotation is a reflection (det < 0), not rigid")
    R = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]
    if orthonormality_error > _SNAP_TOL:
        # Snap onto SO(3) so that all branches of the solver see one
        # consistent rotation.
        U, _, Vt = np.linalg.svd(np.array(R))
        R = (U @ Vt).tolist()
    return R, [px, py, pz]


def is_rigid_pose(X: np.ndarray | RigidTransform) -> bool:
    """Whether ``X`` is a finite rigid transform (what the solver accepts), without raising."""
    try:
        _pose_entries(X)
    except ValueError:
        return False
    return True
