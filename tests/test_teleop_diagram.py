"""The whole teleoperation diagram on the simulated station, driven by scripted hands."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import VectorLogSink

from mirage_drake.core.errors import MirageError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.models.ur5e import UR5E_POSITION_LOWER, UR5E_POSITION_UPPER
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

HAND_START = np.array([0.0, 1.2, 0.3])  # Unity: 1.2 m up, 0.3 m in front of the operator.


def ramp(t, t0, t1):
    return float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))


class Rig:
    """A teleop diagram with helpers to read the TCP and the cubes."""

    def __init__(self, script, condition="baseline", extra_yaml="", log_commands=False,
                 grasp_planner=None):
        from pydrake.systems.framework import DiagramBuilder

        scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}\n{extra_yaml}")
        self.scenario = scenario
        teleop = MakeTeleopDiagram(scenario, source=ScriptedOperatorSource(script),
                                   grasp_planner=grasp_planner)
        builder = DiagramBuilder()
        self.teleop = builder.AddNamedSystem("teleop", teleop)
        self.log = None
        if log_commands:
            self.log = builder.AddNamedSystem("log", VectorLogSink(6))
            builder.Connect(teleop.GetOutputPort("ur5e.position_commanded"),
                            self.log.get_input_port())
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.station = teleop.GetSubsystemByName("station")
        self.plant = self.station.GetSubsystemByName("plant")
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.simulator.Initialize()

    def tcp(self) -> np.ndarray:
        X = self.plant.GetFrameByName("flange").CalcPoseInWorld(self.plant_context)
        return (X @ X_FLANGE_TCP).translation().copy()

    def cube(self, name) -> np.ndarray:
        body = self.plant.GetBodyByName(f"cube_{name}")
        return self.plant.EvalBodyPoseInWorld(self.plant_context, body).translation().copy()

    def advance(self, t):
        self.simulator.AdvanceTo(t)


def test_clutched_hand_motion_moves_the_tcp_by_k_m_in_the_mapped_direction():
    """10 cm hand forward with the clutch held: 3 cm TCP along robot +y, nothing else."""
    def script(t):
        return OperatorInput(controller_position=HAND_START + [0, 0, 0.1 * ramp(t, 0.3, 1.3)],
                             grip=t > 0.1)

    rig = Rig(script)
    p0 = rig.tcp()
    rig.advance(2.5)
    np.testing.assert_allclose(rig.tcp() - p0, [0, 0.03, 0], atol=1e-3)


def test_released_clutch_holds_and_reengaging_does_not_jump():
    """Hand moves with the clutch released: the TCP stays; engaging again: no jump."""
    def script(t):
        x = 0.1 * ramp(t, 0.3, 1.0) - 0.1 * ramp(t, 1.5, 2.2)  # Out and back.
        grip = 0.1 < t < 1.2 or t > 2.5
        return OperatorInput(controller_position=HAND_START + [x, 0, 0], grip=grip)

    rig = Rig(script)
    p0 = rig.tcp()
    rig.advance(1.4)
    p_moved = rig.tcp()
    np.testing.assert_allclose(p_moved - p0, [0.03, 0, 0], atol=1e-3)
    rig.advance(2.4)  # The hand went back with the clutch released.
    np.testing.assert_allclose(rig.tcp(), p_moved, atol=5e-4)
    rig.advance(3.0)  # Engaged again, the hand still: no motion at all.
    np.testing.assert_allclose(rig.tcp(), p_moved, atol=5e-4)


def _reach_toward(cube_xy, tcp_start, scenario, height=0.12, seconds=(0.3, 2.3)):
    """A script moving the hand so that the TCP would go above ``cube_xy`` (VA off)."""
    calibration = HeadsetCalibration(scenario)
    delta_robot = np.array([cube_xy[0] - tcp_start[0], cube_xy[1] - tcp_start[1],
                            height - tcp_start[2]])
    delta_hand = np.linalg.solve(calibration.A, delta_robot) / scenario.teleop.mapping.k_m

    def script(t, button_at=None):
        s = ramp(t, *seconds)
        s = s**3 * (10 - 15 * s + 6 * s * s)
        return OperatorInput(controller_position=HAND_START + s * delta_hand, grip=t > 0.1,
                             button_a=button_at is not None and button_at < t < button_at + 0.2)

    return script


def test_virtual_admittance_brings_the_tcp_closer_to_the_cube_than_va_off():
    """The same hand motion ends nearer the target cube with VA on; its force points there."""
    probe = Rig(lambda t: OperatorInput(controller_position=HAND_START))
    cube, tcp0 = probe.cube("green"), probe.tcp()
    # Aim 4 cm short of the cube (a typical depth misjudgement), 12 cm above the table.
    aim = cube[:2] + 0.04 * (tcp0[:2] - cube[:2]) / np.linalg.norm(tcp0[:2] - cube[:2])
    script = _reach_toward(aim, tcp0, probe.scenario)
    distances = {}
    for condition in ("baseline", "va"):
        rig = Rig(script, condition)
        rig.advance(4.0)
        distances[condition] = np.linalg.norm(rig.tcp() - cube)
        if condition == "va":
            admittance = rig.teleop.GetSubsystemByName("admittance")
            admittance_context = admittance.GetMyContextFromRoot(rig.context)
            force = admittance.GetOutputPort("force").Eval(admittance_context)
            x_r = admittance.GetOutputPort("X_RT_commanded").Eval(admittance_context)
            cubes = rig.station.GetOutputPort("objects.positions").Eval(
                rig.station.GetMyContextFromRoot(rig.context))
            to_cubes = cubes - x_r.translation()
            nearest = np.argmin(np.linalg.norm(to_cubes, axis=1))
            cosines = to_cubes @ force / np.linalg.norm(to_cubes, axis=1) / np.linalg.norm(force)
            assert np.argmax(cosines) == nearest and cosines[nearest] > 0.7
    assert distances["va"] < distances["baseline"] - 0.005


def test_grasp_button_above_a_cube_picks_it_up_with_the_vertical_planner():
    """Drive above the cube, press A: the supervised grasp lifts the cube and hands back."""
    extra = "cubes: {placement: {random_yaw: false}}"
    probe = Rig(lambda t: OperatorInput(controller_position=HAND_START), extra_yaml=extra)
    cube, tcp0 = probe.cube("blue"), probe.tcp()
    reach = _reach_toward(cube[:2], tcp0, probe.scenario)

    rig = Rig(lambda t: reach(t, button_at=2.6), extra_yaml=extra)
    rig.advance(2.5)
    rest_z = rig.cube("blue")[2]
    supervised_seen = False
    while rig.context.get_time() < 9.0:
        rig.advance(rig.context.get_time() + 0.1)
        supervised = rig.teleop.GetOutputPort("supervised").Eval(
            rig.teleop.GetMyContextFromRoot(rig.context))[0]
        supervised_seen |= supervised == 1
        if supervised_seen and supervised == 0:
            break
    assert supervised_seen and supervised == 0  # The grasp ran and control came back.
    lifted = rig.cube("blue")[2] - rest_z
    assert lifted > 0.08
    rig.advance(rig.context.get_time() + 0.5)  # Still held after control returns.
    assert rig.cube("blue")[2] - rest_z > 0.08
    assert np.linalg.norm(rig.cube("blue") - rig.tcp()) < 0.03


@pytest.mark.parametrize("condition", ["baseline", "va"])
def test_adversarial_operator_input_never_gives_a_bad_command(condition):
    """Random jumps, NaN, huge values, poses outside the workspace: commands stay finite,
    within joint limits, and within the joint speed limit every tick."""
    rng = np.random.default_rng(3)
    frames = []
    for i in range(40):
        kind = i % 5
        if kind == 0:
            p = rng.normal(size=3) * 2.0  # Big random jumps.
        elif kind == 1:
            p = np.array([np.nan, 1.0, np.inf])
        elif kind == 2:
            p = np.full(3, 1e9)
        elif kind == 3:
            p = HAND_START + [0, -3.0, 0]  # Far below the table after scaling.
        else:
            p = HAND_START + rng.normal(size=3) * 0.3
        q = rng.normal(size=4)
        frames.append(OperatorInput(controller_position=p, controller_orientation=q,
                                    grip=bool(rng.integers(2)), button_a=False))

    def script(t):
        return frames[min(int(t / 0.1), len(frames) - 1)]

    rig = Rig(script, condition, log_commands=True)
    box = np.reshape(rig.scenario.teleop.guard.workspace, (3, 2))
    teleop_context = rig.teleop.GetMyContextFromRoot(rig.context)
    while rig.context.get_time() < 4.0:
        rig.advance(rig.context.get_time() + 0.05)
        target = rig.teleop.GetOutputPort("X_RT_guarded").Eval(teleop_context).translation()
        assert np.all(target >= box[:, 0] - 1e-12) and np.all(target <= box[:, 1] + 1e-12)
        # The joints move between IK solutions at a limited speed, so the TCP may leave the
        # straight path to the target a little, never far.
        assert np.all(rig.tcp() >= box[:, 0] - 0.06) and np.all(rig.tcp() <= box[:, 1] + 0.06)
    q = rig.log.FindLog(rig.context).data().T
    assert np.all(np.isfinite(q))
    assert np.all((q >= UR5E_POSITION_LOWER) & (q <= UR5E_POSITION_UPPER))
    step = np.abs(np.diff(q, axis=0)).max()
    assert step <= rig.scenario.teleop.guard.max_joint_speed * rig.scenario.time_step + 1e-9
    assert np.all(np.isfinite(rig.tcp()))


def test_a_missing_mmipn_checkpoint_says_what_to_do(tmp_path):
    """An MMIPN planner without its checkpoint fails with the commands that make one."""
    from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner

    with pytest.raises(MirageError, match="mirage train"):
        MmipnGraspPlanner(tmp_path / "missing.pt")


def test_a_hand_step_moves_the_tcp_once_and_it_stays():
    """A 10 cm hand jump with the clutch held, then a still hand: 3 cm of TCP, no creep.

    (Caught a real bug: a mapping anchor that aliased Drake's cached measured pose followed
    the robot and ran away.)"""
    def script(t):
        return OperatorInput(controller_position=HAND_START + [0, 0, 0.1 if t > 0.5 else 0.0],
                             grip=True)

    rig = Rig(script)
    p0 = rig.tcp()
    rig.advance(1.5)
    np.testing.assert_allclose(rig.tcp() - p0, [0, 0.03, 0], atol=1e-3)
    rig.advance(3.0)
    np.testing.assert_allclose(rig.tcp() - p0, [0, 0.03, 0], atol=1e-3)


def test_the_task_diagram_has_the_ports_the_readme_lists():
    """The teleop diagram with the task's simulated operator (its target_index exported)."""
    from test_hardware_station import _assert_ports_as_the_readme_lists

    from mirage_drake.station.operator_source import MakeSimulatedOperator

    scenario = LoadScenario()
    diagram = MakeTeleopDiagram(scenario, source=MakeSimulatedOperator(scenario))
    assert diagram.HasInputPort("target_index")
    _assert_ports_as_the_readme_lists(diagram, "teleop diagram")
