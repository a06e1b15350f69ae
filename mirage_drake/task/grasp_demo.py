"""The station demo: hold the start pose, then grasp a cube from above and lift it.

This is the main job until the tele-grasping task exists: it shows that the arm tracks its
commands, that the gripper holds a cube through contact alone, and prints what happened.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from mirage_drake.core.errors import MirageError
from mirage_drake.core.kinematics import closest_ik_solution, ur5e_forward_kinematics
from mirage_drake.core.simulation import MakeSimulator
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING, X_FLANGE_TCP
from mirage_drake.models.ur5e import UR5E_POSITION_LOWER, UR5E_POSITION_UPPER
from mirage_drake.scenario import Scenario
from mirage_drake.station.simulated import MakeStation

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


class GraspDemo:
    """The demo's diagram: the station driven by a planned grasp-and-lift trajectory.

    The commands come from a planned trajectory (straight TCP lines, analytic IK), not from an
    operator: the teleoperation pipeline replaces that source. ``simulator`` is exposed so a
    caller (the benchmark) can add a monitor before ``Run()``.
    """

    # Segment durations (s) after the hold: approach, descend, close, lift, hold lifted.
    SEGMENT_SECONDS = (2.0, 1.5, 1.0, 1.5, 1.5)

    def __init__(self, scenario: Scenario, cube: str | None = None,
                 meshcat: Meshcat | None = None, hold_seconds: float = 1.0,
                 close_opening: float = 0.0):
        """Builds the diagram; ``close_opening`` (m) is the opening commanded to grasp (0
        squeezes the cube; 0.085 makes the same motion without grasping)."""
        names = [c.name for c in scenario.cubes.cubes]
        self.cube = cube or names[0]
        if self.cube not in names:
            raise MirageError(f"No cube named '{self.cube}'; the scenario has {names}.")
        self._scenario, self._meshcat, self._hold = scenario, meshcat, hold_seconds
        builder = DiagramBuilder()
        self.station = builder.AddNamedSystem("station", MakeStation(scenario, meshcat))
        self._plant = self.station.GetSubsystemByName("plant")
        self._body = self._plant.GetBodyByName(f"cube_{self.cube}")
        default_context = self._plant.CreateDefaultContext()
        p_cube = self._plant.EvalBodyPoseInWorld(default_context, self._body).translation()
        yaw = _cube_yaw(self._plant, default_context, self._body)

        q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
        q_approach = plan_joint_path([top_grasp_tcp_pose(p_cube, yaw, _APPROACH_HEIGHT)], q0)
        q_descend = plan_joint_path([top_grasp_tcp_pose(p_cube, yaw)], q_approach[-1])
        q_lift = plan_joint_path([top_grasp_tcp_pose(p_cube, yaw, _LIFT_HEIGHT)],
                                 q_descend[-1])
        approach, descend, close, lift, hold_lifted = self.SEGMENT_SECONDS
        times, points = _timed_path(
            q0, [([q0], hold_seconds), (q_approach, approach), (q_descend, descend),
                 ([q_descend[-1]], close), (q_lift, lift), ([q_lift[-1]], hold_lifted)])
        t_close = hold_seconds + approach + descend
        self.end_time = times[-1]
        self._q_final = points[-1]
        arm = builder.AddNamedSystem("arm_trajectory", TrajectorySource(
            PiecewisePolynomial.FirstOrderHold(times, np.array(points).T)))
        grip = builder.AddNamedSystem("gripper_trajectory", TrajectorySource(
            PiecewisePolynomial.ZeroOrderHold(
                [0.0, t_close, self.end_time + 1],
                [[GRIPPER_MAX_OPENING, close_opening, close_opening]])))
        builder.Connect(arm.get_output_port(), self.station.GetInputPort("ur5e.position"))
        builder.Connect(grip.get_output_port(), self.station.GetInputPort("gripper.command"))
        self.diagram = builder.Build()
        self.simulator = MakeSimulator(self.diagram, scenario.simulator)

    def Run(self) -> GraspDemoReport:
        """Simulates the whole demo and measures it."""
        context = self.simulator.get_mutable_context()
        station_context = self.station.GetMyContextFromRoot(context)
        plant_context = self._plant.GetMyContextFromRoot(context)
        flange = self._plant.GetFrameByName("flange")

        def tcp_position():
            return (flange.CalcPoseInWorld(plant_context) @ X_FLANGE_TCP).translation()

        def cube_position():
            return self._plant.EvalBodyPoseInWorld(plant_context, self._body).translation()

        if self._meshcat is not None:
            self._meshcat.StartRecording()
        p_start = tcp_position()
        self.simulator.AdvanceTo(self._hold)
        drift = np.linalg.norm(tcp_position() - p_start)
        z_rest = cube_position()[2]
        self.simulator.AdvanceTo(self.end_time)
        X_cmd = RigidTransform(ur5e_forward_kinematics(self._q_final)) @ X_FLANGE_TCP
        tracking = np.linalg.norm(tcp_position() - X_cmd.translation())
        opening = self.station.GetOutputPort("gripper.position_measured").Eval(station_context)
        between = np.linalg.norm(cube_position() - tcp_position()) < self._scenario.cubes.size
        lift = float(cube_position()[2] - z_rest)
        if self._meshcat is not None:
            self._meshcat.StopRecording()
            self._meshcat.PublishRecording()
        return GraspDemoReport(
            cube=self.cube,
            hold_tcp_drift_mm=float(1000 * drift),
            tracking_error_mm=float(1000 * tracking),
            cube_lift_m=lift,
            gripper_opening_m=float(opening[0]),
            held=bool(between and lift > 0.9 * _LIFT_HEIGHT),
            simulated_time_s=float(context.get_time()),
        )


def _timed_path(q_start, segments):
    """Knot times and joint positions: each (path, duration) segment spreads its points evenly
    over its duration, after the previous segment's end."""
    times, points, t = [0.0], [np.asarray(q_start)], 0.0
    for path, duration in segments:
        ts = t + np.linspace(0.0, duration, len(path) + 1)[1:]
        times += list(ts)
        points += list(path)
        t += duration
    return times, points


def RunGraspDemo(scenario: Scenario, cube: str | None = None, meshcat: Meshcat | None = None,
                 hold_seconds: float = 1.0, close_opening: float = 0.0) -> GraspDemoReport:
    """Holds the start pose, then grasps ``cube`` (default: the first) and lifts it 10 cm."""
    return GraspDemo(scenario, cube, meshcat, hold_seconds, close_opening).Run()
