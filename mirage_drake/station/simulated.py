"""The station: the robot and its scene behind the ports every MIRAGE diagram talks to.

``MakeStation(scenario)`` builds the simulated station: a MultibodyPlant with the UR5e, the
Robotiq 2F-85, the table and the cubes, a SceneGraph with a VTK renderer for the operator's
camera, and the servo loops a real controller would run (every 2 ms, ``time_step``; the
plant itself steps every ``plant.time_step``, 4 ms by default, and applies the servos'
latest targets at each step). It is a straight sequence: Drake's ``AddMultibodyPlant`` with
``scenario.plant``, the models, the servos, the camera from ``scenario.camera.sensor``
(Drake's CameraConfig) and, with a Meshcat, Drake's ``ApplyVisualizationConfig`` with
``scenario.visualization``. The hardware station (RTDE, ``MakeHardwareStation(scenario)``
in ``mirage_drake.station.hardware``) exports the same ports (less the camera unless
``hardware.camera`` is set; plus ``ur5e.hold``, ``ur5e.status``, ``ur5e.halted``), so nothing
upstream knows which one it drives. The README's port table lists them all.

Exported ports:
    inputs:
        ``ur5e.position`` (6, rad): joint position command, sampled every 2 ms and tracked like
            the UR controller's servoJ (non-finite commands are ignored, targets are clipped to
            the joint limits and rate-limited to 180 deg/s).
        ``gripper.command`` (1, m): opening between the pads, 0 (closed) to 0.085.
    outputs:
        ``ur5e.position_measured`` (6, rad), ``ur5e.velocity_estimated`` (6, rad/s): the
            plant's state, new at each plant step.
        ``gripper.position_measured`` (1, m): the opening between the pads.
        ``camera.rgb_image`` (ImageRgb8U, 160x160 by default): the operator's perspective view
            from beside the table; rendered only when evaluated.
        ``objects.positions`` ((n, 3) numpy array, m, robot base frame): cube centres, in the
            order of ``scenario.cubes.cubes``. Simulation only: read from the plant (ground
            truth); the hardware station fills it from configuration or perception.
        ``ur5e.commands_rejected`` (1): how many non-finite arm commands were ignored.
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    GeometrySet,
    MakeRenderEngineVtk,
    Meshcat,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.lcm import DrakeLcm
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, ModelInstanceIndex
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, MatrixGain
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import CameraConfig, RgbdSensor
from pydrake.visualization import ApplyVisualizationConfig, VisualizationConfig

from mirage_drake.core.errors import ModelError
from mirage_drake.models.aruco_markers import ArucoMarkerTexture
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING, AddRobotiq2F85
from mirage_drake.models.scene import AddCubes, AddTable, sample_cube_poses
from mirage_drake.models.ur5e import (
    UR5E_POSITION_LOWER,
    UR5E_POSITION_UPPER,
    UR5E_VELOCITY_LIMIT,
    AddUr5e,
)
from mirage_drake.scenario import OperatorCameraConfig, Scenario
from mirage_drake.station.camera import CameraPoseFromLookAt, ShowOperatorView
from mirage_drake.systems.object_positions import ObjectPositions
from mirage_drake.systems.position_servo import PositionServo
from mirage_drake.systems.rgba_to_rgb import RgbaToRgb

GRIPPER_MAX_SPEED = 0.15  # m/s, the 2F-85's fastest closing speed (Robotiq datasheet).


def MakeStation(scenario: Scenario, meshcat: Meshcat | None = None) -> Diagram:
    """Builds the simulated station described by ``scenario``.

    Args:
        scenario: From ``LoadScenario``. Its seed places the cubes.
        meshcat: If given, the station draws itself there (illustration, and optionally the
            collision geometry and contact forces, per ``scenario.visualization``).

    Returns:
        A Diagram named "station" with the ports listed in this module's docstring. Its plant
        is ``station.GetSubsystemByName("plant")``.
    """
    builder = DiagramBuilder()
    physics = scenario.physics
    plant, scene_graph = AddMultibodyPlant(scenario.plant, builder)

    ur5e, gripper, cubes = AddStationModels(plant, scenario, hydroelastic=[
        part for part in physics.hydroelastic if scenario.plant.contact_model != "point"])

    q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
    plant.SetDefaultPositions(ur5e.model_instance, q0)
    opening0 = scenario.gripper.initial_opening
    plant.SetDefaultPositions(gripper.model_instance, [opening0 / 2, opening0 / 2])
    rng = np.random.default_rng(scenario.seed)
    for cube, X_WC in zip(cubes, sample_cube_poses(scenario.cubes, rng), strict=True):
        plant.SetDefaultFloatingBaseBodyPose(cube.body, X_WC)
    # The fingers' pads touch when fully closed; they are not meant to collide.
    _ExcludeCollisionsWithin(plant, scene_graph, gripper.finger_bodies)
    _ApplyCubeCornerFilter(plant, scene_graph, cubes)
    ApplyCollisionFilter(plant, scene_graph, physics.collision_filter, ur5e.model_instance,
                         gripper.model_instance)

    # Arm: servo loop -> PD actuators, plus gravity feedforward as the UR controller applies.
    arm_servo = builder.AddNamedSystem("ur5e_servo", PositionServo(
        initial_position=q0, lower=UR5E_POSITION_LOWER, upper=UR5E_POSITION_UPPER,
        max_speed=UR5E_VELOCITY_LIMIT, period=scenario.time_step))
    builder.Connect(arm_servo.GetOutputPort("state_desired"),
                    plant.get_desired_state_input_port(ur5e.model_instance))
    gravity = builder.AddNamedSystem("gravity_compensation", InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port_estimated_state())
    select_arm = builder.AddNamedSystem(
        "ur5e_gravity_selector", MatrixGain(_VelocitySelector(plant, ur5e.model_instance)))
    builder.Connect(gravity.get_output_port_generalized_force(), select_arm.get_input_port())
    builder.Connect(select_arm.get_output_port(),
                    plant.get_actuation_input_port(ur5e.model_instance))
    arm_state = builder.AddNamedSystem("ur5e_state_demux", Demultiplexer([6, 6]))
    builder.Connect(plant.get_state_output_port(ur5e.model_instance), arm_state.get_input_port())

    # Gripper: one opening -> two fingers, each at half the opening.
    gripper_servo = builder.AddNamedSystem("gripper_servo", PositionServo(
        initial_position=[opening0], lower=[0.0], upper=[GRIPPER_MAX_OPENING],
        max_speed=[GRIPPER_MAX_SPEED], period=scenario.gripper.command_period))
    to_fingers = builder.AddNamedSystem("gripper_opening_to_fingers", MatrixGain(
        np.array([[0.5, 0], [0.5, 0], [0, 0.5], [0, 0.5]])))
    builder.Connect(gripper_servo.GetOutputPort("state_desired"), to_fingers.get_input_port())
    builder.Connect(to_fingers.get_output_port(),
                    plant.get_desired_state_input_port(gripper.model_instance))
    opening = builder.AddNamedSystem("gripper_fingers_to_opening",
                                     MatrixGain(np.array([[1.0, 1.0, 0.0, 0.0]])))
    builder.Connect(plant.get_state_output_port(gripper.model_instance), opening.get_input_port())

    # Operator camera.
    if scenario.camera.own_scene_graph:
        camera_scene_graph = _AddCameraSceneGraph(builder, plant, scenario)
    else:
        camera_scene_graph = scene_graph
    sensor = scenario.camera.sensor
    camera_scene_graph.AddRenderer(sensor.renderer_name, _MakeRenderer(sensor))
    camera = builder.AddNamedSystem("camera", _MakeCamera(scenario.camera, camera_scene_graph))
    builder.Connect(camera_scene_graph.get_query_output_port(),
                    camera.query_object_input_port())
    to_rgb = builder.AddNamedSystem("camera_rgb", RgbaToRgb(sensor.width, sensor.height))
    builder.Connect(camera.color_image_output_port(), to_rgb.get_input_port())

    objects = builder.AddNamedSystem("object_positions",
                                     ObjectPositions(plant, [c.body for c in cubes]))
    builder.Connect(plant.get_state_output_port(), objects.get_input_port())

    builder.ExportInput(arm_servo.GetInputPort("position_commanded"), "ur5e.position")
    builder.ExportInput(gripper_servo.GetInputPort("position_commanded"), "gripper.command")
    builder.ExportOutput(arm_state.get_output_port(0), "ur5e.position_measured")
    builder.ExportOutput(arm_state.get_output_port(1), "ur5e.velocity_estimated")
    builder.ExportOutput(opening.get_output_port(), "gripper.position_measured")
    builder.ExportOutput(to_rgb.GetOutputPort("rgb_image"), "camera.rgb_image")
    builder.ExportOutput(objects.GetOutputPort("positions"), "objects.positions")
    builder.ExportOutput(arm_servo.GetOutputPort("commands_rejected"), "ur5e.commands_rejected")

    if meshcat is not None:
        _AddMeshcat(builder, plant, scene_graph, meshcat, scenario)

    station = builder.Build()
    station.set_name("station")
    return station


def AddStationModels(plant: MultibodyPlant, scenario: Scenario, *,
                     hydroelastic: list[str] = (), cubes: bool = True):
    """Adds the arm, the gripper, the table and (``cubes``) the cubes, and finalizes ``plant``;
    returns (ur5e, gripper, cubes). The one model assembly: the simulated station's plant, its
    camera's copy and the hardware station's twin.

    ``hydroelastic`` names the parts given hydroelastic properties (``physics.hydroelastic``).
    """
    ur5e = AddUr5e(plant, (scenario.arm.kp, scenario.arm.kd))
    gripper = AddRobotiq2F85(
        plant,
        ur5e.flange_frame,
        pad_friction=scenario.gripper.pad_friction,
        finger_pd_gains=(scenario.gripper.kp, scenario.gripper.kd),
        pad_geometry=scenario.physics.pad_geometry,
        hydroelastic_pads="pads" in hydroelastic,
        hydroelastic_housing="housing" in hydroelastic,
    )
    AddTable(plant, scenario.table, hydroelastic_table="table" in hydroelastic,
             hydroelastic_floor="floor" in hydroelastic)
    cubes = AddCubes(plant, scenario.cubes, hydroelastic="cubes" in hydroelastic,
                     geometry=scenario.physics.cube_geometry,
                     marker_textures=_MarkerTextures(scenario)) if cubes else []
    plant.Finalize()
    return ur5e, gripper, cubes


def _MarkerTextures(scenario: Scenario):
    """The cubes' ArUco marker textures with ``cubes.aruco_markers``, else None."""
    if not scenario.cubes.aruco_markers:
        return None
    perception = scenario.hardware.perception
    return [ArucoMarkerTexture(perception.dictionary, marker_id, scenario.cubes.size,
                               perception.marker_size) for marker_id in perception.marker_ids]


def _AddCameraSceneGraph(builder: DiagramBuilder, plant: MultibodyPlant,
                         scenario: Scenario) -> SceneGraph:
    """A SceneGraph of the camera's own, posed from ``plant``'s state only when it renders.

    A renderer in the plant's SceneGraph is re-posed at every plant step (SceneGraph updates
    every render engine with the proximity poses), which cost about 30% of the station's
    time though the camera renders only at grasp decisions. Here a copy of the models in a
    plant without dynamics (never simulated: it only maps positions to geometry poses) feeds
    a second SceneGraph, which the camera alone pulls from.
    """
    scene_graph = builder.AddNamedSystem("camera_scene_graph", SceneGraph())
    camera_plant = MultibodyPlant(0.0)
    camera_plant.set_name("camera_plant")
    camera_plant.RegisterAsSourceForSceneGraph(scene_graph)
    AddStationModels(camera_plant, scenario)
    if camera_plant.num_positions() != plant.num_positions():
        raise ModelError("The camera's copy of the plant does not match the plant.")
    # The system keeps a reference to camera_plant, which pydrake keeps alive with it.
    to_poses = builder.AddNamedSystem("camera_geometry_poses", MultibodyPositionToGeometryPose(
        camera_plant, input_multibody_state=True))
    builder.Connect(plant.get_state_output_port(), to_poses.get_input_port())
    builder.Connect(to_poses.get_output_port(),
                    scene_graph.get_source_pose_port(camera_plant.get_source_id()))
    return scene_graph


def SetArmPositions(station: Diagram, station_context: Context, q: np.ndarray) -> None:
    """Puts the arm at ``q`` (rad) and makes the servo hold it there (no jump on start)."""
    plant = station.GetSubsystemByName("plant")
    servo = station.GetSubsystemByName("ur5e_servo")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(station_context),
                       plant.GetModelInstanceByName("ur5e"), q)
    servo.SetPosition(servo.GetMyMutableContextFromRoot(station_context), q)


def _VelocitySelector(plant: MultibodyPlant, model_instance) -> np.ndarray:
    """The matrix that picks one model instance's velocities out of the plant's."""
    nv = plant.num_velocities()
    indices = plant.GetVelocitiesFromArray(model_instance, np.arange(nv, dtype=float))
    selector = np.zeros((indices.size, nv))
    selector[np.arange(indices.size), indices.astype(int)] = 1.0
    return selector


def _CollisionGeometries(plant: MultibodyPlant, bodies) -> GeometrySet:
    return GeometrySet([g for b in bodies for g in plant.GetCollisionGeometriesForBody(b)])


def _ExcludeCollisionsWithin(plant, scene_graph, bodies) -> None:
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(_CollisionGeometries(plant, bodies)))


def _ApplyCubeCornerFilter(plant: MultibodyPlant, scene_graph, cubes) -> None:
    """With corner spheres, the table and the floor meet a cube's corners, not its box."""
    if not any(cube.corners for cube in cubes):
        return
    corners = GeometrySet([g for cube in cubes for g in cube.corners])
    supports = GeometrySet(
        plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top"))
        + plant.GetCollisionGeometriesForBody(plant.world_body()))
    everything = _CollisionGeometries(
        plant, [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())])
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration()
        .ExcludeBetween(GeometrySet([cube.box for cube in cubes]), supports)
        .ExcludeBetween(corners, everything)
        .AllowBetween(corners, supports))


# The arm links that never reach the table or the cubes: the shoulder only turns about the base
# axis (its capsule stays 3 mm above the table top, within 6 cm of the axis, where no cube is
# placed: cubes.placement.min_radius is 0.30 m); the upper arm points up from the shoulder in
# the elbow-up solutions the IK keeps (it would reach the table 14 degrees below horizontal).
UR5E_LINKS_CLEAR_OF_THE_TABLE = ("shoulder_link", "upper_arm_link")


def ApplyCollisionFilter(plant: MultibodyPlant, scene_graph, collision_filter: str,
                         arm: ModelInstanceIndex, gripper: ModelInstanceIndex) -> None:
    """Removes the geometry pairs ``collision_filter`` names from contact (``physics``).

    none: nothing more than Drake's own filters; arm_self: the arm's links against each other
    and the gripper; task: also the links of ``UR5E_LINKS_CLEAR_OF_THE_TABLE`` against
    everything.
    """
    if collision_filter == "none":
        return
    arm_bodies = [plant.get_body(i) for i in plant.GetBodyIndices(arm)]
    gripper_bodies = [plant.get_body(i) for i in plant.GetBodyIndices(gripper)]
    declaration = CollisionFilterDeclaration().ExcludeWithin(
        _CollisionGeometries(plant, arm_bodies + gripper_bodies))
    if collision_filter == "task":
        clear = [b for b in arm_bodies if b.name() in UR5E_LINKS_CLEAR_OF_THE_TABLE]
        everything = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())]
        declaration.ExcludeBetween(_CollisionGeometries(plant, clear),
                                   _CollisionGeometries(plant, everything))
    scene_graph.collision_filter_manager().Apply(declaration)


def _MakeRenderer(sensor: CameraConfig):
    """The VTK render engine ``sensor`` asks for (its renderer_class, else Drake's defaults with
    its background), as Drake's ApplyCameraConfig would make it."""
    params = sensor.renderer_class
    if not isinstance(params, RenderEngineVtkParams):
        params = RenderEngineVtkParams()
        params.default_clear_color = sensor.background.rgba[:3]
    return MakeRenderEngineVtk(params)


def _MakeCamera(config: OperatorCameraConfig, scene_graph) -> RgbdSensor:
    """The operator's camera, rendering on demand (an RgbdSensor, not Drake's periodic
    RgbdSensorDiscrete that ApplyCameraConfig adds: the images are needed only at grasp
    decisions), with Drake's camera models from ``config.sensor``."""
    color, depth = config.sensor.MakeCameras()
    return RgbdSensor(scene_graph.world_frame_id(),
                      CameraPoseFromLookAt(config.eye_position, config.target_position),
                      color, depth)


def AddStationVisualization(builder: DiagramBuilder, plant: MultibodyPlant,
                            scene_graph: SceneGraph, meshcat: Meshcat,
                            config: VisualizationConfig) -> None:
    """Drake's ApplyVisualizationConfig into ``meshcat`` (LCM kept in this process), with the
    contact arrows at this package's scale (the simulated and the hardware station's twin).

    Drake draws contact forces at 10 N per metre: a grasp's 40 N squeeze would be a 4 m arrow,
    so with ``publish_contacts`` the arrows are added here at ``CONTACT_FORCE_NEWTONS_PER_METER``.
    Drake's visualizers also publish to LCM (for Meldis); an in-memory LCM keeps that off the
    network.
    """
    drake_part = copy.copy(config)
    drake_part.publish_contacts = False
    owner = builder.AddNamedSystem("visualization_lcm", _InProcessLcm())
    ApplyVisualizationConfig(drake_part, builder, plant=plant, scene_graph=scene_graph,
                             meshcat=meshcat, lcm=owner.lcm)
    if config.publish_contacts:
        ContactVisualizer.AddToBuilder(builder, plant, meshcat, ContactVisualizerParams(
            publish_period=config.publish_period,
            newtons_per_meter=CONTACT_FORCE_NEWTONS_PER_METER))


class _InProcessLcm(LeafSystem):
    """Holds the in-memory LCM that Drake's visualizers publish to, for as long as the diagram
    lives (they keep only a pointer to it). No ports, no state: nothing else."""

    def __init__(self):
        super().__init__()
        self.lcm = DrakeLcm("memq://")


# N per metre of a contact-force arrow: the 40 N squeeze of a grasp is 10 cm, in view.
CONTACT_FORCE_NEWTONS_PER_METER = 400.0


def _AddMeshcat(builder, plant, scene_graph, meshcat, scenario) -> None:
    ShowOperatorView(meshcat, scenario)
    AddStationVisualization(builder, plant, scene_graph, meshcat, scenario.visualization)
