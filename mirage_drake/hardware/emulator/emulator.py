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

import math
import os
import socket
import threading
import time
from collections.abc import Sequence

import numpy as np

from mirage_drake.hardware.emulator.arm import _ArmModel, _flange_pose
from mirage_drake.hardware.emulator.constants import (
    _EMERGENCY_STOPPED_BIT,
    _SAFETY_BIT_OF_MODE,
    JOINT_MODE_RUNNING,
    ROBOT_MODE_POWER_OFF,
    ROBOT_MODE_RUNNING,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_MODE_NORMAL,
    SAFETY_MODE_PROTECTIVE_STOP,
    SAFETY_MODE_ROBOT_EMERGENCY_STOP,
)
from mirage_drake.hardware.emulator.gripper import _GRIPPER_VARIABLES, _GripperModel
from mirage_drake.hardware.emulator.script import _ControlScript
from mirage_drake.hardware.emulator.servers import _Servers
from mirage_drake.hardware.rtde_protocol import output_type
from mirage_drake.models.ur5e import UR5E_HOME_POSITIONS

__all__ = ["BusyPorts", "STANDARD_PORTS", "UrEmulator"]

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


class UrEmulator(_ControlScript, _Servers):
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
