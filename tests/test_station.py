"""The simulated station: ports, tracking, grasping through contact, camera, object positions."""

import numpy as np
import pytest
from image_colors import count_pixels_of_color, count_robot_blue_pixels
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgb8U

from mirage_drake.core.errors import MirageError
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.simulated import MakeStation, SetArmPositions
from mirage_drake.systems.object_positions import ObjectPositions
from mirage_drake.task.grasp_demo import RunGraspDemo


def _fix_inputs(station, context, q, opening=0.085):
    station.GetInputPort("ur5e.position").FixValue(context, np.asarray(q, dtype=float))
    station.GetInputPort("gripper.command").FixValue(context, [opening])


def _tcp(station, context) -> RigidTransform:
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    return plant.GetFrameByName("flange").CalcPoseInWorld(plant_context) @ X_FLANGE_TCP


def test_exported_port_names_and_sizes(station):
    """Exactly the ports the issue names, with their sizes."""
    inputs = {station.get_input_port(i).get_name(): station.get_input_port(i).size()
              for i in range(station.num_input_ports())}
    assert inputs == {"ur5e.position": 6, "gripper.command": 1}
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert {"ur5e.position_measured", "ur5e.velocity_estimated", "gripper.position_measured",
            "camera.rgb_image", "objects.positions"} <= outputs
    assert station.GetOutputPort("ur5e.position_measured").size() == 6
    assert station.GetOutputPort("ur5e.velocity_estimated").size() == 6
    assert station.GetOutputPort("gripper.position_measured").size() == 1
    context = station.CreateDefaultContext()
    image = station.GetOutputPort("camera.rgb_image").Eval(context)
    assert isinstance(image, ImageRgb8U)
    assert image.data.shape == (160, 160, 3)
    assert station.GetOutputPort("objects.positions").Eval(context).shape == (4, 3)


def test_measured_ports_report_the_plant_state_in_joint_order(station, scenario):
    """position_measured follows the UR joint order; the gripper reports its opening."""
    context = station.CreateDefaultContext()
    q = np.array([0.1, -1.2, 1.3, -1.4, -1.5, 0.6])
    SetArmPositions(station, context, q)
    np.testing.assert_allclose(station.GetOutputPort("ur5e.position_measured").Eval(context), q)
    np.testing.assert_allclose(station.GetOutputPort("ur5e.velocity_estimated").Eval(context),
                               np.zeros(6))
    opening = station.GetOutputPort("gripper.position_measured").Eval(context)
    np.testing.assert_allclose(opening, [scenario.gripper.initial_opening])


def test_arm_tracks_a_joint_command_to_under_a_millimetre(station, scenario):
    """After settling, the TCP is within 1 mm of the commanded joints' forward kinematics."""
    q0 = np.asarray(scenario.arm.initial_positions)
    q_cmd = q0 + np.array([0.35, -0.25, 0.3, 0.2, -0.3, 0.5])
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    _fix_inputs(station, context, q_cmd)
    simulator.AdvanceTo(0.3)
    moved = np.linalg.norm(_tcp(station, context).translation()
                           - (RigidTransform(ur5e_forward_kinematics(q0)) @ X_FLANGE_TCP)
                           .translation())
    assert moved > 0.02  # It is on its way, not teleported.
    simulator.AdvanceTo(2.5)
    X_cmd = RigidTransform(ur5e_forward_kinematics(q_cmd)) @ X_FLANGE_TCP
    error = np.linalg.norm(_tcp(station, context).translation() - X_cmd.translation())
    assert error < 1e-3
    np.testing.assert_allclose(station.GetOutputPort("ur5e.position_measured").Eval(context),
                               q_cmd, atol=2e-3)


def test_a_jump_in_the_command_is_followed_at_the_joint_speed_limit(station, scenario):
    """A 2 rad step command moves the joint no faster than 180 deg/s."""
    q0 = np.asarray(scenario.arm.initial_positions)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    _fix_inputs(station, context, q0 + np.array([2.0, 0, 0, 0, 0, 0]))
    simulator.AdvanceTo(0.2)
    q = station.GetOutputPort("ur5e.position_measured").Eval(context)
    assert 0.2 * np.pi * 0.5 < q[0] - q0[0] <= 0.2 * np.pi + 1e-3
    speed = station.GetOutputPort("ur5e.velocity_estimated").Eval(context)
    assert np.all(np.abs(speed) <= np.pi * 1.05)


def test_non_finite_command_is_ignored_and_counted(station, scenario):
    """A NaN command holds the last valid target; the robot state stays finite."""
    q0 = np.asarray(scenario.arm.initial_positions)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    _fix_inputs(station, context, np.array([np.nan, 0, 0, 0, 0, np.inf]), opening=np.nan)
    simulator.AdvanceTo(0.5)
    q = station.GetOutputPort("ur5e.position_measured").Eval(context)
    np.testing.assert_allclose(q, q0, atol=1e-4)
    assert station.GetOutputPort("ur5e.commands_rejected").Eval(context)[0] >= 200
    assert np.isfinite(station.GetOutputPort("gripper.position_measured").Eval(context)).all()


def test_gripper_closes_on_a_cube_and_lifts_it_through_contact():
    """Close on a cube between the fingers and lift 10 cm: the cube rises and stays held."""
    report = RunGraspDemo(LoadScenario(), cube="green", hold_seconds=0.2)
    assert report.held
    assert report.cube_lift_m > 0.095
    assert 0.044 < report.gripper_opening_m < 0.051  # The fingers rest on the cube's faces.
    assert report.tracking_error_mm < 1.0


def test_without_closing_the_gripper_the_cube_stays_on_the_table():
    """The same motion with the gripper left open does not lift the cube (contact matters)."""
    report = RunGraspDemo(LoadScenario(), cube="green", hold_seconds=0.2, close_opening=0.085)
    assert not report.held
    assert abs(report.cube_lift_m) < 0.01


def test_camera_shows_the_cubes_and_the_robot(station, scenario):
    """The operator's view holds pixels of every cube colour and of the robot."""
    context = station.CreateDefaultContext()
    rgb = station.GetOutputPort("camera.rgb_image").Eval(context).data
    for cube in scenario.cubes.cubes:
        assert count_pixels_of_color(rgb, cube.rgba) >= 10, cube.name
    assert count_robot_blue_pixels(rgb) >= 50


def test_camera_view_changes_with_the_scene(scenario):
    """Moving the cubes off the table removes their colours from the image (not a fixed image)."""
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    red = plant.GetBodyByName("cube_red")
    plant.SetFreeBodyPose(plant_context, red, RigidTransform([5.0, 5.0, -3.0]))
    rgb = station.GetOutputPort("camera.rgb_image").Eval(context).data
    assert count_pixels_of_color(rgb, scenario.cubes.cubes[0].rgba) == 0
    assert count_pixels_of_color(rgb, scenario.cubes.cubes[1].rgba) >= 10


def test_object_positions_are_the_cube_centres_in_the_base_frame(station, scenario):
    """objects.positions lists the cubes in scenario order, resting on the table (z = 2.5 cm)."""
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    positions = station.GetOutputPort("objects.positions").Eval(context)
    for row, cube in zip(positions, scenario.cubes.cubes, strict=True):
        body = plant.GetBodyByName(f"cube_{cube.name}")
        np.testing.assert_allclose(row, plant.EvalBodyPoseInWorld(plant_context, body)
                                   .translation())
    np.testing.assert_allclose(positions[:, 2], scenario.cubes.size / 2)


def test_object_positions_are_the_body_poses_bit_for_bit_while_the_cubes_tumble(station):
    """Read from the floating joints' coordinates, not the body poses: exactly the body poses'
    translations, also for a cube dropped turned and tumbling (what the admittance reads)."""
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    _fix_inputs(station, context, station.GetOutputPort("ur5e.position_measured").Eval(context))
    red = plant.GetBodyByName("cube_red")
    plant.SetFreeBodyPose(plant_context, red, RigidTransform(RollPitchYaw(0.4, 0.3, 0.2),
                                                             [0.1, 0.45, 0.09]))
    bodies = [plant.GetBodyByName(f"cube_{name}") for name in ("red", "green", "blue", "yellow")]
    for _ in range(5):
        simulator.AdvanceTo(context.get_time() + 0.05)
        positions = station.GetOutputPort("objects.positions").Eval(context)
        poses = np.array([plant.EvalBodyPoseInWorld(plant_context, b).translation()
                          for b in bodies])
        assert positions.tobytes() == poses.tobytes()
    assert positions[0, 2] < 0.08  # It fell.


def test_object_positions_refuse_a_body_that_is_not_free(station):
    plant = station.GetSubsystemByName("plant")
    with pytest.raises(MirageError, match="wrist_3_link is welded or jointed"):
        ObjectPositions(plant, [plant.GetBodyByName("cube_red"),
                                plant.GetBodyByName("wrist_3_link")])


def test_same_seed_same_station_placement_other_seed_differs():
    """Two stations from one seed place the cubes identically; another seed does not."""
    def positions(seed):
        station = MakeStation(LoadScenario(data=f"seed: {seed}"))
        return station.GetOutputPort("objects.positions").Eval(station.CreateDefaultContext())

    np.testing.assert_array_equal(positions(4), positions(4))
    assert not np.allclose(positions(4), positions(5))


@pytest.mark.parametrize("seed", [11, 12])
def test_cubes_rest_still_on_the_table(seed):
    """Cubes dropped at their sampled poses settle without sliding or sinking."""
    station = MakeStation(LoadScenario(data=f"seed: {seed}"))
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    q0 = LoadScenario().arm.initial_positions
    _fix_inputs(station, context, q0)
    before = station.GetOutputPort("objects.positions").Eval(context).copy()
    simulator.AdvanceTo(1.0)
    after = station.GetOutputPort("objects.positions").Eval(context)
    np.testing.assert_allclose(after, before, atol=1e-3)
