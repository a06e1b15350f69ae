"""The station demo: hold the start pose, then grasp a cube from above and lift it.

This is the main job until the tele-grasping task exists: it shows that the arm tracks its
commands, that the gripper holds a cube through contact alone, and prints what happened.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from mirage_drake.errors import MirageError
from mirage_drake.kinematics import closest_ik_solution, ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING, X_FLANGE_GRIPPERBASE
from mirage_drake.models.robotiq_2f85 import X_GRIPPERBASE_TCP as _X_BASE_TCP
from mirage_drake.models.ur5e import UR5E_POSITION_LOWER, UR5E_POSITION_UPPER
from mirage_drake.scenario import Scenario
from mirage_drake.station import MakeStation

# The gripper TCP (pinch point between the pad tips) in the flange frame.
X_FLANGE_TCP = X_FLANGE_GRIPPERBASE @ _X_BASE_TCP
# How far below the cube's centre the pinch point goes, so the pads' middles meet the cube's.
_GRASP_DEPTH_BELOW_CENTER = 0.012  # m
_APPROACH_HEIGHT = 0.10  # m above the grasp pose.
_LIFT_HEIGHT = 0.10  # m


@dataclass
class GraspDemoReport:
    """What the demo measured (SI units)."""

    cube: str
    hold_tcp_drift_mm: float  # TCP motion while holding the start pose.
    tracking_error_mm: float  # TCP error against the commanded pose after settling.
    cube_lift_m: float  # How far the cube rose from its resting height.
    gripper_opening_m: float  # Opening while holding the cube (about the cube size).
    held: bool  # The cube rose with the gripper and stayed between the pads.
    simulated_time_s: float

    def as_dict(self) -> dict:
        return asdict(self)


def tcp_pose_to_flange_pose(X_RT: RigidTransform) -> RigidTransform:
    """The flange pose that puts the gripper TCP at ``X_RT``."""
    return X_RT @ X_FLANGE_TCP.inverse()


def top_grasp_tcp_pose(cube_position: np.ndarray, cube_yaw: float, height: float = 0.0):
    """A TCP pose pointing straight down with the fingers closing across two cube faces."""
    # TCP z points down; fingers close along the TCP's x axis (the gripper base's y axis turned
    # by the -90 deg mount), so x is set along a cube face normal.
    R = RotationMatrix.MakeZRotation(cube_yaw) @ RotationMatrix.MakeXRotation(np.pi)
    p = np.asarray(cube_position) + [0, 0, height - _GRASP_DEPTH_BELOW_CENTER]
    return RigidTransform(R, p)


def plan_joint_path(X_RT_waypoints, q_start: np.ndarray, samples_per_segment: int = 25):
    """Joint positions along straight TCP lines through the waypoints (closest IK each step)."""
    q = np.asarray(q_start, dtype=float)
    path = [q]
    X_prev = RigidTransform(ur5e_forward_kinematics(q)) @ X_FLANGE_TCP
    for X_next in X_RT_waypoints:
        for s in np.linspace(0, 1, samples_per_segment + 1)[1:]:
            p = (1 - s) * X_prev.translation() + s * X_next.translation()
            R = X_prev.rotation().ToQuaternion().slerp(s, X_next.rotation().ToQuaternion())
            X_flange = tcp_pose_to_flange_pose(RigidTransform(RotationMatrix(R), p))
            q = closest_ik_solution(X_flange.GetAsMatrix4(), q, UR5E_POSITION_LOWER,
                                    UR5E_POSITION_UPPER)
            if q is None:
                raise MirageError(f"The grasp path passes an unreachable TCP position {p}.")
            path.append(q)
        X_prev = X_next
    return np.array(path)


def _cube_yaw(plant, plant_context, body) -> float:
    R = plant.EvalBodyPoseInWorld(plant_context, body).rotation().matrix()
    return float(np.arctan2(R[1, 0], R[0, 0]))


def RunGraspDemo(
    scenario: Scenario, cube: str | None = None, meshcat: Meshcat | None = None,
    hold_seconds: float = 1.0, close_opening: float = 0.0,
) -> GraspDemoReport:
    """Holds the start pose, then grasps ``cube`` (default: the first) and lifts it 10 cm.

    ``close_opening`` (m) is the opening commanded to grasp: 0 squeezes the cube; the open
    width (0.085) makes the same motion without grasping.

    The commands come from a planned trajectory (straight TCP lines, analytic IK), not from an
    operator: the teleoperation pipeline replaces that source.
    """
    names = [c.name for c in scenario.cubes.cubes]
    cube = cube or names[0]
    if cube not in names:
        raise MirageError(f"No cube named '{cube}'; the scenario has {names}.")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario, meshcat))
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.CreateDefaultContext()
    body = plant.GetBodyByName(f"cube_{cube}")
    p_cube = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    yaw = _cube_yaw(plant, plant_context, body)

    q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
    above = top_grasp_tcp_pose(p_cube, yaw, _APPROACH_HEIGHT)
    at_cube = top_grasp_tcp_pose(p_cube, yaw)
    lifted = top_grasp_tcp_pose(p_cube, yaw, _LIFT_HEIGHT)
    # Segment times (s): hold, approach, descend, close, lift, hold.
    t_hold = hold_seconds
    durations = [2.0, 1.5, 1.0, 1.5, 1.5]
    q_approach = plan_joint_path([above], q0)
    q_descend = plan_joint_path([at_cube], q_approach[-1])
    q_lift = plan_joint_path([lifted], q_descend[-1])
    times, points = [0.0, t_hold], [q0, q0]
    t = t_hold
    for path, duration in ((q_approach, durations[0]), (q_descend, durations[1])):
        ts = t + np.linspace(0, duration, len(path))
        times += list(ts[1:])
        points += list(path[1:])
        t = ts[-1]
    t_close = t
    t += durations[2]
    times.append(t)
    points.append(points[-1])
    ts = t + np.linspace(0, durations[3], len(q_lift))
    times += list(ts[1:])
    points += list(q_lift[1:])
    t_end = ts[-1] + durations[4]
    times.append(t_end)
    points.append(points[-1])
    arm = builder.AddNamedSystem("arm_trajectory", TrajectorySource(
        PiecewisePolynomial.FirstOrderHold(times, np.array(points).T)))
    grip = builder.AddNamedSystem("gripper_trajectory", TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold([0.0, t_close, t_end + 1],
                                          [[GRIPPER_MAX_OPENING, close_opening, close_opening]])))
    builder.Connect(arm.get_output_port(), station.GetInputPort("ur5e.position"))
    builder.Connect(grip.get_output_port(), station.GetInputPort("gripper.command"))
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station_context = station.GetMyContextFromRoot(context)
    plant_context = plant.GetMyContextFromRoot(context)
    flange = plant.GetFrameByName("flange")
    if meshcat is not None:
        meshcat.StartRecording()

    def tcp_position():
        return (flange.CalcPoseInWorld(plant_context) @ X_FLANGE_TCP).translation()

    p_start = tcp_position()
    simulator.AdvanceTo(t_hold)
    drift = np.linalg.norm(tcp_position() - p_start)
    z_rest = plant.EvalBodyPoseInWorld(plant_context, body).translation()[2]
    simulator.AdvanceTo(t_end)
    q_cmd = points[-1]
    X_cmd = RigidTransform(ur5e_forward_kinematics(q_cmd)) @ X_FLANGE_TCP
    tracking = np.linalg.norm(tcp_position() - X_cmd.translation())
    p_cube_end = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    opening = float(station.GetOutputPort("gripper.position_measured").Eval(station_context)[0])
    between = np.linalg.norm(p_cube_end - tcp_position()) < scenario.cubes.size
    lift = float(p_cube_end[2] - z_rest)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return GraspDemoReport(
        cube=cube,
        hold_tcp_drift_mm=1000 * drift,
        tracking_error_mm=1000 * tracking,
        cube_lift_m=lift,
        gripper_opening_m=opening,
        held=bool(between and lift > 0.9 * _LIFT_HEIGHT),
        simulated_time_s=float(context.get_time()),
    )
