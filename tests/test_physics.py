"""The station's contact physics (scenario `physics`): which pairs touch, and that they still
hold a cube and stop the arm at the table."""

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from mirage_drake.core.errors import ScenarioError
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING, X_FLANGE_TCP
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.simulated import MakeStation
from mirage_drake.task.grasp_demo import plan_joint_path

# The configuration before issue 12 (as in benchmarks/bench_station.py).
OLD = ("plant: {contact_model: hydroelastic_with_fallback, use_sampled_output_ports: true, "
       "time_step: 0.002, sap_near_rigid_threshold: 1.0}\n"
       "physics: {collision_filter: none, pad_geometry: box, cube_geometry: box, "
       "hydroelastic: [pads, housing, table, floor, cubes]}\n"
       "gripper: {command_period: 0.002}\ncamera: {own_scene_graph: false}")
ARM_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link")
GRIPPER_BODIES = ("gripper_base", "right_finger", "left_finger")
CUBES = ("cube_red", "cube_green", "cube_blue", "cube_yellow")


def _candidate_pairs(station) -> set[frozenset[str]]:
    """SceneGraph's collision candidates as pairs of "body/geometry" names."""
    plant = station.GetSubsystemByName("plant")
    inspector = station.GetSubsystemByName("scene_graph").model_inspector()

    def name(g):
        return f"{plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()}/{inspector.GetName(g)}"

    return {frozenset((name(a), name(b))) for a, b in inspector.GetCollisionCandidates()}


def _body(geometry_name: str) -> str:
    return geometry_name.split("/")[0]


def _is_corner(geometry_name: str) -> bool:
    return "_corner_" in geometry_name


def test_default_task_filter_leaves_exactly_the_intended_pairs():
    """Candidates: the gripper and the lower arm links against the table, the floor and the
    cube boxes; cube boxes against each other; cube corners against table and floor; no more."""
    station = MakeStation(LoadScenario())
    plant = station.GetSubsystemByName("plant")
    inspector = station.GetSubsystemByName("scene_graph").model_inspector()
    names = {f"{plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()}/{inspector.GetName(g)}"
             for g in inspector.GetAllGeometryIds(Role.kProximity)}
    supports = {"table_top/table::table_top", "world/floor"}
    cube_boxes = {f"{c}/{c}::{c}" for c in CUBES}
    corners = {g for g in names if _is_corner(g)}
    # The shoulder and the upper arm never reach the table or the cubes: in no pair.
    movers = {g for g in names if _body(g) in ARM_LINKS[2:] + GRIPPER_BODIES}
    assert len(corners) == 8 * len(CUBES)
    assert names == supports | cube_boxes | corners | movers | {
        g for g in names if _body(g) in ARM_LINKS[:2]}
    expected = {frozenset((g, other)) for g in movers for other in supports | cube_boxes}
    expected |= {frozenset((a, b)) for a in cube_boxes for b in cube_boxes if a != b}
    expected |= {frozenset((c, s)) for c in corners for s in supports}
    assert _candidate_pairs(station) == expected


@pytest.mark.parametrize("collision_filter, arm_self_pairs", [("none", True), ("arm_self", False)])
def test_the_other_filters_keep_or_drop_the_arm_self_pairs(collision_filter, arm_self_pairs):
    """`none` keeps the arm's links against each other and the gripper; `arm_self` drops them
    and keeps the shoulder and upper arm against the table."""
    pairs = _candidate_pairs(MakeStation(LoadScenario(
        data=f"physics: {{collision_filter: {collision_filter}}}")))
    arm = ARM_LINKS + GRIPPER_BODIES
    self_pairs = {p for p in pairs if all(_body(g) in arm for g in p)}
    assert bool(self_pairs) == arm_self_pairs
    assert any({_body(g) for g in p} == {"upper_arm_link", "table_top"} for p in pairs)


def test_old_configuration_is_still_expressible():
    """The configuration before issue 12: hydroelastic cubes, boxes, every pair, one SceneGraph."""
    station = MakeStation(LoadScenario(data=OLD))
    plant = station.GetSubsystemByName("plant")
    inspector = station.GetSubsystemByName("scene_graph").model_inspector()
    assert plant.get_contact_model().name == "kHydroelasticWithFallback"
    assert plant.get_discrete_contact_approximation().name == "kSap"
    assert plant.time_step() == 0.002
    cube = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("cube_red"))
    assert len(cube) == 1 and inspector.GetProximityProperties(cube[0]).HasGroup("hydroelastic")
    assert len(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("right_finger"))) == 1
    assert not station.HasSubsystemNamed("camera_scene_graph")
    assert len(_candidate_pairs(station)) == 133  # Every pair Drake does not filter itself.


def test_the_plant_steps_every_4_ms_under_the_500_hz_servo():
    """The plant advances every second control tick; the arm's servo still every tick, and a
    command it sends between two plant steps reaches the plant at the next one."""
    scenario = LoadScenario()
    assert (scenario.time_step, scenario.plant.time_step) == (0.002, 0.004)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    plant = station.GetSubsystemByName("plant")
    assert plant.time_step() == 0.004
    q0 = np.asarray(scenario.arm.initial_positions)
    # From t = 0.101 s (between ticks) the shoulder is commanded 0.2 rad away.
    turn = np.array([0.2, 0, 0, 0, 0, 0])
    command = builder.AddNamedSystem("command", TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold([0.0, 0.101, 1.0],
                                          np.stack([q0, q0 + turn, q0 + turn]).T)))
    builder.Connect(command.get_output_port(), station.GetInputPort("ur5e.position"))
    builder.Connect(builder.AddSystem(TrajectorySource(PiecewisePolynomial(
        np.array([[scenario.gripper.initial_opening]])))).get_output_port(),
        station.GetInputPort("gripper.command"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    servo = station.GetSubsystemByName("ur5e_servo")
    servo_context = servo.GetMyContextFromRoot(context)
    measured = station.GetOutputPort("ur5e.position_measured")
    station_context = station.GetMyContextFromRoot(context)
    changes, servo_moves, last, last_servo = [], [], None, None
    for tick in range(1, 76):  # 0.15 s in 2 ms ticks.
        simulator.AdvanceTo(tick * 0.002)
        q = measured.Eval(station_context).copy()
        q_servo = servo_context.get_discrete_state(0).get_value().copy()
        if last is not None and not np.array_equal(q, last):
            changes.append(tick)
        if last_servo is not None and not np.array_equal(q_servo, last_servo):
            servo_moves.append(tick)
        last, last_servo = q, q_servo
    # The measured state changes every second tick only (every 4 ms step), the servo's on both.
    assert len({tick % 2 for tick in changes}) == 1 and len(changes) >= 30
    assert {tick % 2 for tick in servo_moves} == {0, 1}
    assert last[0] - q0[0] > 0.02  # The command reached the plant and the shoulder turned.


def test_new_default_grips_with_a_hydroelastic_patch_and_rests_cubes_on_corner_points():
    """Hydroelastic only where the pads grip a cube (a box per pad, rigid; the cube's box,
    compliant); every other pair is point contact: the cube's eight corner spheres on the
    table, the arm."""
    station = MakeStation(LoadScenario())
    plant = station.GetSubsystemByName("plant")
    inspector = station.GetSubsystemByName("scene_graph").model_inspector()
    assert plant.get_contact_model().name == "kHydroelasticWithFallback"
    assert plant.get_discrete_contact_approximation().name == "kSap"

    def hydroelastic(body):
        return [inspector.GetProximityProperties(g).HasGroup("hydroelastic")
                for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(body))]

    assert hydroelastic("left_finger") == [True]  # One box pad.
    cube = hydroelastic("cube_red")
    assert len(cube) == 9 and sum(cube) == 1  # The box (for the pads); 8 corner points.
    assert not any(hydroelastic("table_top")) and not any(hydroelastic("gripper_base"))


@pytest.mark.parametrize("offset_mm", [15.0, 25.0])
def test_an_off_centre_grasp_holds_as_the_pads_overlap_the_cube(offset_mm):
    """Closing 15 or 25 mm off the cube's centre across the pads (the pads still overlap the
    cube's face, as in the task's novice grasps): lifted and held. Point contact lost these
    (seed 0, with sphere pads or box pads)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_station import seeded_grasp

    outcome = seeded_grasp("", 0, offset=(offset_mm / 1000, 0.0))
    assert outcome.success and outcome.lift_m > 0.095, outcome


def _vertical_grasp(scenario, cube: str):
    """Grasps ``cube`` from above keeping the gripper's starting yaw (as the teleoperation's
    supervised grasp does), lifts 10 cm and holds 1 s; returns (rest z, lifted z, end z) of the
    cube, the end distance cube-TCP (m) and the cube's yaw change in the gripper (rad)."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    plant = station.GetSubsystemByName("plant")
    body = plant.GetBodyByName(f"cube_{cube}")
    p_cube = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), body).translation()
    q0 = np.asarray(scenario.arm.initial_positions)
    R = (RigidTransform(ur5e_forward_kinematics(q0)) @ X_FLANGE_TCP).rotation()
    above, grasp, lifted = (RigidTransform(R, [p_cube[0], p_cube[1], 0.013 + dz])
                            for dz in (0.1, 0.0, 0.1))
    q_above = plan_joint_path([above], q0, 10)
    q_grasp = plan_joint_path([grasp], q_above[-1], 10)
    q_lifted = plan_joint_path([lifted], q_grasp[-1], 10)
    # Knots: settle 0.3 s, above by 1.8 s, down by 3.0 s, closed by 3.8 s, up by 5.0 s.
    points = [q0, q0, *q_above[1:], *q_grasp[1:], q_grasp[-1], *q_lifted[1:]]
    times = [0.0, 0.3, *np.linspace(0.3, 1.8, 11)[1:], *np.linspace(1.8, 3.0, 11)[1:], 3.8,
             *np.linspace(3.8, 5.0, 11)[1:]]
    arm = builder.AddNamedSystem("arm", TrajectorySource(
        PiecewisePolynomial.FirstOrderHold(times, np.array(points).T)))
    grip = builder.AddNamedSystem("grip", TrajectorySource(PiecewisePolynomial.ZeroOrderHold(
        [0.0, 3.0, 10.0], [[GRIPPER_MAX_OPENING, 0.0, 0.0]])))
    builder.Connect(arm.get_output_port(), station.GetInputPort("ur5e.position"))
    builder.Connect(grip.get_output_port(), station.GetInputPort("gripper.command"))
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())

    def cube_pose():
        return plant.EvalBodyPoseInWorld(plant_context, body)

    simulator.AdvanceTo(0.3)
    z_rest = cube_pose().translation()[2]
    simulator.AdvanceTo(3.8)
    yaw_closed = RollPitchYaw(cube_pose().rotation()).yaw_angle()
    simulator.AdvanceTo(5.2)
    z_lifted = cube_pose().translation()[2]
    simulator.AdvanceTo(6.2)
    X = cube_pose()
    tcp = (plant.GetFrameByName("flange").CalcPoseInWorld(plant_context) @ X_FLANGE_TCP)
    turn = RollPitchYaw(X.rotation()).yaw_angle() - yaw_closed
    return (z_rest, z_lifted, X.translation()[2], np.linalg.norm(X.translation()
            - tcp.translation()), turn)


@pytest.mark.parametrize("seed, cube", [(0, "red"), (9, "green")])
def test_new_default_lifts_and_holds_a_cube_the_gripper_meets_at_an_angle(seed, cube):
    """Fingers closing on a cube turned 40 degrees against them lift it 10 cm and hold it."""
    scenario = LoadScenario(data=f"seed: {seed}")
    plant = MakeStation(scenario).GetSubsystemByName("plant")
    X_cube = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(),
                                       plant.GetBodyByName(f"cube_{cube}"))
    X_tcp = RigidTransform(ur5e_forward_kinematics(scenario.arm.initial_positions)) @ X_FLANGE_TCP
    closing = X_tcp.rotation().matrix()[:, 1]  # The fingers close along the TCP's y axis.
    turn = np.degrees(RollPitchYaw(X_cube.rotation()).yaw_angle()
                      - np.arctan2(closing[1], closing[0]))
    assert 35 < abs((turn + 45) % 90 - 45)  # The pads meet the cube near its edges.
    z_rest, z_lifted, z_end, to_tcp, _ = _vertical_grasp(scenario, cube)
    assert z_lifted - z_rest > 0.095
    assert abs(z_end - z_lifted) < 5e-4  # Held: no slip over the last second.
    assert to_tcp < 0.02


def test_cubes_rest_still_without_turning():
    """Resting cubes neither sink, slide nor turn over 2 s (one contact point per box did)."""
    station = MakeStation(LoadScenario(data="seed: 5"))
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    station.GetInputPort("ur5e.position").FixValue(
        context, np.asarray(LoadScenario().arm.initial_positions))
    station.GetInputPort("gripper.command").FixValue(context, [0.085])
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    bodies = [plant.GetBodyByName(c) for c in CUBES]
    before = [plant.EvalBodyPoseInWorld(plant_context, b) for b in bodies]
    simulator.AdvanceTo(2.0)
    for body, X0 in zip(bodies, before, strict=True):
        X = plant.EvalBodyPoseInWorld(plant_context, body)
        np.testing.assert_allclose(X.translation(), X0.translation(), atol=2e-4)
        assert X0.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle() < 1e-3


@pytest.mark.parametrize("name", ["clutter6", "clutter8"])
def test_close_cubes_of_the_clutter_scenarios_rest_still(name):
    """Six or eight cubes 6-8 cm apart (turned ones redrawn until 5 mm apart) start clear of
    each other and rest: none sinks, slides, turns or is pushed by a neighbour over 1 s."""
    from mirage_drake.models.scene import sample_cube_poses

    scenario = LoadScenario(filename=name)

    def closest(seed):
        xy = np.array([X.translation()[:2] for X in
                       sample_cube_poses(scenario.cubes, np.random.default_rng(seed))])
        return (np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))).min()

    scenario.seed = min(range(50), key=closest)  # The closest layout of 50.
    station = MakeStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    station.GetInputPort("ur5e.position").FixValue(
        context, np.asarray(scenario.arm.initial_positions))
    station.GetInputPort("gripper.command").FixValue(context, [0.085])
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    bodies = [plant.GetBodyByName(f"cube_{c.name}") for c in scenario.cubes.cubes]
    before = [plant.EvalBodyPoseInWorld(plant_context, b) for b in bodies]
    centres = np.array([X.translation()[:2] for X in before])
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1) + np.eye(len(bodies))
    assert gaps.min() < scenario.cubes.placement.min_separation + 0.005  # As close as meant.
    simulator.AdvanceTo(1.0)
    for body, X0 in zip(bodies, before, strict=True):
        X = plant.EvalBodyPoseInWorld(plant_context, body)
        np.testing.assert_allclose(X.translation(), X0.translation(), atol=2e-4)
        assert X0.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle() < 1e-3


def _push(station_data: str, dq) -> tuple[float, float]:
    """Commands the home pose + ``dq`` (rad) for 1.5 s; returns the lowest z (m) of the arm's
    and gripper's collision geometry and the largest joint error left (rad)."""
    scenario = LoadScenario(data=station_data)
    station = MakeStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    q_cmd = np.asarray(scenario.arm.initial_positions) + np.asarray(dq)
    station.GetInputPort("ur5e.position").FixValue(context, q_cmd)
    station.GetInputPort("gripper.command").FixValue(context, [0.085])
    simulator.AdvanceTo(1.5)
    plant = station.GetSubsystemByName("plant")
    query = station.GetSubsystemByName("scene_graph").get_query_output_port().Eval(
        station.GetSubsystemByName("scene_graph").GetMyContextFromRoot(context))
    inspector = query.inspector()
    lowest = np.inf
    for name in ARM_LINKS + GRIPPER_BODIES:
        for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(name)):
            X = query.GetPoseInWorld(g)
            # Sample the shape's surface coarsely: its pose plus its bounding-box corners.
            for corner in _box_corners(inspector.GetShape(g)):
                lowest = min(lowest, (X @ corner)[2])
    q = station.GetOutputPort("ur5e.position_measured").Eval(context)
    return lowest, float(np.max(np.abs(q - q_cmd)))


def _box_corners(shape) -> list[np.ndarray]:
    from pydrake.geometry import Box, Capsule, Cylinder, Sphere

    if isinstance(shape, Box):
        h = np.array([shape.width(), shape.depth(), shape.height()]) / 2
    elif isinstance(shape, Sphere):
        h = np.full(3, shape.radius())
    elif isinstance(shape, Capsule):
        h = np.array([shape.radius(), shape.radius(), shape.length() / 2 + shape.radius()])
    elif isinstance(shape, Cylinder):
        h = np.array([shape.radius(), shape.radius(), shape.length() / 2])
    else:
        raise AssertionError(f"unexpected collision shape {shape}")
    # Points on the shape: the ends of its three axes (a sphere's or capsule's lowest point
    # lies on one of them when the shape is vertical; close enough otherwise).
    return [s * h[i] * np.eye(3)[i] for i in range(3) for s in (-1, 1)]


# Commands whose forward kinematics put the fingers 12.5 cm, or the wrist 11.7 cm (the
# forearm 3 cm), below the table top.
@pytest.mark.parametrize("dq, what", [
    ([0, 0.9, 0, 0, 0, 0], "the fingers, pointing down"),
    ([0, 1.3, -0.5, 1.6, 0, 0], "the wrist and forearm, the gripper turned up"),
])
def test_the_arm_cannot_pass_through_the_table(dq, what):
    """A joint command that would drive the arm into the table leaves it on the table top."""
    lowest, joint_error = _push("", dq)
    assert joint_error > 0.05, what  # The table stopped the arm short of the command.
    assert lowest > -0.012, what  # At most a pad's or link's compliance into the 4 cm top.


@pytest.mark.parametrize("data, named", [
    ("plant: {contact_model: hydroelastic}", "plant.contact_model"),
    ("plant: {discrete_contact_approximation: fast}", "plant.discrete_contact_approximation"),
    ("physics: {collision_filter: all}", "physics.collision_filter"),
    ("physics: {pad_geometry: mesh}", "physics.pad_geometry"),
    ("physics: {cube_geometry: spheres}", "physics.cube_geometry"),
    ("physics: {hydroelastic: [cubes, arm]}", "physics.hydroelastic"),
    ("physics: {hydroelastic: [cubes, cubes]}", "physics.hydroelastic"),
    ("plant: {sap_near_rigid_threshold: -0.5}", "plant.sap_near_rigid_threshold"),
    ("plant: {use_sampled_output_ports: 1}", "plant.use_sampled_output_ports"),
    ("physics: {bogus: 1}", "physics.bogus"),
    ("plant: {time_step: 0.003}", "plant.time_step"),
    ("plant: {time_step: 0.012}", "plant.time_step"),
    ("plant: {time_step: .nan}", "plant.time_step"),
    ("plant: {time_step: .inf}", "plant.time_step"),
    ("time_step: 0.004\nplant: {time_step: 0.002}", "plant.time_step"),
    ("gripper: {command_period: 0.001}", "gripper.command_period"),
    ("camera: {own_scene_graph: yes please}", "camera.own_scene_graph"),
])
def test_physics_fields_are_validated_and_named(data, named):
    """A bad physics value fails with the field's path."""
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        LoadScenario(data=data)


def test_camera_in_its_own_scene_graph_renders_the_same_image():
    """The camera's own SceneGraph shows what the plant's would, after the plant moved."""
    images = []
    for own in ("true", "false"):
        station = MakeStation(LoadScenario(data=f"camera: {{own_scene_graph: {own}}}"))
        context = station.CreateDefaultContext()
        plant = station.GetSubsystemByName("plant")
        plant_context = plant.GetMyMutableContextFromRoot(context)
        q = plant.GetPositions(plant_context)
        q[:2] += [0.3, 0.2]  # Turn the arm.
        plant.SetPositions(plant_context, q)
        plant.SetFreeBodyPose(plant_context, plant.GetBodyByName("cube_red"),
                              RigidTransform([0.1, 0.45, 0.025]))
        images.append(station.GetOutputPort("camera.rgb_image").Eval(context).data.copy())
    np.testing.assert_array_equal(images[0], images[1])
