"""MakeTeleopDiagram: the MIRAGE pipeline from the operator's hand to the robot's joints.

    source -> IncrementalMapping -> VirtualAdmittance (va, mirage) -> ModeSwitcher
           -> CommandGuard -> UrAnalyticIK -> joint limiter -> station
    grasp planner (vertical or MMIPN) -> ModeSwitcher (read at a grasp request)

The scenario's ``teleop.condition`` picks one of the paper's four conditions: ``baseline`` (no
assistance), ``va`` (virtual admittance), ``mmipn`` (MMIPN grasp planner), ``mirage`` (both).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, Demultiplexer

from mirage_drake.core.conditions import MMIPN_CONDITIONS, VA_CONDITIONS
from mirage_drake.core.errors import MirageError, ScenarioError
from mirage_drake.models.ur5e import UR5E_POSITION_LOWER, UR5E_POSITION_UPPER
from mirage_drake.models.workspace import TcpWorkspace
from mirage_drake.scenario import Scenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.operator_source import MakeOperatorSource
from mirage_drake.station.simulated import MakeStation
from mirage_drake.systems.command_guard import CommandGuard
from mirage_drake.systems.grasp_planner_system import PLANNER_INPUTS
from mirage_drake.systems.incremental_mapping import IncrementalMapping
from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner
from mirage_drake.systems.mode_switcher import ModeSwitcher
from mirage_drake.systems.position_servo import PositionServo
from mirage_drake.systems.tcp_pose_from_joints import TcpPoseFromJoints
from mirage_drake.systems.ur_analytic_ik import UrAnalyticIK
from mirage_drake.systems.vertical_grasp_planner import VerticalGraspPlanner
from mirage_drake.systems.virtual_admittance import VirtualAdmittance


def MakeTeleopDiagram(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    source: LeafSystem | Diagram | None = None,
    *,
    grasp_planner: LeafSystem | Diagram | None = None,
    station: Diagram | None = None,
) -> Diagram:
    """Builds the teleoperation diagram for ``scenario.teleop.condition``.

    Args:
        scenario: From ``LoadScenario``.
        meshcat: Drawn into by the station; also the default source's page.
        source: A system with an ``operator_input`` output (OperatorInput). Default: the
            scenario's ``operator`` (``MakeOperatorSource``; by default the Meshcat keyboard,
            which needs ``meshcat``).
        grasp_planner: Overrides the condition's planner (``VerticalGraspPlanner`` for
            baseline and va, ``MmipnGraspPlanner`` for mmipn and mirage): any System with a
            ``grasp_target`` output (3, m). Its inputs named in ``PLANNER_INPUTS``
            (``X_RT_measured``, ``objects_positions``, ``tcp_history``, ``gaze_history``,
            ``camera_image``) are connected; any other becomes an input of the diagram.
        station: Overrides the simulated station (e.g. a hardware one with the same ports).

    Returns:
        A Diagram with the subsystems named "station", "operator_source", "mapping",
        "admittance" (va, mirage), "grasp_planner", "mode_switcher", "command_guard", "ik",
        "joint_limiter".
        Exported outputs: ``operator_input``, the station's ``ur5e.position_measured``,
        ``ur5e.velocity_estimated``, ``gripper.position_measured``, ``objects.positions``;
        ``X_RT_measured`` (TCP), ``ur5e.position_commanded`` (what the station receives),
        ``supervised``, ``grasp_target``, ``ik_status``, ``X_RT_guarded``,
        ``clutch_engaged``. A source with inputs named ``objects_positions``,
        ``X_RT_measured``, ``supervised``, ``gripper_position_measured`` or
        ``position_measured`` gets them connected (a simulated operator sees the scene); its
        other inputs (e.g. ``target_index``) become inputs of the diagram.
    """
    teleop = scenario.teleop
    dt = scenario.time_step
    calibration = HeadsetCalibration(scenario)  # One mirror for the mapping, source, planner.
    if grasp_planner is None:
        if teleop.condition in MMIPN_CONDITIONS:
            box = teleop.guard.workspace
            grasp_planner = MmipnGraspPlanner(teleop.mmipn.checkpoint or None,
                                              snap_radius=teleop.mmipn.snap_radius,
                                              headset_to_robot=calibration,
                                              grasp_height=teleop.grasp.grasp_height,
                                              workspace=(box[0], box[1], box[2], box[3]))
        else:
            grasp_planner = VerticalGraspPlanner(teleop.grasp.grasp_height)
    if not grasp_planner.HasOutputPort("grasp_target"):
        raise MirageError(f"The grasp planner {grasp_planner.get_name()!r} has no "
                          "grasp_target output: a planner is a System whose grasp_target "
                          "output (3, m) gives the grasp position (see GraspPlannerSystem).")
    if source is None:  # The scenario's (by default the Meshcat keyboard).
        source = MakeOperatorSource(scenario, meshcat)

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", station or MakeStation(scenario, meshcat))
    source = builder.AddNamedSystem("operator_source", source)
    operator = source.GetOutputPort("operator_input")
    tcp = builder.AddNamedSystem("tcp_pose", TcpPoseFromJoints())
    builder.Connect(station.GetOutputPort("ur5e.position_measured"), tcp.get_input_port())
    X_measured = tcp.GetOutputPort("X_RT_measured")

    # One workspace (the guard's box and the arm's reach) for the mapping, which stops at its
    # edge without winding up, and for the guard, which holds every command inside it.
    workspace = TcpWorkspace(teleop.guard.workspace)
    mapping = builder.AddNamedSystem("mapping", IncrementalMapping(
        teleop.mapping, calibration=calibration, workspace=workspace, period=dt))
    builder.Connect(operator, mapping.GetInputPort("operator_input"))
    builder.Connect(X_measured, mapping.GetInputPort("X_RT_measured"))
    direct_target = mapping.GetOutputPort("X_RT_desired")

    mode = builder.AddNamedSystem("mode_switcher", ModeSwitcher(
        teleop.grasp, history_rate=teleop.headset_rate, period=dt))
    # "paused": the operator's input does not drive the arm now, because a supervised grasp
    # runs or a real arm stands still (``ur5e.halted``: a fault, a stale operator). Meanwhile
    # the mapping follows the mode switcher's target (the grasp's path; the measured pose while
    # halted) and the admittance holds its offset at zero, so control never resumes toward a
    # target set meanwhile and the hand-back does not jump.
    paused = mode.GetOutputPort("supervised")
    if station.HasOutputPort("ur5e.halted"):
        either = builder.AddNamedSystem("supervised_or_halted", Adder(2, 1))
        builder.Connect(mode.GetOutputPort("supervised"), either.get_input_port(0))
        builder.Connect(station.GetOutputPort("ur5e.halted"), either.get_input_port(1))
        paused = either.get_output_port()
        builder.Connect(station.GetOutputPort("ur5e.halted"), mode.GetInputPort("halted"))
    if teleop.condition in VA_CONDITIONS:
        admittance = builder.AddNamedSystem("admittance", VirtualAdmittance(
            teleop.admittance, period=dt))
        builder.Connect(direct_target, admittance.GetInputPort("X_RT_desired"))
        builder.Connect(station.GetOutputPort("objects.positions"),
                        admittance.GetInputPort("objects_positions"))
        builder.Connect(paused, admittance.GetInputPort("paused"))
        builder.Connect(mapping.GetOutputPort("clutch_engaged"),
                        admittance.GetInputPort("clutch_engaged"))
        direct_target = admittance.GetOutputPort("X_RT_commanded")
    builder.Connect(paused, mapping.GetInputPort("paused"))
    builder.Connect(mode.GetOutputPort("X_RT_reanchor"), mapping.GetInputPort("X_RT_reanchor"))
    builder.Connect(operator, mode.GetInputPort("operator_input"))
    builder.Connect(direct_target, mode.GetInputPort("X_RT_commanded"))
    builder.Connect(X_measured, mode.GetInputPort("X_RT_measured"))
    # The planner: evaluated by the mode switcher alone, at a grasp request.
    planner = builder.AddNamedSystem("grasp_planner", grasp_planner)
    builder.Connect(planner.GetOutputPort("grasp_target"), mode.GetInputPort("grasp_target"))
    if planner.HasInputPort("camera_image") and not station.HasOutputPort("camera.rgb_image"):
        raise ScenarioError(f"The grasp planner ({type(grasp_planner).__name__}, condition "
                            f"{teleop.condition}) needs the operator's view, but the station "
                            "has no camera.rgb_image: set hardware.camera to an OpenCV "
                            "capture, or run baseline or va.")
    # The diagram's signals, by the names Systems' inputs give them (a station signal
    # ``<model>.<signal>`` is ``<model>_<signal>`` at a System's input; the arm's joints are
    # ``position_measured``, as the IK names them): the planner and the operator source take
    # what they name.
    signals = {
        "X_RT_measured": X_measured,
        "objects_positions": station.GetOutputPort("objects.positions"),
        "gripper_position_measured": station.GetOutputPort("gripper.position_measured"),
        "position_measured": station.GetOutputPort("ur5e.position_measured"),
        "supervised": mode.GetOutputPort("supervised"),
        "tcp_history": mode.GetOutputPort("tcp_history"),
        "gaze_history": mode.GetOutputPort("gaze_history"),
    }
    if station.HasOutputPort("camera.rgb_image"):
        signals["camera_image"] = station.GetOutputPort("camera.rgb_image")
    assert set(PLANNER_INPUTS) <= set(signals) | {"camera_image"}
    _ConnectInputsByName(builder, planner, signals)

    guard = builder.AddNamedSystem("command_guard", CommandGuard(
        teleop.guard, workspace=workspace, period=dt))
    builder.Connect(mode.GetOutputPort("X_RT_desired"), guard.GetInputPort("X_RT_desired"))
    builder.Connect(X_measured, guard.GetInputPort("X_RT_measured"))
    ik = builder.AddNamedSystem("ik", UrAnalyticIK(period=dt))
    builder.Connect(guard.GetOutputPort("X_RT_guarded"), ik.GetInputPort("X_RT_desired"))
    builder.Connect(station.GetOutputPort("ur5e.position_measured"),
                    ik.GetInputPort("position_measured"))
    # Joint-side guard: limits, the teleop joint speed, and no NaN reach the robot.
    limiter = builder.AddNamedSystem("joint_limiter", PositionServo(
        initial_position=None, lower=UR5E_POSITION_LOWER, upper=UR5E_POSITION_UPPER,
        max_speed=np.full(6, teleop.guard.max_joint_speed), period=dt, feedthrough=True))
    builder.Connect(ik.GetOutputPort("position_commanded"),
                    limiter.GetInputPort("position_commanded"))
    builder.Connect(station.GetOutputPort("ur5e.position_measured"),
                    limiter.GetInputPort("position_measured"))
    # The limiter's desired state is [q, v]: the station takes q.
    split = builder.AddNamedSystem("joint_limiter_split", Demultiplexer([6, 6]))
    builder.Connect(limiter.GetOutputPort("state_desired"), split.get_input_port())
    builder.Connect(split.get_output_port(0), station.GetInputPort("ur5e.position"))
    builder.Connect(mode.GetOutputPort("gripper_command"), station.GetInputPort("gripper.command"))

    # A source that watches the scene (the simulated operator, the headset's twin) sees what
    # a person sees.
    _ConnectInputsByName(builder, source, signals)

    # A stale operator stream stops a real arm at the station (servoStop), not only here.
    if station.HasInputPort("ur5e.hold") and source.HasOutputPort("stale"):
        builder.Connect(source.GetOutputPort("stale"), station.GetInputPort("ur5e.hold"))
    if station.HasOutputPort("ur5e.status"):
        builder.ExportOutput(station.GetOutputPort("ur5e.status"), "ur5e.status")
    builder.ExportOutput(operator, "operator_input")
    for name in ("ur5e.position_measured", "ur5e.velocity_estimated",
                 "gripper.position_measured", "objects.positions"):
        builder.ExportOutput(station.GetOutputPort(name), name)
    builder.ExportOutput(X_measured, "X_RT_measured")
    builder.ExportOutput(split.get_output_port(0), "ur5e.position_commanded")
    builder.ExportOutput(mode.GetOutputPort("supervised"), "supervised")
    builder.ExportOutput(mode.GetOutputPort("grasp_target"), "grasp_target")
    builder.ExportOutput(ik.GetOutputPort("status"), "ik_status")
    builder.ExportOutput(guard.GetOutputPort("X_RT_guarded"), "X_RT_guarded")
    builder.ExportOutput(mapping.GetOutputPort("clutch_engaged"), "clutch_engaged")
    diagram = builder.Build()
    diagram.set_name(f"mirage_teleop_{teleop.condition}")
    return diagram


def _ConnectInputsByName(builder: DiagramBuilder, system, available: dict) -> None:
    """Connects each input of ``system`` whose name is in ``available`` to that output; any
    other input (e.g. the task's ``target_index``) is exported from the diagram under its own
    name."""
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        if port.get_name() in available:
            builder.Connect(available[port.get_name()], port)
        else:
            builder.ExportInput(port, port.get_name())
