"""The emulated Robotiq 2F-85 (``_GripperModel``), its URCap socket's replies (``GET``/``SET``)
and its Modbus RTU slave (id 9: the action request and status registers)."""

from __future__ import annotations

import math
import struct
import time

import numpy as np

from mirage_drake.hardware.robotiq_modbus import (
    ACTION_REQUEST_REGISTER,
    GRIPPER_STATUS_REGISTER,
    crc16_modbus,
    with_crc,
)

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


def _gripper_reply(emulator, line: str) -> bytes:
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


def _modbus_replies(emulator, buffer: bytes, quiet: bool) -> tuple[bytes, list]:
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


def _modbus_reply(emulator, pdu: bytes) -> bytes:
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
