"""One emulated RTDE client session (port 30004): protocol version, output and input recipes,
input data packages, and output data packages at the requested rate."""

from __future__ import annotations

import collections
import socket
import struct
import time

from mirage_drake.hardware.emulator.constants import _MAX_RATE_HZ
from mirage_drake.hardware.emulator.script import CMD_SERVOJ
from mirage_drake.hardware.rtde_protocol import (
    TYPE_FORMATS,
    Command,
    input_type,
    output_type,
    pack_packet,
    recipe_format,
)


def _zero_of(type_name: str):
    count = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(type_name)
    if count is not None:
        return [0] * count
    return False if type_name == "BOOL" else 0


class _RtdeSession:
    """One RTDE client connection: its protocol version, recipes and streaming state."""

    def __init__(self, emulator, conn: socket.socket):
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
