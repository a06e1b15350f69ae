"""The Robotiq URCap socket of the UR emulator, through RobotiqSocketGripper and raw sockets."""

import socket
import threading
import time

import pytest
from polling import wait_until

from mirage_drake.core.errors import HardwareError
from mirage_drake.hardware.robotiq_socket import (
    OBJECT_AT_TARGET,
    OBJECT_DETECTED_CLOSING,
    RobotiqSocketGripper,
    opening_to_position,
)
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING


def _ask(f, line):
    f.write(line.encode() + b"\n")
    f.flush()


def test_raw_protocol_replies(emulator):
    """GET answers 'VAR value', SET exactly 'ack', floats round, unknown names and garbage '?'."""
    with socket.create_connection(("127.0.0.1", emulator.gripper_port), timeout=2.0) as s:
        f = s.makefile("rwb")
        _ask(f, "GET STA")
        assert f.readline() == b"STA 0\n"
        _ask(f, "SET ACT 1")
        assert s.recv(3) == b"ack"
        _ask(f, "GET STA")
        assert f.readline() == b"STA 1\n"  # Activating.
        assert wait_until(lambda: emulator.gripper_state["STA"] == 3, 1.0)
        _ask(f, "SET POS 127.6 SPE 255 FOR 10 GTO 1")
        assert s.recv(3) == b"ack"
        _ask(f, "GET PRE")
        assert f.readline() == b"PRE 128\n"  # The request, rounded, echoed at once.
        _ask(f, "GET FLT")
        assert f.readline() == b"FLT 0\n"
        _ask(f, "GET XYZ")
        assert f.readline() == b"?\n"
        _ask(f, "SET POS banana")
        assert f.readline() == b"?\n"
        _ask(f, "\x00\xff garbage \x7f")
        assert f.readline() == b"?\n"
        _ask(f, "GET POS")
        assert f.readline().startswith(b"POS ")
    assert emulator.running


def test_activate_move_and_reach_target(emulator):
    """activate() returns once STA is 3; move() returns at once and POS reaches the target."""
    with RobotiqSocketGripper("127.0.0.1", emulator.gripper_port, timeout=1.0) as gripper:
        start = time.monotonic()
        gripper.activate(timeout=3.0)
        assert 0.15 < time.monotonic() - start < 2.0  # The activation time is modelled.
        assert gripper.state().activated
        start = time.monotonic()
        gripper.move(200, speed=255, force=100)
        assert time.monotonic() - start < 0.05  # Non-blocking (the stroke takes ~0.44 s).
        assert wait_until(lambda: gripper.state().position > 10, 0.5)
        assert gripper.object_status() == 0 or gripper.position() >= 200
        # Full speed is 150 mm/s, so 200/255 of the 85 mm stroke takes ~0.44 s.
        assert wait_until(lambda: gripper.object_status() == OBJECT_AT_TARGET, 2.0)
        elapsed = time.monotonic() - start
        assert 0.3 < elapsed < 1.5
        assert gripper.position() == 200
        assert gripper.opening() == pytest.approx(GRIPPER_MAX_OPENING * (1 - 200 / 255))
        # Opening in metres, slowly (20 mm/s at speed 0): moving, then there.
        gripper.move(opening_m=0.08, speed=0)
        assert wait_until(lambda: gripper.state().requested == opening_to_position(0.08), 0.5)
        time.sleep(0.2)
        assert gripper.object_status() == 0
        assert 0 < gripper.state().age_s < 0.5  # Polled, not the state at activation.
        assert emulator.gripper_state["POS"] > opening_to_position(0.08)


def test_object_detection(emulator):
    """Closing on a set object width stops there with OBJ 2."""
    emulator.set_gripper_object(0.04)
    with RobotiqSocketGripper("127.0.0.1", emulator.gripper_port) as gripper:
        gripper.activate(timeout=3.0)
        gripper.move(255)
        assert wait_until(lambda: gripper.object_status() == OBJECT_DETECTED_CLOSING, 2.0)
        assert gripper.opening() == pytest.approx(0.04, abs=GRIPPER_MAX_OPENING / 255)
        assert gripper.position() < 255


def assert_move_and_state_never_block(gripper, seconds=0.5):
    """Calls move() and state() from a 500 Hz-like loop against a slave that takes 50 ms per
    reply: a call that waited on the link would take ~50 ms most of the time (the worker is
    always mid-poll). Percentiles, not the max: a loaded machine may preempt any one call."""
    durations = []
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        start = time.perf_counter()
        gripper.move(i % 256, speed=100, force=50)
        gripper.state()
        durations.append(time.perf_counter() - start)
        i += 1
        time.sleep(0.002)
    durations.sort()
    assert durations[len(durations) // 2] < 0.001
    assert durations[int(len(durations) * 0.95)] < 0.01


def test_move_from_a_fast_loop_does_not_block():
    """move() and state() never wait on the socket, even when each reply takes 50 ms."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        requests = []

        def slow_urcap():
            conn, _ = server.accept()
            with conn:
                f = conn.makefile("rwb")
                for line in f:
                    requests.append(line.decode().strip())
                    time.sleep(0.05)
                    words = line.decode().split()
                    f.write(b"ack" if words[0] == "SET" else f"{words[1]} 0\n".encode())
                    f.flush()

        thread = threading.Thread(target=slow_urcap, daemon=True)
        thread.start()
        with RobotiqSocketGripper("127.0.0.1", server.getsockname()[1], timeout=1.0) as gripper:
            assert_move_and_state_never_block(gripper)

            def move_sent():
                return any(r.startswith("SET POS") and "SPE 100 FOR 50 GTO 1" in r
                           for r in list(requests))
            # The worker sends the latest move between its (slow) polls: give it a few.
            deadline = time.monotonic() + 3.0
            while not move_sent() and time.monotonic() < deadline:
                time.sleep(0.01)
        assert move_sent()


def test_refused_connection_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(HardwareError, match="refused"):
        RobotiqSocketGripper("127.0.0.1", port, timeout=0.5).connect()


def test_garbled_replies_are_a_clear_error():
    """A server that is not the URCap gives HardwareError on connect, not a hang."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)

        def babble():
            conn, _ = server.accept()
            with conn:
                conn.recv(100)
                conn.sendall(b"HTTP/1.1 400 Bad Request\n")
                time.sleep(1.0)

        thread = threading.Thread(target=babble, daemon=True)
        thread.start()
        with pytest.raises(HardwareError, match="garbled"):
            RobotiqSocketGripper("127.0.0.1", server.getsockname()[1], timeout=0.5).connect()
        thread.join(2.0)


def test_lost_connection_is_reported(emulator):
    """When the emulator drops the socket, state() says so and the getters raise."""
    with RobotiqSocketGripper("127.0.0.1", emulator.gripper_port, timeout=0.5) as gripper:
        assert gripper.state().connected
        emulator.drop_connections()
        assert wait_until(lambda: gripper.state().error is not None, 2.0)
        assert not gripper.state().connected
        with pytest.raises(HardwareError):
            gripper.position()
    # The listener stays up: a new client connects.
    with RobotiqSocketGripper("127.0.0.1", emulator.gripper_port) as gripper:
        assert gripper.position() == 0


@pytest.mark.parametrize("interface", ["socket", "modbus"])
def test_connect_gripper_names_a_silent_gripper_within_its_reply_timeout(silent_listener,
                                                                         interface):
    """A port that accepts and never answers: ConnectGripper fails within
    hardware.gripper.reply_timeout, naming the step and the address."""
    from mirage_drake.hardware.ur_connection import ConnectionStepError
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.hardware import ConnectGripper

    host, (port,) = silent_listener(0)
    link = {"socket": f"!RobotiqSocketLink {{host: '{host}', port: {port}}}",
            "modbus": f"!RobotiqModbusLink {{host: '{host}', rs485_port: {port}}}"}[interface]
    scenario = LoadScenario(data=f"hardware: {{gripper: {{link: {link}, reply_timeout: 0.3}}}}")
    start = time.monotonic()
    with pytest.raises(ConnectionStepError) as error:
        ConnectGripper(scenario)
    assert time.monotonic() - start < 3.0
    name = {"socket": "URCap socket", "modbus": "Modbus RTU"}[interface]
    assert error.value.step == f"Robotiq gripper connection ({name})"
    assert error.value.address == f"{host}:{port}"
    assert "within 0.3 s" in str(error.value) and "check" in str(error.value)
    assert "\n" not in str(error.value)
