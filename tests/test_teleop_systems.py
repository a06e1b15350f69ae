"""Each teleoperation system on its own: FixValue the inputs, run its events, check outputs."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.models.ur5e import UR5E_HOME_POSITIONS
from mirage_drake.models.workspace import TcpWorkspace
from mirage_drake.scenario import (
    AdmittanceConfig,
    GuardConfig,
    MappingConfig,
    SupervisedGraspConfig,
)
from mirage_drake.systems.command_guard import CommandGuard
from mirage_drake.systems.grasp_planner_system import PLANNER_INPUTS, GraspPlannerSystem
from mirage_drake.systems.incremental_mapping import IncrementalMapping
from mirage_drake.systems.mode_switcher import ModeSwitcher
from mirage_drake.systems.position_servo import PositionServo
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource
from mirage_drake.systems.ur_analytic_ik import IK_BRANCH_JUMP, IK_OK, IK_UNREACHABLE, UrAnalyticIK
from mirage_drake.systems.vertical_grasp_planner import VerticalGraspPlanner
from mirage_drake.systems.virtual_admittance import (
    VirtualAdmittance,
    attraction_force,
    backward_euler_matrices,
)

DOWN = RotationMatrix.MakeXRotation(np.pi)  # TCP z pointing at the table.
X_START = RigidTransform(DOWN, [0.0, 0.45, 0.20])


def _fix(port, context, value):
    if isinstance(value, (RigidTransform, OperatorInput, np.ndarray)) and port.get_data_type() \
            .name == "kAbstractValued":
        port.FixValue(context, AbstractValue.Make(value))
    else:
        port.FixValue(context, value)


def _hand(position, grip=True, yaw=0.0, button_a=False) -> OperatorInput:
    q = RotationMatrix.MakeYRotation(yaw).ToQuaternion().wxyz()
    return OperatorInput(controller_position=np.asarray(position, dtype=float),
                         controller_orientation=q, grip=grip, button_a=button_a)


class _MappingRig:
    """An IncrementalMapping with fixed inputs, advanced by a Simulator."""

    def __init__(self, follow_orientation=False, workspace=None):
        self.dut = IncrementalMapping(
            MappingConfig(k_m=0.3, follow_orientation=follow_orientation), workspace=workspace)
        self.simulator = Simulator(self.dut)
        self.context = self.simulator.get_mutable_context()
        _fix(self.dut.GetInputPort("X_RT_measured"), self.context, X_START)
        self.dut.GetInputPort("paused").FixValue(self.context, [0.0])
        self.hand([0, 1.2, 0.3], grip=False)
        self.simulator.Initialize()

    def hand(self, position, **kwargs):
        _fix(self.dut.GetInputPort("operator_input"), self.context, _hand(position, **kwargs))

    def step(self, seconds=0.01):
        self.simulator.AdvanceTo(self.context.get_time() + seconds)
        return self.dut.GetOutputPort("X_RT_desired").Eval(self.context)


def test_mapping_scales_hand_motion_by_k_m_along_the_mirrored_axis():
    """Clutch held, hand 10 cm forward (Unity +z): TCP target 3 cm along robot +y."""
    rig = _MappingRig()
    rig.hand([0, 1.2, 0.3], grip=True)
    rig.step()
    rig.hand([0, 1.2, 0.4], grip=True)
    X = rig.step()
    np.testing.assert_allclose(X.translation() - X_START.translation(), [0, 0.03, 0], atol=1e-12)
    rig.hand([0.1, 1.3, 0.4], grip=True)  # Right and up.
    X = rig.step()
    np.testing.assert_allclose(X.translation() - X_START.translation(), [0.03, 0.03, 0.03],
                               atol=1e-12)


def test_mapping_holds_without_clutch_and_reengages_without_a_jump():
    """Release: the target freezes while the hand moves; engage: no jump, then increments."""
    rig = _MappingRig()
    rig.hand([0, 1.2, 0.3], grip=True)
    rig.step()
    rig.hand([0, 1.2, 0.4], grip=True)
    held = rig.step().translation().copy()
    rig.hand([0, 1.2, 0.2], grip=False)  # The hand re-centres with the clutch released.
    np.testing.assert_allclose(rig.step().translation(), held)
    rig.hand([0, 1.2, 0.2], grip=True)
    np.testing.assert_allclose(rig.step().translation(), held)  # No jump on engagement.
    rig.hand([0, 1.2, 0.25], grip=True)
    np.testing.assert_allclose(rig.step().translation(), held + [0, 0.015, 0], atol=1e-12)
    assert rig.dut.GetOutputPort("clutch_engaged").Eval(rig.context)[0] == 1.0


def test_mapping_turns_the_gripper_with_the_hand():
    """With six degrees of freedom a hand yaw increment turns the TCP target by the same angle
    about robot z."""
    rig = _MappingRig(follow_orientation=True)
    rig.hand([0, 1.2, 0.3], grip=True, yaw=0.1)
    rig.step()
    rig.hand([0, 1.2, 0.3], grip=True, yaw=0.3)
    R = rig.step().rotation()
    relative = RollPitchYaw(DOWN.inverse() @ R)
    assert abs(relative.yaw_angle()) == pytest.approx(0.2, abs=1e-9)


def test_mapping_ignores_non_finite_and_untracked_frames():
    """NaN or tracking-lost frames hold the target and are counted."""
    rig = _MappingRig()
    rig.hand([0, 1.2, 0.3], grip=True)
    before = rig.step().translation().copy()
    rig.hand([np.nan, 1.2, 0.3], grip=True)
    np.testing.assert_allclose(rig.step().translation(), before)
    lost = dataclasses.replace(_hand([0, 1.5, 0.9]), tracking_valid=False)
    _fix(rig.dut.GetInputPort("operator_input"), rig.context, lost)
    np.testing.assert_allclose(rig.step().translation(), before)
    assert rig.dut.GetOutputPort("ignored_frames").Eval(rig.context)[0] >= 2
    rig.hand([0, 1.2, 0.3], grip=True)  # Tracking back: no jump, it re-engages where it is.
    np.testing.assert_allclose(rig.step().translation(), before)


def test_mapping_keeps_the_gripper_vertical_by_default():
    """The paper's three degrees of freedom (the default): hand rotations move nothing, the
    target keeps its starting orientation, also through a re-anchoring on a tilted pose."""
    rig = _MappingRig()
    rig.hand([0, 1.2, 0.3], grip=True, yaw=0.1)
    rig.step()
    rig.hand([0, 1.2, 0.35], grip=True, yaw=0.9)
    X = rig.step()
    np.testing.assert_allclose(X.rotation().matrix(), DOWN.matrix(), atol=1e-12)
    np.testing.assert_allclose(X.translation() - X_START.translation(), [0, 0.015, 0],
                               atol=1e-12)
    tilted = RigidTransform(DOWN @ RotationMatrix.MakeXRotation(0.05), [0.1, 0.5, 0.12])
    _fix(rig.dut.GetInputPort("X_RT_measured"), rig.context, tilted)
    rig.dut.GetInputPort("paused").FixValue(rig.context, [1.0])
    X = rig.step()
    np.testing.assert_allclose(X.translation(), tilted.translation())
    np.testing.assert_allclose(X.rotation().matrix(), DOWN.matrix(), atol=1e-12)


def test_mapping_reanchors_on_the_measured_tcp():
    """With reanchor = 1 the target follows the measured TCP (the robot ran a grasp)."""
    rig = _MappingRig()
    X_moved = RigidTransform(DOWN, [0.1, 0.5, 0.12])
    _fix(rig.dut.GetInputPort("X_RT_measured"), rig.context, X_moved)
    rig.dut.GetInputPort("paused").FixValue(rig.context, [1.0])
    np.testing.assert_allclose(rig.step().translation(), X_moved.translation())


def test_mapping_reanchors_on_the_pose_the_robot_is_sent_to():
    """With X_RT_reanchor connected, reanchor = 1 follows it (the grasp's own target), not
    the lagging measured TCP, so the hand-back starts exactly where the grasp ended."""
    rig = _MappingRig()
    X_sent = RigidTransform(DOWN, [0.1, 0.5, 0.22])
    _fix(rig.dut.GetInputPort("X_RT_reanchor"), rig.context, X_sent)
    rig.dut.GetInputPort("paused").FixValue(rig.context, [1.0])
    np.testing.assert_allclose(rig.step().translation(), X_sent.translation())
    rig.dut.GetInputPort("paused").FixValue(rig.context, [0.0])
    rig.hand([0, 1.2, 0.3], grip=True)
    np.testing.assert_allclose(rig.step().translation(), X_sent.translation())


def test_mapping_stops_at_the_edge_of_reach_without_a_dead_zone():
    """Pushing the hand 2 m forward and 0.5 m up (60 cm and 15 cm of robot, past the arm's
    reach): the target stops inside the workspace at the edge of reach, short of the box; the
    first 2 cm of hand back move it 6 mm back at once."""
    workspace = TcpWorkspace([-0.55, 0.55, 0.15, 0.85, 0.005, 0.65])
    rig = _MappingRig(workspace=workspace)
    rig.hand([0, 1.2, 0.3], grip=True)
    rig.step()
    for s in np.linspace(0.0, 1.0, 201):
        rig.hand([0, 1.2 + 0.5 * s, 0.3 + 2.0 * s], grip=True)
        X_edge = RigidTransform(rig.step(0.004))
        assert workspace.Contains(X_edge)
    assert 0.70 < X_edge.translation()[1] < 0.84  # As far as the arm reaches, short of the box.
    assert 0.2 < X_edge.translation()[2] < 0.35  # Up along the edge, as far as it reaches.
    rig.hand([0, 1.7, 2.28], grip=True)
    X_back = rig.step()
    np.testing.assert_allclose(X_back.translation() - X_edge.translation(), [0, -0.006, 0],
                               atol=1e-9)


def test_apf_force_attracts_toward_objects_and_is_bounded():
    """F points from the TCP to the object with magnitude k/r; near r = 0 it stays bounded."""
    k, r_min = 0.1, 0.05
    F = attraction_force([0, 0, 0], [[0.2, 0, 0]], k, r_min)
    np.testing.assert_allclose(F, [k / 0.2, 0, 0])  # Attractive: toward +x, where it is.
    for r in (1e-9, 1e-4, 0.01, 0.049, 0.05, 0.051):
        magnitude = np.linalg.norm(attraction_force([0, 0, 0], [[r, 0, 0]], k, r_min))
        assert magnitude <= k / r_min + 1e-12
    assert np.linalg.norm(attraction_force([0, 0, 0], [[0, 0, 0]], k, r_min)) == 0.0
    below = np.linalg.norm(attraction_force([0, 0, 0], [[r_min - 1e-9, 0, 0]], k, r_min))
    above = np.linalg.norm(attraction_force([0, 0, 0], [[r_min + 1e-9, 0, 0]], k, r_min))
    assert below == pytest.approx(above, rel=1e-6)  # Continuous at the bound.
    # The nearest of two objects dominates the direction.
    F = attraction_force([0, 0, 0], [[0.1, 0, 0], [0, -0.4, 0]], k, r_min)
    assert F[0] > 3 * abs(F[1])


def test_admittance_discretisation_is_stable_at_2_ms_for_default_and_extreme_gains():
    """The backward-Euler update has spectral radius < 1, even for stiff, undamped gains."""
    for mass, damping, stiffness in ((1.0, 16.0, 60.0), (1.0, 0.0, 1e6), (1e-3, 0.0, 1e3)):
        Phi, _ = backward_euler_matrices(mass, damping, stiffness, 0.002)
        assert max(abs(np.linalg.eigvals(Phi))) < 1.0


def _admittance_rig(x_d, objects, suspended=0.0, **config):
    dut = VirtualAdmittance(AdmittanceConfig(**config))
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    _fix(dut.GetInputPort("X_RT_desired"), context, RigidTransform(DOWN, x_d))
    _fix(dut.GetInputPort("objects_positions"), context, np.asarray(objects, dtype=float))
    dut.GetInputPort("paused").FixValue(context, [suspended])
    return dut, simulator, context


def test_admittance_pulls_the_command_toward_the_cube_and_settles():
    """Near one cube, x_r moves toward it and settles at e = F/K without oscillating away."""
    cube = np.array([0.0, 0.45, 0.025])
    x_d = cube + [0.08, 0.0, 0.10]
    dut, simulator, context = _admittance_rig(x_d, [cube])
    simulator.AdvanceTo(3.0)
    x_r = dut.GetOutputPort("X_RT_commanded").Eval(context).translation()
    e = x_r - x_d
    assert np.linalg.norm(x_r - cube) < np.linalg.norm(x_d - cube)
    direction = (cube - x_d) / np.linalg.norm(cube - x_d)
    assert e @ direction / np.linalg.norm(e) > 0.99
    F = dut.GetOutputPort("force").Eval(context)
    np.testing.assert_allclose(e, F / 60.0, rtol=1e-3)  # Equilibrium K e = F.


def test_admittance_is_the_identity_when_suspended_and_capped_otherwise():
    """suspended = 1 gives x_r = x_d; a huge gain is capped at max_offset."""
    x_d = np.array([0.0, 0.45, 0.2])
    dut, simulator, context = _admittance_rig(x_d, [[0.0, 0.45, 0.025]], suspended=1.0)
    simulator.AdvanceTo(1.0)
    np.testing.assert_allclose(dut.GetOutputPort("X_RT_commanded").Eval(context).translation(),
                               x_d)
    dut, simulator, context = _admittance_rig(x_d, [[0.0, 0.45, 0.025]], attraction_gain=100.0,
                                              max_offset=0.02)
    simulator.AdvanceTo(1.0)
    assert np.linalg.norm(dut.GetOutputPort("offset").Eval(context)) <= 0.02 + 1e-12


def test_admittance_ignores_non_finite_object_positions():
    """A NaN object row is skipped; the rest still attract and the output stays finite."""
    x_d = np.array([0.0, 0.45, 0.2])
    dut, simulator, context = _admittance_rig(x_d, [[np.nan, 0, 0], [0.0, 0.45, 0.025]])
    simulator.AdvanceTo(0.5)
    x_r = dut.GetOutputPort("X_RT_commanded").Eval(context).translation()
    assert np.all(np.isfinite(x_r)) and x_r[2] < x_d[2]


def test_admittance_acts_only_while_the_operator_drives():
    """Clutch released: the commanded pose stands still however the cubes pull (also when
    they are re-placed); engaged: the pull continues from where it held, without a jump."""
    cube = np.array([0.0, 0.45, 0.025])
    x_d = cube + [0.08, 0.0, 0.10]
    dut, simulator, context = _admittance_rig(x_d, [cube])
    dut.GetInputPort("clutch_engaged").FixValue(context, [0.0])
    simulator.AdvanceTo(1.0)
    x_r = dut.GetOutputPort("X_RT_commanded").Eval(context).translation()
    np.testing.assert_allclose(x_r, x_d, atol=0)  # No pull at rest.
    dut.GetInputPort("clutch_engaged").FixValue(context, [1.0])
    simulator.AdvanceTo(1.3)
    pulled = dut.GetOutputPort("X_RT_commanded").Eval(context).translation().copy()
    assert np.linalg.norm(pulled - x_d) > 1e-3
    dut.GetInputPort("clutch_engaged").FixValue(context, [0.0])
    _fix(dut.GetInputPort("objects_positions"), context, np.array([[0.3, 0.6, 0.025]]))
    simulator.AdvanceTo(2.0)  # Released, the cubes re-placed: nothing moves.
    np.testing.assert_allclose(dut.GetOutputPort("X_RT_commanded").Eval(context).translation(),
                               pulled, atol=0)
    dut.GetInputPort("clutch_engaged").FixValue(context, [1.0])
    simulator.AdvanceTo(2.002)  # Engaged again: the first tick moves a little, no jump.
    step = dut.GetOutputPort("X_RT_commanded").Eval(context).translation() - pulled
    assert np.linalg.norm(step) < 1e-4


def _guard_rig(X_in):
    dut = CommandGuard(GuardConfig(workspace=[-0.5, 0.5, 0.15, 0.85, 0.005, 0.65],
                                   max_tcp_speed=0.5, max_tcp_angular_speed=1.5))
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    _fix(dut.GetInputPort("X_RT_measured"), context, X_START)
    _fix(dut.GetInputPort("X_RT_desired"), context, X_in)
    simulator.Initialize()
    return dut, simulator, context


def test_guard_starts_at_the_measured_pose_and_limits_the_step():
    """A 30 cm jump is followed at 0.5 m/s: 1 mm per 2 ms tick, never more, starting from the
    measured pose (the output is already the first tick's step from there)."""
    X_far = RigidTransform(DOWN, X_START.translation() + [0.3, 0, 0])
    dut, simulator, context = _guard_rig(X_far)
    port = dut.GetOutputPort("X_RT_guarded")
    np.testing.assert_allclose(port.Eval(context).translation(),
                               X_START.translation() + [0.001, 0, 0], atol=1e-12)
    previous = port.Eval(context).translation()
    for _ in range(20):
        simulator.AdvanceTo(context.get_time() + 0.002)
        p = port.Eval(context).translation()
        assert np.linalg.norm(p - previous) <= 0.5 * 0.002 + 1e-12
        previous = p
    assert previous[0] > 0.01


def test_guard_clips_to_the_workspace_and_limits_rotation():
    """A target below the table ends on the box floor; a flip turns at the angular limit."""
    X_low = RigidTransform(DOWN, [0.0, 0.45, -0.3])
    dut, simulator, context = _guard_rig(X_low)
    simulator.AdvanceTo(2.0)
    p = dut.GetOutputPort("X_RT_guarded").Eval(context).translation()
    np.testing.assert_allclose(p, [0.0, 0.45, 0.005], atol=1e-12)
    X_flip = RigidTransform(RotationMatrix(), X_START.translation())
    dut, simulator, context = _guard_rig(X_flip)
    simulator.AdvanceTo(0.1)
    R = dut.GetOutputPort("X_RT_guarded").Eval(context).rotation()
    angle = np.arccos(np.clip((np.trace((DOWN.inverse() @ R).matrix()) - 1) / 2, -1, 1))
    assert angle == pytest.approx(1.5 * 0.1, rel=0.03)


def test_guard_holds_on_non_finite_targets():
    """NaN in the target: the last guarded pose holds and the rejection is counted."""
    bad = RigidTransform(DOWN, [np.nan, 0.4, 0.2])
    dut, simulator, context = _guard_rig(bad)
    simulator.AdvanceTo(0.1)
    np.testing.assert_allclose(dut.GetOutputPort("X_RT_guarded").Eval(context).translation(),
                               X_START.translation())
    assert dut.GetOutputPort("rejected").Eval(context)[0] >= 40


def _ik_rig(X_RT, q_measured=UR5E_HOME_POSITIONS):
    dut = UrAnalyticIK()
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    _fix(dut.GetInputPort("X_RT_desired"), context, X_RT)
    dut.GetInputPort("position_measured").FixValue(context, np.asarray(q_measured))
    simulator.Initialize()
    return dut, simulator, context


def _tcp_of(q):
    return RigidTransform(ur5e_forward_kinematics(q)) @ X_FLANGE_TCP


def test_ik_tracks_a_reachable_pose_with_the_closest_solution():
    """A pose near the current one gives joints whose FK is that pose, near the old joints."""
    q_goal = UR5E_HOME_POSITIONS + [0.05, -0.04, 0.03, 0.02, -0.03, 0.05]
    dut, simulator, context = _ik_rig(_tcp_of(q_goal))
    simulator.AdvanceTo(0.004)
    q = dut.GetOutputPort("position_commanded").Eval(context)
    np.testing.assert_allclose(q, q_goal, atol=1e-9)
    assert dut.GetOutputPort("status").Eval(context)[0] == IK_OK


def test_ik_holds_and_reports_unreachable_and_branch_jumps():
    """Unreachable, NaN, or a far solution: the last command holds, never NaN."""
    for X, status in ((RigidTransform(DOWN, [1.5, 0, 0.2]), IK_UNREACHABLE),
                      (RigidTransform(DOWN, [np.nan, 0.4, 0.2]), IK_UNREACHABLE),
                      (_tcp_of(UR5E_HOME_POSITIONS + [1.0, 0, 0, 0, 0, 0]), IK_BRANCH_JUMP)):
        dut, simulator, context = _ik_rig(X)
        simulator.AdvanceTo(0.01)
        q = dut.GetOutputPort("position_commanded").Eval(context)
        np.testing.assert_allclose(q, UR5E_HOME_POSITIONS)
        assert dut.GetOutputPort("status").Eval(context)[0] == status
        assert dut.GetOutputPort("failures").Eval(context)[0] >= 4


def test_ik_is_finite_and_continuous_at_the_wrist_singularity():
    """With q5 = 0 the chosen solution is finite and reproduces the pose."""
    q_singular = np.array([-1.5, -1.6, 1.5, -1.4, 0.0, 0.3])
    dut, simulator, context = _ik_rig(_tcp_of(q_singular), q_measured=q_singular + 0.01)
    simulator.AdvanceTo(0.004)
    q = dut.GetOutputPort("position_commanded").Eval(context)
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(_tcp_of(q).GetAsMatrix4(), _tcp_of(q_singular).GetAsMatrix4(),
                               atol=1e-7)


def test_position_servo_starts_at_the_measured_position():
    """With initial_position=None the first command equals the measured joints."""
    dut = PositionServo(initial_position=None, lower=-np.ones(2), upper=np.ones(2),
                        max_speed=np.ones(2), period=0.002)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("position_measured").FixValue(context, [0.3, -0.2])
    dut.GetInputPort("position_commanded").FixValue(context, [0.9, 0.9])
    simulator.Initialize()
    np.testing.assert_allclose(dut.GetOutputPort("state_desired").Eval(context)[:2], [0.3, -0.2])


def test_feedthrough_limiter_passes_a_command_in_its_tick_and_still_limits_the_rate():
    """The teleop chain's joint limiter (feedthrough=True): a new command shows at the output
    before any update (the same tick), at most max_speed * period from the last output; a
    non-finite command holds the last output and is counted; the desired velocity is the
    step's rate."""
    period = 0.002
    dut = PositionServo(initial_position=None, lower=-np.ones(2), upper=np.ones(2),
                        max_speed=np.ones(2), period=period, feedthrough=True)
    assert dut.HasDirectFeedthrough(
        dut.GetInputPort("position_commanded").get_index(),
        dut.GetOutputPort("state_desired").get_index())
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("position_measured").FixValue(context, [0.3, -0.2])
    command = dut.GetInputPort("position_commanded")
    command.FixValue(context, [0.3, -0.2])
    simulator.Initialize()
    desired = dut.GetOutputPort("state_desired")
    np.testing.assert_allclose(desired.Eval(context), [0.3, -0.2, 0.0, 0.0])
    command.FixValue(context, [0.3 + 0.0005, 0.9])  # No update in between.
    step = desired.Eval(context)
    # The whole step is scaled to the limit on the farther joint (0.002 rad), same direction.
    np.testing.assert_allclose(step[:2], [0.3 + 0.0005 * 0.002 / 1.1, -0.2 + 0.002])
    np.testing.assert_allclose(step[2:], (step[:2] - [0.3, -0.2]) / period)
    simulator.AdvanceTo(period)  # The tick keeps what it showed as the last output.
    command.FixValue(context, [np.nan, 0.0])
    np.testing.assert_allclose(desired.Eval(context)[:2], step[:2])
    np.testing.assert_allclose(desired.Eval(context)[2:], 0.0)
    simulator.AdvanceTo(2 * period)
    assert dut.GetOutputPort("commands_rejected").Eval(context)[0] == 1
    command.FixValue(context, [-5.0, step[1]])  # Beyond the limit: toward -1, limited.
    np.testing.assert_allclose(desired.Eval(context)[:2], step[:2] + [-0.002, 0.0], atol=1e-12)


def test_guard_keeps_the_target_within_the_arm_s_reach():
    """A target in the box but out of reach (far front, high up): the guarded target stops at
    the edge of reach, where the IK still solves, and comes back with the first step back."""
    workspace = [-0.55, 0.55, 0.15, 0.85, 0.005, 0.65]
    dut = CommandGuard(GuardConfig(workspace=workspace, max_tcp_speed=0.5,
                                   max_tcp_angular_speed=1.5))
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    start = RigidTransform(DOWN, [0.0, 0.6, 0.33])
    _fix(dut.GetInputPort("X_RT_measured"), context, start)
    _fix(dut.GetInputPort("X_RT_desired"), context, RigidTransform(DOWN, [0.0, 0.85, 0.33]))
    simulator.AdvanceTo(1.0)
    X_edge = RigidTransform(dut.GetOutputPort("X_RT_guarded").Eval(context))
    assert 0.75 < X_edge.translation()[1] < 0.85
    ik = UrAnalyticIK()
    q, status = ik.Solve(X_edge, UR5E_HOME_POSITIONS)
    assert status in (IK_OK, IK_BRANCH_JUMP)  # Solvable (a jump from home is expected).
    _fix(dut.GetInputPort("X_RT_desired"), context, RigidTransform(DOWN, [0.0, 0.70, 0.33]))
    simulator.AdvanceTo(1.002)
    back = dut.GetOutputPort("X_RT_guarded").Eval(context).translation()
    # One tick stored, the next one shown (the output feeds through): 2 mm back at once.
    assert back[1] == pytest.approx(X_edge.translation()[1] - 0.002, abs=1e-9)


class _CountingPlanner(GraspPlannerSystem):
    """Answers ``target``, keeping every request (and the image, if it wants it)."""

    def __init__(self, target, wants_image=False):
        super().__init__(inputs=tuple(PLANNER_INPUTS))
        self.target, self.wants_image, self.requests, self.images = target, wants_image, [], []

    def Plan(self, request):
        self.requests.append(request)
        if self.wants_image:
            self.images.append(request.camera_image())
        return np.asarray(self.target, dtype=float)


def _mode_rig(planner, gripper_opening=None):
    """The mode switcher and ``planner`` in a diagram with the mode switcher's ports (and the
    planner's scene inputs) exported under their names."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.sensors import ImageRgb8U

    builder = DiagramBuilder()
    mode = builder.AddSystem(ModeSwitcher(SupervisedGraspConfig(
        speed=0.2, open_seconds=0.2, close_seconds=0.3, lift_height=0.1)))
    builder.AddSystem(planner)
    builder.Connect(planner.GetOutputPort("grasp_target"), mode.GetInputPort("grasp_target"))
    for name in ("tcp_history", "gaze_history"):
        builder.Connect(mode.GetOutputPort(name), planner.GetInputPort(name))
    for name in ("operator_input", "X_RT_commanded", "X_RT_measured", "halted"):
        builder.ExportInput(mode.GetInputPort(name), name)
    builder.ConnectInput("X_RT_measured", planner.GetInputPort("X_RT_measured"))
    for name in ("objects_positions", "camera_image"):
        builder.ExportInput(planner.GetInputPort(name), name)
    for i in range(mode.num_output_ports()):
        builder.ExportOutput(mode.get_output_port(i), mode.get_output_port(i).get_name())
    dut = builder.Build()
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    _fix(dut.GetInputPort("X_RT_commanded"), context, X_START)
    _fix(dut.GetInputPort("X_RT_measured"), context, X_START)
    _fix(dut.GetInputPort("objects_positions"), context, np.zeros((1, 3)))
    dut.GetInputPort("camera_image").FixValue(context, AbstractValue.Make(ImageRgb8U(8, 6)))
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0]))
    return dut, simulator, context


def test_grasp_button_runs_the_supervised_grasp_and_hands_back_holding():
    """A press: one plan, open, descend to the target, close, lift; then direct, closed."""
    target = [0.0, 0.45, 0.013]
    planner = _CountingPlanner(target)
    dut, simulator, context = _mode_rig(planner)
    simulator.AdvanceTo(0.05)
    assert dut.GetOutputPort("supervised").Eval(context)[0] == 0
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    simulator.AdvanceTo(0.1)
    assert len(planner.requests) == 1 and dut.GetOutputPort("supervised").Eval(context)[0] == 1
    lowest, closed_seen = np.inf, False
    while dut.GetOutputPort("supervised").Eval(context)[0] == 1 and context.get_time() < 10:
        simulator.AdvanceTo(context.get_time() + 0.01)
        p = dut.GetOutputPort("X_RT_desired").Eval(context).translation()
        lowest = min(lowest, p[2])
        closed_seen |= dut.GetOutputPort("gripper_command").Eval(context)[0] == 0.0
    assert len(planner.requests) == 1  # Holding the button does not plan again.
    assert lowest == pytest.approx(0.013, abs=1e-6) and closed_seen
    assert dut.GetOutputPort("supervised").Eval(context)[0] == 0
    assert dut.GetOutputPort("gripper_command").Eval(context)[0] == 0.0  # Still holding.
    np.testing.assert_allclose(dut.GetOutputPort("grasp_target").Eval(context), target)
    # Release the button, press again: the gripper opens (drop), no new plan.
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0]))
    simulator.AdvanceTo(context.get_time() + 0.02)
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    simulator.AdvanceTo(context.get_time() + 0.02)
    assert dut.GetOutputPort("gripper_command").Eval(context)[0] == pytest.approx(0.085)
    assert len(planner.requests) == 1


def test_grasp_starts_from_the_direct_target_and_ends_where_control_resumes():
    """The supervised path starts at the direct-control target (not the lagging measured
    TCP), in its orientation; while aborted the target is the measured TCP."""
    planner = _CountingPlanner([0.0, 0.45, 0.013])
    dut, simulator, context = _mode_rig(planner)
    X_commanded = RigidTransform(DOWN, [0.01, 0.46, 0.2])
    _fix(dut.GetInputPort("X_RT_commanded"), context, X_commanded)
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    simulator.AdvanceTo(0.004)
    assert dut.GetOutputPort("supervised").Eval(context)[0] == 1
    X = dut.GetOutputPort("X_RT_desired").Eval(context)
    np.testing.assert_allclose(X.GetAsMatrix4(), X_commanded.GetAsMatrix4(), atol=1e-12)
    dut.GetInputPort("halted").FixValue(context, [1.0])
    simulator.AdvanceTo(0.006)
    X = dut.GetOutputPort("X_RT_desired").Eval(context)
    np.testing.assert_allclose(X.GetAsMatrix4(), X_START.GetAsMatrix4(), atol=1e-12)
    assert dut.GetOutputPort("supervised").Eval(context)[0] == 0


def test_request_carries_histories_and_renders_the_image_only_on_demand():
    """The request has T = 3 robot and gaze frames; camera_image() returns the image."""
    planner = _CountingPlanner([0.0, 0.45, 0.013], wants_image=True)
    dut, simulator, context = _mode_rig(planner)
    simulator.AdvanceTo(0.1)
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    simulator.AdvanceTo(0.11)
    request = planner.requests[0]
    assert request.robot_positions.shape == (3, 3) and request.gaze.shape == (3, 12)
    assert planner.images[0].shape == (6, 8, 3)


def test_a_planner_without_an_answer_leaves_the_operator_in_control():
    """A NaN plan starts no grasp."""
    dut, simulator, context = _mode_rig(_CountingPlanner([np.nan, 0, 0]))
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    simulator.AdvanceTo(0.1)
    assert dut.GetOutputPort("supervised").Eval(context)[0] == 0


def test_vertical_planner_grasps_straight_below_the_gripper():
    """The baseline planner System keeps x, y of the measured TCP and goes to the grasp
    height; it has the one input it uses."""
    planner = VerticalGraspPlanner(0.013)
    assert [planner.get_input_port(i).get_name() for i in range(planner.num_input_ports())] \
        == ["X_RT_measured"]
    context = planner.CreateDefaultContext()
    _fix(planner.GetInputPort("X_RT_measured"), context, X_START)
    np.testing.assert_allclose(planner.GetOutputPort("grasp_target").Eval(context),
                               [0.0, 0.45, 0.013])


def test_an_unconnected_planner_input_is_a_clear_error_at_the_grasp_request():
    """A mode switcher whose grasp_target is not connected says so when A is pressed."""
    from mirage_drake.core.errors import MirageError

    dut = ModeSwitcher()
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    _fix(dut.GetInputPort("X_RT_commanded"), context, X_START)
    _fix(dut.GetInputPort("X_RT_measured"), context, X_START)
    _fix(dut.GetInputPort("operator_input"), context, _hand([0, 1, 0], button_a=True))
    with pytest.raises(MirageError, match="grasp_target input is not connected"):
        simulator.AdvanceTo(0.01)


def test_planner_inputs_must_be_ones_the_diagram_provides():
    from mirage_drake.core.errors import MirageError

    with pytest.raises(MirageError, match="choose from"):
        GraspPlannerSystem(inputs=("depth_image",))


def test_scripted_source_samples_at_the_headset_rate():
    """The scripted source holds each frame between samples and stamps its time."""
    dut = ScriptedOperatorSource(lambda t: _hand([t, 0, 0]), rate=10.0)
    simulator = Simulator(dut)
    simulator.AdvanceTo(0.25)
    message = dut.GetOutputPort("operator_input").Eval(simulator.get_context())
    assert message.time == pytest.approx(0.2)
    assert message.controller_position[0] == pytest.approx(0.2)


def test_admittance_step_is_the_backward_euler_update_with_its_cap():
    """admittance_step, in plain floats, is Phi [e, e'] + Gamma F per axis, then the cap."""
    from mirage_drake.systems.virtual_admittance import admittance_step

    Phi, Gamma = backward_euler_matrices(1.0, 16.0, 60.0, 0.002)
    e, e_dot, F = [0.01, -0.02, 0.005], [0.1, 0.0, -0.3], [0.4, -1.0, 2.0]
    e_next, e_dot_next = admittance_step(e, e_dot, F, Phi, Gamma, max_offset=1.0)
    stacked = np.kron(Phi, np.eye(3)) @ np.r_[e, e_dot] + np.kron(Gamma.reshape(2, 1),
                                                                    np.eye(3)) @ F
    np.testing.assert_allclose(e_next + e_dot_next, stacked, rtol=1e-14, atol=1e-17)
    capped, capped_dot = admittance_step([0.3, 0.4, 0.0], [1.0, 0.0, 0.0], [0.0] * 3, Phi,
                                         Gamma, max_offset=0.05)
    assert np.isclose(np.linalg.norm(capped), 0.05)
    assert np.dot(capped_dot, capped) <= 1e-12  # No motion outward at the cap.


# The admittance in closed loop for 0.8 s among three cubes, printing its states' digest.
ADMITTANCE_RUN = """
import hashlib, numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from mirage_drake.systems.virtual_admittance import VirtualAdmittance
from mirage_drake.scenario import AdmittanceConfig
dut = VirtualAdmittance(AdmittanceConfig(attraction_gain=2.0))
simulator = Simulator(dut)
context = simulator.get_mutable_context()
dut.GetInputPort("objects_positions").FixValue(
    context, np.array([[0.05, 0.45, 0.025], [-0.07, 0.5, 0.025], [0.1, 0.6, 0.025]]))
dut.GetInputPort("paused").FixValue(context, [0.0])
dut.GetInputPort("clutch_engaged").FixValue(context, [1.0])
states = []
for k in range(1, 401):
    dut.GetInputPort("X_RT_desired").FixValue(context, RigidTransform(
        [0.01 * np.sin(k / 20), 0.45 + 1e-4 * k, 0.1 - 5e-5 * k]))
    simulator.AdvanceTo(0.002 * k)
    states.append(context.get_discrete_state_vector().CopyToVector())
print(hashlib.sha256(np.array(states).tobytes()).hexdigest())
"""


def test_the_admittance_gives_the_same_bits_under_every_blas_kernel():
    """The admittance's closed-loop state does not depend on which BLAS kernel the CPU picks:
    OpenBLAS's generic SSE kernel (Prescott) and its AVX2/FMA one (Haswell) give the same
    bytes. (Its update was a numpy matrix product, through BLAS: on another machine the same
    seed gave other grasps.)"""
    import os
    import subprocess
    import sys

    digests = set()
    for core in ("Prescott", "Haswell"):
        done = subprocess.run([sys.executable, "-c", ADMITTANCE_RUN], capture_output=True,
                              text=True, env={**os.environ, "OPENBLAS_CORETYPE": core},
                              timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        digests.add(done.stdout.strip())
    assert len(digests) == 1, digests
