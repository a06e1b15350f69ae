"""A UR e-Series controller emulator that the unmodified ur-rtde client can talk to.

It serves, on loopback or any host, in daemon threads:

* RTDE (port 30004): protocol version, controller version, output and input recipe setup with
  the types UR assigns, start/pause, and data packages at the requested rate (at most 500 Hz).
  Input data packages from clients are decoded and kept (``input_values``).
* The dashboard server (port 29999): its line protocol, with the replies ur-rtde expects.
* The script ports (30001-30003): accepted, and whatever URScript arrives is recorded
  (``received_scripts``); nothing runs it.

First slice: the arm holds its joint positions (``set_actual_q`` moves it by hand). The TCP pose
is the UR5e flange pose in the controller base frame (no TCP offset), as a rotation vector.
See ``shared/UR_PROTOCOLS.md`` for the wire facts this follows.

The ur-rtde Python bindings hold the GIL while they block (the ``RTDEReceiveInterface``
constructor waits for the handshake replies), so a ur-rtde client in the same process as a
threaded ``UrEmulator`` deadlocks. Run the client in another process, or run the emulator in one
with ``UrEmulatorProcess`` (same constructor, state calls go over a pipe).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import select
import socket
import struct
import threading
import time
from collections.abc import Sequence

import numpy as np
from pydrake.math import RotationMatrix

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

__all__ = ["ROBOT_MODE_NAMES", "SAFETY_MODE_NAMES", "UrEmulator", "UrEmulatorProcess"]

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
RUNTIME_STOPPED = 1
RUNTIME_PLAYING = 2
RUNTIME_PAUSED = 4
JOINT_MODE_RUNNING = 253

_MAX_RATE_HZ = 500.0
_POLL_S = 0.1  # How often idle threads look at the stop flag.
_MAX_PACKET_PAYLOAD = 4096  # Larger packets are a protocol error: the connection is dropped.


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def _zero_of(type_name: str):
    count = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(type_name)
    if count is not None:
        return [0] * count
    return False if type_name == "BOOL" else 0


class _ProtocolError(Exception):
    """A client sent something that cannot be framed; its connection is dropped."""


class UrEmulator:
    """Emulates a UR controller's RTDE, dashboard and script servers (see the module docstring).

    A port of 0 binds an ephemeral port; the bound ports are available after ``start()`` as
    ``rtde_port``, ``dashboard_port`` and ``script_ports``. Use as a context manager, or call
    ``start()`` and ``stop()``.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        rtde_port: int = 30004,
        dashboard_port: int = 29999,
        script_ports: Sequence[int] = (30001, 30002, 30003),
        initial_q: Sequence[float] = (0.0, -1.5707963267948966, 1.5707963267948966,
                                      -1.5707963267948966, -1.5707963267948966, 0.0),
        controller_version: tuple[int, int, int, int] = (5, 11, 1, 108318),
        serial_number: str = "20205500000",
    ):
        if not serial_number.isdigit():
            raise ValueError("serial_number must be digits only (ur-rtde checks it)")
        self.host = host
        self._requested_ports = (rtde_port, dashboard_port, tuple(script_ports))
        self.rtde_port = rtde_port
        self.dashboard_port = dashboard_port
        self.script_ports = tuple(script_ports)
        self.controller_version = tuple(int(v) for v in controller_version)
        self.serial_number = serial_number

        self._lock = threading.Lock()
        self._stop_event = threading.Event()
        self._listeners: list[socket.socket] = []
        self._connections: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._t0 = time.monotonic()

        # Emulated controller state (guarded by _lock).
        self._q = np.zeros(6)
        self._tcp_pose = np.zeros(6)
        self.set_actual_q(initial_q)
        self._robot_mode = ROBOT_MODE_RUNNING
        self._safety_mode = SAFETY_MODE_NORMAL
        self._emergency_stopped = False
        self._runtime_state = RUNTIME_STOPPED
        self._loaded_program: str | None = None
        self._inputs: dict[str, object] = {}
        self._outputs: dict[str, object] = {}
        self._input_owner: dict[str, int] = {}
        self._scripts: list[list[str]] = []
        self._dashboard_log: list[str] = []

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> UrEmulator:
        """Binds every port and starts the server threads; raises OSError if a port is busy."""
        if self._started:
            raise RuntimeError("UrEmulator already started")
        self._stop_event.clear()
        rtde_req, dash_req, script_req = self._requested_ports
        try:
            rtde = self._listen(rtde_req)
            dash = self._listen(dash_req)
            scripts = [self._listen(port) for port in script_req]
        except OSError:
            self._close_listeners()
            raise
        self.rtde_port = rtde.getsockname()[1]
        self.dashboard_port = dash.getsockname()[1]
        self.script_ports = tuple(s.getsockname()[1] for s in scripts)
        self._t0 = time.monotonic()
        self._spawn(self._accept_loop, rtde, self._serve_rtde, "rtde")
        self._spawn(self._accept_loop, dash, self._serve_dashboard, "dashboard")
        for listener in scripts:
            self._spawn(self._accept_loop, listener, self._serve_script, "script")
        self._started = True
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Closes every port and connection and joins the threads."""
        self._stop_event.set()
        self._close_listeners()
        with self._lock:
            connections = list(self._connections)
        for conn in connections:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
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

    # ---------------------------------------------------------------- emulated state

    @property
    def actual_q(self) -> np.ndarray:
        """The emulated joint positions (rad)."""
        with self._lock:
            return self._q.copy()

    def set_actual_q(self, q: Sequence[float]) -> None:
        """Moves the emulated arm to q (rad); the TCP pose follows."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be 6 finite joint angles, got {q}")
        X = ur5e_forward_kinematics(q)
        pose = np.concatenate([X[:3, 3], _rotation_vector(X[:3, :3])])
        with self._lock:
            self._q = q.copy()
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
    def runtime_state(self) -> int:
        with self._lock:
            return self._runtime_state

    def trigger_protective_stop(self) -> None:
        """Puts the emulated robot in protective stop (cleared by `unlock protective stop`)."""
        with self._lock:
            self._safety_mode = SAFETY_MODE_PROTECTIVE_STOP
            if self._runtime_state == RUNTIME_PLAYING:
                self._runtime_state = RUNTIME_PAUSED

    def trigger_emergency_stop(self, engaged: bool = True) -> None:
        """Engages (or releases) the emulated emergency stop."""
        with self._lock:
            self._emergency_stopped = engaged
            if engaged:
                self._safety_mode = 7
                self._robot_mode = ROBOT_MODE_POWER_OFF
                self._runtime_state = RUNTIME_STOPPED
            else:
                self._safety_mode = SAFETY_MODE_NORMAL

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
            q = self._q.tolist()
            pose = self._tcp_pose.tolist()
            powered = self._robot_mode >= 4
            playing = self._runtime_state == RUNTIME_PLAYING
            values: dict[str, object] = {
                "timestamp": time.monotonic() - self._t0,
                "target_q": q,
                "actual_q": q,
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

    # ---------------------------------------------------------------- sockets

    def _listen(self, port: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, port))
            listener.listen(8)
        except OSError:
            listener.close()
            raise
        listener.settimeout(_POLL_S)
        self._listeners.append(listener)
        return listener

    def _close_listeners(self) -> None:
        for listener in self._listeners:
            with contextlib.suppress(OSError):
                listener.close()
        self._listeners = []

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
                self._connections.add(conn)
            self._threads = [t for t in self._threads if t.is_alive()]
            self._spawn(self._run_connection, conn, serve, f"{label}-conn")

    def _run_connection(self, conn: socket.socket, serve, label: str) -> None:
        try:
            serve(conn)
        except (OSError, _ProtocolError, struct.error, ValueError, UnicodeDecodeError):
            pass  # A misbehaving or vanished client only loses its own connection.
        finally:
            with self._lock:
                self._connections.discard(conn)
                for name in [n for n, owner in self._input_owner.items() if owner == id(conn)]:
                    del self._input_owner[name]
            with contextlib.suppress(OSError):
                conn.close()

    # ---------------------------------------------------------------- dashboard, script

    def _serve_dashboard(self: UrEmulator, conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        buffer = b""
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(4096)
            if not data:
                return
            buffer += data
            if len(buffer) > 65536:
                raise _ProtocolError("dashboard line too long")
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                answer, hang_up = _dashboard_reply(self, raw.decode("utf-8", "replace"))
                conn.sendall(answer.encode() + b"\n")
                if hang_up:
                    return


    def _serve_script(self: UrEmulator, conn: socket.socket) -> None:
        with self._lock:
            chunks: list[str] = []
            self._scripts.append(chunks)
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(65536)
            if not data:
                return
            with self._lock:
                chunks.append(data.decode("utf-8", "replace"))

    # ---------------------------------------------------------------- RTDE

    def _serve_rtde(self, conn: socket.socket) -> None:
        session = _RtdeSession(self, conn)
        buffer = bytearray()
        while not self._stop_event.is_set():
            now = time.monotonic()
            timeout = _POLL_S
            if session.streaming:
                timeout = min(timeout, max(0.0, session.next_send - now))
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
            if session.streaming and time.monotonic() >= session.next_send:
                session.send_data()


class _RtdeSession:
    """One RTDE client connection: its protocol version, recipes and streaming state."""

    def __init__(self, emulator: UrEmulator, conn: socket.socket):
        self.emulator = emulator
        self.conn = conn
        self.protocol_version = 1
        self.recipe_count = 0
        self.outputs: list[tuple[int, list[str], list[str], struct.Struct]] = []
        self.inputs: dict[int, tuple[list[str], list[str], struct.Struct]] = {}
        self.period = 1.0 / _MAX_RATE_HZ
        self.streaming = False
        self.next_send = 0.0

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

    def next_recipe_id(self) -> int:
        self.recipe_count = min(self.recipe_count + 1, 255)
        return self.recipe_count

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
        recipe_id = self.next_recipe_id()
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
        recipe_id = self.next_recipe_id()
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

    def send_data(self) -> None:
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
        self.conn.sendall(b"".join(packets))
        now = time.monotonic()
        self.next_send += self.period
        if self.next_send < now - 10 * self.period:  # Fell far behind: do not burst to catch up.
            self.next_send = now + self.period


# -------------------------------------------------------------------- dashboard and script ports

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
            e._robot_mode = ROBOT_MODE_POWER_OFF
            e._runtime_state = RUNTIME_STOPPED
            return "Powering off", False
        if lower == "brake release":
            if e._robot_mode >= ROBOT_MODE_IDLE:
                e._robot_mode = ROBOT_MODE_RUNNING
            return "Brake releasing", False
        if lower == "unlock protective stop":
            if e._safety_mode == SAFETY_MODE_PROTECTIVE_STOP:
                e._safety_mode = SAFETY_MODE_NORMAL
            return "Protective stop releasing", False
        if lower == "close safety popup":
            return "closing safety popup", False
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
            e._runtime_state = RUNTIME_PLAYING
            return "Starting program", False
        if lower == "stop":
            e._runtime_state = RUNTIME_STOPPED
            return "Stopped", False
        if lower == "pause":
            if e._runtime_state != RUNTIME_PLAYING:
                return "Failed to execute: pause", False
            e._runtime_state = RUNTIME_PAUSED
            return "Pausing program", False
        if lower.startswith("load "):
            e._loaded_program = command[5:].strip()
            e._runtime_state = RUNTIME_STOPPED
            return f"Loading program: {e._loaded_program}", False
        if lower == "get loaded program":
            return (f"Loaded program: {program}" if program else "No program loaded"), False
        if lower == "isprogramsaved":
            return f"true {program or '<unnamed>'}", False
        if lower == "quit":
            return "Disconnected", True
        return f"could not understand: '{command}'", False


def _emulator_process_main(conn, kwargs) -> None:
    """Child process of UrEmulatorProcess: runs a UrEmulator and answers calls over the pipe."""
    try:
        emulator = UrEmulator(**kwargs).start()
    except Exception as exc:  # Reported to the parent, which raises it.
        conn.send(("error", exc))
        return
    conn.send(("ok", (emulator.rtde_port, emulator.dashboard_port, emulator.script_ports)))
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

    Takes UrEmulator's arguments. ``call(name, *args)`` and ``get(name)`` reach the emulator's
    methods and properties; the common ones have wrappers.
    """

    def __init__(self, start_timeout: float = 30.0, **kwargs):
        self._kwargs = kwargs
        self._start_timeout = start_timeout
        self._process = None
        self._conn = None
        self._pipe_lock = threading.Lock()
        self.host = kwargs.get("host", "127.0.0.1")
        self.rtde_port = self.dashboard_port = None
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
        self.rtde_port, self.dashboard_port, self.script_ports = value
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
