"""A UR e-Series controller emulator that the unmodified ur-rtde client can talk to.

It serves, on loopback or any host, in daemon threads:

* RTDE (port 30004): protocol version, controller version, output and input recipe setup with
  the types UR assigns, start/pause, and data packages at the requested rate (at most 500 Hz).
  Input data packages from clients are decoded and kept (``input_values``).
* The dashboard server (port 29999): its line protocol, with the replies ur-rtde expects.
* The script ports (30001-30003): whatever URScript arrives is recorded (``received_scripts``).
  A complete ``def rtde_control(): ... end`` program (ur-rtde's control script) "starts": the
  emulator does not interpret URScript, it models that script by its register behaviour (below).
* The Robotiq URCap gripper socket (port 63352): ``GET``/``SET`` of the 2F-85's variables.
* The same gripper as a Modbus RTU slave (id 9): raw RS-485 bytes over TCP, as the RS485 URCap
  serves the tool connector (``rs485_port``, 54321 on a robot; off unless asked for), or over
  a pseudo-terminal for serial clients (``open_modbus_pty``). Function 16 writes the action
  request (0x03E8), functions 4 and 3 read the status (0x07D0), as the 2F-85 manual gives them.

The modelled control script runs in a 2 ms loop, like the real one: ``output_int_register_0``
is 1 (ready) while ``input_int_register_0`` is 0, a command id there is executed once and
answered 2 (done) until the client writes 0 again; the realtime commands (servoJ 11, speedJ 9)
are applied every cycle and answered ready. Supported ids: servoJ 11, speedJ 9, speedStop 15,
servoStop 16, triggerProtectiveStop 31, stopL 33, stopJ 34, setWatchdog 35, stopScript 255;
any other id is answered done without effect (and recorded in ``events``), so commands that
compute a result (IK, Jacobian) return garbage here and moveJ/moveL do not move. The watchdog
(setWatchdog, then kickWatchdog or any other command at that rate) stops the program when
``input_int_register_0`` goes unwritten for longer than 1 / min_frequency.

Arm model: joint positions and velocities integrate in the same loop. servoJ tracks its target
with a first-order lag of time constant ``lookahead_time * 300 / gain`` (0.1 s with ur-rtde's
defaults 0.1 s and 300; a larger gain or a shorter lookahead tracks tighter), the velocity
clipped to ``UR5E_VELOCITY_LIMIT`` and to what can still be braked at the acceleration limit,
the acceleration to ``JOINT_ACCELERATION_LIMIT``. The servoJ speed and acceleration arguments
are ignored, as on the real controller. Stops (servoStop, stopJ, program stop) decelerate at
the requested rate; protective and emergency stops halt the arm at once.

The TCP pose is the UR5e flange pose in the controller base frame (no TCP offset), as a rotation
vector. See ``shared/UR_PROTOCOLS.md`` for the wire facts this follows.

The ur-rtde Python bindings hold the GIL while they block (the ``RTDEReceiveInterface``
constructor waits for the handshake replies), so a ur-rtde client in the same process as a
threaded ``UrEmulator`` deadlocks. Run the client in another process, or run the emulator in one
with ``UrEmulatorProcess`` (same constructor, state calls go over a pipe).
"""

from __future__ import annotations

import collections
import contextlib
import math
import multiprocessing
import os
import re
import select
import socket
import struct
import threading
import time
from collections.abc import Sequence

import numpy as np
from pydrake.math import RotationMatrix

from mirage_drake.hardware.robotiq_modbus import (
    ACTION_REQUEST_REGISTER,
    GRIPPER_STATUS_REGISTER,
    crc16_modbus,
    with_crc,
)
from mirage_drake.hardware.rtde_protocol import (
    HEADER,
    TYPE_FORMATS,
    Command,
    input_type,
    output_type,
    pack_packet,
    recipe_format,
)
from mirage_drake.kinematics import ur5e_forward_kinematics
from mirage_drake.models.ur5e import (
    UR5E_HOME_POSITIONS,
    UR5E_POSITION_LOWER,
    UR5E_POSITION_UPPER,
    UR5E_VELOCITY_LIMIT,
)

__all__ = [
    "BusyPorts",
    "STANDARD_PORTS",
    "JOINT_ACCELERATION_LIMIT",
    "ROBOT_MODE_NAMES",
    "SAFETY_MODE_NAMES",
    "UrEmulator",
    "UrEmulatorProcess",
]

# The controller's ports: RTDE, dashboard, script (primary, secondary, real-time), Robotiq URCap.
# ur-rtde's clients use them and cannot be pointed elsewhere.
STANDARD_PORTS = (30004, 29999, 30001, 30002, 30003, 63352)


def BusyPorts(ports=STANDARD_PORTS, host: str = "127.0.0.1") -> list[int]:
    """The ports of ``ports`` that cannot be bound on ``host`` (another emulator or robot
    driver holds them)."""
    busy = []
    for port in ports:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, port))
            except OSError:
                busy.append(port)
    return busy


ROBOT_MODE_NAMES = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
SAFETY_MODE_NAMES = {
    1: "NORMAL",
    2: "REDUCED",
    3: "PROTECTIVE_STOP",
    4: "RECOVERY",
    5: "SAFEGUARD_STOP",
    6: "SYSTEM_EMERGENCY_STOP",
    7: "ROBOT_EMERGENCY_STOP",
    8: "VIOLATION",
    9: "FAULT",
}
# safety_status_bits: bit n is set while safety_mode is the mode listed for n.
_SAFETY_BIT_OF_MODE = {1: 0, 2: 1, 3: 2, 4: 3, 5: 4, 6: 5, 7: 6, 8: 8, 9: 9}
_EMERGENCY_STOPPED_BIT = 7

ROBOT_MODE_POWER_OFF = 3
ROBOT_MODE_IDLE = 5
ROBOT_MODE_RUNNING = 7
SAFETY_MODE_NORMAL = 1
SAFETY_MODE_PROTECTIVE_STOP = 3
SAFETY_MODE_ROBOT_EMERGENCY_STOP = 7
RUNTIME_STOPPED = 1
RUNTIME_PLAYING = 2
RUNTIME_PAUSED = 4
JOINT_MODE_RUNNING = 253

# Joint acceleration limit of the arm model (rad/s^2): ur-rtde clamps joint accelerations to
# 40 rad/s^2 (its UR_JOINT_ACCELERATION_MAX); ``mirage_drake.models.ur5e`` has no such limit.
JOINT_ACCELERATION_LIMIT = 40.0
_PROGRAM_STOP_DECELERATION = 10.0  # rad/s^2, when the program ends while the arm moves.
_SERVO_TAU_MIN = 0.004  # s; the servo lag never goes below two control cycles.

_CYCLE_S = 0.002  # The controller's 500 Hz cycle: control script and arm model step.
_MAX_RATE_HZ = 500.0
_POLL_S = 0.1  # How often idle threads look at the stop flag.
_MAX_PACKET_PAYLOAD = 4096  # Larger packets are a protocol error: the connection is dropped.

# Control-script command ids (ur-rtde's rtde_control.script).
CMD_SPEEDJ = 9
CMD_SERVOJ = 11
CMD_SPEED_STOP = 15
CMD_SERVO_STOP = 16
CMD_PROTECTIVE_STOP = 31
CMD_STOPL = 33
CMD_STOPJ = 34
CMD_SET_WATCHDOG = 35
CMD_STOP_SCRIPT = 255
# Ids the script treats as realtime: applied every cycle and answered "ready", not "done".
_REALTIME_COMMANDS = {6, 9, 10, 11, 24, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
_SCRIPT_READY = 1
_SCRIPT_DONE = 2
_PROGRAM = re.compile(r"^def\s+(\w+)\s*\(\s*\)\s*:.*?^end\b", re.MULTILINE | re.DOTALL)
_UNLOCK_TOO_EARLY = ("Cannot unlock protective stop until 5s after occurrence. "
                     "Always inspect cause of protective stop before unlocking")


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def _flange_pose(q: np.ndarray) -> np.ndarray:
    X = ur5e_forward_kinematics(q)
    return np.concatenate([X[:3, 3], _rotation_vector(X[:3, :3])])


def _zero_of(type_name: str):
    count = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(type_name)
    if count is not None:
        return [0] * count
    return False if type_name == "BOOL" else 0


class _ProtocolError(Exception):
    """A client sent something that cannot be framed; its connection is dropped."""


class _ArmModel:
    """Joint positions and velocities under servo, speed and braking commands (one cycle a step).

    Not thread-safe: the emulator calls it with its lock held.
    """

    def __init__(self, q: np.ndarray):
        self.q = q.copy()
        self.qd = np.zeros(6)
        self.target_q = q.copy()
        self.mode = "hold"  # hold, servo, speed or brake.
        self.tau = 0.1
        self.target_qd = np.zeros(6)
        self.acceleration = JOINT_ACCELERATION_LIMIT
        self.deceleration = JOINT_ACCELERATION_LIMIT

    def servo(self, q: Sequence[float], lookahead_time: float, gain: float) -> None:
        self.target_q = np.asarray(q, dtype=float)
        lookahead = min(max(float(lookahead_time), 0.03), 0.2)
        gain = min(max(float(gain), 100.0), 2000.0)
        self.tau = max(_SERVO_TAU_MIN, lookahead * 300.0 / gain)
        self.mode = "servo"

    def speed(self, qd: Sequence[float], acceleration: float) -> None:
        self.target_qd = np.clip(np.asarray(qd, dtype=float), -UR5E_VELOCITY_LIMIT,
                                 UR5E_VELOCITY_LIMIT)
        self.acceleration = self._rate(acceleration)
        self.mode = "speed"

    def brake(self, deceleration: float) -> None:
        self.deceleration = self._rate(deceleration)
        self.mode = "brake"

    def halt(self) -> None:
        """Stops the arm within the cycle (protective and emergency stops)."""
        self.qd = np.zeros(6)
        self.target_q = self.q.copy()
        self.mode = "hold"

    @staticmethod
    def _rate(value: float) -> float:
        value = float(value)
        if not math.isfinite(value) or value <= 0:
            return JOINT_ACCELERATION_LIMIT
        return min(value, JOINT_ACCELERATION_LIMIT)

    def step(self, dt: float) -> bool:
        """Advances by dt seconds; returns whether the joints moved."""
        if self.mode == "servo":
            error = self.target_q - self.q
            braking = np.sqrt(2.0 * JOINT_ACCELERATION_LIMIT * np.abs(error))
            limit = np.minimum(UR5E_VELOCITY_LIMIT, braking)
            wanted = np.clip(error / max(self.tau, dt), -limit, limit)
            accel = JOINT_ACCELERATION_LIMIT
        elif self.mode == "speed":
            wanted, accel = self.target_qd, self.acceleration
        else:
            wanted = np.zeros(6)
            accel = self.deceleration if self.mode == "brake" else JOINT_ACCELERATION_LIMIT
        if not self.qd.any() and not wanted.any():
            if self.mode == "brake":
                self.mode = "hold"
            return False
        step = accel * dt
        qd = self.qd + np.clip(wanted - self.qd, -step, step)
        q = self.q + 0.5 * (self.qd + qd) * dt
        if self.mode == "servo":  # Never step past the target within one cycle.
            error = self.target_q - self.q
            overshoot = (np.sign(self.target_q - q) != np.sign(error)) & (error != 0)
            q = np.where(overshoot, self.target_q, q)
        at_limit = (q <= UR5E_POSITION_LOWER) | (q >= UR5E_POSITION_UPPER)
        q = np.clip(q, UR5E_POSITION_LOWER, UR5E_POSITION_UPPER)
        qd = np.where(at_limit, 0.0, qd)
        qd[np.abs(qd) < 1e-9] = 0.0
        self.q, self.qd = q, qd
        return True


# Robotiq 2F-85 as its URCap presents it.
_GRIPPER_STROKE_M = 0.085  # Opening at POS 0; POS 255 is closed (linear in between here).
_GRIPPER_SPEED_MM_S = (20.0, 150.0)  # At SPE 0 and 255.
_GRIPPER_VARIABLES = ("ACT", "GTO", "ATR", "ADR", "FOR", "SPE", "POS", "STA", "PRE", "OBJ", "FLT")
_GRIPPER_WRITABLE = ("ACT", "GTO", "ATR", "ADR", "FOR", "SPE", "POS")
_MODBUS_SLAVE_ID = 9
_RTU_GAP_S = 0.25  # Silence that ends an incomplete frame (a real slave: 3.5 characters).
_RTU_MAX_FRAME = 256


class _GripperModel:
    """The 2F-85 behind the Robotiq URCap's socket: activation, motion, object detection.

    Not thread-safe: the emulator calls it with its lock held.
    """

    def __init__(self, activation_time: float = 0.5):
        self.activation_time = activation_time
        self.values = dict.fromkeys(_GRIPPER_VARIABLES, 0)
        self.values.update(SPE=255, FOR=255)
        self.position = 0.0  # POS as a float, 0 (open) to 255 (closed).
        self.activated_at: float | None = None
        self.object_width: float | None = None

    def set(self, name: str, value: int, now: float) -> None:
        value = min(max(value, 0), 255)
        v = self.values
        if name == "ACT":
            if value and not v["ACT"]:
                self.activated_at = now
                v["STA"] = 1
            elif not value:
                self.activated_at = None
                v.update(STA=0, GTO=0, OBJ=0)
            v["ACT"] = int(bool(value))
        elif name == "POS":
            v["POS"] = value  # The request; PRE echoes it, the reported POS is the actual one.
            v["PRE"] = value
            v["OBJ"] = 0
        elif name == "GTO":
            v["GTO"] = int(bool(value))
            if value:
                v["OBJ"] = 0
        else:
            v[name] = value

    def get(self, name: str) -> int:
        if name == "POS":
            return int(round(self.position))
        return self.values[name]

    def opening(self) -> float:
        return _GRIPPER_STROKE_M * (1.0 - self.position / 255.0)

    def step(self, dt: float, now: float) -> None:
        v = self.values
        if v["STA"] == 1 and self.activated_at is not None:
            if now - self.activated_at >= self.activation_time:
                v["STA"] = 3
            return
        if v["STA"] != 3 or not v["GTO"] or v["OBJ"] != 0:
            return
        target = float(v["PRE"])
        low, high = _GRIPPER_SPEED_MM_S
        speed = (low + (high - low) * v["SPE"] / 255.0) / (_GRIPPER_STROKE_M * 1e3) * 255.0
        move = float(np.clip(target - self.position, -speed * dt, speed * dt))
        closing = move > 0
        self.position += move
        if closing and self.object_width is not None:
            contact = 255.0 * (1.0 - self.object_width / _GRIPPER_STROKE_M)
            if self.position >= contact and contact < target:
                self.position = max(contact, self.position - move)
                v["OBJ"] = 2
                return
        if abs(target - self.position) < 1e-9:
            v["OBJ"] = 3


class UrEmulator:
    """Emulates a UR controller's RTDE, dashboard, script and gripper servers (module docstring).

    A port of 0 binds an ephemeral port; the bound ports are available after ``start()`` as
    ``rtde_port``, ``dashboard_port``, ``script_ports``, ``gripper_port`` (None: no gripper
    socket) and ``rs485_port`` (the gripper's Modbus RTU over TCP; None, the default: off, so
    that emulators on ephemeral ports never bind the robot's 54321). Use as a context manager,
    or call ``start()`` and ``stop()``.
    ``protective_stop_unlock_delay`` is how long after a protective stop an unlock is refused
    (5 s on a real e-Series); ``gripper_activation_time`` how long STA stays 1 after ACT=1.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        rtde_port: int = 30004,
        dashboard_port: int = 29999,
        script_ports: Sequence[int] = (30001, 30002, 30003),
        initial_q: Sequence[float] = tuple(UR5E_HOME_POSITIONS),
        controller_version: tuple[int, int, int, int] = (5, 11, 1, 108318),
        serial_number: str = "20205500000",
        gripper_port: int | None = 63352,
        protective_stop_unlock_delay: float = 5.0,
        gripper_activation_time: float = 0.5,
        rs485_port: int | None = None,
    ):
        if not serial_number.isdigit():
            raise ValueError("serial_number must be digits only (ur-rtde checks it)")
        self.host = host
        self._requested_ports = (rtde_port, dashboard_port, tuple(script_ports), gripper_port,
                                 rs485_port)
        self.rtde_port = rtde_port
        self.dashboard_port = dashboard_port
        self.script_ports = tuple(script_ports)
        self.gripper_port = gripper_port
        self.rs485_port = rs485_port
        self.controller_version = tuple(int(v) for v in controller_version)
        self.serial_number = serial_number
        self.protective_stop_unlock_delay = float(protective_stop_unlock_delay)

        self._lock = threading.Lock()
        self._stop_event = threading.Event()
        self._listeners: list[socket.socket] = []
        self._connections: dict[socket.socket, str] = {}  # Open connections and their server.
        self._threads: list[threading.Thread] = []
        self._started = False
        self._t0 = time.monotonic()

        # Emulated controller state (guarded by _lock).
        q = np.asarray(initial_q, dtype=float).reshape(-1)
        self._check_q(q)
        self._arm = _ArmModel(q)
        self._tcp_pose = _flange_pose(q)
        self._gripper = _GripperModel(gripper_activation_time)
        self._robot_mode = ROBOT_MODE_RUNNING
        self._safety_mode = SAFETY_MODE_NORMAL
        self._emergency_stopped = False
        self._protective_stop_time = -math.inf
        self._runtime_state = RUNTIME_STOPPED
        self._loaded_program: str | None = None
        self._control_script = False  # Whether the running program is ur-rtde's script.
        self._executing = False
        self._watchdog_period: float | None = None
        self._last_int0_write = 0.0
        self._commands_received = 0
        self._watchdog_expired = 0
        self._events: list[str] = []
        self._inputs: dict[str, object] = {}
        self._outputs: dict[str, object] = {}
        self._input_owner: dict[str, int] = {}
        self._scripts: list[list[str]] = []
        self._dashboard_log: list[str] = []
        self._packet_delay = 0.0
        self._paused_until = 0.0
        self._cycle_time = 0.0

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> UrEmulator:
        """Binds every port and starts the server threads.

        Raises OSError naming the port when one cannot be bound (busy: EADDRINUSE).
        """
        if self._started:
            raise RuntimeError("UrEmulator already started")
        self._stop_event.clear()
        rtde_req, dash_req, script_req, gripper_req, rs485_req = self._requested_ports
        try:
            rtde = self._listen(rtde_req)
            dash = self._listen(dash_req)
            scripts = [self._listen(port) for port in script_req]
            gripper = self._listen(gripper_req) if gripper_req is not None else None
            rs485 = self._listen(rs485_req) if rs485_req is not None else None
        except OSError:
            self._close_listeners()
            raise
        self.rtde_port = rtde.getsockname()[1]
        self.dashboard_port = dash.getsockname()[1]
        self.script_ports = tuple(s.getsockname()[1] for s in scripts)
        self.gripper_port = gripper.getsockname()[1] if gripper is not None else None
        self.rs485_port = rs485.getsockname()[1] if rs485 is not None else None
        self._t0 = time.monotonic()
        self._spawn(self._control_loop, "control")
        self._spawn(self._accept_loop, rtde, self._serve_rtde, "rtde")
        self._spawn(self._accept_loop, dash, self._serve_dashboard, "dashboard")
        for listener in scripts:
            self._spawn(self._accept_loop, listener, self._serve_script, "script")
        if gripper is not None:
            self._spawn(self._accept_loop, gripper, self._serve_gripper, "gripper")
        if rs485 is not None:
            self._spawn(self._accept_loop, rs485, self._serve_rs485, "rs485")
        self._started = True
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Closes every port and connection and joins the threads."""
        self._stop_event.set()
        self._close_listeners()
        self._shutdown_connections()
        deadline = time.monotonic() + timeout
        for thread in list(self._threads):
            if thread is not threading.current_thread():
                thread.join(max(0.0, deadline - time.monotonic()))
        self._threads = [t for t in self._threads if t.is_alive()]
        self._started = False

    def __enter__(self) -> UrEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """Whether the servers are up."""
        return self._started and not self._stop_event.is_set()

    def clock(self) -> float:
        """The controller time (s since start) that data packages carry as ``timestamp``."""
        return time.monotonic() - self._t0

    # ---------------------------------------------------------------- emulated state

    @staticmethod
    def _check_q(q: np.ndarray) -> None:
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be 6 finite joint angles, got {q}")

    @property
    def actual_q(self) -> np.ndarray:
        """The emulated joint positions (rad)."""
        with self._lock:
            return self._arm.q.copy()

    @property
    def actual_qd(self) -> np.ndarray:
        """The emulated joint velocities (rad/s)."""
        with self._lock:
            return self._arm.qd.copy()

    @property
    def target_q(self) -> np.ndarray:
        """The servo target (rad): the latest servoJ target, else the current position."""
        with self._lock:
            return self._arm.target_q.copy()

    def set_actual_q(self, q: Sequence[float]) -> None:
        """Moves the emulated arm to q (rad) at once and holds it there; the TCP pose follows."""
        q = np.asarray(q, dtype=float).reshape(-1)
        self._check_q(q)
        pose = _flange_pose(q)
        with self._lock:
            self._arm.q = q.copy()
            self._arm.halt()
            self._tcp_pose = pose

    @property
    def actual_tcp_pose(self) -> np.ndarray:
        """The flange pose [x, y, z, rx, ry, rz] in the base frame (m, rotation vector)."""
        with self._lock:
            return self._tcp_pose.copy()

    @property
    def robot_mode(self) -> int:
        with self._lock:
            return self._robot_mode

    @property
    def safety_mode(self) -> int:
        with self._lock:
            return self._safety_mode

    @property
    def safety_status_bits(self) -> int:
        with self._lock:
            return self._safety_status_bits()

    @property
    def runtime_state(self) -> int:
        with self._lock:
            return self._runtime_state

    @property
    def program_running(self) -> bool:
        """Whether a program plays (runtime_state 2)."""
        with self._lock:
            return self._runtime_state == RUNTIME_PLAYING

    @property
    def commands_received(self) -> int:
        """How many servoJ commands clients have sent (one per data package carrying id 11)."""
        with self._lock:
            return self._commands_received

    @property
    def watchdog_expired(self) -> int:
        """How many times the RTDE watchdog stopped the program."""
        with self._lock:
            return self._watchdog_expired

    @property
    def events(self) -> list[str]:
        """What happened, in order: "program started", "watchdog expired", "protective stop"..."""
        with self._lock:
            return list(self._events)

    def _event(self, text: str) -> None:
        self._events.append(text)

    # ---------------------------------------------------------------- faults

    def trigger_protective_stop(self) -> None:
        """Protective stop: the arm halts, the program stops, motion is refused until unlocked.

        After ``unlock_protective_stop`` (or the dashboard's ``unlock protective stop``) the
        program is not running: ur-rtde must re-upload its script (``reuploadScript``).
        """
        with self._lock:
            self._protective_stop_locked()

    def _protective_stop_locked(self) -> None:
        self._safety_mode = SAFETY_MODE_PROTECTIVE_STOP
        self._protective_stop_time = time.monotonic()
        self._arm.halt()
        self._stop_program_locked(None)
        self._event("protective stop")

    @property
    def protective_stop_unlockable(self) -> bool:
        """Whether an unlock would be accepted now: no protective stop, or one older than
        ``protective_stop_unlock_delay`` (tests wait on this, not on the clock)."""
        with self._lock:
            return (self._safety_mode != SAFETY_MODE_PROTECTIVE_STOP or time.monotonic()
                    - self._protective_stop_time >= self.protective_stop_unlock_delay)

    def unlock_protective_stop(self) -> bool:
        """Clears a protective stop; False while it is too recent (see the constructor)."""
        with self._lock:
            return self._unlock_protective_stop_locked()

    def _unlock_protective_stop_locked(self) -> bool:
        if self._safety_mode != SAFETY_MODE_PROTECTIVE_STOP:
            return True
        if time.monotonic() - self._protective_stop_time < self.protective_stop_unlock_delay:
            self._event("protective stop unlock refused: too soon after the stop")
            return False
        self._safety_mode = SAFETY_MODE_NORMAL
        self._event("protective stop unlocked")
        return True

    def trigger_emergency_stop(self, engaged: bool = True) -> None:
        """Presses (True) or releases (False) the emergency stop.

        Pressing halts the arm, stops the program and powers the arm off. Releasing clears the
        safety state only: the arm stays off until the dashboard's ``power on`` and
        ``brake release`` (or use ``release_emergency_stop``).
        """
        with self._lock:
            if engaged:
                self._emergency_stopped = True
                self._safety_mode = SAFETY_MODE_ROBOT_EMERGENCY_STOP
                self._arm.halt()
                self._stop_program_locked(None)
                self._robot_mode = ROBOT_MODE_POWER_OFF
                self._event("emergency stop")
            elif self._emergency_stopped:
                self._emergency_stopped = False
                self._safety_mode = SAFETY_MODE_NORMAL
                self._event("emergency stop released")

    def release_emergency_stop(self) -> None:
        """Releases the emergency stop, powers the arm on and releases the brakes."""
        self.trigger_emergency_stop(False)
        with self._lock:
            if self._safety_mode == SAFETY_MODE_NORMAL:
                self._robot_mode = ROBOT_MODE_RUNNING

    def drop_connections(self, servers: Sequence[str] | None = None) -> int:
        """Closes every client connection at once (listeners stay up); returns how many.

        ``servers`` limits it to some of "rtde", "dashboard", "script", "gripper" and "rs485".
        """
        known = {"rtde", "dashboard", "script", "gripper", "rs485"}
        if servers is not None and not set(servers) <= known:
            raise ValueError(f"servers must be among {sorted(known)}, got {servers}")
        count = self._shutdown_connections(servers)
        with self._lock:
            self._event(f"dropped {count} connections")
        return count

    def set_packet_delay(self, seconds: float) -> None:
        """Delays every outgoing RTDE data package by seconds (0: off)."""
        seconds = float(seconds)
        if not math.isfinite(seconds) or seconds < 0:
            raise ValueError(f"packet delay must be >= 0 s, got {seconds}")
        with self._lock:
            self._packet_delay = seconds

    def pause_data(self, seconds: float) -> None:
        """Sends no RTDE data packages for seconds (ur-rtde gives up after about 2.5 s)."""
        with self._lock:
            self._paused_until = time.monotonic() + float(seconds)

    def set_gripper_object(self, width_m: float | None) -> None:
        """Puts an object of that width between the fingers (None: nothing), for OBJ 2."""
        with self._lock:
            self._gripper.object_width = None if width_m is None else float(width_m)

    def open_modbus_pty(self) -> str:
        """Serves the gripper's Modbus RTU on a new pseudo-terminal; returns its path.

        A serial client (pyserial) opens the path as it would a USB-RS485 adapter. It is served
        until ``stop()``.
        """
        if not self._started:
            raise RuntimeError("start() the UrEmulator before opening a Modbus pty")
        import tty  # POSIX only, as are ptys.

        master, slave = os.openpty()
        tty.setraw(slave)  # No echo, no line editing: bytes as on the RS-485 line.
        self._spawn(self._serve_pty, master, slave, "modbus-pty")
        return os.ttyname(slave)

    @property
    def gripper_state(self) -> dict[str, object]:
        """The emulated gripper's variables and its opening (m)."""
        with self._lock:
            state = {name: self._gripper.get(name) for name in _GRIPPER_VARIABLES}
            state["opening_m"] = self._gripper.opening()
            return state

    # ---------------------------------------------------------------- RTDE state

    @property
    def input_values(self) -> dict[str, object]:
        """The latest value clients wrote to each RTDE input field."""
        with self._lock:
            return dict(self._inputs)

    def set_output(self, name: str, value) -> None:
        """Sets an RTDE output (e.g. ``output_int_register_0``) that clients read back."""
        if output_type(name) is None:
            raise KeyError(f"no RTDE output named {name!r}")
        with self._lock:
            self._outputs[name] = value

    @property
    def received_scripts(self) -> list[str]:
        """The text each script-port connection has sent so far, one entry per connection."""
        with self._lock:
            return ["".join(chunks) for chunks in self._scripts]

    @property
    def dashboard_commands(self) -> list[str]:
        """Every dashboard command received, in order."""
        with self._lock:
            return list(self._dashboard_log)

    def _safety_status_bits(self) -> int:
        bits = 1 << _SAFETY_BIT_OF_MODE.get(self._safety_mode, 0)
        if self._emergency_stopped:
            bits |= 1 << _EMERGENCY_STOPPED_BIT
        return bits

    def _snapshot(self) -> dict[str, object]:
        """Every output value that is not zero by default (caller must not hold _lock)."""
        with self._lock:
            arm = self._arm
            q = arm.q.tolist()
            pose = self._tcp_pose.tolist()
            powered = self._robot_mode >= 4
            playing = self._runtime_state == RUNTIME_PLAYING
            values: dict[str, object] = {
                "timestamp": self._cycle_time,  # The time of the cycle this state is from.
                "target_q": arm.target_q.tolist() if arm.mode == "servo" else q,
                "target_qd": arm.qd.tolist(),
                "actual_q": q,
                "actual_qd": arm.qd.tolist(),
                "actual_TCP_pose": pose,
                "target_TCP_pose": pose,
                "robot_mode": self._robot_mode,
                "safety_mode": self._safety_mode,
                "safety_status": self._safety_mode,
                "safety_status_bits": self._safety_status_bits(),
                "runtime_state": self._runtime_state,
                "robot_status_bits": int(powered) | (int(playing) << 1),
                "joint_mode": [JOINT_MODE_RUNNING] * 6,
                "speed_scaling": 1.0,
                "target_speed_fraction": 1.0,
                "actual_main_voltage": 48.0,
                "actual_robot_voltage": 48.0 if powered else 0.0,
                "joint_temperatures": [30.0] * 6,
                "actual_execution_time": 0.5,
                "tool_output_voltage": 24,
                "tool_temperature": 30.0,
            }
            values.update(self._inputs)
            values.update(self._outputs)
        return values

    # ---------------------------------------------------------------- the control script

    def _start_program_locked(self, name: str) -> None:
        if (self._robot_mode != ROBOT_MODE_RUNNING or self._safety_mode != SAFETY_MODE_NORMAL
                or self._emergency_stopped):
            self._event(f"program {name} not started: robot not running or not in normal "
                        f"safety mode")
            return
        self._runtime_state = RUNTIME_PLAYING
        self._loaded_program = name
        self._control_script = name == "rtde_control"
        self._executing = False
        self._watchdog_period = None
        if self._control_script:
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        self._event(f"program {name} started")

    def _stop_program_locked(self, reason: str | None) -> None:
        was_playing = self._runtime_state in (RUNTIME_PLAYING, RUNTIME_PAUSED)
        self._runtime_state = RUNTIME_STOPPED
        self._control_script = False
        self._watchdog_period = None
        self._outputs["output_int_register_0"] = 0
        if self._arm.mode in ("servo", "speed"):
            self._arm.brake(_PROGRAM_STOP_DECELERATION)
        if was_playing and reason:
            self._event(reason)

    def _run_script_cycle_locked(self, now: float) -> None:
        """One cycle of ur-rtde's control script, by its register behaviour."""
        if self._watchdog_period is not None and (
                now - self._last_int0_write > self._watchdog_period):
            self._watchdog_expired += 1
            self._event("watchdog expired")
            self._event(f"input_int_register_0 unwritten for "
                        f"{(now - self._last_int0_write) * 1e3:.0f} ms")
            self._stop_program_locked("program stopped by the RTDE watchdog")
            return
        inputs = self._inputs
        cmd = int(inputs.get("input_int_register_0", 0))

        def double(i: int) -> float:
            return float(inputs.get(f"input_double_register_{i}", 0.0))

        if cmd in _REALTIME_COMMANDS:
            if cmd == CMD_SERVOJ:
                self._arm.servo([double(i) for i in range(6)], double(9), double(10))
            elif cmd == CMD_SPEEDJ:
                self._arm.speed([double(i) for i in range(6)], double(6))
            elif f"unsupported realtime command {cmd}" not in self._events:
                self._event(f"unsupported realtime command {cmd}")
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        elif cmd == 0:
            self._executing = False
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        elif not self._executing:
            self._executing = True
            if cmd == CMD_STOP_SCRIPT:
                self._stop_program_locked("program stopped by stopScript")
                return
            if cmd == CMD_PROTECTIVE_STOP:
                self._protective_stop_locked()
                return
            if cmd in (CMD_SERVO_STOP, CMD_SPEED_STOP, CMD_STOPJ, CMD_STOPL):
                self._arm.brake(double(0))
            elif cmd == CMD_SET_WATCHDOG:
                frequency = double(0)
                self._watchdog_period = 1.0 / frequency if frequency > 0 else None
                self._last_int0_write = now
                self._event(f"watchdog set to {frequency:g} Hz")
            else:
                self._event(f"unsupported command {cmd} (answered done without effect)")
            self._outputs["output_int_register_0"] = _SCRIPT_DONE

    def _control_loop(self, label: str) -> None:
        """The controller's 2 ms cycle: the control script, then the arm and gripper models."""
        last = time.monotonic()
        next_cycle = last + _CYCLE_S
        while not self._stop_event.is_set():
            delay = next_cycle - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = time.monotonic()
            dt = min(now - last, 10 * _CYCLE_S)
            last = now
            next_cycle += _CYCLE_S
            if next_cycle < now:
                next_cycle = now + _CYCLE_S
            with self._lock:
                self._cycle_time = now - self._t0
                if self._control_script and self._runtime_state == RUNTIME_PLAYING:
                    self._run_script_cycle_locked(now)
                if self._safety_mode != SAFETY_MODE_NORMAL or self._robot_mode != 7:
                    self._arm.halt()
                if self._arm.step(dt):  # ~50 us: inside the lock, so q and pose always match.
                    self._tcp_pose = _flange_pose(self._arm.q)
                self._gripper.step(dt, now)

    # ---------------------------------------------------------------- sockets

    def _listen(self, port: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, port))
            listener.listen(8)
        except OSError as exc:
            listener.close()
            raise OSError(exc.errno, f"cannot listen on {self.host}:{port}: {exc.strerror}") \
                from exc
        listener.settimeout(_POLL_S)
        self._listeners.append(listener)
        return listener

    def _close_listeners(self) -> None:
        for listener in self._listeners:
            with contextlib.suppress(OSError):
                listener.close()
        self._listeners = []

    def _shutdown_connections(self, servers: Sequence[str] | None = None) -> int:
        with self._lock:
            connections = [conn for conn, label in self._connections.items()
                           if servers is None or label in servers]
        for conn in connections:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        return len(connections)

    def _spawn(self, target, *args) -> None:
        name = f"UrEmulator-{args[-1]}" if args and isinstance(args[-1], str) else "UrEmulator"
        thread = threading.Thread(target=target, args=args, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def _accept_loop(self, listener: socket.socket, serve, label: str) -> None:
        while not self._stop_event.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # Closed by stop().
            conn.setblocking(True)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._connections[conn] = label
            self._threads = [t for t in self._threads if t.is_alive()]
            self._spawn(self._run_connection, conn, serve, f"{label}-conn")

    def _run_connection(self, conn: socket.socket, serve, label: str) -> None:
        try:
            serve(conn)
        except (OSError, _ProtocolError, struct.error, ValueError, UnicodeDecodeError):
            pass  # A misbehaving or vanished client only loses its own connection.
        finally:
            with self._lock:
                self._connections.pop(conn, None)
                for name in [n for n, owner in self._input_owner.items() if owner == id(conn)]:
                    del self._input_owner[name]
            with contextlib.suppress(OSError):
                conn.close()

    def _lines(self, conn: socket.socket, limit: int = 65536):
        """Yields the lines a client sends (without the newline) until it hangs up."""
        buffer = b""
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(4096)
            if not data:
                return
            buffer += data
            if len(buffer) > limit:
                raise _ProtocolError("line too long")
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                yield raw.decode("utf-8", "replace").rstrip("\r")

    # ---------------------------------------------------------------- dashboard, script, gripper

    def _serve_dashboard(self, conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in self._lines(conn):
            answer, hang_up = _dashboard_reply(self, line)
            conn.sendall(answer.encode() + b"\n")
            if hang_up:
                return

    def _serve_script(self, conn: socket.socket) -> None:
        with self._lock:
            chunks: list[str] = []
            self._scripts.append(chunks)
        pending = ""
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(65536)
            if not data:
                return
            text = data.decode("utf-8", "replace")
            pending = (pending + text)[-1_000_000:]
            with self._lock:
                chunks.append(text)
                end = 0
                for match in _PROGRAM.finditer(pending):
                    # A new program replaces the running one, as on the controller.
                    self._stop_program_locked(None)
                    self._start_program_locked(match.group(1))
                    end = match.end()
                pending = pending[end:]

    def _serve_gripper(self, conn: socket.socket) -> None:
        for line in self._lines(conn, limit=4096):
            conn.sendall(_gripper_reply(self, line))

    def _serve_rs485(self, conn: socket.socket) -> None:
        self._serve_modbus(conn, lambda: conn.recv(4096), conn.sendall)

    def _serve_pty(self, master: int, slave: int, label: str) -> None:
        try:  # The slave end stays open here, so a client's close is no EOF (EIO) for us.
            self._serve_modbus(master, lambda: os.read(master, 4096),
                               lambda data: os.write(master, data))
        except OSError:
            pass
        finally:
            os.close(master)
            os.close(slave)

    def _serve_modbus(self, stream, read, write) -> None:
        """Answers the RTU frames read from a byte stream (select()-able) until it ends."""
        buffer, last = b"", time.monotonic()
        while not self._stop_event.is_set():
            readable, _, _ = select.select([stream], [], [], _RTU_GAP_S / 5 if buffer else _POLL_S)
            now = time.monotonic()
            if readable:
                data = read()
                if not data:
                    return
                buffer, last = buffer + data, now
            buffer, replies = _modbus_replies(self, buffer, quiet=now - last >= _RTU_GAP_S)
            for reply in replies:
                write(reply)

    # ---------------------------------------------------------------- RTDE

    def _serve_rtde(self, conn: socket.socket) -> None:
        session = _RtdeSession(self, conn)
        buffer = bytearray()
        while not self._stop_event.is_set():
            now = time.monotonic()
            timeout = _POLL_S
            if session.streaming:
                timeout = min(timeout, max(0.0, session.next_send - now))
            if session.delayed:
                timeout = min(timeout, max(0.0, session.delayed[0][0] - now))
            readable, _, _ = select.select([conn], [], [], timeout)
            if readable:
                data = conn.recv(65536)
                if not data:
                    return
                buffer += data
                while len(buffer) >= HEADER.size:
                    size, command = HEADER.unpack_from(buffer)
                    if size < HEADER.size or size - HEADER.size > _MAX_PACKET_PAYLOAD:
                        raise _ProtocolError(f"bad packet size {size}")
                    if len(buffer) < size:
                        break
                    payload = bytes(buffer[HEADER.size:size])
                    del buffer[:size]
                    session.handle(command, payload)
            session.send_due()
            if session.streaming and time.monotonic() >= session.next_send:
                session.send_data()


class _RtdeSession:
    """One RTDE client connection: its protocol version, recipes and streaming state."""

    def __init__(self, emulator: UrEmulator, conn: socket.socket):
        self.emulator = emulator
        self.conn = conn
        self.protocol_version = 1
        # The controller numbers output and input recipes separately, each from 1; ur-rtde
        # relies on it (it sends its n-th input recipe as id n, ignoring the reply's id).
        self.recipe_counts = {"output": 0, "input": 0}
        self.outputs: list[tuple[int, list[str], list[str], struct.Struct]] = []
        self.inputs: dict[int, tuple[list[str], list[str], struct.Struct]] = {}
        self.period = 1.0 / _MAX_RATE_HZ
        self.streaming = False
        self.next_send = 0.0
        self.delayed: collections.deque[tuple[float, bytes]] = collections.deque()

    def reply(self, command: int, payload: bytes = b"") -> None:
        self.conn.sendall(pack_packet(command, payload))

    @staticmethod
    def names(text: bytes) -> list[str]:
        return [n.strip() for n in text.decode("ascii").split(",") if n.strip()]

    def handle(self, command: int, payload: bytes) -> None:
        if command == Command.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack_from(">H", payload)
            accepted = version in (1, 2)
            if accepted:
                self.protocol_version = version
            self.reply(command, struct.pack(">B", int(accepted)))
        elif command == Command.GET_URCONTROL_VERSION:
            self.reply(command, struct.pack(">IIII", *self.emulator.controller_version))
        elif command == Command.CONTROL_PACKAGE_SETUP_OUTPUTS:
            self.setup_outputs(payload)
        elif command == Command.CONTROL_PACKAGE_SETUP_INPUTS:
            self.setup_inputs(payload)
        elif command == Command.CONTROL_PACKAGE_START:
            self.reply(command, struct.pack(">B", 1))
            self.streaming = bool(self.outputs)
            self.next_send = time.monotonic()
        elif command == Command.CONTROL_PACKAGE_PAUSE:
            self.streaming = False
            self.reply(command, struct.pack(">B", 1))
        elif command == Command.DATA_PACKAGE:
            self.receive_inputs(payload)
        # Text messages from the client and unknown packet types are ignored.

    def next_recipe_id(self, direction: str) -> int:
        self.recipe_counts[direction] = min(self.recipe_counts[direction] + 1, 255)
        return self.recipe_counts[direction]

    def setup_outputs(self, payload: bytes) -> None:
        if self.protocol_version >= 2:
            (frequency,) = struct.unpack_from(">d", payload)
            payload = payload[8:]
            if frequency > 0:
                self.period = 1.0 / min(frequency, _MAX_RATE_HZ)
        names = self.names(payload)
        types = [output_type(n) or "NOT_FOUND" for n in names]
        if not names or "NOT_FOUND" in types:
            self.reply(Command.CONTROL_PACKAGE_SETUP_OUTPUTS, b"\x00" + ",".join(types).encode())
            return
        recipe_id = self.next_recipe_id("output")
        self.outputs.append((recipe_id, names, types, recipe_format(types)))
        self.reply(Command.CONTROL_PACKAGE_SETUP_OUTPUTS,
                   bytes([recipe_id]) + ",".join(types).encode())

    def setup_inputs(self, payload: bytes) -> None:
        names = self.names(payload)
        owner = id(self.conn)
        with self.emulator._lock:
            types = []
            for name in names:
                type_name = input_type(name)
                if type_name is None:
                    types.append("NOT_FOUND")
                elif self.emulator._input_owner.get(name, owner) != owner:
                    types.append("IN_USE")
                else:
                    types.append(type_name)
            ok = bool(names) and not {"NOT_FOUND", "IN_USE"} & set(types)
            if ok:
                for name in names:
                    self.emulator._input_owner[name] = owner
        if not ok:
            self.reply(Command.CONTROL_PACKAGE_SETUP_INPUTS, b"\x00" + ",".join(types).encode())
            return
        recipe_id = self.next_recipe_id("input")
        self.inputs[recipe_id] = (names, types, recipe_format(types))
        self.reply(Command.CONTROL_PACKAGE_SETUP_INPUTS,
                   bytes([recipe_id]) + ",".join(types).encode())

    def receive_inputs(self, payload: bytes) -> None:
        if not payload or payload[0] not in self.inputs:
            return
        names, types, fmt = self.inputs[payload[0]]
        if len(payload) != fmt.size:
            return  # The real controller answers with a text message; the data is dropped.
        flat = fmt.unpack(payload)[1:]
        values = {}
        i = 0
        for name, type_name in zip(names, types, strict=True):
            width = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(
                type_name, 0)
            if width:
                values[name] = list(flat[i:i + width])
                i += width
            else:
                values[name] = flat[i]
                i += 1
        with self.emulator._lock:
            self.emulator._inputs.update(values)
            if "input_int_register_0" in values:
                self.emulator._last_int0_write = time.monotonic()
                if values["input_int_register_0"] == CMD_SERVOJ:
                    self.emulator._commands_received += 1

    def send_due(self) -> None:
        """Sends the delayed data packages whose time has come."""
        now = time.monotonic()
        due = []
        while self.delayed and self.delayed[0][0] <= now:
            due.append(self.delayed.popleft()[1])
        if due:
            self.conn.sendall(b"".join(due))

    def send_data(self) -> None:
        with self.emulator._lock:
            delay = self.emulator._packet_delay
            paused = time.monotonic() < self.emulator._paused_until
        if paused:
            self.schedule_next()
            return
        snapshot = self.emulator._snapshot()
        packets = []
        for recipe_id, names, types, fmt in self.outputs:
            flat: list[object] = [recipe_id]
            for name, type_name in zip(names, types, strict=True):
                value = snapshot.get(name)
                if value is None:
                    value = _zero_of(type_name)
                if TYPE_FORMATS[type_name][0].isdigit():
                    flat.extend(value)
                else:
                    flat.append(value)
            packets.append(pack_packet(Command.DATA_PACKAGE, fmt.pack(*flat)))
        if delay > 0:
            self.delayed.append((time.monotonic() + delay, b"".join(packets)))
        else:  # Delay off: what was held back goes out now, in order.
            held = [packet for _, packet in self.delayed]
            self.delayed.clear()
            self.conn.sendall(b"".join([*held, *packets]))
        self.schedule_next()

    def schedule_next(self) -> None:
        now = time.monotonic()
        self.next_send += self.period
        if self.next_send < now - 10 * self.period:  # Fell far behind: do not burst to catch up.
            self.next_send = now + self.period



# -------------------------------------------------------------------- dashboard, script, gripper

def _dashboard_reply(emulator: UrEmulator, line: str) -> tuple[str, bool]:
    """The dashboard server's answer to one command line, and whether to hang up after it."""
    command = line.strip()
    lower = command.lower()
    e = emulator
    with e._lock:
        e._dashboard_log.append(command)
        program = e._loaded_program
        if lower == "robotmode":
            return f"Robotmode: {ROBOT_MODE_NAMES.get(e._robot_mode, 'NO_CONTROLLER')}", False
        if lower == "safetystatus":
            return f"Safetystatus: {SAFETY_MODE_NAMES.get(e._safety_mode, 'NORMAL')}", False
        if lower == "safetymode":
            return f"Safetymode: {SAFETY_MODE_NAMES.get(e._safety_mode, 'NORMAL')}", False
        if lower == "programstate":
            state = {RUNTIME_PLAYING: "PLAYING", RUNTIME_PAUSED: "PAUSED"}.get(
                e._runtime_state, "STOPPED")
            return f"{state} {program or '<unnamed>'}", False
        if lower == "running":
            return f"Program running: {str(e._runtime_state == RUNTIME_PLAYING).lower()}", False
        if lower == "polyscopeversion":
            major, minor, bugfix, build = e.controller_version
            return f"URSoftware {major}.{minor}.{bugfix}.{build} (Mar 22 2022)", False
        if lower == "version":
            return "Version: {}.{}.{}.{}".format(*e.controller_version), False
        if lower == "get serial number":
            return e.serial_number, False
        if lower == "get robot model":
            return "UR5", False
        if lower == "is in remote control":
            return "true", False
        if lower == "power on":
            if e._robot_mode < ROBOT_MODE_IDLE and not e._emergency_stopped:
                e._robot_mode = ROBOT_MODE_IDLE
            return "Powering on", False
        if lower == "power off":
            e._arm.halt()
            e._stop_program_locked("program stopped by power off")
            e._robot_mode = ROBOT_MODE_POWER_OFF
            return "Powering off", False
        if lower == "brake release":
            if e._robot_mode >= ROBOT_MODE_IDLE:
                e._robot_mode = ROBOT_MODE_RUNNING
            return "Brake releasing", False
        if lower == "unlock protective stop":
            if not e._unlock_protective_stop_locked():
                return _UNLOCK_TOO_EARLY, False
            return "Protective stop releasing", False
        if lower == "close safety popup":
            return "closing safety popup", False
        if lower.startswith("popup "):
            return "showing popup", False
        if lower == "close popup":
            return "closing popup", False
        if lower == "restart safety":
            if not e._emergency_stopped:
                e._safety_mode = SAFETY_MODE_NORMAL
                e._robot_mode = ROBOT_MODE_POWER_OFF
            return "Restarting safety", False
        if lower == "play":
            if program is None or e._robot_mode != ROBOT_MODE_RUNNING:
                return "Failed to execute: play", False
            e._runtime_state = RUNTIME_PLAYING  # A loaded .urp "plays"; nothing is modelled.
            e._control_script = False
            return "Starting program", False
        if lower == "stop":
            e._stop_program_locked("program stopped by the dashboard")
            return "Stopped", False
        if lower == "pause":
            if e._runtime_state != RUNTIME_PLAYING:
                return "Failed to execute: pause", False
            e._runtime_state = RUNTIME_PAUSED
            return "Pausing program", False
        if lower.startswith("load "):
            e._stop_program_locked(None)
            e._loaded_program = command[5:].strip()
            return f"Loading program: {e._loaded_program}", False
        if lower == "get loaded program":
            return (f"Loaded program: {program}" if program else "No program loaded"), False
        if lower == "isprogramsaved":
            return f"true {program or '<unnamed>'}", False
        if lower == "quit":
            return "Disconnected", True
        return f"could not understand: '{command}'", False


def _gripper_reply(emulator: UrEmulator, line: str) -> bytes:
    """The Robotiq URCap's answer to one line: ``VAR value``, ``ack`` (no newline) or ``?``."""
    words = line.split()
    if not words:
        return b""
    verb = words[0].upper()
    g = emulator._gripper
    with emulator._lock:
        if verb == "GET" and len(words) == 2 and words[1].upper() in _GRIPPER_VARIABLES:
            name = words[1].upper()
            return f"{name} {g.get(name)}\n".encode()
        if verb == "SET" and len(words) >= 3 and len(words) % 2 == 1:
            pairs = []
            for name, text in zip(words[1::2], words[2::2], strict=True):
                try:
                    value = float(text)
                except ValueError:
                    return b"?\n"
                if name.upper() not in _GRIPPER_WRITABLE or not math.isfinite(value):
                    return b"?\n"
                pairs.append((name.upper(), int(round(value))))
            now = time.monotonic()
            for name, value in pairs:
                g.set(name, value, now)
            return b"ack"
    return b"?\n"


def _modbus_replies(emulator: UrEmulator, buffer: bytes, quiet: bool) -> tuple[bytes, list]:
    """Takes the complete RTU frames off the buffer; returns what is left and the replies.

    Frame lengths follow from their function (3, 4: 8 bytes; 16: 9 + its byte count); a frame
    of another function ends when the line goes ``quiet``. As on a real slave, a bad CRC, a
    frame for another slave and an incomplete frame at silence get no reply, and a bad frame
    discards the rest of the burst.
    """
    replies = []
    while len(buffer) >= 2:
        function = buffer[1]
        length = {3: 8, 4: 8}.get(function)
        if function == 16:
            length = 9 + buffer[6] if len(buffer) >= 7 else None
        if length is None or len(buffer) < length:
            if not quiet and len(buffer) < _RTU_MAX_FRAME:
                break  # More to come.
            length = len(buffer) if function not in (3, 4, 16) else 0
        frame, buffer = buffer[:length], buffer[length:]
        if len(frame) < 4 or crc16_modbus(frame) != 0:
            return b"", replies  # Garbage: drop the burst.
        if frame[0] in (0, _MODBUS_SLAVE_ID):  # 0: a broadcast, obeyed but not answered.
            reply = _modbus_reply(emulator, frame[:-2])
            if frame[0]:
                replies.append(with_crc(reply))
    if quiet and len(buffer) < 2:
        buffer = b""
    return buffer, replies


def _modbus_reply(emulator: UrEmulator, pdu: bytes) -> bytes:
    """The gripper's answer (without its CRC) to one frame (without its CRC)."""
    slave, function = pdu[0], pdu[1]

    def exception(code: int) -> bytes:
        return bytes([slave, function | 0x80, code])

    if function not in (3, 4, 16):
        return exception(1)
    address, count = struct.unpack(">HH", pdu[2:6])
    base = GRIPPER_STATUS_REGISTER if function != 16 else ACTION_REQUEST_REGISTER
    if not 1 <= count <= (123 if function == 16 else 125):
        return exception(3)
    if address < base or address + count > base + 3:
        return exception(2)
    offset = 2 * (address - base)
    g = emulator._gripper
    with emulator._lock:
        v = {name: g.get(name) for name in _GRIPPER_VARIABLES}
        if function != 16:
            status = bytes([v["ACT"] | v["GTO"] << 3 | v["STA"] << 4 | v["OBJ"] << 6, 0,
                            v["FLT"], v["PRE"], v["POS"], 0])
            return bytes([slave, function, 2 * count]) + status[offset:offset + 2 * count]
        if pdu[6] != 2 * count or len(pdu) != 7 + 2 * count:
            return exception(3)
        request = bytearray([v["ACT"] | v["GTO"] << 3 | v["ATR"] << 4 | v["ADR"] << 5, 0, 0,
                             v["PRE"], v["SPE"], v["FOR"]])
        request[offset:offset + 2 * count] = pdu[7:]
        flags, now = request[0], time.monotonic()
        g.set("ACT", flags & 1, now)  # First: clearing it resets GTO.
        for name, value in (("ATR", flags >> 4 & 1), ("ADR", flags >> 5 & 1), ("SPE", request[4]),
                            ("FOR", request[5]), ("POS", request[3]), ("GTO", flags >> 3 & 1)):
            g.set(name, value, now)
    return pdu[:6]


def _emulator_process_main(conn, kwargs) -> None:
    """Child process of UrEmulatorProcess: runs a UrEmulator and answers calls over the pipe."""
    from mirage_drake.realtime import DropRealtimePriority, RequestRealtimePriority

    DropRealtimePriority()  # Started from a real-time thread: 0 means normal here too.

    # Before the emulator's threads start: they inherit it (a real controller is a machine of
    # its own; on a shared one the emulated robot then keeps its 500 Hz beside a busy client).
    RequestRealtimePriority(kwargs.pop("realtime_priority", 0), who="the UR emulator")
    try:
        emulator = UrEmulator(**kwargs).start()
    except Exception as exc:  # Reported to the parent, which raises it.
        conn.send(("error", exc))
        return
    conn.send(("ok", (emulator.rtde_port, emulator.dashboard_port, emulator.script_ports,
                      emulator.gripper_port, emulator.rs485_port)))
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:
                break
            kind, name, args = request
            if kind == "stop":
                break
            try:
                attribute = getattr(emulator, name)
                result = attribute(*args) if kind == "call" else attribute
                conn.send(("ok", result))
            except Exception as exc:
                conn.send(("error", exc))
    finally:
        emulator.stop()
        with contextlib.suppress(OSError):
            conn.send(("ok", None))


class UrEmulatorProcess:
    """A UrEmulator in a child process, for ur-rtde clients in this process (see the docstring).

    Takes UrEmulator's arguments, and ``realtime_priority`` (the child's SCHED_FIFO priority,
    0: normal; ``mirage_drake/realtime.py``). ``call(name, *args)`` and ``get(name)`` reach the
    emulator's methods and properties; the common ones have wrappers. ``start_timeout`` (s)
    only guards against a child that never comes up (a loaded machine takes seconds to import
    it).
    """

    def __init__(self, start_timeout: float = 120.0, **kwargs):
        self._kwargs = kwargs
        self._start_timeout = start_timeout
        self._process = None
        self._conn = None
        self._pipe_lock = threading.Lock()
        self.host = kwargs.get("host", "127.0.0.1")
        self.rtde_port = self.dashboard_port = self.gripper_port = self.rs485_port = None
        self.script_ports: tuple[int, ...] = ()

    def start(self) -> UrEmulatorProcess:
        """Starts the child and waits until its ports are bound; raises what the child raised."""
        context = multiprocessing.get_context("spawn")
        parent, child = context.Pipe()
        self._process = context.Process(target=_emulator_process_main, args=(child, self._kwargs),
                                        name="UrEmulatorProcess", daemon=True)
        self._process.start()
        child.close()
        self._conn = parent
        if not parent.poll(self._start_timeout):
            self._kill()
            raise TimeoutError("UrEmulatorProcess did not start in time")
        status, value = parent.recv()
        if status == "error":
            self._kill()
            raise value
        (self.rtde_port, self.dashboard_port, self.script_ports, self.gripper_port,
         self.rs485_port) = value
        return self

    def _request(self, kind: str, name: str = "", args: tuple = ()):
        if self._conn is None:
            raise RuntimeError("UrEmulatorProcess is not running")
        with self._pipe_lock:
            self._conn.send((kind, name, args))
            status, value = self._conn.recv()
        if status == "error":
            raise value
        return value

    def call(self, name: str, *args):
        """Calls an emulator method in the child and returns its result."""
        return self._request("call", name, args)

    def get(self, name: str):
        """Reads an emulator property in the child."""
        return self._request("get", name)

    def set_actual_q(self, q) -> None:
        self.call("set_actual_q", [float(v) for v in q])

    @property
    def actual_q(self) -> np.ndarray:
        return self.get("actual_q")

    @property
    def events(self) -> list[str]:
        return self.get("events")

    def stop(self, timeout: float = 5.0) -> None:
        """Stops the emulator (its ports close) and ends the child."""
        if self._conn is not None:
            with contextlib.suppress(OSError, EOFError):
                with self._pipe_lock:
                    self._conn.send(("stop", "", ()))
                    if self._conn.poll(timeout):
                        self._conn.recv()
        if self._process is not None:
            self._process.join(timeout)
        self._kill()

    def _kill(self) -> None:
        if self._process is not None and self._process.is_alive():
            self._process.kill()
            self._process.join(1.0)
        if self._conn is not None:
            self._conn.close()
        self._process = None
        self._conn = None

    def __enter__(self) -> UrEmulatorProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
