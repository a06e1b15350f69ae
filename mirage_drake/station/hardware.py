"""The hardware station: a UR5e over RTDE and a Robotiq 2F-85, with the simulated ports.

``MakeHardwareStation(scenario, meshcat)`` builds it; ``MakeTeleopDiagram(...,
station=...)`` drives it exactly as it drives the simulation. Ports (as the simulated station):

    input  ur5e.position (6)          servoJ targets, 500 Hz (UrRtdeDriver)
    input  gripper.command (1, m)     the Robotiq URCap socket or Modbus RTU (RobotiqGripperDriver)
    input  ur5e.hold (1)              1 stops the arm (a stale operator stream); optional
    output ur5e.position_measured, ur5e.velocity_estimated, ur5e.commands_rejected
    output ur5e.status (UrDriverStatus), ur5e.halted (1 unless streaming)
    output gripper.position_measured (1, m)
    output camera.rgb_image           only when hardware.camera names an OpenCV capture
    output objects.positions ((n, 3)) the scenario's known placement, or the cubes found by
                                      ArucoObjectPositions in the camera's images
                                      (hardware.perception.source: aruco), which adds
    output objects.seen (n), objects.age (n, s)

Meshcat, when given, shows the measured robot (a MultibodyPlant used for its geometry only).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Meshcat,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    MatrixGain,
    Multiplexer,
    PassThrough,
)
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from mirage_drake.core.errors import HardwareError, ScenarioError
from mirage_drake.hardware.robotiq_modbus import RobotiqModbusGripper
from mirage_drake.hardware.robotiq_socket import RobotiqSocketGripper
from mirage_drake.hardware.rtde_process import ConnectInChild
from mirage_drake.hardware.ur_connection import (
    ConnectionStepError,
    ConnectUrRtde,
    DisconnectUrRtde,
)
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.models.ur5e import (
    UR5E_POSITION_LOWER,
    UR5E_POSITION_UPPER,
    UR5E_VELOCITY_LIMIT,
)
from mirage_drake.scenario import NoGripper, RobotiqModbusLink, Scenario, ValidateScenario
from mirage_drake.station.camera import ShowOperatorView
from mirage_drake.station.perception import MakeArucoObjectPositions
from mirage_drake.station.simulated import AddStationModels, AddStationVisualization
from mirage_drake.systems.opencv_camera import OpenCvCamera
from mirage_drake.systems.robotiq_gripper_driver import RobotiqGripperDriver
from mirage_drake.systems.ur_rtde_driver import UrRtdeDriver

__all__ = ["ConnectUr5e", "ConnectGripper", "MakeHardwareStation", "KnownObjectPositions",
           "AddObjectPositions", "RTDE_FREQUENCY"]

RTDE_FREQUENCY = 500.0  # Hz, the e-Series rate: one servoJ target per 2 ms.


def ConnectUr5e(scenario: Scenario):
    """Connects ur-rtde's receive and control interfaces (uploads the control program), each
    step within ``hardware.ur5e.connect_timeout`` (``ur_connection``). Returns ``(control,
    receive)``; the driver turns the watchdog on when it starts streaming.

    Raises:
        HardwareError: ur-rtde is missing, the robot is unreachable, silent or refuses (a
            ``ConnectionStepError`` names the step).
    """
    config = scenario.hardware.ur5e
    if config.rtde_process == "child":  # Its SCHED_FIFO priority is the live loop's.
        return ConnectInChild(config.robot_ip, RTDE_FREQUENCY, config.connect_timeout,
                              scenario.teleop.realtime_priority)
    return ConnectUrRtde(config.robot_ip, RTDE_FREQUENCY, config.connect_timeout)


def ConnectGripper(scenario: Scenario, *, activate_timeout: float = 10.0):
    """The activated Robotiq link (URCap socket or Modbus RTU), or None for
    ``hardware.gripper.link: !NoGripper {}``. Connecting and every reply wait at most
    ``hardware.gripper.reply_timeout``.

    Raises:
        ConnectionStepError: the gripper is unreachable, silent, garbled or did not activate.
    """
    config = scenario.hardware.gripper
    link = config.link
    if isinstance(link, NoGripper):
        return None
    host = link.host or scenario.hardware.ur5e.robot_ip
    if isinstance(link, RobotiqModbusLink):
        where = ({"device": link.modbus_device} if link.modbus_device
                 else {"host": host, "port": link.rs485_port})
        address = link.modbus_device or f"{host}:{link.rs485_port}"
        step = "Robotiq gripper connection (Modbus RTU)"
        gripper = RobotiqModbusGripper(**where, slave_id=link.slave_id,
                                       baudrate=link.baudrate, timeout=config.reply_timeout)
    else:
        address, step = f"{host}:{link.port}", "Robotiq gripper connection (URCap socket)"
        gripper = RobotiqSocketGripper(host, link.port, timeout=config.reply_timeout)
    try:
        gripper.connect()
        gripper.activate(timeout=activate_timeout)
    except HardwareError as e:
        gripper.close()
        # The link's message already says what to check.
        raise ConnectionStepError(step, address, str(e)) from e
    except BaseException:  # Ctrl-C: the link's worker and socket go too.
        gripper.close()
        raise
    return gripper


def KnownObjectPositions(scenario: Scenario) -> np.ndarray:
    """The cubes' centres (n, 3): ``hardware.objects_positions``, else the seeded placement."""
    if scenario.hardware.objects_positions:
        return np.array(scenario.hardware.objects_positions, dtype=float)
    poses = sample_cube_poses(scenario.cubes, np.random.default_rng(scenario.seed))
    return np.array([X.translation() for X in poses])


def AddObjectPositions(builder: DiagramBuilder, scenario: Scenario,
                       rgb_image) -> np.ndarray | None:
    """Adds and exports ``objects.positions``: the known placement (``hardware.perception.source:
    config``), or ``ArucoObjectPositions`` on the camera's ``rgb_image`` (``aruco``), which
    also exports ``objects.seen`` and ``objects.age``. Returns the known positions (None with
    perception: they are not known in advance).

    Raises:
        ScenarioError: ``aruco`` without a camera (``rgb_image`` None).
    """
    if scenario.hardware.perception.source != "aruco":
        objects = KnownObjectPositions(scenario)
        known = builder.AddNamedSystem("object_positions",
                                       ConstantValueSource(AbstractValue.Make(objects)))
        builder.ExportOutput(known.get_output_port(), "objects.positions")
        return objects
    if rgb_image is None:
        raise ScenarioError("hardware.perception.source is aruco, but hardware.camera is empty: "
                            "set hardware.camera to the OpenCV capture that sees the cubes' "
                            "markers, or set hardware.perception.source to config.")
    # Detection in a thread of its own: the 500 Hz loop does not wait for OpenCV.
    perception = builder.AddNamedSystem("aruco_object_positions",
                                        MakeArucoObjectPositions(scenario, worker_thread=True))
    builder.Connect(rgb_image, perception.get_rgb_image_input_port())
    builder.ExportOutput(perception.get_positions_output_port(), "objects.positions")
    builder.ExportOutput(perception.get_seen_output_port(), "objects.seen")
    builder.ExportOutput(perception.get_age_output_port(), "objects.age")
    return None


def MakeHardwareStation(scenario: Scenario, meshcat: Meshcat | None = None, *, control=None,
                        receive=None, gripper=None) -> Diagram:
    """Builds the hardware station (see the module's docstring).

    Args:
        scenario: Its ``hardware`` section says where the robot, gripper and camera are.
        meshcat: Shows the measured robot and the known cubes.
        control, receive, gripper: Already connected links (else ``ConnectUr5e`` and
            ``ConnectGripper`` connect them). The gripper may be None (no gripper).
    """
    ValidateScenario(scenario)
    if control is None or receive is None:
        control, receive = ConnectUr5e(scenario)
        if gripper is None:
            try:
                gripper = ConnectGripper(scenario)
            except BaseException:  # Ctrl-C too: the uploaded program must not stay running.
                DisconnectUrRtde(control, receive, scenario.hardware.ur5e.connect_timeout)
                raise
    hw = scenario.hardware
    period = 1.0 / RTDE_FREQUENCY
    builder = DiagramBuilder()
    arm = builder.AddNamedSystem("ur5e_driver", UrRtdeDriver(
        control, receive, period=period, lower=UR5E_POSITION_LOWER, upper=UR5E_POSITION_UPPER,
        max_speed=UR5E_VELOCITY_LIMIT, servo_lookahead_time=hw.ur5e.servo_lookahead_time,
        servo_gain=hw.ur5e.servo_gain, max_state_age=hw.ur5e.max_state_age,
        watchdog_min_frequency=hw.ur5e.watchdog_min_frequency))
    builder.ExportInput(arm.GetInputPort("position"), "ur5e.position")
    builder.ExportInput(arm.GetInputPort("hold"), "ur5e.hold")
    builder.ExportOutput(arm.GetOutputPort("position_measured"), "ur5e.position_measured")
    builder.ExportOutput(arm.GetOutputPort("velocity_estimated"), "ur5e.velocity_estimated")
    builder.ExportOutput(arm.GetOutputPort("commands_rejected"), "ur5e.commands_rejected")
    builder.ExportOutput(arm.GetOutputPort("status"), "ur5e.status")
    builder.ExportOutput(arm.GetOutputPort("halted"), "ur5e.halted")

    if gripper is not None:
        hand = builder.AddNamedSystem("gripper_driver", RobotiqGripperDriver(
            gripper, speed=hw.gripper.speed, force=hw.gripper.force))
        builder.ExportInput(hand.GetInputPort("command"), "gripper.command")
        opening = hand.GetOutputPort("position_measured")
    else:  # No gripper: the command goes nowhere, the opening stays as configured.
        sink = builder.AddNamedSystem("gripper_absent", PassThrough(1))
        builder.ExportInput(sink.get_input_port(), "gripper.command")
        opening = builder.AddNamedSystem("gripper_opening", ConstantVectorSource(
            [scenario.gripper.initial_opening])).get_output_port()
    builder.ExportOutput(opening, "gripper.position_measured")

    if hw.camera:
        camera = builder.AddNamedSystem("camera", OpenCvCamera(
            hw.camera, width=scenario.camera.sensor.width, height=scenario.camera.sensor.height))
        builder.ExportOutput(camera.GetOutputPort("rgb_image"), "camera.rgb_image")

    objects = AddObjectPositions(
        builder, scenario, camera.GetOutputPort("rgb_image") if hw.camera else None)

    if meshcat is not None:
        _ShowMeasuredRobot(builder, scenario, meshcat, arm.GetOutputPort("position_measured"),
                           opening, objects)
    station = builder.Build()
    station.set_name("station")
    return station


def _ShowMeasuredRobot(builder, scenario, meshcat, q_measured, opening, objects) -> None:
    """Draws the robot at its measured joints and opening; the cubes where they are known
    (``objects`` None: found by perception, not drawn)."""
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    # Used for its geometry only: the simulated station's models, less the cubes.
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    AddStationModels(plant, scenario, cubes=False)
    # Plant positions: the six joints, then each finger at half the opening.
    joints = builder.AddNamedSystem("measured_positions", Multiplexer([6, 1]))
    builder.Connect(q_measured, joints.get_input_port(0))
    builder.Connect(opening, joints.get_input_port(1))
    split = np.zeros((8, 7))
    split[:6, :6] = np.eye(6)
    split[6:, 6] = 0.5
    to_plant = builder.AddNamedSystem("measured_to_plant_positions", MatrixGain(split))
    builder.Connect(joints.get_output_port(), to_plant.get_input_port())
    to_pose = builder.AddNamedSystem("measured_to_geometry",
                                     MultibodyPositionToGeometryPose(plant))
    builder.Connect(to_plant.get_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(),
                    scene_graph.get_source_pose_port(plant.get_source_id()))
    AddStationVisualization(builder, plant, scene_graph, meshcat, scenario.visualization)
    ShowOperatorView(meshcat, scenario)  # As in the simulation: the operator's view.
    size = scenario.cubes.size
    for cube, position in zip(scenario.cubes.cubes, () if objects is None else objects,
                              strict=objects is not None):
        path = f"known_objects/{cube.name}"
        meshcat.SetObject(path, Box(size, size, size), Rgba(*cube.rgba))
        meshcat.SetTransform(path, RigidTransform(position))
    # Not added to the diagram (it would integrate a falling arm): pydrake keeps it alive
    # with the pose system that refers to it.
