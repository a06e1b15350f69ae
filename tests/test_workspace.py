"""TcpWorkspace: the box and the arm's reach the mapping and the guard clamp to."""

import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from mirage_drake.core.kinematics import UR5E_DH, solve_ur5e_ik
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.models.workspace import TcpWorkspace

BOX = [-0.55, 0.55, 0.15, 0.85, 0.005, 0.65]
VERTICAL = RotationMatrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))


def _reachable_by_ik(X_RT, elbow_margin=0.15, shoulder_margin=0.01):
    """The definition, the slow way: an IK solution with the elbow inside its margins and the
    wrist centre clear of the base axis."""
    X_RF = X_RT @ X_FLANGE_TCP.inverse()
    M = X_RF.GetAsMatrix4()
    p5 = M[:3, 3] - UR5E_DH.d6 * M[:3, 2]
    if math.hypot(p5[0], p5[1]) < UR5E_DH.d4 + shoulder_margin:
        return False
    q3 = np.abs(solve_ur5e_ik(M)[:, 2])
    return bool(np.any((q3 >= elbow_margin) & (q3 <= math.pi - elbow_margin)))


def test_reachability_agrees_with_the_ik_on_random_poses():
    """The cheap test for poses well inside the reach never disagrees with the IK."""
    workspace = TcpWorkspace(BOX)
    rng = np.random.default_rng(12)
    for _ in range(3000):
        X = RigidTransform(RotationMatrix(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3))),
                           rng.uniform(-1.0, 1.0, 3))
        assert workspace.IsReachable(X) == _reachable_by_ik(X), X.translation()


def test_the_reach_ends_inside_the_box_in_front_at_the_home_height():
    """At the home height (z = 0.33 m) the arm reaches about y = 0.81 m in front, not the
    box's 0.85 m; near the table it reaches the box edge."""
    workspace = TcpWorkspace(BOX)
    assert workspace.Contains(RigidTransform(VERTICAL, [0.0, 0.80, 0.33]))
    assert not workspace.Contains(RigidTransform(VERTICAL, [0.0, 0.82, 0.33]))
    assert workspace.Contains(RigidTransform(VERTICAL, [0.0, 0.85, 0.05]))
    assert not workspace.Contains(RigidTransform(VERTICAL, [0.0, 0.90, 0.05]))  # Out of the box.


def test_clamp_stops_at_the_edge_and_slides_along_it():
    """A move out of reach stops inside it; what is left slides along the edge where it can
    (sideways here), and a move that stays inside is untouched."""
    workspace = TcpWorkspace(BOX)
    X_from = RigidTransform(VERTICAL, [0.0, 0.80, 0.33])
    X_to = RigidTransform(VERTICAL, [0.02, 0.84, 0.33])
    X, changed = workspace.Clamp(X_from, X_to)
    assert changed and workspace.Contains(X)
    assert X.translation()[0] == 0.02  # The sideways part went through.
    assert 0.80 <= X.translation()[1] < 0.81
    X_inside = RigidTransform(VERTICAL, [0.01, 0.70, 0.30])
    X, changed = workspace.Clamp(X_from, X_inside)
    assert not changed and X is X_inside


def test_from_an_unreachable_start_any_solvable_move_is_allowed():
    """An arm started stretched (outside the margins) can move back in."""
    workspace = TcpWorkspace(BOX, elbow_margin=0.15)
    X_far = RigidTransform(VERTICAL, [0.0, 0.81, 0.33])  # Solvable, inside the elbow margin.
    assert not workspace.IsReachable(X_far)
    X_closer = RigidTransform(VERTICAL, [0.0, 0.809, 0.33])
    X, _ = workspace.Clamp(X_far, X_closer)
    np.testing.assert_array_equal(X.translation(), X_closer.translation())
