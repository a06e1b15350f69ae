"""The Robotiq 2F-85 over Modbus RTU: the frames against the manual, and RobotiqModbusGripper
against the UR emulator's RS-485 bridge (TCP) and its pseudo-terminal (pyserial).

Ephemeral ports only: a CI run on this machine may hold the robot's (54321 among them).
"""

import os
import socket
import sys
import threading
import time

import pytest
from polling import wait_until
from test_robotiq_socket import assert_move_and_state_never_block

from mirage_drake.core.errors import HardwareError
from mirage_drake.hardware.robotiq_link import (
    OBJECT_AT_TARGET,
    OBJECT_DETECTED_CLOSING,
    opening_to_position,
)
from mirage_drake.hardware.robotiq_modbus import (
    RobotiqModbusGripper,
    action_request_frame,
    crc16_modbus,
    decode_status,
    read_status_frame,
    with_crc,
)
from mirage_drake.hardware.robotiq_socket import RobotiqSocketGripper
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING


def _tcp(emulator):
    return RobotiqModbusGripper(host="127.0.0.1", port=emulator.rs485_port, timeout=1.0)


# ------------------------------------------------------------------------------------------------
# Frames

# The 2F-85 manual's "Modbus RTU example" (requests; their CRCs recomputed below).
MANUAL_ACTIVATION_CLEAR = "09 10 03 E8 00 03 06 00 00 00 00 00 00 73 30"
MANUAL_ACTIVATE = "09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1"
MANUAL_READ_STATUS = "09 04 07 D0 00 01 30 0F"
MANUAL_CLOSE = "09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29"
MANUAL_READ_3 = "09 04 07 D0 00 03 B1 CE"


def test_frames_and_crc_match_the_manual():
    """The encoder rebuilds the manual's example requests byte for byte, CRC included."""
    assert crc16_modbus(b"123456789") == 0x4B37  # The CRC-16/MODBUS check value.
    examples = {
        MANUAL_ACTIVATION_CLEAR: action_request_frame(9, act=False),
        MANUAL_ACTIVATE: action_request_frame(9, act=True),
        MANUAL_READ_STATUS: read_status_frame(9, 1),
        MANUAL_CLOSE: action_request_frame(9, act=True, gto=True, position=255, speed=255,
                                           force=255),
        MANUAL_READ_3: read_status_frame(9),
    }
    for text, frame in examples.items():
        expected = bytes.fromhex(text)
        assert frame == expected, text
        assert with_crc(expected[:-2]) == expected
        assert crc16_modbus(expected) == 0  # A frame with its CRC checks to zero.
    # Its replies: the write's acknowledgement, and status reads (function 3 in that example)
    # before and after a grip.
    for text in ("09 10 03 E8 00 03 01 30", "09 03 06 39 00 00 FF 0E 0A F7 8B",
                 "09 03 06 B9 00 00 FF BD 00 1D 7C"):
        assert crc16_modbus(bytes.fromhex(text)) == 0, text
    moving = decode_status(bytes.fromhex("39 00 00 FF 0E 0A"))
    assert moving == {"ACT": 1, "GTO": 1, "STA": 3, "OBJ": 0, "FLT": 0, "PRE": 255, "POS": 14,
                      "CUR": 10}
    gripped = decode_status(bytes.fromhex("B9 00 00 FF BD 00"))
    assert gripped["OBJ"] == OBJECT_DETECTED_CLOSING and gripped["POS"] == 0xBD
    assert decode_status(bytes([0x40 | 0x20, 0, 0x0A, 0, 0, 0]))["FLT"] == 0x0A
    assert action_request_frame(9, act=True, atr=True, ard=True)[7] == 0b110001
    with pytest.raises(ValueError, match="position"):
        action_request_frame(9, act=True, position=256)


# ------------------------------------------------------------------------------------------------
# The emulator's slave, raw


class _Raw:
    """A raw TCP link to the emulator's RS-485 bridge."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=2.0)

    def ask(self, *parts, pause=0.0):
        for part in parts:
            self.sock.sendall(part)
            time.sleep(pause)

    def read(self, size):
        data = b""
        while len(data) < size:
            chunk = self.sock.recv(4096)
            assert chunk, "the emulator closed the connection"
            data += chunk
        return data

    def silent(self, seconds):
        """Whether nothing arrives for that long."""
        self.sock.settimeout(seconds)
        try:
            return not self.sock.recv(4096)
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(2.0)


def test_raw_frames(emulator):
    """Split and concatenated frames are answered; bad CRC, other slaves, garbage are not."""
    raw = _Raw(emulator.rs485_port)
    read3 = read_status_frame(9)
    raw.ask(read3[:3], read3[3:], pause=0.02)  # Split across two TCP segments.
    reply = raw.read(11)
    assert reply[:3] == bytes([9, 4, 6]) and crc16_modbus(reply) == 0
    assert decode_status(reply[3:9])["STA"] == 0
    # Concatenated: activate, then read one register (the manual's own request).
    raw.ask(bytes.fromhex(MANUAL_ACTIVATE) + bytes.fromhex(MANUAL_READ_STATUS))
    reply = raw.read(8 + 7)
    assert reply[:8] == bytes.fromhex("09 10 03 E8 00 03 01 30")
    assert reply[8:11] == bytes([9, 4, 2]) and reply[11] & 0x31 == 0x11  # ACT 1, STA 1.
    assert crc16_modbus(reply[8:]) == 0
    assert wait_until(lambda: emulator.gripper_state["STA"] == 3, 2.0)
    # Function 3 reads the same registers (the manual's other example).
    raw.ask(bytes.fromhex("09 03 07 D0 00 01 85 CF"))
    assert raw.read(7)[:5] == bytes([9, 3, 2, 0x31, 0])
    # A bad CRC, another slave and a lone byte: silence, and the line still works after.
    bad = bytearray(read3)
    bad[-1] ^= 0xFF
    raw.ask(bytes(bad))
    raw.ask(read_status_frame(10))
    raw.ask(b"\x09")
    assert raw.silent(0.6)
    raw.ask(read3)
    assert crc16_modbus(raw.read(11)) == 0
    # Exceptions: an unsupported function (1, read coils) and an address off the registers.
    raw.ask(with_crc(bytes.fromhex("09 01 00 00 00 01")))
    assert raw.read(5) == with_crc(bytes([9, 0x81, 1]))
    raw.ask(with_crc(bytes.fromhex("09 04 00 00 00 03")))
    assert raw.read(5) == with_crc(bytes([9, 0x84, 2]))
    raw.ask(with_crc(bytes.fromhex("09 04 07 D1 00 03")))  # Runs past the last register.
    assert raw.read(5) == with_crc(bytes([9, 0x84, 2]))
    # A write of the last register only (position 0, speed 0x80, force 0x40 → only SPE, FOR).
    raw.ask(with_crc(bytes.fromhex("09 10 03 EA 00 01 02 80 40")))
    assert raw.read(8) == with_crc(bytes.fromhex("09 10 03 EA 00 01"))
    state = emulator.gripper_state
    assert (state["SPE"], state["FOR"], state["ACT"]) == (0x80, 0x40, 1)
    raw.sock.close()
    assert emulator.running


# ------------------------------------------------------------------------------------------------
# RobotiqModbusGripper


def test_activate_move_and_reach_target_over_tcp(emulator):
    """activate() returns once STA is 3; move() returns at once and POS reaches the target."""
    with _tcp(emulator) as gripper:
        assert not gripper.state().activated
        gripper.activate(timeout=3.0)
        assert gripper.state().activated
        start = time.monotonic()
        gripper.move(200, speed=255, force=100)
        assert time.monotonic() - start < 0.05  # Non-blocking (the stroke takes ~0.44 s).
        assert wait_until(lambda: gripper.object_status() == OBJECT_AT_TARGET, 3.0)
        assert gripper.position() == 200
        assert gripper.opening() == pytest.approx(GRIPPER_MAX_OPENING * (1 - 200 / 255))
        state = emulator.gripper_state
        assert (state["SPE"], state["FOR"], state["GTO"], state["ACT"]) == (255, 100, 1, 1)
        gripper.move(opening_m=0.08, speed=0)
        assert wait_until(lambda: gripper.state().requested == opening_to_position(0.08), 1.0)
        assert 0 <= gripper.state().age_s < 0.5


def test_object_detection_over_tcp(emulator):
    """Closing on a set object width stops there with OBJ 2."""
    emulator.set_gripper_object(0.04)
    with _tcp(emulator) as gripper:
        gripper.activate(timeout=3.0)
        gripper.move(255)
        assert wait_until(lambda: gripper.object_status() == OBJECT_DETECTED_CLOSING, 3.0)
        assert gripper.opening() == pytest.approx(0.04, abs=GRIPPER_MAX_OPENING / 255)
        assert gripper.position() < 255


def test_one_gripper_two_protocols(emulator):
    """The URCap socket sees what Modbus did: one emulated gripper behind both."""
    with _tcp(emulator) as modbus, \
            RobotiqSocketGripper("127.0.0.1", emulator.gripper_port) as urcap:
        modbus.activate(timeout=3.0)
        modbus.move(100)
        assert wait_until(lambda: urcap.object_status() == OBJECT_AT_TARGET, 3.0)
        assert urcap.position() == 100 and urcap.state().activated


def test_move_before_activation_does_not_activate(emulator):
    """A move leaves rACT as the gripper reports it, as the socket's SET POS leaves ACT."""
    with _tcp(emulator) as gripper:
        gripper.move(200)
        assert wait_until(lambda: emulator.gripper_state["GTO"] == 1, 1.0)
        time.sleep(0.1)
        assert emulator.gripper_state["ACT"] == 0 and emulator.gripper_state["POS"] == 0


def test_serial_transport_over_a_pty(emulator):
    """pyserial on the emulator's pseudo-terminal, as on a USB-RS485 adapter."""
    pytest.importorskip("serial", reason="needs pyserial (pip install pyserial==3.5)")
    path = emulator.open_modbus_pty()
    assert os.path.exists(path)
    with RobotiqModbusGripper(device=path, timeout=1.0) as gripper:
        gripper.activate(timeout=3.0)
        gripper.move(opening_m=0.05)
        assert wait_until(lambda: gripper.object_status() == OBJECT_AT_TARGET, 3.0)
        assert gripper.opening() == pytest.approx(0.05, abs=GRIPPER_MAX_OPENING / 255)
    with RobotiqModbusGripper(device=path, timeout=1.0) as gripper:  # Reopens.
        assert gripper.position() == opening_to_position(0.05)


def _fake_slave(answer):
    """A one-connection TCP server answering each request frame with answer(frame).

    Returns (port, requests); answer may sleep, return None (silence) or bad bytes.
    """
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    requests = []

    def serve():
        with server:
            server.settimeout(5.0)
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                buffer = b""
                while True:
                    try:
                        data = conn.recv(4096)
                    except OSError:
                        return
                    if not data:
                        return
                    buffer += data
                    while len(buffer) >= 8:
                        size = 9 + buffer[6] if buffer[1] == 16 else 8
                        if len(buffer) < size:
                            break
                        frame, buffer = buffer[:size], buffer[size:]
                        requests.append(frame)
                        reply = answer(frame)
                        if reply:
                            conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return server.getsockname()[1], requests


def _good_reply(frame):
    if frame[1] == 16:
        return with_crc(frame[:6])
    return with_crc(bytes([frame[0], 4, 6, 0x31, 0, 0, 0, 0, 0]))


def test_move_from_a_fast_loop_does_not_block():
    """move() and state() never wait on the link, even when each reply takes 50 ms."""

    def slow(frame):
        time.sleep(0.05)
        return _good_reply(frame)

    port, requests = _fake_slave(slow)
    with RobotiqModbusGripper(host="127.0.0.1", port=port, timeout=1.0) as gripper:
        assert_move_and_state_never_block(gripper)

        def move_sent():
            return any(r[1] == 16 and r[11:13] == bytes([100, 50]) for r in list(requests))
        assert wait_until(move_sent, 3.0)


def test_refused_connection_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(HardwareError, match="refused"):
        RobotiqModbusGripper(host="127.0.0.1", port=port, timeout=0.5).connect()


def test_silent_slave_times_out():
    """A bridge that never answers (wrong slave id, unpowered gripper) fails within the timeout."""
    port, requests = _fake_slave(lambda frame: None)
    gripper = RobotiqModbusGripper(host="127.0.0.1", port=port, timeout=0.3)
    start = time.monotonic()
    with pytest.raises(HardwareError, match=r"did not answer .* within 0.3 s \(no reply\)"):
        gripper.connect()
    assert time.monotonic() - start < 3.0
    assert requests and requests[0] == read_status_frame(9)


def test_wrong_slave_id_gets_no_reply(emulator):
    with pytest.raises(HardwareError, match="slave 10 did not answer"):
        RobotiqModbusGripper(host="127.0.0.1", port=emulator.rs485_port, slave_id=10,
                             timeout=0.3).connect()


@pytest.mark.parametrize("reply, message", [
    (lambda f: with_crc(bytes([9, f[1] | 0x80, 2])), r"exception 2 \(illegal data address\)"),
    (lambda f: _good_reply(f)[:-1] + bytes([_good_reply(f)[-1] ^ 1]), "CRC error"),
    (lambda f: _good_reply(f)[:6], r"got 6 of 11 bytes"),
    (lambda f: with_crc(bytes([7]) + _good_reply(f)[1:-2]), "slave 7 answered"),
])
def test_bad_replies_are_clear_errors(reply, message):
    port, _ = _fake_slave(reply)
    with pytest.raises(HardwareError, match=message):
        RobotiqModbusGripper(host="127.0.0.1", port=port, timeout=0.3).connect()


def test_missing_device_and_bad_arguments(tmp_path, monkeypatch):
    pytest.importorskip("serial", reason="needs pyserial (pip install pyserial==3.5)")
    with pytest.raises(HardwareError, match="no such device"):
        RobotiqModbusGripper(device=str(tmp_path / "ttyUSB9")).connect()
    with pytest.raises(ValueError, match="exactly one of device"):
        RobotiqModbusGripper(device="/dev/ttyUSB0", host="10.0.0.2")
    with pytest.raises(ValueError, match="exactly one of device"):
        RobotiqModbusGripper()
    with pytest.raises(ValueError, match="slave_id"):
        RobotiqModbusGripper(host="10.0.0.2", slave_id=0)
    with pytest.raises(HardwareError, match="not connected"):
        RobotiqModbusGripper(host="10.0.0.2").position()
    monkeypatch.setitem(sys.modules, "serial", None)  # As if pyserial were not installed.
    with pytest.raises(HardwareError, match="pip install pyserial"):
        RobotiqModbusGripper(device=str(tmp_path / "ttyUSB9")).connect()


def test_lost_connection_is_reported(emulator):
    """When the emulator drops the bridge, state() says so and the getters raise."""
    with _tcp(emulator) as gripper:
        assert gripper.state().connected
        assert emulator.drop_connections(["rs485"]) == 1
        assert wait_until(lambda: gripper.state().error is not None, 3.0)
        assert not gripper.state().connected
        with pytest.raises(HardwareError):
            gripper.position()
    with _tcp(emulator) as gripper:  # The listener stays up.
        assert gripper.position() == 0
