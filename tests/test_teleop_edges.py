"""The teleop diagram at its edges: beyond the arm's reach, the admittance at rest, and the
hand-back after a supervised grasp (issue 16's review faults), on the simulated station."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import VectorLogSink

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource
from mirage_drake.systems.ur_analytic_ik import IK_UNREACHABLE

HAND_START = np.array([0.0, 1.2, 0.3])  # Unity: 1.2 m up, 0.3 m in front of the operator.


class Run:
    """A teleop diagram with a log of the joint commands and the IK status every tick, and
    the mode switcher's target (what the guard receives) recorded by a monitor."""

    def __init__(self, script, condition="baseline"):
        self.scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}")
        builder = DiagramBuilder()
        self.teleop = builder.AddNamedSystem("teleop", MakeTeleopDiagram(
            self.scenario, source=ScriptedOperatorSource(script)))
        self.commands = builder.AddNamedSystem("commands", VectorLogSink(6))
        builder.Connect(self.teleop.GetOutputPort("ur5e.position_commanded"),
                        self.commands.get_input_port())
        self.ik_status = builder.AddNamedSystem("ik_status", VectorLogSink(1))
        builder.Connect(self.teleop.GetOutputPort("ik_status"), self.ik_status.get_input_port())
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        station = self.teleop.GetSubsystemByName("station")
        self.plant = station.GetSubsystemByName("plant")
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        mode = self.teleop.GetSubsystemByName("mode_switcher")
        mode_context = mode.GetMyContextFromRoot(self.context)
        self.targets, self.supervised = [], []

        def monitor(root_context):
            self.targets.append(mode.GetOutputPort("X_RT_desired").Eval(mode_context)
                                .translation().copy())
            self.supervised.append(mode.GetOutputPort("supervised").Eval(mode_context)[0])
            return EventStatus.Succeeded()

        self.simulator.set_monitor(monitor)
        self.simulator.Initialize()

    def tcp(self) -> np.ndarray:
        X = self.plant.GetFrameByName("flange").CalcPoseInWorld(self.plant_context)
        return (X @ X_FLANGE_TCP).translation().copy()

    def advance(self, t):
        self.simulator.AdvanceTo(t)

    def assert_commands_never_jump(self):
        q = self.commands.FindLog(self.context).data().T
        assert np.all(np.isfinite(q))
        step = np.abs(np.diff(q, axis=0)).max()
        bound = self.scenario.teleop.guard.max_joint_speed * self.scenario.time_step
        assert step <= bound + 1e-9


def _hand_offset(scenario, robot_delta):
    """The hand displacement (Unity) that moves the TCP target by ``robot_delta`` (m)."""
    A = HeadsetCalibration(scenario).A
    return np.linalg.solve(A, np.asarray(robot_delta, dtype=float)) / scenario.teleop.mapping.k_m


# Robot-frame directions pushed 60 cm past the start: ahead, sideways, up, and the box's corners.
DIRECTIONS = [(0, 1, 0), (1, 1, 1), (-1, 1, -1), (1, 0, 0), (0, 0, 1), (-1, -1, 1)]
OUT, HOLD, BACK, RESET = 1.5, 0.3, 0.3, 0.2  # s per phase of one excursion.


def test_pushing_past_the_reach_and_back_the_robot_responds_at_once():
    """The hand drives the target 60 cm past the start in six directions (the box's corners
    among them), holds, and comes back 12 cm (of robot motion): the IK never loses the target,
    the robot starts back at once (no dead zone), every joint step is within the limiter's
    bound. Between excursions the operator re-clutches to re-centre the hand."""
    scenario = LoadScenario()
    period = OUT + HOLD + BACK + RESET
    offsets = [_hand_offset(scenario, 0.6 * np.array(d) / np.linalg.norm(d)) for d in DIRECTIONS]

    def script(t):
        i = min(int(t // period), len(DIRECTIONS) - 1)
        s = t - i * period
        if s < OUT:
            out = s / OUT
        elif s < OUT + HOLD:
            out = 1.0
        elif s < OUT + HOLD + BACK:
            out = 1.0 - 0.2 * (s - OUT - HOLD) / BACK  # 12 cm of robot motion back.
        else:  # Released: the hand goes back to the start, the robot stays.
            return OperatorInput(controller_position=HAND_START, grip=False)
        return OperatorInput(controller_position=HAND_START + out * offsets[i], grip=True)

    run = Run(script)
    for i, direction in enumerate(DIRECTIONS):
        t_back = i * period + OUT + HOLD
        run.advance(t_back)
        p_edge = run.tcp()
        run.advance(t_back + BACK)
        p_back = run.tcp()
        unit = np.array(direction) / np.linalg.norm(direction)
        moved_back = (p_edge - p_back) @ unit
        assert moved_back > 0.03, (direction, p_edge, p_back)
        run.advance((i + 1) * period)
    status = run.ik_status.FindLog(run.context).data()[0]
    assert not np.any(status == IK_UNREACHABLE)
    run.assert_commands_never_jump()


def test_the_admittance_does_not_move_the_robot_while_the_clutch_is_released():
    """VA on, the operator's hand still and the clutch released: the robot stays where it is
    (it used to be pulled about 1.5 cm toward the cubes); engaging the clutch lets the pull act
    smoothly."""
    run = Run(lambda t: OperatorInput(controller_position=HAND_START, grip=t > 2.0), "va")
    p0 = run.tcp()
    run.advance(2.0)
    np.testing.assert_allclose(run.tcp(), p0, atol=5e-4)
    run.advance(4.0)
    assert np.linalg.norm(run.tcp() - p0) > 2e-3  # Driving: the pull acts.
    run.assert_commands_never_jump()


@pytest.mark.parametrize("condition", ["baseline", "va", "mmipn", "mirage"])
def test_the_hand_back_after_a_supervised_grasp_does_not_jump(condition):
    """A grasp above a cube, the hand still: at the switch to the supervised grasp and at the
    hand-back, the target the guard receives moves by no more than the guard's per-tick step
    (at the hand-back by under 10 um), and the joint commands never jump."""
    scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}")
    probe = Run(lambda t: OperatorInput(controller_position=HAND_START))
    plant, context = probe.plant, probe.plant_context
    cube = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("cube_green")).translation()
    p_tcp = probe.tcp()
    offset = _hand_offset(scenario, [cube[0] - p_tcp[0], cube[1] - p_tcp[1], 0.12 - p_tcp[2]])

    def script(t):
        s = float(np.clip((t - 0.3) / 2.0, 0.0, 1.0))
        s = s**3 * (10 - 15 * s + 6 * s * s)
        return OperatorInput(controller_position=HAND_START + s * offset, grip=True,
                             button_a=3.0 < t < 3.2)

    run = Run(script, condition)
    run.advance(3.1)
    assert run.supervised[-1] == 1
    while run.supervised[-1] == 1 and run.context.get_time() < 20.0:
        run.advance(run.context.get_time() + 0.1)
    run.advance(run.context.get_time() + 0.5)  # Back in direct control, the hand still.
    supervised = np.array(run.supervised)
    switches = np.flatnonzero(np.diff(supervised) != 0)
    assert len(switches) == 2  # Into the grasp, and back.
    targets = np.array(run.targets)
    max_step = scenario.teleop.guard.max_tcp_speed * scenario.time_step
    for k in switches:
        window = targets[max(k - 5, 0):k + 50]
        steps = np.linalg.norm(np.diff(window, axis=0), axis=1)
        assert steps.max() <= max_step + 1e-9, (condition, k, steps.max())
    # Control resumes exactly where the grasp ended (re-anchored on the grasp's own target,
    # not on the measured TCP, which lagged it by 80 um): only the admittance's first pull.
    hand_back = switches[1]
    steps = np.linalg.norm(np.diff(targets[hand_back - 2:hand_back + 4], axis=0), axis=1)
    assert steps.max() < 1e-5, (condition, steps)
    run.assert_commands_never_jump()
