"""TcpWorkspace: where a TCP target may go, the workspace box and the arm's reach together.

The guard's box alone holds poses the arm cannot reach (in front, the UR5e runs out of reach
at about y = 0.80 m at grasp height while the box goes on to 0.85 m). A target that leaves the
reach makes the IK hold the joints; a mapping that keeps integrating the hand past the reach
then needs as much hand motion back before the robot moves again (a dead zone), and a target
that re-enters elsewhere can land on another IK branch. So the mapping and the guard both
clamp their targets here: inside the box and where the arm reaches with a margin from its
singular configurations (a stretched elbow, the wrist over the base axis), so the IK can
always follow and the targets never leave what the arm can do.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from mirage_drake.core.kinematics import (
    UR5E_DH,
    _elbow_candidates,
    _shoulder_candidates,
    _wrist_candidates,
    solve_ur5e_ik,
)
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP

# Bisection steps when a move leaves the reach: the edge is found to 1/64 of the move (a
# tick's move is a few mm at most).
_BISECTION_STEPS = 6


def _planar_reach(q3: float) -> float:
    """Distance (m) from the shoulder axis to the wrist (frame 4) in the arm's plane at elbow
    angle q3: D^2 = a2^2 + a3^2 + 2 a2 a3 cos q3."""
    a2, a3 = UR5E_DH.a2, UR5E_DH.a3
    return math.sqrt(a2 * a2 + a3 * a3 + 2.0 * a2 * a3 * math.cos(q3))


class TcpWorkspace:
    """The TCP targets the teleoperation may command: in the box and within reach.

    Args:
        box: [x_min, x_max, y_min, y_max, z_min, z_max] of the TCP position (m, base frame).
        X_FT: The TCP in the flange frame (the gripper's pinch point).
        elbow_margin: rad; the elbow stays at least this far from straight (q3 = 0) and from
            folded (|q3| = pi). Near straight, a millimetre of TCP motion needs tenths of a
            radian at the elbow; 0.15 rad gives up about 2.5 mm of reach.
        shoulder_margin: m; the wrist centre stays this much farther from the base axis than
            the shoulder offset d4 (closer, the shoulder pan has to turn ever faster).
    """

    def __init__(self, box, *, X_FT: RigidTransform = X_FLANGE_TCP,
                 elbow_margin: float = 0.15, shoulder_margin: float = 0.01):
        box = np.asarray(box, dtype=float).reshape(3, 2)
        self._lower, self._upper = box[:, 0].copy(), box[:, 1].copy()
        self._bounds = tuple(zip(self._lower.tolist(), self._upper.tolist(), strict=True))
        self._X_TF = X_FT.inverse()
        # The wrist centre (d6 behind the flange along its z) in the TCP frame: p5 = p + R c.
        X_TF = self._X_TF
        self._wrist_in_tcp = (
            X_TF.translation() - UR5E_DH.d6 * X_TF.rotation().matrix()[:, 2]).tolist()
        self._R_TF = X_TF.rotation().matrix()  # The flange's orientation in the TCP frame.
        self._elbow_margin = elbow_margin
        self._min_wrist_radius = UR5E_DH.d4 + shoulder_margin
        self._max_planar = _planar_reach(elbow_margin)
        self._min_planar = _planar_reach(math.pi - elbow_margin)

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box's lower and upper corners (m)."""
        return self._lower.copy(), self._upper.copy()

    def ClipToBox(self, p) -> list[float]:
        """A TCP position (m) clipped to the box, as a list (NaN stays NaN).

        Scalar Python: for three numbers, numpy's per-call cost is most of the work, and this
        runs twice per control tick.
        """
        return [min(max(v, low), high) for v, (low, high) in zip(p, self._bounds, strict=True)]

    def InBox(self, p: np.ndarray) -> bool:
        """Whether a TCP position lies in the box."""
        return bool(np.all(p >= self._lower) and np.all(p <= self._upper))

    def IsReachable(self, X_RT: RigidTransform) -> bool:
        """Whether the arm reaches the TCP pose X_RT with the margins (the box is not checked)."""
        dh = UR5E_DH
        # Scalar Python from the pose's entries (numpy's per-call cost would be most of it).
        (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = (
            X_RT.GetAsMatrix34().tolist())
        cx, cy, cz = self._wrist_in_tcp
        p5x = px + (r00 * cx + r01 * cy + r02 * cz)
        p5y = py + (r10 * cx + r11 * cy + r12 * cz)
        p5z = pz + (r20 * cx + r21 * cy + r22 * cz)
        if not math.hypot(p5x, p5y) >= self._min_wrist_radius:  # NaN fails too.
            return False
        # Sufficient and cheap: frame 4 lies within d5 of the wrist centre and d4 off the
        # arm's plane, which bounds its planar distance D from the shoulder on both sides.
        length = math.sqrt(p5x * p5x + p5y * p5y + (p5z - dh.d1) ** 2)
        inner = (length - dh.d5) ** 2 - dh.d4 * dh.d4
        if length + dh.d5 <= self._max_planar and inner >= self._min_planar ** 2:
            return True
        # Near the edge: does some IK solution keep the elbow inside its margins? The solver's
        # own stages, without building the solution set.
        R = (X_RT.rotation().matrix() @ self._R_TF).tolist()
        p = [p5x + dh.d6 * R[0][2], p5y + dh.d6 * R[1][2], p5z + dh.d6 * R[2][2]]  # Flange.
        p5, shoulders = _shoulder_candidates(R, p)
        for q1 in shoulders:
            for q5, q6 in _wrist_candidates(R, p5, q1, 0.0):
                for _, q3, _ in _elbow_candidates(R, p5, q1, q5, q6):
                    if self._elbow_margin <= abs(q3) <= math.pi - self._elbow_margin:
                        return True
        return False

    def Contains(self, X_RT: RigidTransform) -> bool:
        """Whether X_RT is a pose the teleoperation may command: in the box and reachable."""
        return self.InBox(X_RT.translation()) and self.IsReachable(X_RT)

    def Clamp(self, X_from: RigidTransform, X_to: RigidTransform) -> tuple[RigidTransform, bool]:
        """The pose to command for a move from ``X_from`` (a commanded pose) toward ``X_to``,
        and whether the workspace changed it.

        The position is clipped to the box; if the arm cannot reach the result, the move stops
        where it leaves the reach and the rest of it slides along the edge axis by axis, so a
        hand pushing past the reach moves the target along the edge and any motion back moves
        it at once. From a pose that is itself out of reach (an arm started stretched), any
        move the IK can solve is allowed, so the arm can come back into the workspace.
        """
        p_in = X_to.translation().tolist()
        p_to = self.ClipToBox(p_in)
        clipped = p_to != p_in  # NaN is never equal: a non-finite target counts as clipped.
        X_goal = RigidTransform(X_to.rotation(), np.array(p_to)) if clipped else X_to
        if self.IsReachable(X_goal):
            return X_goal, clipped
        if not self.IsReachable(X_from):
            solvable = len(solve_ur5e_ik(X_goal @ self._X_TF)) > 0
            return (X_goal, clipped) if solvable else (X_from, True)
        X_edge = self._Farthest(X_from, X_goal)
        # Slide along the edge: each axis of what is left of the move, where it stays reachable.
        for axis in range(3):
            p_slide = X_edge.translation().copy()
            if p_slide[axis] != p_to[axis]:
                p_slide[axis] = p_to[axis]
                X_slide = RigidTransform(X_edge.rotation(), p_slide)
                if self.IsReachable(X_slide):
                    X_edge = X_slide
        return X_edge, True

    def _Farthest(self, X_from: RigidTransform, X_to: RigidTransform) -> RigidTransform:
        """The reachable pose farthest along the straight move from X_from (reachable) to X_to."""
        if self.IsReachable(X_to):
            return X_to
        p_a, p_b = X_from.translation(), X_to.translation()
        q_a, q_b = X_from.rotation().ToQuaternion(), X_to.rotation().ToQuaternion()
        same_rotation = np.array_equal(X_from.rotation().matrix(), X_to.rotation().matrix())
        low, high, best = 0.0, 1.0, X_from
        for _ in range(_BISECTION_STEPS):
            s = 0.5 * (low + high)
            R = X_from.rotation() if same_rotation else RotationMatrix(q_a.slerp(s, q_b))
            X = RigidTransform(R, p_a + s * (p_b - p_a))
            if self.IsReachable(X):
                low, best = s, X
            else:
                high = s
        return best

