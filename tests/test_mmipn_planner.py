"""The MMIPN grasp planner in the teleop diagram: the supervised grasp goes to the estimate."""

import dataclasses

import numpy as np
import pytest
from test_teleop_diagram import HAND_START, Rig, _reach_toward

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.systems.mmipn_grasp_planner import DefaultCheckpoint, MmipnGraspPlanner


def _unit(v):
    return np.asarray(v) / np.linalg.norm(v)


def test_an_estimate_outside_the_workspace_falls_back_to_vertical():
    """A wild estimate (out of the workspace) is not followed: straight below the gripper."""
    from pydrake.math import RigidTransform

    from mirage_drake.core.grasp_planning import GraspRequest

    planner = MmipnGraspPlanner(workspace=(-0.55, 0.55, 0.15, 0.85))
    request = GraspRequest(time=0.0, X_RT=RigidTransform([0.1, 0.4, 0.2]),
                           objects_positions=np.zeros((4, 3)), robot_positions=np.zeros((3, 3)),
                           gaze=np.zeros((3, 12)),
                           camera_image=lambda: np.zeros((160, 160, 3), np.uint8))
    for wild in ([0.84, -0.51, 0.02], [np.nan, 0.4, 0.02], [0.1, 2.0, 0.02]):
        planner._estimator.estimate = lambda *args, wild=wild: np.array(wild)
        np.testing.assert_allclose(planner.Plan(request), [0.1, 0.4, 0.013])
    assert planner.fallbacks == 3
    planner._estimator.estimate = lambda *args: np.array([0.2, 0.5, 0.03])
    np.testing.assert_allclose(planner.Plan(request), [0.2, 0.5, 0.013])
    assert planner.fallbacks == 3


def test_snap_radius_grasps_the_centre_of_the_object_the_estimate_is_near():
    """With snap_radius an estimate near a cube grasps the cube's centre; one far from every
    cube, or a fallback, is left as it is; 0 (the default) never snaps."""
    from pydrake.math import RigidTransform

    from mirage_drake.core.grasp_planning import GraspRequest

    cubes = np.array([[0.0, 0.5, 0.025], [0.12, 0.5, 0.025], [np.nan, np.nan, np.nan]])
    request = GraspRequest(time=0.0, X_RT=RigidTransform([0.3, 0.4, 0.2]),
                           objects_positions=cubes, robot_positions=np.zeros((3, 3)),
                           gaze=np.zeros((3, 12)),
                           camera_image=lambda: np.zeros((160, 160, 3), np.uint8))
    snapping = MmipnGraspPlanner(snap_radius=0.04)
    plain = MmipnGraspPlanner()
    cases = [([0.09, 0.48, 0.02], [0.12, 0.5]),  # 3.6 cm from the second cube: its centre.
             ([0.06, 0.45, 0.02], [0.06, 0.45]),  # 7 cm from both: the estimate.
             ([0.9, 0.5, 0.02], [0.3, 0.4])]  # Outside the workspace: below the gripper.
    for estimate, expected in cases:
        for planner in (snapping, plain):
            planner._estimator.estimate = lambda *args, e=estimate: np.array(e)
        np.testing.assert_allclose(snapping.Plan(request), [*expected, 0.013])
        plain_expected = expected if estimate[0] > 0.55 else estimate[:2]
        np.testing.assert_allclose(plain.Plan(request), [*plain_expected, 0.013])
    assert (snapping.snapped, snapping.fallbacks) == (1, 1)
    assert (plain.snapped, plain.fallbacks) == (0, 1)


def test_the_packaged_checkpoint_loads():
    """The small default checkpoint ships in the package and loads."""
    assert DefaultCheckpoint().is_file()


def test_a_packaged_checkpoint_by_name_plans_and_a_wrong_name_says_which_exist():
    """teleop.mmipn.checkpoint: clutter_cues (the select variant, which looks at the view)
    plans a grasp at one of the cubes; a name that is neither packaged nor a file is refused."""
    from pydrake.math import RigidTransform

    from mirage_drake.core.errors import MirageError
    from mirage_drake.core.grasp_planning import GraspRequest

    planner = MmipnGraspPlanner("clutter_cues")
    assert planner.HasInputPort("camera_image")
    cubes = np.array([[-0.06 + 0.06 * i, 0.5, 0.025] for i in range(3)])
    renders = []
    request = GraspRequest(time=0.0, X_RT=RigidTransform([0.0, 0.5, 0.12]),
                           objects_positions=cubes, robot_positions=np.tile([0, 0.5, 0.12], (3, 1)),
                           gaze=np.zeros((3, 12)),
                           camera_image=lambda: renders.append(1) or np.zeros((160, 160, 3),
                                                                               np.uint8))
    target = planner.Plan(request)
    assert renders == [1] and planner.fallbacks == 0
    # The select variant answers with one of the objects: the grasp is at a cube's centre.
    assert np.min(np.linalg.norm(cubes[:, :2] - target[:2], axis=1)) < 1e-6
    with pytest.raises(MirageError, match="clutter_cues, clutter_mmipn"):
        MmipnGraspPlanner("clutter")


def test_supervised_grasp_goes_to_the_mmipn_estimate():
    """Condition mmipn: the A press plans with MMIPN once; the grasp target is its estimate and
    the TCP descends there."""
    probe = Rig(lambda t: OperatorInput(controller_position=HAND_START))
    cube, tcp0 = probe.cube("red"), probe.tcp()
    reach = _reach_toward(cube[:2], tcp0, probe.scenario)
    planner = MmipnGraspPlanner(grasp_height=probe.scenario.teleop.grasp.grasp_height)
    # Eyes where the scenario's operator stands, both looking at the cube (headset frame).
    calibration = HeadsetCalibration(probe.scenario)
    eye = np.asarray(probe.scenario.camera.eye_position)
    left, right = (calibration.A.T @ (eye + [0, dy, 0]) for dy in (0.0315, -0.0315))
    gaze = {"gaze_left_origin": left, "gaze_right_origin": right,
            "gaze_left_direction": _unit(calibration.A.T @ (cube - eye)),
            "gaze_right_direction": _unit(calibration.A.T @ (cube - eye)),
            "head_position": calibration.A.T @ eye}

    def script(t):
        return dataclasses.replace(reach(t, button_at=2.6), **gaze)

    rig = Rig(script, condition="mmipn", grasp_planner=planner)
    lowest = None  # The lowest commanded TCP (the guard's output) during the grasp.
    teleop_context = rig.teleop.GetMyContextFromRoot(rig.context)
    while rig.context.get_time() < 7.0:
        rig.advance(rig.context.get_time() + 0.05)
        p = rig.teleop.GetOutputPort("X_RT_guarded").Eval(teleop_context).translation().copy()
        if planner.estimates and (lowest is None or p[2] < lowest[2]):
            lowest = p
    assert len(planner.estimates) == 1
    assert planner.fallbacks == 0
    estimate = planner.estimates[0]
    target = rig.teleop.GetOutputPort("grasp_target").Eval(
        rig.teleop.GetMyContextFromRoot(rig.context))
    np.testing.assert_allclose(target[:2], estimate[:2])
    assert target[2] == pytest.approx(rig.scenario.teleop.grasp.grasp_height)
    np.testing.assert_allclose(lowest, [estimate[0], estimate[1], target[2]], atol=2e-3)


def test_a_cue_checkpoint_measures_gaze_in_the_scenarios_calibration():
    """teleop.mmipn.checkpoint: clutter_cues measures each cube against the gaze rays in the
    robot frame: the teleop diagram gives its planner the scenario's headset_to_robot and
    headset_to_robot_offset (here not the default mirror, and a headset 1.5 m from the robot's
    origin), and with the gripper stopped between two cubes the planner picks the one the eyes
    are on; measured with another mirror, or without the offset, the same rays do not."""
    from mirage_drake.mmipn.model import SetHeadsetToRobot
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.headset import HeadsetCalibration
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

    mirror = [-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]  # det -1, not the default
    offset = [0.3, 1.5, -0.4]
    scenario = LoadScenario(data="teleop: {condition: mmipn, mmipn: {checkpoint: clutter_cues}, "
                            f"mapping: {{headset_to_robot: {mirror}, "
                            f"headset_to_robot_offset: {offset}}}}}")
    teleop = MakeTeleopDiagram(scenario, source=ScriptedOperatorSource(
        lambda t: OperatorInput(controller_position=HAND_START)))
    planner = teleop.GetSubsystemByName("grasp_planner")
    calibration = HeadsetCalibration(scenario)
    A = calibration.A
    branches = planner._estimator.model.branches
    np.testing.assert_array_equal(branches.headset_to_robot_matrix.numpy(), A)
    np.testing.assert_allclose(branches.headset_to_robot_offset.numpy(), offset)
    picks = [_PickBetweenTwoCubes(planner, calibration, looked_at) for looked_at in (0, 1)]
    assert picks == [0, 1]
    SetHeadsetToRobot(planner._estimator.model, A)  # The offset forgotten.
    assert [_PickBetweenTwoCubes(planner, calibration, i) for i in (0, 1)] != [0, 1]
    SetHeadsetToRobot(planner._estimator.model, HeadsetCalibration(LoadScenario()).A, offset)
    assert [_PickBetweenTwoCubes(planner, calibration, i) for i in (0, 1)] != [0, 1]


def _PickBetweenTwoCubes(planner, calibration, looked_at) -> int:
    """The cube (of three 6 cm apart) the planner grasps with the gripper stopped halfway
    between cubes 0 and 1 and both eyes on cube ``looked_at`` (gaze in the headset frame of
    ``calibration``)."""
    from pydrake.math import RigidTransform

    from mirage_drake.core.grasp_planning import GraspRequest

    cubes = np.array([[-0.06, 0.5, 0.025], [0.0, 0.5, 0.025], [0.06, 0.5, 0.025]])
    eye = np.array([0.0, -0.2, 0.6])
    rays = []
    for dx in (0.0315, -0.0315):
        origin = eye + [dx, 0.0, 0.0]
        direction = (cubes[looked_at] - origin) / np.linalg.norm(cubes[looked_at] - origin)
        rays += [calibration.A.T @ (origin - calibration.offset), calibration.A.T @ direction]
    tcp = np.array([[-0.03, 0.5, 0.1]] * 3)
    request = GraspRequest(time=0.0, X_RT=RigidTransform(tcp[-1]), objects_positions=cubes,
                           robot_positions=tcp, gaze=np.tile(np.concatenate(rays), (3, 1)),
                           camera_image=lambda: np.zeros((160, 160, 3), np.uint8))
    return int(np.argmin(np.linalg.norm(cubes[:, :2] - planner.Plan(request)[:2], axis=1)))
