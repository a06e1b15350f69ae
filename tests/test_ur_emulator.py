"""The UR controller emulator against the real ur-rtde client and raw loopback sockets."""

import socket
import struct
import time

import numpy as np
import pytest

from mirage_drake.hardware.rtde_protocol import Command, pack_packet
from mirage_drake.hardware.ur_emulator import UrEmulator, UrEmulatorProcess
from mirage_drake.kinematics import ur5e_forward_kinematics

Q = [0.1, -1.2, 1.3, -1.4, -1.5, 0.6]
EPHEMERAL = {"rtde_port": 0, "dashboard_port": 0, "script_ports": (0, 0, 0)}


def _port_free(port):
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _recv_packet(sock):
    header = b""
    while len(header) < 3:
        chunk = sock.recv(3 - len(header))
        assert chunk, "connection closed"
        header += chunk
    size, command = struct.unpack(">HB", header)
    payload = b""
    while len(payload) < size - 3:
        chunk = sock.recv(size - 3 - len(payload))
        assert chunk, "connection closed"
        payload += chunk
    return command, payload


def _raw_handshake_read_q(port):
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
        s.sendall(pack_packet(Command.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)))
        assert _recv_packet(s) == (Command.REQUEST_PROTOCOL_VERSION, b"\x01")
        s.sendall(pack_packet(Command.CONTROL_PACKAGE_SETUP_OUTPUTS,
                              struct.pack(">d", 500.0) + b"timestamp,actual_q,robot_mode,"))
        command, payload = _recv_packet(s)
        assert command == Command.CONTROL_PACKAGE_SETUP_OUTPUTS
        assert payload[1:] == b"DOUBLE,VECTOR6D,INT32"
        s.sendall(pack_packet(Command.CONTROL_PACKAGE_START))
        assert _recv_packet(s) == (Command.CONTROL_PACKAGE_START, b"\x01")
        command, payload = _recv_packet(s)
        assert command == Command.DATA_PACKAGE
        values = struct.unpack(">Bd6di", payload)
        return list(values[2:8]), values[8]


@pytest.fixture(scope="module")
def rtde_receive():
    return pytest.importorskip("rtde_receive", reason="needs ur-rtde (pip install ur-rtde==1.6.5)")


def test_real_rtde_receive_reads_emulated_state(rtde_receive):
    """The real RTDEReceiveInterface connects and reads the emulated joints and modes exactly."""
    # ur-rtde hard-codes RTDE port 30004; the dashboard and script ports are not used by it.
    if not _port_free(30004):
        pytest.skip("port 30004 on 127.0.0.1 is busy")
    # The binding holds the GIL while it blocks, so the emulator runs in a child process.
    with UrEmulatorProcess(initial_q=Q, dashboard_port=0, script_ports=(0, 0, 0)) as emulator:
        start = time.monotonic()
        receiver = rtde_receive.RTDEReceiveInterface("127.0.0.1")
        try:
            assert time.monotonic() - start < 3.0
            assert receiver.isConnected()
            assert receiver.getActualQ() == Q
            assert receiver.getActualQd() == [0.0] * 6
            X = ur5e_forward_kinematics(Q)
            pose = receiver.getActualTCPPose()
            np.testing.assert_allclose(pose[:3], X[:3, 3], atol=1e-12)
            np.testing.assert_allclose(pose, emulator.get("actual_tcp_pose"), atol=0)
            assert receiver.getRobotMode() == 7
            assert receiver.getSafetyMode() == 1
            assert receiver.getSafetyStatusBits() == 1
            t0 = receiver.getTimestamp()
            q_new = [0.0, -1.0, 1.0, -1.0, -1.0, 0.0]
            emulator.set_actual_q(q_new)
            deadline = time.monotonic() + 2.0
            while receiver.getActualQ() != q_new and time.monotonic() < deadline:
                time.sleep(0.01)
            assert receiver.getActualQ() == q_new
            time.sleep(0.2)
            # Streaming data: the emulated clock advanced and the client kept its connection.
            assert receiver.getTimestamp() - t0 > 0.1
            assert receiver.isConnected()
        finally:
            receiver.disconnect()


def test_dashboard_answers_robotmode():
    """The dashboard greets, answers robotmode and the other common commands, and hangs up."""
    with UrEmulator(**EPHEMERAL) as emulator, socket.create_connection(
            ("127.0.0.1", emulator.dashboard_port), timeout=2.0) as s:
        f = s.makefile("rwb")
        assert f.readline() == b"Connected: Universal Robots Dashboard Server\n"

        def ask(command):
            f.write(command.encode() + b"\n")
            f.flush()
            return f.readline().decode().rstrip("\n")

        assert ask("robotmode") == "Robotmode: RUNNING"
        assert ask("safetystatus") == "Safetystatus: NORMAL"
        assert ask("is in remote control") == "true"
        assert ask("PolyscopeVersion").startswith("URSoftware 5.11")
        assert ask("get serial number").isdigit()
        assert ask("load /programs/teleop.urp") == "Loading program: /programs/teleop.urp"
        assert ask("play") == "Starting program"
        assert ask("programState") == "PLAYING /programs/teleop.urp"
        assert ask("running") == "Program running: true"
        assert ask("stop") == "Stopped"
        assert ask("power off") == "Powering off"
        assert ask("robotmode") == "Robotmode: POWER_OFF"
        assert ask("power on") == "Powering on"
        assert ask("brake release") == "Brake releasing"
        assert ask("robotmode") == "Robotmode: RUNNING"
        emulator.trigger_protective_stop()
        assert ask("safetystatus") == "Safetystatus: PROTECTIVE_STOP"
        assert ask("unlock protective stop") == "Protective stop releasing"
        assert ask("close safety popup") == "closing safety popup"
        assert ask("no such command").startswith("could not understand")
        assert ask("quit") == "Disconnected"
        assert f.read() == b""


def test_garbage_rtde_client_does_not_crash_emulator():
    """Garbage on the RTDE port only drops that connection; a proper client still gets data."""
    rng = np.random.default_rng(0)
    with UrEmulator(initial_q=Q, **EPHEMERAL) as emulator:
        for garbage in [rng.bytes(4096), b"\x00\x01V", b"\xff\xffU" + bytes(100),
                        pack_packet(Command.CONTROL_PACKAGE_SETUP_OUTPUTS, b"\xff\xfe"),
                        pack_packet(Command.DATA_PACKAGE, b"\x07\x01")]:
            with socket.create_connection(("127.0.0.1", emulator.rtde_port), timeout=2.0) as s:
                s.sendall(garbage)
                s.settimeout(0.5)
                try:
                    while s.recv(4096):  # Whatever comes back, it ends or goes quiet.
                        pass
                except (TimeoutError, ConnectionError):
                    pass
        q, robot_mode = _raw_handshake_read_q(emulator.rtde_port)
        assert q == Q
        assert robot_mode == 7
        assert emulator.running


def test_unknown_output_is_not_found():
    """An unknown output name is answered NOT_FOUND with recipe id 0."""
    with UrEmulator(**EPHEMERAL) as emulator, socket.create_connection(
            ("127.0.0.1", emulator.rtde_port), timeout=2.0) as s:
        s.sendall(pack_packet(Command.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)))
        _recv_packet(s)
        s.sendall(pack_packet(Command.CONTROL_PACKAGE_SETUP_OUTPUTS,
                              struct.pack(">d", 500.0) + b"actual_q,no_such_field"))
        assert _recv_packet(s) == (Command.CONTROL_PACKAGE_SETUP_OUTPUTS, b"\x00VECTOR6D,NOT_FOUND")


def test_stop_closes_ports():
    """After stop() every port refuses connections and can be bound again."""
    emulator = UrEmulator(**EPHEMERAL).start()
    ports = [emulator.rtde_port, emulator.dashboard_port, *emulator.script_ports]
    live = socket.create_connection(("127.0.0.1", emulator.dashboard_port), timeout=2.0)
    assert live.recv(4096).startswith(b"Connected")
    emulator.stop()
    assert not emulator.running
    assert live.recv(4096) == b""  # The open connection was closed too.
    live.close()
    for port in ports:
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", port), timeout=2.0).close()
        assert _port_free(port)
