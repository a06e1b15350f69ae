"""The Robotiq 2F-85 over Modbus RTU, for a gripper without the Robotiq URCap's socket.

The gripper is a Modbus RTU slave (id 9, 115200 baud 8N1 by default; the 2F-85 manual's
"Control" and "Modbus RTU example" sections). Its action request is three holding registers at
0x03E8, written with function 16: byte 0 holds rACT (bit 0), rGTO (bit 3), rATR (bit 4) and
rARD (bit 5), bytes 1-2 are reserved, then the position request, speed and force (0-255). Its
status is three input registers at 0x07D0, read with function 4: byte 0 holds gACT (bit 0),
gGTO (bit 3), gSTA (bits 4-5) and gOBJ (bits 6-7), byte 1 is reserved, then the fault (gFLT,
low nibble), the echo of the position request, the position and the motor current. Every frame
ends with its CRC-16/MODBUS, low byte first.

Two transports carry the bytes: a serial device (a USB-RS485 adapter; needs pyserial) or a TCP
socket that forwards raw RS-485 bytes, as the "RS485 URCap" does on a UR e-Series for the tool
connector (port 54321). The worker thread, the non-blocking ``move`` and the state getters are
``RobotiqGripperBase``'s (``robotiq_link``, shared with the URCap socket link); one poll is one
round trip of 19 bytes.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import time

from mirage_drake.core.errors import HardwareError
from mirage_drake.hardware.robotiq_link import RobotiqGripperBase

# The state, OBJ constants and position conversions are robotiq_link's.
__all__ = [
    "ACTION_REQUEST_REGISTER",
    "GRIPPER_STATUS_REGISTER",
    "MODBUS_EXCEPTIONS",
    "RobotiqModbusGripper",
    "action_request_frame",
    "crc16_modbus",
    "decode_status",
    "read_status_frame",
    "with_crc",
]

ACTION_REQUEST_REGISTER = 0x03E8  # First of the 3 output (holding) registers, function 16.
GRIPPER_STATUS_REGISTER = 0x07D0  # First of the 3 input registers, function 4.
READ_INPUT_REGISTERS = 4
WRITE_MULTIPLE_REGISTERS = 16
MODBUS_EXCEPTIONS = {1: "illegal function", 2: "illegal data address", 3: "illegal data value",
                     4: "slave device failure", 5: "acknowledge", 6: "slave device busy"}
_SERIAL_HINT = ("check the slave id, that it runs at {baud} baud 8N1, the RS-485 wiring and "
                "the gripper's 24 V")
_TCP_HINT = ("check the slave id and, on the robot, that the tool's 24 V is on and Installation "
             "> General > Tool I/O sets the tool communication to {baud} baud, no parity, one "
             "stop bit")


def crc16_modbus(data: bytes) -> int:
    """CRC-16/MODBUS (polynomial 0xA001 reflected, initial 0xFFFF) of data."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(frame: bytes) -> bytes:
    """The frame with its CRC appended, low byte first as RTU sends it."""
    return bytes(frame) + struct.pack("<H", crc16_modbus(frame))


def action_request_frame(slave_id: int, *, act: bool, gto: bool = False, atr: bool = False,
                         ard: bool = False, position: int = 0, speed: int = 0,
                         force: int = 0) -> bytes:
    """The function-16 frame that writes the whole action request (0x03E8, 3 registers)."""
    for name, value in (("position", position), ("speed", speed), ("force", force)):
        if not 0 <= value <= 255:
            raise ValueError(f"{name} must be 0-255, got {value}")
    flags = int(bool(act)) | int(bool(gto)) << 3 | int(bool(atr)) << 4 | int(bool(ard)) << 5
    data = bytes([flags, 0, 0, position, speed, force])
    return with_crc(struct.pack(">BBHHB", slave_id, WRITE_MULTIPLE_REGISTERS,
                                ACTION_REQUEST_REGISTER, 3, len(data)) + data)


def read_status_frame(slave_id: int, count: int = 3) -> bytes:
    """The function-4 frame that reads count status registers from 0x07D0."""
    return with_crc(struct.pack(">BBHH", slave_id, READ_INPUT_REGISTERS,
                                GRIPPER_STATUS_REGISTER, count))


def decode_status(data: bytes) -> dict[str, int]:
    """The status registers' 6 bytes as the URCap's variable names (and CUR, the current)."""
    if len(data) != 6:
        raise ValueError(f"the gripper status is 6 bytes, got {len(data)}")
    flags = data[0]
    return {"ACT": flags & 1, "GTO": flags >> 3 & 1, "STA": flags >> 4 & 3,
            "OBJ": flags >> 6 & 3, "FLT": data[2] & 0x0F, "PRE": data[3], "POS": data[4],
            "CUR": data[5]}


class _TcpTransport:
    """Raw RS-485 bytes over TCP (the RS485 URCap, or the emulator's ``rs485_port``)."""

    def __init__(self, host: str, port: int, timeout: float):
        where = f"{host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except ConnectionRefusedError as exc:
            raise HardwareError(
                f"the RS-485 bridge {where} refused the connection: is the robot on and the "
                f"RS485 URCap installed and running? (Only one program may drive the tool's "
                f"RS-485: the Robotiq URCap's gripper service must not use it too.)") from exc
        except OSError as exc:
            raise HardwareError(f"cannot reach the RS-485 bridge {where} within {timeout:g} s "
                                f"({exc}): check the robot's address") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def send(self, data: bytes) -> None:
        self._sock.sendall(data)

    def recv(self, size: int, timeout: float) -> bytes:
        """Up to size bytes, b"" when none came within timeout."""
        self._sock.settimeout(max(timeout, 1e-4))
        try:
            data = self._sock.recv(size)
        except TimeoutError:
            return b""
        if not data:
            raise ConnectionError("the RS-485 bridge closed the connection")
        return data

    def discard_input(self) -> None:
        self._sock.setblocking(False)
        try:
            with contextlib.suppress(BlockingIOError):
                while self._sock.recv(4096):
                    pass
        finally:
            self._sock.setblocking(True)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.close()


class _SerialTransport:
    """A serial device (a USB-RS485 adapter), through pyserial."""

    def __init__(self, device: str, baudrate: int, timeout: float):
        try:
            # Lazy: optional: pyserial only for a Modbus RTU serial device.
            import serial
        except ImportError as exc:
            raise HardwareError("the Modbus RTU serial transport needs pyserial: pip install "
                                "pyserial==3.5 (in the 'hardware' extra)") from exc
        try:
            self._port = serial.Serial(device, baudrate, bytesize=8, parity="N", stopbits=1,
                                       timeout=timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            hint = {2: "no such device: is the adapter plugged in (ls /dev/ttyUSB*)?",
                    13: "permission denied: add yourself to the 'dialout' group (then log in "
                        "again)"}.get(getattr(exc, "errno", None), "check the device path")
            raise HardwareError(f"cannot open the serial device {device!r} ({exc}): "
                                f"{hint}") from exc

    def send(self, data: bytes) -> None:
        self._port.write(data)

    def recv(self, size: int, timeout: float) -> bytes:
        self._port.timeout = max(timeout, 0.0)
        return self._port.read(size)

    def discard_input(self) -> None:
        self._port.reset_input_buffer()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._port.close()


class RobotiqModbusGripper(RobotiqGripperBase):
    """The Robotiq 2F-85 as a Modbus RTU slave; ``move`` and the getters never block.

    Give exactly one of ``device`` (a serial device, e.g. ``/dev/ttyUSB0``) and ``host`` (a TCP
    bridge of raw RS-485 bytes, e.g. the robot with the RS485 URCap on ``port`` 54321).
    ``timeout`` bounds the connection and every reply (s); ``poll_period`` is how often the
    worker thread refreshes the state (s). Same API as ``RobotiqSocketGripper``: use as a
    context manager or call ``connect()`` and ``close()``; when the link fails the worker stops,
    ``state().error`` says why and the getters raise ``HardwareError``.
    """

    def __init__(self, *, device: str = "", host: str = "", port: int = 54321,
                 slave_id: int = 9, baudrate: int = 115200, timeout: float = 1.0,
                 poll_period: float = 0.01):
        if bool(device) == bool(host):
            raise ValueError("give exactly one of device (a serial device such as /dev/ttyUSB0) "
                             "and host (an RS-485 bridge such as the robot's RS485 URCap), got "
                             f"device={device!r}, host={host!r}")
        if not 1 <= int(slave_id) <= 247:
            raise ValueError(f"slave_id must be 1-247 (the 2F-85's default is 9), got {slave_id}")
        super().__init__(timeout=timeout, poll_period=poll_period)
        self.device, self.host, self.port = device, host, int(port)
        self.slave_id, self.baudrate = int(slave_id), int(baudrate)
        self._transport: _TcpTransport | _SerialTransport | None = None

    # ---------------------------------------------------------------- the transport

    @property
    def _where(self) -> str:
        link = self.device or f"{self.host}:{self.port} (RS-485 over TCP)"
        return f"Robotiq gripper on {link}, Modbus slave {self.slave_id}"

    def _open(self) -> None:
        if self.device:
            self._transport = _SerialTransport(self.device, self.baudrate, self.timeout)
        else:
            self._transport = _TcpTransport(self.host, self.port, self.timeout)
        # Bytes left in an adapter's or bridge's buffer from before. Not needed per request: a
        # timeout or a bad reply ends the link, so no late reply can arrive on a live one.
        self._transport.discard_input()

    def _close_transport(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def _write_request(self, **fields) -> None:
        request = action_request_frame(self.slave_id, **fields)
        reply = self._transact(request, 8)
        if reply[2:6] != request[2:6]:
            raise HardwareError(f"the {self._where} acknowledged a write with {reply.hex(' ')}, "
                                f"not the address and count it was sent ({request.hex(' ')})")

    def _send_reset(self) -> None:
        self._write_request(act=False)

    def _send_activate(self) -> None:
        self._write_request(act=True)

    def _send_move(self, position: int, speed: int, force: int) -> None:
        # rACT as the gripper reports it: a move neither activates nor resets it (as with the
        # URCap socket, whose SET POS leaves ACT alone).
        with self._lock:
            act = self._values.get("ACT", 0) == 1
        self._write_request(act=act, gto=True, position=position, speed=speed, force=force)

    def _read_status(self) -> dict[str, int]:
        reply = self._transact(read_status_frame(self.slave_id), None)
        if reply[2] != 6:
            raise HardwareError(f"the {self._where} answered a 3-register read with "
                                f"{reply[2]} data bytes, not 6 ({reply.hex(' ')})")
        return decode_status(reply[3:9])

    def _transact(self, request: bytes, length: int | None) -> bytes:
        """Sends one request and returns its checked reply frame.

        ``length`` is the reply's size, None when its third byte counts the data bytes.
        """
        transport = self._transport
        if transport is None:
            raise HardwareError(f"{type(self).__name__} is not connected: call connect() first")
        function = request[1]
        try:
            transport.send(request)
            reply = b""
            deadline = time.monotonic() + self.timeout
            expected = 5  # The shortest reply: an exception, or a read's header and CRC.
            while len(reply) < expected:
                left = deadline - time.monotonic()
                chunk = transport.recv(expected - len(reply), left) if left > 0 else b""
                if not chunk and left <= 0:
                    break
                reply += chunk
                if len(reply) >= 3 and reply[1] == function:
                    expected = length if length is not None else 5 + reply[2]
        except OSError as exc:
            raise HardwareError(f"lost the {self._where}: {exc}") from exc
        what = f"Modbus function {function} ({request.hex(' ')})"
        if len(reply) < expected:
            got = (f"got {len(reply)} of {expected} bytes: {reply.hex(' ')}" if reply
                   else "no reply")
            hint = (_SERIAL_HINT if self.device else _TCP_HINT).format(baud=self.baudrate)
            raise HardwareError(f"the {self._where} did not answer {what} within "
                                f"{self.timeout:g} s ({got}): {hint}")
        if crc16_modbus(reply) != 0:
            raise HardwareError(f"CRC error in the reply of the {self._where} to {what}: "
                                f"{reply.hex(' ')}; noise or a wrong baud rate on the RS-485 "
                                f"line (check its wiring and termination)")
        if reply[0] != self.slave_id:
            raise HardwareError(f"Modbus slave {reply[0]} answered the request to slave "
                                f"{self.slave_id} ({reply.hex(' ')}): two devices on one id?")
        if reply[1] == function | 0x80:
            code = reply[2]
            raise HardwareError(f"the {self._where} refused {what} with Modbus exception "
                                f"{code} ({MODBUS_EXCEPTIONS.get(code, 'unknown')}): is it a "
                                f"Robotiq 2F-85?")
        if reply[1] != function:
            raise HardwareError(f"the {self._where} answered {what} with function {reply[1]} "
                                f"({reply.hex(' ')}): is it a Robotiq 2F-85?")
        return reply
