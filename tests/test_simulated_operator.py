"""The simulated operator: its pure-numpy cores, its profiles, and the system in the teleop loop."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.yaml import yaml_dump_typed
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from mirage_drake.core.errors import MirageError, ScenarioError
from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.operator_model import (
    AvailableOperatorProfiles,
    LoadOperatorProfile,
    LoadOperatorProfileFromText,
    OperatorProfile,
    ParticipantProfile,
)
from mirage_drake.operator_model.gaze import (
    ClosestApproach,
    EyeRays,
    LookAtRotation,
    QuaternionFromRotationMatrix,
    VergenceDepthError,
)
from mirage_drake.operator_model.perception import (
    ParallaxEndpoint,
    PerceivedAlignmentError,
    PerceiveOffset,
    SamplePerceptionDraw,
    ViewingRay,
)
from mirage_drake.operator_model.reach import (
    MIN_JERK_PEAK_SPEED_FACTOR,
    FittsDuration,
    FractionWithinRange,
    MinJerkPosition,
    MinJerkSpeed,
    ScatterEndpoint,
)
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.operator_source import MakeSimulatedOperator
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.simulated_operator import Phase, SimulatedOperator

EYE_R = np.array([-0.75, -0.15, 0.85])  # The default scenario's eye position (m, robot frame).
UP_H = np.array([0.0, 1.0, 0.0])  # Unity's up.


# Gaze geometry.


def test_noise_free_eye_rays_meet_at_the_fixation_point():
    """Without noise both eye rays pass through the fixation point and meet there."""
    head, right = np.array([0.1, 1.5, -0.2]), np.array([1.0, 0.0, 0.0])
    for fixation in ([0.3, 0.9, 0.6], [-0.4, 0.8, 1.2], [0.0, 1.5, 0.25]):
        left, d_left, right_eye, d_right = EyeRays(head, right, 0.063, fixation, UP_H)
        np.testing.assert_allclose(np.linalg.norm(right_eye - left), 0.063)
        np.testing.assert_allclose(0.5 * (left + right_eye), head)
        point, gap = ClosestApproach(left, d_left, right_eye, d_right)
        np.testing.assert_allclose(point, fixation, atol=1e-9)
        assert gap < 1e-9


@pytest.mark.parametrize("distance", [0.3, 0.5])
def test_vergence_point_scatters_in_depth_as_z2_dtheta_over_ipd(distance):
    """With the profile's per-eye noise the vergence point's depth error has the spread
    z^2 * dtheta / IPD (dtheta = sqrt(2) * per-eye sigma) and is biased toward the observer."""
    gaze = LoadOperatorProfile("expert").gaze
    ipd = LoadOperatorProfile("expert").head.ipd
    sigma = np.deg2rad(np.hypot(gaze.fixation_offset_deg, gaze.jitter_deg))  # Per eye, axis.
    rng = np.random.default_rng(11)
    head, right = np.zeros(3), np.array([1.0, 0.0, 0.0])
    fixation = np.array([0.05, -0.1, distance])
    depth = np.linalg.norm(fixation)
    errors = []
    for _ in range(3000):
        angles = sigma * rng.standard_normal((2, 2))
        rays = EyeRays(head, right, ipd, fixation, UP_H, angles[0], angles[1])
        point, _ = ClosestApproach(*rays)
        errors.append(np.linalg.norm(point - head) - depth)
    expected = VergenceDepthError(depth, np.sqrt(2) * sigma, ipd)
    spread = np.median(np.abs(errors)) / 0.6745  # A robust standard deviation.
    assert spread == pytest.approx(expected, rel=0.1)
    assert np.median(errors) < 0  # Wang, Holmqvist & Alexa 2019: toward the observer.


def test_head_orientation_quaternion_matches_drake():
    """The look-at rotation is proper and its quaternion is Drake's."""
    for forward in ([0.6, -0.5, 0.6], [0.0, 0.0, 1.0], [-0.3, -0.9, -0.2]):
        R = LookAtRotation(forward, UP_H)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], np.asarray(forward) / np.linalg.norm(forward))
        q = QuaternionFromRotationMatrix(R)
        np.testing.assert_allclose(RotationMatrix(Quaternion(q)).matrix(), R, atol=1e-12)


# Reaching.


def test_min_jerk_reach_is_straight_with_a_bell_shaped_speed_peaking_at_1_875_d_over_t():
    """A minimum-jerk reach stays on the line, its speed is a symmetric bell with a single
    peak at mid-time equal to 1.875 D/T, and it starts and ends at rest."""
    start, end, duration = np.array([0.1, 1.2, 0.3]), np.array([0.4, 1.0, 0.7]), 0.8
    t = np.linspace(0.0, duration, 801)
    path = MinJerkPosition(start, end, duration, t)
    direction = (end - start) / np.linalg.norm(end - start)
    off_line = (path - start) - np.outer((path - start) @ direction, direction)
    assert np.abs(off_line).max() < 1e-12
    speed = np.linalg.norm(np.gradient(path, t, axis=0), axis=1)
    distance = np.linalg.norm(end - start)
    assert speed.max() == pytest.approx(MIN_JERK_PEAK_SPEED_FACTOR * distance / duration, rel=1e-3)
    assert t[np.argmax(speed)] == pytest.approx(duration / 2, abs=2e-3)
    np.testing.assert_allclose(speed, speed[::-1], atol=1e-3)  # Symmetric.
    rising = np.diff(speed[: len(t) // 2])
    assert np.all(rising > -1e-9)  # One peak: rises to the middle (and falls after, by symmetry).
    np.testing.assert_allclose(MinJerkSpeed(distance, duration, t), speed, atol=2e-3)
    assert speed[0] < 1e-3 and speed[-1] < 1e-3


def test_fitts_duration_grows_with_the_index_of_difficulty():
    """T = a + b log2(1 + D/W): longer for farther or narrower targets, never below the floor."""
    law = dict(intercept=0.2, slope=0.18, min_duration=0.15)
    assert FittsDuration(0.3, 0.04, **law) == pytest.approx(0.2 + 0.18 * np.log2(1 + 0.3 / 0.04))
    assert FittsDuration(0.6, 0.04, **law) > FittsDuration(0.3, 0.04, **law)
    assert FittsDuration(0.3, 0.02, **law) > FittsDuration(0.3, 0.04, **law)
    assert FittsDuration(0.0, 0.04, intercept=0.0, slope=0.1, min_duration=0.15) == 0.15


def test_endpoint_scatter_is_elongated_along_the_movement():
    """Extent error (along the movement) exceeds direction error (across it), as configured."""
    rng = np.random.default_rng(5)
    displacement = np.array([0.2, 0.0, 0.2])
    along = displacement / np.linalg.norm(displacement)
    errors = np.array(
        [
            ScatterEndpoint(displacement, rng, extent_error=0.08, direction_error_deg=2.0)
            - displacement
            for _ in range(4000)
        ]
    )
    along_error = errors @ along
    across_error = errors - np.outer(along_error, along)
    length = np.linalg.norm(displacement)
    assert np.std(along_error) == pytest.approx(0.08 * length, rel=0.1)
    assert np.sqrt(np.mean(np.sum(across_error**2, 1)) / 2) == pytest.approx(
        np.tan(np.deg2rad(2.0)) * length, rel=0.1
    )
    assert np.std(along_error) > 2 * np.sqrt(np.mean(np.sum(across_error**2, 1)) / 2)


def test_a_stroke_stops_at_the_edge_of_the_comfortable_range():
    """The fraction of a planned move that stays inside the comfortable sphere."""
    center = np.zeros(3)
    assert FractionWithinRange(center, [0.6, 0.0, 0.0], center, 0.3) == pytest.approx(0.5)
    assert FractionWithinRange(center, [0.1, 0.0, 0.0], center, 0.3) == 1.0
    assert FractionWithinRange([0.29, 0, 0], [0.1, 0.0, 0.0], center, 0.3) == pytest.approx(0.1)
    assert FractionWithinRange([0.4, 0, 0], [0.1, 0.0, 0.0], center, 0.3) == 0.0  # Re-clutch.


# Perception.


def test_perceived_depth_error_lies_along_the_viewing_ray_with_the_configured_bias():
    """Without lateral noise the error of a perceived offset is parallel to the viewing ray,
    and on average it is depth_bias times the offset's component along the ray."""
    profile = LoadOperatorProfile("novice").perception
    cube = np.array([0.1, 0.4, 0.025])
    ray, distance = ViewingRay(EYE_R, cube)
    offset = np.array([-0.05, 0.03, 0.12])  # The TCP relative to the grasp point.
    rng = np.random.default_rng(2)
    errors = []
    for _ in range(4000):
        draw = SamplePerceptionDraw(rng, depth_noise=profile.depth_noise, lateral_noise_deg=0.0)
        errors.append(
            PerceiveOffset(offset, ray, distance, depth_bias=profile.depth_bias, draw=draw) - offset
        )
    errors = np.array(errors)
    along = errors @ ray
    np.testing.assert_allclose(errors - np.outer(along, ray), 0.0, atol=1e-12)
    standard_error = profile.depth_noise * distance / np.sqrt(len(errors))
    expected = profile.depth_bias * (offset @ ray)
    assert profile.depth_bias < 0 and offset @ ray < 0  # The TCP above is nearer the eye.
    assert np.mean(along) == pytest.approx(expected, abs=4 * standard_error)
    assert np.mean(along) > 0  # Compressed: judged farther along the ray than it is.
    assert np.std(along) == pytest.approx(profile.depth_noise * distance, rel=0.1)


def test_depth_compression_leaves_the_aligned_tcp_short_toward_the_operator():
    """A noise-free operator correcting until the TCP seems above the cube ends displaced
    toward the eye (the parallax), more with stronger compression or a higher TCP; with no
    bias it ends exactly above."""
    cube = np.array([0.1, 0.4, 0.025])
    grasp_point = np.array([cube[0], cube[1], 0.013])
    toward_eye = (EYE_R[:2] - cube[:2]) / np.linalg.norm(EYE_R[:2] - cube[:2])
    shifts = {}
    for bias, height in ((-0.26, 0.08), (-0.12, 0.08), (-0.26, 0.15), (0.0, 0.08)):
        tcp = ParallaxEndpoint(grasp_point, cube, EYE_R, tcp_height=height, depth_bias=bias)
        seen = PerceivedAlignmentError(
            tcp, grasp_point, cube, EYE_R, pre_grasp_height=height, depth_bias=bias
        )
        np.testing.assert_allclose(seen[:2], 0.0, atol=1e-12)  # The corrections' fixed point.
        shifts[bias, height] = (tcp[:2] - cube[:2]) @ toward_eye
    assert shifts[0.0, 0.08] == pytest.approx(0.0, abs=1e-12)
    assert 0 < shifts[-0.12, 0.08] < shifts[-0.26, 0.08] < shifts[-0.26, 0.15]


# Profiles.


def test_shipped_profiles_load_by_name_and_differ_where_the_design_says():
    """novice and expert ship and load by name; the novice judges depth worse, trembles more,
    reacts and verifies slower and glances at the gripper more often."""
    assert {"novice", "expert"} <= set(AvailableOperatorProfiles())
    novice, expert = LoadOperatorProfile("novice"), LoadOperatorProfile("expert")
    assert (novice.name, expert.name) == ("novice", "expert")
    assert novice.perception.depth_bias < expert.perception.depth_bias < 0
    assert novice.perception.depth_noise > expert.perception.depth_noise
    assert novice.hand.tremor_rms > expert.hand.tremor_rms
    assert novice.timing.reaction_time > expert.timing.reaction_time
    assert novice.timing.verification_time > expert.timing.verification_time
    assert novice.gaze.gripper_glance_probability > expert.gaze.gripper_glance_probability
    assert tuple(expert.hand.tremor_band) == (8.0, 12.0)


def test_a_yaml_file_of_the_dataclass_loads(tmp_path):
    """A dumped profile loads back equal; a partial file keeps the defaults elsewhere."""
    profile = dataclasses.replace(LoadOperatorProfile("novice"), name="mine")
    full = tmp_path / "mine.yaml"
    full.write_text(yaml_dump_typed(profile))
    assert LoadOperatorProfile(full) == profile
    partial = tmp_path / "partial.yaml"
    partial.write_text("name: slow\ntiming: {reaction_time: 0.8}\n")
    loaded = LoadOperatorProfile(str(partial))
    assert loaded.timing.reaction_time == 0.8
    assert loaded.reach == OperatorProfile().reach


def test_a_yaml_file_on_a_base_profile_changes_only_what_it_names(tmp_path):
    path = tmp_path / "slow_novice.yaml"
    path.write_text("base: novice\nname: slow_novice\ntiming: {reaction_time: 0.9}\n")
    novice, slow = LoadOperatorProfile("novice"), LoadOperatorProfile(path)
    assert slow.timing.reaction_time == 0.9 and slow.name == "slow_novice"
    assert dataclasses.replace(slow, name="novice", timing=novice.timing) == novice


def test_an_unknown_field_fails_naming_it(tmp_path):
    """An unknown key, a mistyped value and an out-of-range value each name their field."""
    path = tmp_path / "bad.yaml"
    path.write_text("reach: {fitts_slop: 0.2}\n")
    with pytest.raises(ScenarioError, match=r"reach\.fitts_slop"):
        LoadOperatorProfile(path)
    path.write_text("gaze: {saccade_rate: fast}\n")
    with pytest.raises(ScenarioError, match=r"gaze\.saccade_rate"):
        LoadOperatorProfile(path)
    path.write_text("gaze: {gripper_glance_probability: 1.5}\n")
    with pytest.raises(ScenarioError, match=r"gaze\.gripper_glance_probability"):
        LoadOperatorProfile(path)


def test_an_unknown_profile_name_lists_the_shipped_ones():
    """A name that is neither shipped nor a file fails and lists novice and expert."""
    with pytest.raises(ScenarioError, match="expert.*novice"):
        LoadOperatorProfile("grandmaster")


def test_participant_variants_differ_per_seed_and_are_reproducible():
    """Each participant seed scales the parameters by its own factors; the same seed gives the
    same participant; device parameters and integers stay; spreads are as configured."""
    expert = LoadOperatorProfile("expert")
    a, a_again, b = (ParticipantProfile(expert, s) for s in (1, 1, 2))
    assert a == a_again and a != b and a.name == "expert_p1"
    assert a.timing.reaction_time != expert.timing.reaction_time
    assert a.reach.max_corrections == expert.reach.max_corrections
    factors = (
        np.array(
            [ParticipantProfile(expert, s, spread=0.15).timing.reaction_time for s in range(400)]
        )
        / expert.timing.reaction_time
    )
    assert np.std(np.log(factors)) == pytest.approx(0.15, rel=0.15)
    same = ParticipantProfile(expert, 3, spreads={"timing.reaction_time": 0.0})
    assert same.timing.reaction_time == expert.timing.reaction_time


# The system on its own (inputs fixed: a robot that never moves).


def _standalone_operator(seed, profile="expert", target=0, seconds=3.0):
    """Runs a SimulatedOperator against fixed inputs; returns its messages and phases."""
    if isinstance(profile, str):
        profile = LoadOperatorProfile(profile)
    operator = SimulatedOperator(
        profile, calibration=HeadsetToRobot(), k_m=0.3, eye_position_R=EYE_R, seed=seed
    )
    simulator = Simulator(operator)
    context = simulator.get_mutable_context()
    operator.GetInputPort("target_index").FixValue(context, [float(target)])
    operator.GetInputPort("objects_positions").FixValue(
        context, np.array([[0.3, 0.55, 0.025], [0.1, 0.4, 0.025]])
    )
    operator.GetInputPort("X_RT_measured").FixValue(
        context, RigidTransform(RotationMatrix.MakeXRotation(np.pi), [-0.13, 0.49, 0.33])
    )
    operator.GetInputPort("supervised").FixValue(context, [0.0])
    operator.GetInputPort("gripper_position_measured").FixValue(context, [0.085])
    simulator.Initialize()
    messages, phases = [], []
    for k in range(1, int(seconds * operator.headset_rate())):
        simulator.AdvanceTo(k / operator.headset_rate())
        messages.append(operator.GetOutputPort("operator_input").Eval(context))
        phases.append(Phase(int(operator.GetOutputPort("phase").Eval(context)[0])))
    return operator, messages, phases


def _as_arrays(messages):
    return [
        np.concatenate(
            [
                [m.time, m.grip, m.button_a],
                m.controller_position,
                m.head_position,
                m.head_orientation,
                m.gaze_vector(),
            ]
        )
        for m in messages
    ]


def test_same_seed_gives_identical_operator_input_streams():
    """Two runs with one seed produce the same stream, bit for bit; another seed does not."""
    _, first, _ = _standalone_operator(seed=4)
    _, again, _ = _standalone_operator(seed=4)
    _, other, _ = _standalone_operator(seed=5)
    np.testing.assert_array_equal(_as_arrays(first), _as_arrays(again))
    assert not np.array_equal(_as_arrays(first), _as_arrays(other))


def test_head_and_gaze_are_in_the_headset_frame_and_verge_near_the_fixation():
    """The head sits at A^T eye (plus a little sway) looking at the workspace; the eyes are an
    IPD apart around it; their rays verge near the target or the gripper; the controller keeps
    the identity orientation."""
    operator, messages, _ = _standalone_operator(seed=1, seconds=2.0)
    A = HeadsetToRobot().A
    ipd = operator.profile().head.ipd
    cube_H, tcp_H = A.T @ np.array([0.3, 0.55, 0.025]), A.T @ np.array([-0.13, 0.49, 0.33])
    near = 0
    for m in messages:
        np.testing.assert_allclose(m.head_position, A.T @ EYE_R, atol=0.03)
        np.testing.assert_allclose(np.linalg.norm(m.gaze_right_origin - m.gaze_left_origin), ipd)
        np.testing.assert_allclose(
            0.5 * (m.gaze_left_origin + m.gaze_right_origin), m.head_position
        )
        np.testing.assert_allclose(m.controller_orientation, [1, 0, 0, 0])
        # Rays point at one of the two things the operator looks at (within a few degrees).
        for origin, direction in (
            (m.gaze_left_origin, m.gaze_left_direction),
            (m.gaze_right_origin, m.gaze_right_direction),
        ):
            angles = [
                np.degrees(
                    np.arccos(np.clip(direction @ (p - origin) / np.linalg.norm(p - origin), -1, 1))
                )
                for p in (cube_H, tcp_H)
            ]
            assert min(angles) < 6.0
        point, _ = ClosestApproach(
            m.gaze_left_origin, m.gaze_left_direction, m.gaze_right_origin, m.gaze_right_direction
        )
        near += min(np.linalg.norm(point - cube_H), np.linalg.norm(point - tcp_H)) < 0.6
    assert near > 0.8 * len(messages)
    # The head's forward axis (Unity +z), turned by the head's rotation, then mirrored into R.
    R_R = HeadsetToRobot().rotation_matrix(messages[0].head_orientation).matrix()
    forward_R = R_R @ (A @ [0.0, 0.0, 1.0])
    to_workspace = np.array([0.0, 0.45, 0.0]) - EYE_R
    assert forward_R @ to_workspace / np.linalg.norm(to_workspace) > 0.99


def test_the_hand_stays_in_its_comfortable_range_by_re_clutching():
    """A target out of reach of one stroke: the hand never leaves its comfortable range (plus
    endpoint scatter), the grip is released and pressed again, and the A button is pressed
    once (a single rising edge) after the verification time."""
    novice = LoadOperatorProfile("novice")
    # The robot never moves here, so every look would find the whole error again: no
    # corrections, only the approach.
    novice = dataclasses.replace(novice, reach=dataclasses.replace(novice.reach, max_corrections=0))
    operator, messages, phases = _standalone_operator(
        seed=2, profile=novice, target=1, seconds=12.0
    )
    profile = operator.profile()
    rest = operator.hand_rest_H()
    reach = max(np.linalg.norm(m.controller_position - rest) for m in messages)
    assert reach < 1.3 * profile.hand.comfortable_range
    grip = np.array([m.grip for m in messages])
    button = np.array([m.button_a for m in messages])
    first_press = int(np.argmax(button))
    assert button.any() and np.sum(np.diff(button[: first_press + 20].astype(int)) == 1) == 1
    assert np.sum(np.diff(grip[:first_press].astype(int)) == 1) >= 2  # Re-engaged at least once.
    assert Phase.RETURN in phases[:first_press]
    verify = [i for i in range(first_press) if phases[i] == Phase.VERIFY]
    held = (len(verify) + 1) / operator.headset_rate()
    assert held == pytest.approx(profile.timing.verification_time,
                                 abs=2.5 / operator.headset_rate())


# In the teleoperation loop.


def _operator_for(scenario, seed):
    return SimulatedOperator(
        LoadOperatorProfile("expert"),
        calibration=HeadsetCalibration(scenario),
        k_m=scenario.teleop.mapping.k_m,
        eye_position_R=scenario.camera.eye_position,
        seed=seed,
        grasp_height=scenario.teleop.grasp.grasp_height,
        look_at_R=scenario.camera.target_position,
    )


def test_an_expert_in_the_baseline_loop_decides_to_grasp_above_the_first_cube():
    """An expert with the first cube as the target drives the robot there (re-clutching),
    presses A once it believes the gripper is aligned, and the TCP is then within 4 cm
    horizontally of the cube; the supervised grasp runs."""
    scenario = LoadScenario(data="teleop: {condition: baseline}")
    # MakeTeleopDiagram connects the operator's senses by port name and exports target_index.
    teleop = MakeTeleopDiagram(scenario, source=_operator_for(scenario, seed=0))
    builder = DiagramBuilder()
    builder.AddNamedSystem("teleop", teleop)
    target = builder.AddNamedSystem("target_index", ConstantVectorSource([0.0]))
    builder.Connect(target.get_output_port(), teleop.GetInputPort("target_index"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    teleop_context = teleop.GetMyContextFromRoot(context)
    station = teleop.GetSubsystemByName("station")
    operator = teleop.GetSubsystemByName("operator_source")
    operator_context = operator.GetMyContextFromRoot(context)
    simulator.Initialize()
    cube = (
        station.GetOutputPort("objects.positions")
        .Eval(station.GetMyContextFromRoot(context))[0]
        .copy()
    )
    supervised_seen = False
    while context.get_time() < 20.0 and not supervised_seen:
        simulator.AdvanceTo(context.get_time() + 0.1)
        supervised_seen = teleop.GetOutputPort("supervised").Eval(teleop_context)[0] > 0.5
    assert supervised_seen
    assert operator.GetOutputPort("grasp_decisions").Eval(operator_context)[0] == 1
    assert Phase(int(operator.GetOutputPort("phase").Eval(operator_context)[0])) in (
        Phase.PRESS,
        Phase.AWAIT_GRASP,
    )
    # The vertical planner grasps straight below the TCP as it was at the press.
    grasp_target = teleop.GetOutputPort("grasp_target").Eval(teleop_context)
    assert np.linalg.norm(grasp_target[:2] - cube[:2]) < 0.04
    assert context.get_time() > 2.0  # It took a human-like while, with re-clutching.


def test_the_mechanics_name_each_correction_and_the_time_of_each_part():
    """A TCP straight above the target but 5 cm higher than the operator aims (the pre-grasp
    height), that never moves, and an operator who perceives exactly: every look finds the same
    5 cm height error, so the attempt has the profile's three corrective strokes, each of kind
    height and size 5 cm, four looks (three corrections and the last), none at a moving TCP;
    its react part is the reaction time."""
    from mirage_drake.operator_model.mechanics import CorrectionKind

    expert = LoadOperatorProfile("expert")
    exact = dataclasses.replace(
        expert,
        perception=dataclasses.replace(expert.perception, depth_bias=0.0, depth_noise=0.0,
                                       lateral_noise_deg=0.0),
        reach=dataclasses.replace(expert.reach, extent_error=0.0, direction_error_deg=0.0))
    aim = exact.reach.pre_grasp_height  # The TCP's height above the table it aims at.
    operator = SimulatedOperator(exact, calibration=HeadsetToRobot(), k_m=0.3,
                                 eye_position_R=EYE_R, seed=1)
    mechanics = operator.GetOutputPort("mechanics").Eval(operator.CreateDefaultContext())
    assert mechanics.judgments == 0  # A fresh context: nothing done yet.
    done = operator.GetOutputPort("mechanics").Eval(
        _RunUntilThePress(operator, exact, tcp=(0.3, 0.55, aim + 0.05)))
    assert [c.kind for c in done.corrections] == ["height"] * exact.reach.max_corrections
    for correction in done.corrections:
        assert correction.size_m == pytest.approx(0.05, abs=1e-9)
        assert correction.tcp_speed_m_s == 0.0
    assert (done.judgments, done.judged_moving) == (exact.reach.max_corrections + 1, 0)
    seconds = dict(done.AsDict()["seconds"])
    assert seconds["react"] == pytest.approx(exact.timing.reaction_time, abs=1.5 / 90)
    assert seconds["transport"] > 0 and seconds["correcting"] > 0 and seconds["verifying"] > 0
    # The kinds by geometry: the eyes at the origin, the target 1 m along +y.
    assert CorrectionKind([0.0, 0.02, 0.01], [0, 0, 0], [0, 1, 0]) == "depth"
    assert CorrectionKind([0.02, 0.01, 0.01], [0, 0, 0], [0, 1, 0]) == "sideways"
    assert CorrectionKind([0.01, 0.01, -0.03], [0, 0, 0], [0, 1, 0]) == "height"


def _RunUntilThePress(operator, profile, tcp):
    """The operator's context once it has pressed A, against a TCP at ``tcp``."""
    simulator = Simulator(operator)
    context = simulator.get_mutable_context()
    operator.GetInputPort("target_index").FixValue(context, [0.0])
    operator.GetInputPort("objects_positions").FixValue(
        context, np.array([[0.3, 0.55, 0.025], [0.1, 0.4, 0.025]]))
    operator.GetInputPort("X_RT_measured").FixValue(
        context, RigidTransform(RotationMatrix.MakeXRotation(np.pi), list(tcp)))
    operator.GetInputPort("supervised").FixValue(context, [0.0])
    operator.GetInputPort("gripper_position_measured").FixValue(context, [0.085])
    simulator.Initialize()
    while Phase(int(operator.GetOutputPort("phase").Eval(context)[0])) != Phase.PRESS:
        assert context.get_time() < 30.0, "no press within 30 s"
        simulator.AdvanceTo(context.get_time() + 1.0 / operator.headset_rate())
    return context


def _exact(profile_name="expert", **strategy):
    """A profile that perceives and moves exactly, with the given strategy fields."""
    base = LoadOperatorProfile(profile_name)
    return dataclasses.replace(
        base,
        perception=dataclasses.replace(base.perception, depth_bias=0.0, depth_noise=0.0,
                                       lateral_noise_deg=0.0),
        reach=dataclasses.replace(base.reach, extent_error=0.0, direction_error_deg=0.0),
        strategy=dataclasses.replace(base.strategy, **strategy))


def test_adaptation_learns_the_share_of_each_surprise_and_is_off_by_default():
    """A TCP 5 cm too high that never moves: each look after a planned motion finds that the
    robot did not move by the 5 cm meant, and learns adaptation_rate of it: four looks learn
    (after the transport and each of three corrections), so the bias is 4 x 0.2 x 5 cm up. The
    shipped profiles do not adapt."""
    assert LoadOperatorProfile("novice").strategy.adaptation_rate == 0.0
    assert LoadOperatorProfile("novice").strategy.wait_for_still_speed == 0.0
    profile = _exact(adaptation_rate=0.2)
    operator = SimulatedOperator(profile, calibration=HeadsetToRobot(), k_m=0.3,
                                 eye_position_R=EYE_R, seed=1)
    context = _RunUntilThePress(operator, profile,
                                tcp=(0.3, 0.55, profile.reach.pre_grasp_height + 0.05))
    bias = operator.GetOutputPort("robot_model_bias").Eval(context)
    np.testing.assert_allclose(bias, [0.0, 0.0, 4 * 0.2 * 0.05], atol=1e-9)


def test_move_and_wait_looks_only_at_a_still_tcp():
    """A TCP that creeps down at 2 cm/s for the first 6 s, then stops: without the strategy
    the operator judges it while it moves; waiting for a TCP slower than 5 mm/s, every look
    comes after it stopped."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import LeafSystem

    class CreepingTcp(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareAbstractOutputPort(
                "X_RT", lambda: AbstractValue.Make(RigidTransform()),
                lambda context, out: out.set_value(RigidTransform(
                    RotationMatrix.MakeXRotation(np.pi),
                    [0.3, 0.55, 0.20 - 0.02 * min(context.get_time(), 6.0)])))

    looks = {}
    for speed in (0.0, 0.005):
        profile = _exact(wait_for_still_speed=speed, max_wait=10.0)
        builder = DiagramBuilder()
        operator = builder.AddSystem(SimulatedOperator(
            profile, calibration=HeadsetToRobot(), k_m=0.3, eye_position_R=EYE_R, seed=1))
        tcp = builder.AddSystem(CreepingTcp())
        builder.Connect(tcp.get_output_port(), operator.GetInputPort("X_RT_measured"))
        for name in ("target_index", "supervised", "gripper_position_measured"):
            builder.ExportInput(operator.GetInputPort(name), name)
        builder.ExportInput(operator.GetInputPort("objects_positions"), "objects")
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        for name, value in (("target_index", [0.0]), ("supervised", [0.0]),
                            ("gripper_position_measured", [0.085])):
            diagram.GetInputPort(name).FixValue(context, value)
        diagram.GetInputPort("objects").FixValue(
            context, np.array([[0.3, 0.55, 0.025], [0.1, 0.4, 0.025]]))
        simulator.Initialize()
        own = operator.GetMyContextFromRoot(context)
        while Phase(int(operator.GetOutputPort("phase").Eval(own)[0])) != Phase.PRESS:
            assert context.get_time() < 40.0, "no press within 40 s"
            simulator.AdvanceTo(context.get_time() + 1.0 / operator.headset_rate())
        looks[speed] = operator.GetOutputPort("mechanics").Eval(own)
    assert looks[0.0].judged_moving >= 1
    assert looks[0.005].judgments >= 1 and looks[0.005].judged_moving == 0
    assert all(c.time >= 6.0 for c in looks[0.005].corrections)


def test_the_headset_rate_is_the_scenarios_and_a_profile_naming_it_is_refused():
    """One source for the headset's rate: the scenario's teleop.headset_rate, passed to the
    simulated operator; a profile file that still sets one is refused, naming where it went.
    Its retired draw stays, so a participant is the person drawn before (the 2.0119 s is the
    value that novice participant 7 drew while the profile held the rate)."""
    scenario = LoadScenario(overrides={"teleop": {"headset_rate": 72.0}})
    operator = MakeSimulatedOperator(scenario)
    assert operator.headset_rate() == 72.0
    with pytest.raises(ScenarioError, match="headset_rate moved to the scenario's "
                       "teleop.headset_rate"):
        LoadOperatorProfileFromText("base: novice\nheadset_rate: 72\n")
    with pytest.raises(MirageError, match="headset_rate >= 1"):
        SimulatedOperator(LoadOperatorProfile("expert"), calibration=HeadsetToRobot(), k_m=0.3,
                          eye_position_R=EYE_R, seed=1, headset_rate=0.0)
    drawn = ParticipantProfile(LoadOperatorProfile("novice"), 7)
    assert drawn.strategy.max_wait == pytest.approx(2.0119111915081986, rel=1e-15)
