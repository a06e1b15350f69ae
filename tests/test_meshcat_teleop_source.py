"""Tests of MeshcatTeleopSource, with browser messages injected into a real Meshcat.

Meshcat's test hook ``_InjectWebsocketMessage`` takes what the browser would send: a msgpack map
``{"type": "button", "name": NAME}`` for a click (or a key press) and ``{"type": "gamepad",
"name": "", "gamepad": {"index", "button_values", "axes"}}`` for a gamepad (``{}`` when it is
unplugged).
"""

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import DiagramBuilder

from mirage_drake.core.errors import MirageError
from mirage_drake.core.frames import PAPER_MIRROR, UNITY_TO_ROBOT, HeadsetToRobot
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource

PERIOD = 1.0 / 60.0
STEP = 0.01
SPEED = 0.25
START = np.array([0.25, 1.2, 0.4])
KEYS = ("W", "S", "A", "D", "R", "F", "Q", "E", "G", "Space")
UNITY_TO_ROS = HeadsetToRobot(UNITY_TO_ROBOT)  # (x, y, z) -> (z, -x, y).


@pytest.fixture(scope="module")
def shared_meshcat():
    # One server for the module: a Python LeafSystem is never freed (its C++ side holds its
    # Python callbacks), so each source would keep its Meshcat, and its port, to the end.
    return Meshcat()


@pytest.fixture
def meshcat(shared_meshcat):
    """The shared Meshcat with no controls and no gamepad connected."""
    shared_meshcat.DeleteAddedControls()
    _UnplugGamepad(shared_meshcat)
    return shared_meshcat


def _MakeSimulator(meshcat, **kwargs):
    dut = MeshcatTeleopSource(meshcat, **kwargs)
    simulator = Simulator(dut)
    simulator.Initialize()
    return dut, simulator


def _Press(meshcat, dut, key, times=1):
    """Sends what the browser sends when ``key`` is pressed (a click of its button)."""
    name = dut.button_names[KEYS.index(key)]
    for _ in range(times):
        meshcat._InjectWebsocketMessage(msgpack.packb({"type": "button", "name": name}))


def _SetGamepad(meshcat, axes=(0.0, 0.0, 0.0, 0.0), pressed=()):
    """Sends a connected standard gamepad's state: 4 axes and 17 buttons."""
    buttons = [1.0 if i in pressed else 0.0 for i in range(17)]
    gamepad = {"index": 0, "button_values": buttons, "axes": list(axes)}
    meshcat._InjectWebsocketMessage(
        msgpack.packb({"type": "gamepad", "name": "", "gamepad": gamepad})
    )


def _UnplugGamepad(meshcat):
    """Sends what the browser sends once no gamepad is connected."""
    meshcat._InjectWebsocketMessage(msgpack.packb({"type": "gamepad", "name": "", "gamepad": {}}))


def _Run(simulator, samples=1, period=PERIOD) -> OperatorInput:
    """Runs ``samples`` more periodic samples (stopping halfway to the next) and returns the
    output."""
    done = int(np.floor(simulator.get_context().get_time() / period + 0.5))
    simulator.AdvanceTo((done + samples - 0.5) * period)
    return _Output(simulator)


def _Output(simulator) -> OperatorInput:
    dut = simulator.get_system()
    return dut.get_operator_input_output_port().Eval(simulator.get_context())


def test_w_click_moves_hand_one_step_forward(meshcat):
    """One W click moves the controller by `step` along Unity +z and nothing else."""
    dut, simulator = _MakeSimulator(meshcat, step=STEP)
    np.testing.assert_allclose(_Run(simulator).controller_position, START)
    _Press(meshcat, dut, "W")
    np.testing.assert_allclose(_Run(simulator).controller_position, START + [0, 0, STEP])
    np.testing.assert_allclose(_Run(simulator, 3).controller_position, START + [0, 0, STEP])


@pytest.mark.parametrize(
    "key, direction_H, direction_R",
    [
        ("W", [0, 0, 1], [1, 0, 0]),
        ("S", [0, 0, -1], [-1, 0, 0]),
        ("A", [-1, 0, 0], [0, 1, 0]),
        ("D", [1, 0, 0], [0, -1, 0]),
        ("R", [0, 1, 0], [0, 0, 1]),
        ("F", [0, -1, 0], [0, 0, -1]),
    ],
)
def test_motion_keys_step_along_their_axes(meshcat, key, direction_H, direction_R):
    """Each motion key steps along its Unity axis, which is the labelled robot direction."""
    dut, simulator = _MakeSimulator(meshcat, step=STEP, calibration=UNITY_TO_ROS)
    _Press(meshcat, dut, key, times=3)  # Three auto-repeat keydowns in one sample.
    displacement = _Run(simulator).controller_position - START
    np.testing.assert_allclose(displacement, 3 * STEP * np.array(direction_H), atol=1e-12)
    np.testing.assert_allclose(UNITY_TO_ROS.vector(displacement / (3 * STEP)), direction_R)
    label = dut.button_names[KEYS.index(key)]
    axis = "xyz"[int(np.argmax(np.abs(direction_R)))]
    assert f"(robot {'+' if sum(direction_R) > 0 else '-'}{axis})" in label


def test_q_and_e_yaw_about_unity_y(meshcat):
    """E yaws the hand right by `yaw_step` about Unity +y (robot -z), Q yaws it back left."""
    yaw_step = np.deg2rad(5.0)
    dut, simulator = _MakeSimulator(meshcat, yaw_step=yaw_step)
    _Press(meshcat, dut, "E")
    q = _Run(simulator).controller_orientation
    np.testing.assert_allclose(q, [np.cos(yaw_step / 2), 0, np.sin(yaw_step / 2), 0])
    R_R = UNITY_TO_ROS.rotation_matrix(q)
    np.testing.assert_allclose(
        R_R.ToAngleAxis().axis() * R_R.ToAngleAxis().angle(), [0, 0, -yaw_step], atol=1e-12
    )
    _Press(meshcat, dut, "Q", times=2)
    q = _Run(simulator).controller_orientation
    np.testing.assert_allclose(q, [np.cos(yaw_step / 2), 0, -np.sin(yaw_step / 2), 0])
    np.testing.assert_allclose(_Output(simulator).controller_position, START)


def test_labels_follow_the_calibration(meshcat):
    """The button labels give each key's robot direction under the calibration passed in."""
    dut = MeshcatTeleopSource(meshcat, calibration=HeadsetToRobot(PAPER_MIRROR))  # x flipped.
    assert dut.button_names == (
        "W: hand forward (robot +z)",
        "S: hand back (robot -z)",
        "A: hand left (robot +x)",
        "D: hand right (robot -x)",
        "R: hand up (robot +y)",
        "F: hand down (robot -y)",
        "Q: hand yaw left (about robot +y)",
        "E: hand yaw right (about robot -y)",
        "G: grip (clutch) on/off",
        "Space: grasp (button A)",
    )
    assert sorted(meshcat.GetButtonNames()) == sorted(dut.button_names)


def test_grip_starts_engaged_and_g_toggles_it(meshcat):
    """The clutch is engaged at start; each G click toggles it."""
    dut, simulator = _MakeSimulator(meshcat)
    assert _Run(simulator).grip
    _Press(meshcat, dut, "G")
    assert not _Run(simulator).grip
    assert not _Run(simulator, 2).grip
    _Press(meshcat, dut, "G")
    assert _Run(simulator).grip
    _Press(meshcat, dut, "G", times=2)
    assert _Run(simulator).grip


def test_space_gives_exactly_one_true_sample(meshcat):
    """One Space click makes button_a True for exactly one sample period."""
    dut, simulator = _MakeSimulator(meshcat)
    before = [_Run(simulator).button_a for _ in range(3)]
    _Press(meshcat, dut, "Space")
    after = [_Run(simulator).button_a for _ in range(5)]
    assert before + after == [False] * 3 + [True] + [False] * 4


def test_space_clicks_in_a_row_each_give_a_rising_edge(meshcat):
    """A click while a press is shown is reported after one False sample; clicks coalesce."""
    dut, simulator = _MakeSimulator(meshcat)
    samples = []
    for clicks in (1, 2, 0, 0, 0):
        _Press(meshcat, dut, "Space", times=clicks)
        samples.append(_Run(simulator).button_a)
    assert samples == [True, False, True, False, False]


def test_clicks_before_start_are_not_replayed(meshcat):
    """Clicks made before the simulation starts don't move the hand or press A."""
    dut = MeshcatTeleopSource(meshcat)
    _Press(meshcat, dut, "W", times=5)
    _Press(meshcat, dut, "Space")
    simulator = Simulator(dut)
    simulator.Initialize()
    output = _Run(simulator, 2)
    np.testing.assert_allclose(output.controller_position, START)
    assert not output.button_a


def test_first_update_without_initialization_only_latches(meshcat):
    """Without the initialization event, the first sample latches the counts and acts on none."""
    dut = MeshcatTeleopSource(meshcat, step=STEP)
    _Press(meshcat, dut, "W", times=5)
    simulator = Simulator(dut)
    simulator.Initialize(InitializeParams(suppress_initialization_events=True))
    np.testing.assert_allclose(_Run(simulator).controller_position, START)
    _Press(meshcat, dut, "W")
    np.testing.assert_allclose(_Run(simulator).controller_position, START + [0, 0, STEP])


def test_left_stick_moves_hand_horizontally_at_speed(meshcat):
    """Full left stick up moves the hand forward at `speed`; stick right moves it along +x."""
    dut, simulator = _MakeSimulator(meshcat, speed=SPEED)
    _SetGamepad(meshcat, axes=(0.0, -1.0, 0.0, 0.0))
    output = _Run(simulator, 60)  # One second.
    np.testing.assert_allclose(output.controller_position, START + [0, 0, SPEED], atol=1e-12)
    _SetGamepad(meshcat, axes=(1.0, 0.0, 0.0, 0.0))
    output = _Run(simulator, 30)
    np.testing.assert_allclose(
        output.controller_position, START + [SPEED / 2, 0, SPEED], atol=1e-12
    )


def test_right_stick_moves_hand_up_and_yaws(meshcat):
    """Right stick up raises the hand at `speed`; right stick right yaws right at `yaw_rate`."""
    dut, simulator = _MakeSimulator(meshcat, speed=SPEED, yaw_rate=1.0)
    _SetGamepad(meshcat, axes=(0.0, 0.0, 1.0, -1.0))
    output = _Run(simulator, 30)  # Half a second.
    np.testing.assert_allclose(output.controller_position, START + [0, SPEED / 2, 0], atol=1e-12)
    np.testing.assert_allclose(output.controller_orientation, [np.cos(0.25), 0, np.sin(0.25), 0])


def test_sticks_have_a_dead_zone(meshcat):
    """Stick values inside the dead zone don't move the hand; beyond it the speed is rescaled."""
    dut, simulator = _MakeSimulator(meshcat, speed=SPEED, dead_zone=0.1)
    _SetGamepad(meshcat, axes=(0.09, -0.09, 0.05, -0.05))
    output = _Run(simulator, 60)
    np.testing.assert_allclose(output.controller_position, START)
    np.testing.assert_allclose(output.controller_orientation, [1, 0, 0, 0])
    _SetGamepad(meshcat, axes=(0.0, -0.55, 0.0, 0.0))  # Halfway between dead zone and full.
    output = _Run(simulator, 60)
    np.testing.assert_allclose(output.controller_position, START + [0, 0, SPEED / 2], atol=1e-12)


def test_gamepad_bumper_is_the_grip_and_a_is_the_grasp(meshcat):
    """With a gamepad, the right bumper held is the grip; A's rising edge is one grasp sample."""
    dut, simulator = _MakeSimulator(meshcat)
    _SetGamepad(meshcat)
    assert not _Run(simulator).grip  # The gamepad decides the grip: bumper not held.
    _SetGamepad(meshcat, pressed=(5,))
    assert _Run(simulator).grip
    _SetGamepad(meshcat, pressed=(5, 0))
    samples = [_Run(simulator) for _ in range(4)]  # A held for four samples.
    assert [s.button_a for s in samples] == [True, False, False, False]
    assert all(s.grip for s in samples)
    _SetGamepad(meshcat, pressed=(7,))  # Right trigger held, A released.
    output = _Run(simulator)
    assert output.grip and not output.button_a


def test_unplugged_gamepad_gives_the_grip_back_to_the_keyboard(meshcat):
    """Once the gamepad is unplugged the G toggle decides the grip again, and sticks stop."""
    dut, simulator = _MakeSimulator(meshcat, speed=SPEED)
    _SetGamepad(meshcat, axes=(0.0, -1.0, 0.0, 0.0))
    assert not _Run(simulator).grip
    _UnplugGamepad(meshcat)
    assert meshcat.GetGamepad().index is not None  # Meshcat keeps the index of an unplugged one.
    position = _Run(simulator).controller_position
    output = _Run(simulator, 10)
    assert output.grip
    np.testing.assert_allclose(output.controller_position, position)


def test_no_gamepad_is_no_error_and_head_is_fixed():
    """Without a gamepad the source runs; the head stands at `head_position`, tracking valid."""
    meshcat = Meshcat()  # A fresh one: no gamepad was ever connected.
    assert meshcat.GetGamepad().index is None
    dut, simulator = _MakeSimulator(meshcat, head_position=(0.1, 1.7, -0.2))
    output = _Run(simulator, 30)
    assert output.tracking_valid and output.is_finite()
    np.testing.assert_allclose(output.head_position, [0.1, 1.7, -0.2])
    np.testing.assert_allclose(output.head_orientation, [1, 0, 0, 0])
    np.testing.assert_allclose(output.controller_position, START)


def test_eyes_look_at_the_hand(meshcat):
    """Both eyes sit `ipd` apart along Unity x and their unit gaze rays pass through the hand."""
    dut, simulator = _MakeSimulator(meshcat, ipd=0.063)
    _Press(meshcat, dut, "D", times=4)
    output = _Run(simulator)
    head = np.array([0.0, 1.6, 0.0])
    np.testing.assert_allclose(output.gaze_left_origin, head - [0.0315, 0, 0])
    np.testing.assert_allclose(output.gaze_right_origin, head + [0.0315, 0, 0])
    for origin, direction in (
        (output.gaze_left_origin, output.gaze_left_direction),
        (output.gaze_right_origin, output.gaze_right_direction),
    ):
        to_hand = output.controller_position - origin
        np.testing.assert_allclose(direction, to_hand / np.linalg.norm(to_hand))


def test_output_time_is_the_context_time(meshcat):
    """The message's time stamp is the context time."""
    dut, simulator = _MakeSimulator(meshcat)
    simulator.AdvanceTo(0.1234)
    assert _Output(simulator).time == pytest.approx(0.1234)


def test_delete_removes_the_buttons_and_the_source_still_runs(meshcat):
    """Delete() removes exactly this source's buttons; sampling afterwards doesn't raise."""
    meshcat.AddButton("other")
    dut, simulator = _MakeSimulator(meshcat)
    assert set(dut.button_names) <= set(meshcat.GetButtonNames())
    dut.Delete()
    assert meshcat.GetButtonNames() == ["other"]
    np.testing.assert_allclose(_Run(simulator, 3).controller_position, START)


def test_source_in_a_diagram_exports_operator_input(meshcat):
    """The named output port is found by name in a diagram and carries an OperatorInput."""
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("teleop", MeshcatTeleopSource(meshcat))
    builder.ExportOutput(source.GetOutputPort("operator_input"), "operator_input")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    assert isinstance(diagram.GetOutputPort("operator_input").Eval(context), OperatorInput)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"period": 0.0},
        {"speed": -1.0},
        {"step": np.nan},
        {"dead_zone": 1.0},
        {"head_position": (0.0, 1.6)},
        {"initial_controller_position": (0.0, np.inf, 0.0)},
    ],
)
def test_bad_parameters_raise(meshcat, kwargs):
    """An out-of-range parameter raises MirageError."""
    with pytest.raises(MirageError):
        MeshcatTeleopSource(meshcat, **kwargs)
