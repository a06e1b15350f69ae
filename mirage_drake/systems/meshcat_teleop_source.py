"""MeshcatTeleopSource: drive the robot from the Meshcat page with the keyboard or a gamepad.

A user without a headset emulates the right VR controller from the browser: keys move a virtual
hand in fixed steps, a gamepad moves it at a set speed. The system outputs the same
``OperatorInput`` message a headset sends, in the headset's Unity frame {H} (left-handed, x right,
y up, z forward, metres), so everything downstream is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.framework import LeafSystem, OutputPort

from mirage_drake.core.errors import MirageError
from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.core.operator_input import OperatorInput

# The motion keys: (key code, key, what it does, step direction in {H}, yaw sign). Unity's
# forward is +z and right is +x; a positive rotation about Unity's +y turns forward toward right
# (Unity is left-handed), so yaw right is +1.
_MOTION_KEYS = (
    ("KeyW", "W", "forward", (0.0, 0.0, 1.0), 0.0),
    ("KeyS", "S", "back", (0.0, 0.0, -1.0), 0.0),
    ("KeyA", "A", "left", (-1.0, 0.0, 0.0), 0.0),
    ("KeyD", "D", "right", (1.0, 0.0, 0.0), 0.0),
    ("KeyR", "R", "up", (0.0, 1.0, 0.0), 0.0),
    ("KeyF", "F", "down", (0.0, -1.0, 0.0), 0.0),
    ("KeyQ", "Q", "yaw left", (0.0, 0.0, 0.0), -1.0),
    ("KeyE", "E", "yaw right", (0.0, 0.0, 0.0), 1.0),
)
_GRIP_KEYCODE = "KeyG"
_GRASP_KEYCODE = "Space"

# The W3C "standard" gamepad mapping, as Meshcat reports it (stick y is positive downward).
_LEFT_STICK_X, _LEFT_STICK_Y, _RIGHT_STICK_X, _RIGHT_STICK_Y = 0, 1, 2, 3
_BUTTON_A, _RIGHT_BUMPER, _RIGHT_TRIGGER = 0, 5, 7
_PRESSED = 0.5  # A button or trigger value above this counts as pressed.


def _RobotDirectionLabel(direction_R: np.ndarray) -> str:
    """'+x', '-z', ... for an axis-aligned robot-frame direction, else the rounded vector."""
    axis = int(np.argmax(np.abs(direction_R)))
    if np.isclose(abs(direction_R[axis]), 1.0) and np.isclose(np.linalg.norm(direction_R), 1.0):
        return f"{'+' if direction_R[axis] > 0 else '-'}{'xyz'[axis]}"
    return np.array2string(np.round(direction_R, 2), separator=", ")


def _DeadZone(value: float, dead_zone: float) -> float:
    """A stick value in [-1, 1] with |value| < dead_zone set to 0 and the rest rescaled so that
    full deflection stays 1 (no jump at the edge of the dead zone)."""
    if not np.isfinite(value) or abs(value) < dead_zone:
        return 0.0
    value = float(np.clip(value, -1.0, 1.0))
    return float(np.sign(value)) * (abs(value) - dead_zone) / (1.0 - dead_zone)


@dataclass(frozen=True)
class _TeleopState:
    """The abstract state: the virtual right controller and what the last sample saw.

    Attributes:
        position: Controller position in {H} (m), shape (3,).
        yaw: Controller yaw about Unity's +y (rad); positive turns forward toward right.
        keyboard_grip: The grip that the G key toggles.
        grip: The grip output: the gamepad's bumper while a gamepad is present, else
            ``keyboard_grip``.
        button_a: The button A output, True for one sample per grasp press.
        grasp_pending: A press that came while ``button_a`` was True, reported after it falls.
        clicks: The click counts last seen, in the order of ``MeshcatTeleopSource.button_names``;
            None until the first sample latches them.
        gamepad_a: Whether the gamepad's A button was held at the last sample.
    """

    position: np.ndarray
    yaw: float
    keyboard_grip: bool
    grip: bool
    button_a: bool = False
    grasp_pending: bool = False
    clicks: tuple[int, ...] | None = None
    gamepad_a: bool = False


class MeshcatTeleopSource(LeafSystem):
    """Emulates the right VR controller from the Meshcat page: keyboard keys or a gamepad.

    Meshcat is sampled in a periodic unrestricted update at ``period``; the output is a pure
    function of the abstract state (virtual controller pose, grip, button A, the click counts
    last seen) and the time. The first sample (the Simulator's initialization event, or else the
    first periodic update) only latches the click counts, so clicks from before the simulation
    started, or from an earlier run on the same Meshcat, are never replayed.

    Keyboard (Meshcat buttons with key codes; each keydown, the browser's auto-repeat included,
    is one click). Each click moves the hand one ``step`` along the operator's fixed axes in {H}
    (not the hand's own axes):

    ===== ====================================== ===============================
    Key   Hand motion in {H}                     Robot, Unity -> ROS calibration
    ===== ====================================== ===============================
    W/S   forward/back, Unity +z/-z              +x/-x
    A/D   left/right, Unity -x/+x                +y/-y
    R/F   up/down, Unity +y/-y                   +z/-z
    Q/E   yaw left/right by yaw_step, Unity y    about +z/-z
    G     toggle grip (the clutch)
    Space grasp request (button A)
    ===== ====================================== ===============================

    Each button's label names its key and the robot-frame direction it gives under
    ``calibration`` (the last column is for ``frames.UNITY_TO_ROBOT``, (x, y, z) -> (z, -x, y)),
    e.g. "W: hand forward (robot +x)".

    A browser button cannot be held, so G toggles the grip, and the clutch starts engaged
    (``initial_grip=True``): the keys move the robot at once. Press G to release the clutch and
    re-centre the hand without moving the robot. Each Space click makes ``button_a`` True for
    exactly one sample period, then False: a rising edge for a downstream mode switch. Clicks
    that arrive while a press is being reported are merged into one more press after it.

    Gamepad (``Meshcat.GetGamepad()``, W3C standard mapping), while one is connected: the left
    stick moves the hand horizontally at up to ``speed`` (stick up = forward, Unity +z; stick
    right = Unity +x), the right stick's y moves it up and down at up to ``speed``, the right
    stick's x yaws it at up to ``yaw_rate``; sticks have a ``dead_zone``. Button 0 (A) is the
    grasp button (its rising edge, reported as for Space); the right bumper (button 5) or the
    right trigger (button 7, past half) held is the grip, which then overrides G. Keys still
    step the hand while a gamepad is connected. No gamepad is no error; Meshcat reports an
    unplugged one with no axes and no buttons, which counts as none.

    The head stands still at ``head_position`` with the identity orientation; both eyes (``ipd``
    apart along Unity x) look at the virtual hand. ``tracking_valid`` is always True.

    Button names are shown in the Meshcat controls panel (``button_names``); ``Delete()``
    removes them (``meshcat.DeleteAddedControls()`` removes them too, with every other control).
    Use one source per Meshcat: another one would share these buttons.

    Ports:
        output ``operator_input`` (abstract ``OperatorInput``): the emulated headset frame, in
            {H}. Depends on the abstract state and the time only (no inputs).
    """

    def __init__(
        self,
        meshcat: Meshcat,
        *,
        period: float = 1.0 / 60.0,
        speed: float = 0.25,
        step: float = 0.01,
        yaw_step: float = np.deg2rad(5.0),
        yaw_rate: float = np.deg2rad(90.0),
        dead_zone: float = 0.1,
        initial_controller_position: tuple[float, float, float] = (0.25, 1.2, 0.4),
        head_position: tuple[float, float, float] = (0.0, 1.6, 0.0),
        ipd: float = 0.063,
        initial_grip: bool = True,
        calibration: HeadsetToRobot | None = None,
    ):
        """Adds the buttons to ``meshcat`` and declares the state, update and output.

        Args:
            meshcat: The Meshcat whose page the user drives from.
            period: Sampling period of Meshcat (s), > 0.
            speed: Hand speed at full stick deflection (m/s), >= 0.
            step: Hand displacement per motion-key click (m), >= 0.
            yaw_step: Hand yaw per Q/E click (rad), >= 0.
            yaw_rate: Hand yaw rate at full right-stick x deflection (rad/s), >= 0.
            dead_zone: Stick values below this magnitude are ignored, in [0, 1).
            initial_controller_position: Virtual hand position at start, in {H} (m).
            head_position: Fixed eye-centre position in {H} (m); the default is a standing
                operator's eye height above the {H} origin.
            ipd: Interpupillary distance (m), >= 0.
            initial_grip: The clutch state at start (True: engaged, keys move the robot).
            calibration: The headset-to-robot calibration the rest of the diagram uses; only
                used to label the buttons with robot directions. None: ``HeadsetToRobot()``.

        Raises:
            MirageError: A parameter is out of its range.
        """
        super().__init__()
        if not (np.isfinite(period) and period > 0):
            raise MirageError(
                f"MeshcatTeleopSource: period must be finite and > 0 s, got {period}."
            )
        for name, value in (
            ("speed", speed),
            ("step", step),
            ("yaw_step", yaw_step),
            ("yaw_rate", yaw_rate),
            ("ipd", ipd),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise MirageError(
                    f"MeshcatTeleopSource: {name} must be finite and >= 0, got {value}."
                )
        if not 0.0 <= dead_zone < 1.0:
            raise MirageError(f"MeshcatTeleopSource: dead_zone must be in [0, 1), got {dead_zone}.")
        initial_position = np.asarray(initial_controller_position, dtype=float)
        self._head_position = np.asarray(head_position, dtype=float)
        for name, value in (
            ("initial_controller_position", initial_position),
            ("head_position", self._head_position),
        ):
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise MirageError(
                    f"MeshcatTeleopSource: {name} must be 3 finite numbers (m), got {value}."
                )
        self._meshcat = meshcat
        self._period = float(period)
        self._speed = float(speed)
        self._step = float(step)
        self._yaw_step = float(yaw_step)
        self._yaw_rate = float(yaw_rate)
        self._dead_zone = float(dead_zone)
        self._ipd = float(ipd)
        calibration = HeadsetToRobot() if calibration is None else calibration

        # One button per key; the label tells the user what the key does to the robot.
        self._steps = []  # (displacement in {H} (m), yaw (rad)) per motion button.
        names = []
        for _, key, action, direction, yaw_sign in _MOTION_KEYS:
            direction = np.array(direction)
            if yaw_sign == 0:
                robot = _RobotDirectionLabel(calibration.vector(direction))
                names.append(f"{key}: hand {action} (robot {robot})")
            else:
                # A rotation axis is a pseudovector: it maps to det(A) A axis.
                axis = yaw_sign * np.linalg.det(calibration.A) * calibration.vector([0, 1, 0])
                names.append(f"{key}: hand {action} (about robot {_RobotDirectionLabel(axis)})")
            self._steps.append((self._step * direction, yaw_sign * self._yaw_step))
        names.append("G: grip (clutch) on/off")
        names.append("Space: grasp (button A)")
        keycodes = [k[0] for k in _MOTION_KEYS] + [_GRIP_KEYCODE, _GRASP_KEYCODE]
        self._button_names = tuple(names)
        self._grip_button = len(names) - 2
        self._grasp_button = len(names) - 1
        for name, keycode in zip(names, keycodes, strict=True):
            meshcat.AddButton(name, keycode)

        initial = _TeleopState(
            position=initial_position,
            yaw=0.0,
            keyboard_grip=bool(initial_grip),
            grip=bool(initial_grip),
        )
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Update)
        self._operator_input_port = self.DeclareAbstractOutputPort(
            "operator_input",
            lambda: AbstractValue.Make(OperatorInput()),
            self._CalcOperatorInput,
            prerequisites_of_calc={
                self.abstract_state_ticket(self._state_index),
                self.time_ticket(),
            },
        )

    @property
    def button_names(self) -> tuple[str, ...]:
        """The Meshcat button names (their labels), W S A D R F Q E G Space in that order."""
        return self._button_names

    def get_operator_input_output_port(self) -> OutputPort:
        """The ``operator_input`` output port."""
        return self._operator_input_port

    def Delete(self) -> None:
        """Removes this source's buttons from Meshcat; the source then sees no more keys."""
        for name in self._button_names:
            self._meshcat.DeleteButton(name, strict=False)

    def _ReadClicks(self, last: tuple[int, ...] | None) -> tuple[int, ...]:
        """The click count of each button; a deleted button keeps its last count."""
        counts = []
        for i, name in enumerate(self._button_names):
            try:
                counts.append(self._meshcat.GetButtonClicks(name))
            except RuntimeError:  # Deleted (Delete() or DeleteAddedControls()).
                counts.append(0 if last is None else last[i])
        return tuple(counts)

    def _ReadGamepad(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(axes (4,), button values (8,)) of the connected gamepad, or None if there is none.

        Missing entries read 0 and non-finite ones 0; Meshcat reports an unplugged gamepad with
        its old index but no axes and no buttons.
        """
        gamepad = self._meshcat.GetGamepad()
        if gamepad.index is None or (len(gamepad.axes) == 0 and len(gamepad.button_values) == 0):
            return None
        axes, buttons = np.zeros(4), np.zeros(8)
        values = np.asarray(gamepad.axes, dtype=float)[:4]
        axes[: values.size] = values
        values = np.asarray(gamepad.button_values, dtype=float)[:8]
        buttons[: values.size] = values
        return np.nan_to_num(axes), np.nan_to_num(buttons)

    def _Initialize(self, context, state) -> None:
        """Latches the click counts and the gamepad's A button: earlier presses don't count."""
        s = context.get_abstract_state(self._state_index).get_value()
        gamepad = self._ReadGamepad()
        latched = replace(
            s,
            clicks=self._ReadClicks(s.clicks),
            gamepad_a=gamepad is not None and gamepad[1][_BUTTON_A] > _PRESSED,
        )
        state.get_mutable_abstract_state(self._state_index).set_value(latched)

    def _Update(self, context, state) -> None:
        """Samples Meshcat: applies the new clicks and one period of gamepad motion."""
        s = context.get_abstract_state(self._state_index).get_value()
        counts = self._ReadClicks(s.clicks)
        if s.clicks is None:  # No initialization event ran: this sample only latches.
            new = (0,) * len(counts)
        else:
            # A count below the last one means the button was re-added (reset to 0).
            new = tuple(
                c - last if c >= last else c for c, last in zip(counts, s.clicks, strict=True)
            )

        position, yaw = s.position.copy(), s.yaw
        for n, (displacement, yaw_step) in zip(new[: len(self._steps)], self._steps, strict=True):
            position += n * displacement
            yaw += n * yaw_step
        keyboard_grip = s.keyboard_grip ^ bool(new[self._grip_button] % 2)
        grip = keyboard_grip
        press = new[self._grasp_button] > 0

        gamepad = self._ReadGamepad()
        gamepad_a = False
        if gamepad is not None:
            axes, buttons = gamepad
            sticks = [_DeadZone(a, self._dead_zone) for a in axes]
            # Browser stick y is positive downward: stick up is forward (left) and up (right).
            velocity = self._speed * np.array(
                [sticks[_LEFT_STICK_X], -sticks[_RIGHT_STICK_Y], -sticks[_LEFT_STICK_Y]]
            )
            position += velocity * self._period
            yaw += self._yaw_rate * sticks[_RIGHT_STICK_X] * self._period
            grip = bool(buttons[_RIGHT_BUMPER] > _PRESSED or buttons[_RIGHT_TRIGGER] > _PRESSED)
            gamepad_a = bool(buttons[_BUTTON_A] > _PRESSED)
            press = press or (gamepad_a and not s.gamepad_a)

        # Button A: one True sample per press, always followed by a False one.
        pending = s.grasp_pending or press
        if s.button_a:
            button_a = False
        else:
            button_a, pending = pending, False

        state.get_mutable_abstract_state(self._state_index).set_value(
            _TeleopState(
                position=position,
                yaw=yaw,
                keyboard_grip=keyboard_grip,
                grip=grip,
                button_a=button_a,
                grasp_pending=pending,
                clicks=counts,
                gamepad_a=gamepad_a,
            )
        )

    def _CalcOperatorInput(self, context, output) -> None:
        s = context.get_abstract_state(self._state_index).get_value()
        half_ipd = np.array([0.5 * self._ipd, 0.0, 0.0])
        eyes = (self._head_position - half_ipd, self._head_position + half_ipd)  # Left, right.
        directions = []
        for eye in eyes:
            to_hand = s.position - eye
            norm = np.linalg.norm(to_hand)
            directions.append(to_hand / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0]))
        output.set_value(
            OperatorInput(
                time=context.get_time(),
                controller_position=s.position.copy(),
                controller_orientation=np.array(
                    [np.cos(0.5 * s.yaw), 0.0, np.sin(0.5 * s.yaw), 0.0]
                ),
                grip=s.grip,
                button_a=s.button_a,
                head_position=self._head_position.copy(),
                head_orientation=np.array([1.0, 0.0, 0.0, 0.0]),
                gaze_left_origin=eyes[0],
                gaze_left_direction=directions[0],
                gaze_right_origin=eyes[1],
                gaze_right_direction=directions[1],
                tracking_valid=True,
            )
        )
