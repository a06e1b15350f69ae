"""The UR controller emulator against the real ur-rtde client and raw loopback sockets."""

import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from polling import wait_until

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.hardware.emulator import (
    JOINT_ACCELERATION_LIMIT,
    BusyPorts,
    UrEmulator,
    UrEmulatorProcess,
)
from mirage_drake.hardware.rtde_protocol import Command, pack_packet
from mirage_drake.models.ur5e import UR5E_HOME_POSITIONS, UR5E_VELOCITY_LIMIT

Q = [0.1, -1.2, 1.3, -1.4, -1.5, 0.6]
EPHEMERAL = {"rtde_port": 0, "dashboard_port": 0, "script_ports": (0, 0, 0), "gripper_port": 0}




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


def test_real_rtde_receive_reads_emulated_state(rtde_receive, loopback_host):
    """The real RTDEReceiveInterface connects and reads the emulated joints and modes exactly."""
    # ur-rtde hard-codes RTDE port 30004 (on an address of this test's own); the dashboard and
    # script ports are not used by it. The binding holds the GIL while it blocks, so the
    # emulator runs in a child process.
    with UrEmulatorProcess(host=loopback_host, initial_q=Q, dashboard_port=0,
                           script_ports=(0, 0, 0), gripper_port=0) as emulator:
        start = time.monotonic()
        receiver = rtde_receive.RTDEReceiveInterface(loopback_host)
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
    with UrEmulator(protective_stop_unlock_delay=0.1, **EPHEMERAL) as emulator, \
            socket.create_connection(("127.0.0.1", emulator.dashboard_port), timeout=2.0) as s:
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
        assert ask("unlock protective stop").startswith("Cannot unlock protective stop")
        time.sleep(0.15)
        assert ask("unlock protective stop") == "Protective stop releasing"
        assert ask("safetystatus") == "Safetystatus: NORMAL"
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


def test_connection_checks_pass_against_the_emulator_and_name_a_wrong_server(emulator):
    """The protocol-level checks that run before ur-rtde: the emulator passes them (the RTDE
    handshake returns its controller version); an RTDE port that greets like the dashboard,
    and a dashboard port that waits to be spoken to, are named."""
    from mirage_drake.hardware.ur_connection import (
        CheckDashboard,
        CheckRtdeHandshake,
        CheckScriptPort,
        ConnectionStepError,
    )

    host = emulator.host
    assert CheckRtdeHandshake(host, emulator.rtde_port, 1.0) == emulator.controller_version
    assert CheckDashboard(host, emulator.dashboard_port, 1.0).startswith("Connected: Universal")
    CheckScriptPort(host, emulator.script_ports[2], 1.0)
    with pytest.raises(ConnectionStepError, match="UR5e RTDE handshake at .*: a broken reply"):
        CheckRtdeHandshake(host, emulator.dashboard_port, 1.0)  # Its greeting is no packet.
    with pytest.raises(ConnectionStepError, match="dashboard server at .*: no greeting within"):
        CheckDashboard(host, emulator.gripper_port, 0.3)  # The gripper socket speaks second.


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
        assert not BusyPorts([port])


def _emulate_args(*argv):
    import argparse

    from mirage_drake.cli import emulate as emulate_cli

    parser = argparse.ArgumentParser()
    emulate_cli.add_arguments(parser)
    return emulate_cli, parser.parse_args(list(argv))


def test_emulate_cli_runs_and_reports_a_busy_port(capsys):
    """`mirage emulate-ur` prints its ports, stops after --duration, and explains a busy port."""
    ephemeral = ["--rtde-port", "0", "--dashboard-port", "0", "--script-ports", "0", "0", "0",
                 "--gripper-port", "0"]
    cli, args = _emulate_args(*ephemeral, "--duration", "0.2", "--initial-q", *map(str, Q))
    assert args.initial_q == Q
    assert cli.run(args) == 0
    assert "RTDE" in capsys.readouterr().out
    _, defaults = _emulate_args()
    np.testing.assert_allclose(defaults.initial_q, UR5E_HOME_POSITIONS)
    assert (defaults.rtde_port, defaults.dashboard_port, defaults.gripper_port) == (
        30004, 29999, 63352)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        cli, args = _emulate_args(*ephemeral[:-2], "--gripper-port", str(port),
                                  "--duration", "0")
        assert cli.run(args) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "in use" in err and "Traceback" not in err


# ------------------------------------------------------------------------------------------------
# The real RTDEControlInterface. ur-rtde fixes the RTDE (30004), dashboard (29999) and script
# (30003) ports, and its constructor can block without a timeout, so each scenario runs in a
# subprocess (``python tests/test_ur_emulator.py NAME HOST [ARG]``) that hosts the emulator in
# a child of its own and prints its findings as JSON; pytest kills it if it hangs. HOST is a
# loopback address of the test's own, so the fixed ports are never another run's.

TARGET_OFFSET = np.array([0.5, -0.3, 0.4, 0.6, -0.5, 1.0])


def _run_scenario(name, host, *args, timeout=120.0):
    pytest.importorskip("rtde_control", reason="needs ur-rtde (pip install ur-rtde==1.6.5)")
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    try:
        done = subprocess.run([sys.executable, __file__, name, host, *args],
                              capture_output=True, text=True, timeout=timeout, cwd=root, env=env)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"scenario {name} hung for {timeout} s; output:\n{exc.stdout}\n{exc.stderr}")
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert done.returncode == 0 and lines, (
        f"scenario {name} failed (rc {done.returncode}):\n{done.stdout}\n{done.stderr}")
    return json.loads(lines[-1][len("RESULT "):])


def _stream_servo(control, receiver, target, seconds, cycles=0):
    """servoJ at 500 Hz for ``seconds`` and at least ``cycles`` commands (a loaded machine
    misses periods); returns the receive side's samples (timestamp, q, qd) and the results."""
    samples, results = [], []
    end = time.monotonic() + seconds
    while time.monotonic() < end or len(results) < cycles:
        t_start = control.initPeriod()
        results.append(control.servoJ(list(target), 0.5, 0.5, 0.002, 0.1, 300))
        samples.append((receiver.getTimestamp(), receiver.getActualQ(), receiver.getActualQd()))
        control.waitPeriod(t_start)
    return samples, results


def _scenario_servo(emulator, rtde_control, rtde_receive):
    start = time.monotonic()
    control = rtde_control.RTDEControlInterface(HOST)
    out = {"construct_s": time.monotonic() - start, "running": control.isProgramRunning()}
    receiver = rtde_receive.RTDEReceiveInterface(HOST)
    target = np.array(Q) + TARGET_OFFSET
    samples, results = _stream_servo(control, receiver, target, 1.0, cycles=500)
    out["results"] = [all(results), len(results)]
    out["samples"] = [[t, list(q), list(qd)] for t, q, qd in samples]
    out["final_q"] = receiver.getActualQ()
    # The emulator is another process: it may not have read the last commands off the socket.
    wait_until(lambda: emulator.get("commands_received") >= len(results))
    out["emulator_target_q"] = list(emulator.get("target_q"))
    out["commands_received"] = emulator.get("commands_received")
    # servoStop while moving fast toward a far target: the arm decelerates to rest short of it.
    far = np.array(out["final_q"]) - 3.0 * np.sign(TARGET_OFFSET)
    _stream_servo(control, receiver, far, 0.25)
    out["speed_before_stop"] = max(abs(v) for v in receiver.getActualQd())
    out["servo_stop"] = control.servoStop(4.0)
    t_stop = time.monotonic()
    out["rest"] = wait_until(lambda: not any(receiver.getActualQd()), 2.0)
    out["stop_s"] = time.monotonic() - t_stop
    out["q_after_stop"] = receiver.getActualQ()
    out["tcp_after_stop"] = receiver.getActualTCPPose()
    out["far"] = list(far)
    out["stop_script"] = control.stopScript()
    out["running_after_stop"] = control.isProgramRunning()
    # Read before the next servoJ: a command on a stopped program may make ur-rtde upload its
    # script again, and the state would then race with that upload. The receiver sees the stop
    # in the next data package the emulator sends (late on a loaded machine): wait for it.
    wait_until(lambda: receiver.getRuntimeState() == 1)
    out["runtime_state"] = receiver.getRuntimeState()
    out["servo_after_stop"] = control.servoJ(list(target), 0.5, 0.5, 0.002, 0.1, 300)
    out["events"] = emulator.events
    control.disconnect()
    receiver.disconnect()
    return out


def _scenario_watchdog(emulator, rtde_control, rtde_receive):
    control = rtde_control.RTDEControlInterface(HOST)
    receiver = rtde_receive.RTDEReceiveInterface(HOST)
    # 2 Hz leaves room for the stalls of a loaded machine (seen: over 250 ms on 2 shared cores).
    out = {"set": control.setWatchdog(2.0)}
    for _ in range(100):  # Kicked at 100 Hz for 1 s: nothing happens.
        control.kickWatchdog()
        time.sleep(0.01)
    out["running_while_kicked"] = control.isProgramRunning()
    out["expired_while_kicked"] = emulator.get("watchdog_expired")
    out["events_while_kicked"] = emulator.events
    t_last = time.monotonic()
    out["stopped"] = wait_until(
        lambda: receiver.getRuntimeState() == 1 and not control.isProgramRunning())
    out["stop_after_s"] = time.monotonic() - t_last  # When this client saw it: no earlier.
    out["running"] = control.isProgramRunning()
    out["expired"] = emulator.get("watchdog_expired")
    out["servo"] = control.servoJ(Q, 0.5, 0.5, 0.002, 0.1, 300)
    out["events"] = emulator.events
    control.disconnect()
    receiver.disconnect()
    return out


def _scenario_protective(emulator, rtde_control, rtde_receive, lag="0"):
    # Every wait is on its condition, with wait_until's generous default: on a loaded machine
    # the receiver, the control link (its own RTDE session) and the emulator (another process)
    # each lag by their own amount; ``lag`` (s) delays the emulator's data packages from each
    # stop on, to make that lag certain. The one clock this scenario depends on is the
    # emulator's unlock delay (1 s): the early unlock goes out right after the stop.
    control = rtde_control.RTDEControlInterface(HOST)
    receiver = rtde_receive.RTDEReceiveInterface(HOST)
    dashboard = dashboard_client.DashboardClient(HOST)
    dashboard.connect()
    target = np.array(Q) + TARGET_OFFSET
    _stream_servo(control, receiver, target, 0.2)
    out = {"moving": max(abs(v) for v in receiver.getActualQd())}
    emulator.call("set_packet_delay", float(lag))
    emulator.call("trigger_protective_stop")
    try:
        dashboard.unlockProtectiveStop()
        out["early_unlock"] = "accepted"
    except RuntimeError as exc:
        out["early_unlock"] = str(exc)
    out["halted"] = wait_until(lambda: not any(receiver.getActualQd()))
    out["protective"] = receiver.isProtectiveStopped()
    out["bits"] = receiver.getSafetyStatusBits()
    out["safety_mode"] = receiver.getSafetyMode()
    q_stopped = receiver.getActualQ()
    # Until the control link sees the stop, ur-rtde still reports success.
    out["control_saw_stop"] = wait_until(lambda: not control.isProgramRunning())
    samples, results = _stream_servo(control, receiver, target, 0.2)
    out["servo_results"] = results
    out["q_drift"] = float(np.max(np.abs(np.array(receiver.getActualQ()) - q_stopped)))
    out["running_stopped"] = control.isProgramRunning()
    out["unlockable"] = wait_until(lambda: emulator.get("protective_stop_unlockable"))
    dashboard.unlockProtectiveStop()
    wait_until(lambda: not receiver.isProtectiveStopped())
    out["protective_after_unlock"] = receiver.isProtectiveStopped()
    out["bits_after_unlock"] = receiver.getSafetyStatusBits()
    out["running_after_unlock"] = control.isProgramRunning()
    out["servo_after_unlock"] = control.servoJ(list(target), 0.5, 0.5, 0.002, 0.1, 300)
    emulator.call("set_packet_delay", 0.0)  # The motion below is judged on fresh data.
    out["reupload"] = control.reuploadScript()
    out["running_after_reupload"] = wait_until(control.isProgramRunning)
    q_before = np.array(receiver.getActualQ())
    _, results = _stream_servo(control, receiver, target, 0.3)
    out["servo_after_reupload"] = all(results)
    out["moved_after_reupload"] = float(np.max(np.abs(np.array(receiver.getActualQ()) - q_before)))
    # Emergency stop: robot powered off, bit 7; released and powered back on.
    emulator.call("set_packet_delay", float(lag))
    emulator.call("trigger_emergency_stop", True)
    wait_until(lambda: receiver.isEmergencyStopped() and not control.isProgramRunning())
    out["estop"] = [receiver.isEmergencyStopped(), receiver.getRobotMode(),
                    receiver.getSafetyStatusBits(), control.isProgramRunning()]
    emulator.call("release_emergency_stop")
    wait_until(lambda: receiver.getRobotMode() == 7)
    out["released"] = [receiver.isEmergencyStopped(), receiver.getRobotMode(),
                       receiver.getSafetyStatusBits()]
    out["events"] = emulator.events
    dashboard.disconnect()
    control.disconnect()
    receiver.disconnect()
    return out


def _scenario_reconnect(emulator, rtde_control, rtde_receive):
    # ur-rtde 1.6.5's RTDEControlInterface reconnects by itself when its RTDE socket drops, and
    # against this emulator that loops and then segfaults the process within a second (even
    # when only the RTDE socket drops), so the control client here disconnects before the drop
    # and leaves its script running: the new client must stop it, as after a crash.
    control = rtde_control.RTDEControlInterface(HOST)
    control.disconnect()
    receiver = rtde_receive.RTDEReceiveInterface(HOST)
    dashboard = dashboard_client.DashboardClient(HOST)
    dashboard.connect()
    out = {"dropped": emulator.call("drop_connections")}
    out["receiver_noticed"] = wait_until(lambda: not receiver.isConnected(), 3.0)
    try:
        dashboard.robotmode()
        out["dashboard_noticed"] = not dashboard.isConnected()
    except RuntimeError:
        out["dashboard_noticed"] = True
    out["emulator_running"] = emulator.get("running")
    out["script_running"] = emulator.get("program_running")
    # A new control interface finds the old script still running: stop, dashboard stop, upload.
    start = time.monotonic()
    control2 = rtde_control.RTDEControlInterface(HOST)
    out["reconstruct_s"] = time.monotonic() - start
    out["running"] = control2.isProgramRunning()
    out["receiver_reconnect"] = receiver.reconnect()
    q0 = np.array(receiver.getActualQ())
    _, results = _stream_servo(control2, receiver, q0 + 0.1, 0.3)
    out["servo"] = all(results)
    out["moved"] = float(np.max(np.abs(np.array(receiver.getActualQ()) - q0)))
    control2.servoStop(10.0)
    wait_until(lambda: not any(receiver.getActualQd()), 1.0)
    # Packet delay: how long a change of the emulated state takes to show on the receive side.
    latencies = {}
    for delay in (0.0, 0.2, 0.0):
        emulator.call("set_packet_delay", delay)
        time.sleep(delay + 0.05)
        q_new = [round(v, 3) + 0.01 * (len(latencies) + 1) for v in receiver.getActualQ()]
        t_set = time.monotonic()
        emulator.set_actual_q(q_new)
        wait_until(lambda q=q_new: receiver.getActualQ() == q, 1.0)
        latencies[len(latencies)] = time.monotonic() - t_set
    out["latencies"] = latencies
    # A short data pause: the clients stay connected and data resumes.
    t_before = receiver.getTimestamp()
    emulator.call("pause_data", 0.5)
    time.sleep(0.25)
    out["frozen"] = receiver.getTimestamp() - t_before < 0.05
    time.sleep(0.5)
    out["resumed"] = receiver.getTimestamp() - t_before > 0.5 and receiver.isConnected()
    out["events"] = emulator.events
    control2.stopScript()
    control2.disconnect()
    receiver.disconnect()
    return out


SCENARIOS = {f.__name__[len("_scenario_"):]: f for f in
             (_scenario_servo, _scenario_watchdog, _scenario_protective, _scenario_reconnect)}


def _scenario_main(name, host, *args):
    global HOST, dashboard_client
    HOST = host
    import dashboard_client
    import rtde_control
    import rtde_receive

    with UrEmulatorProcess(host=host, initial_q=Q, gripper_port=0,
                           protective_stop_unlock_delay=1.0) as emulator:
        result = SCENARIOS[name](emulator, rtde_control, rtde_receive, *args)
    print("RESULT " + json.dumps(result), flush=True)
    os._exit(0)  # Skip ur-rtde's destructors: they may wait on the vanished emulator.


def test_control_construct_servo_and_stop(loopback_host):
    """servoJ at 500 Hz tracks the target within the UR5e's limits; servoStop and stopScript."""
    r = _run_scenario("servo", loopback_host)
    assert r["construct_s"] < 5.0 and r["running"]
    assert r["results"][0] and r["results"][1] >= 500
    assert r["commands_received"] >= r["results"][1]
    target = np.array(Q) + TARGET_OFFSET
    np.testing.assert_allclose(r["emulator_target_q"], target)
    np.testing.assert_allclose(r["final_q"], target, atol=0.02)
    t = np.array([s[0] for s in r["samples"]])
    qd = np.array([s[2] for s in r["samples"]])
    assert np.all(np.abs(qd) <= UR5E_VELOCITY_LIMIT + 1e-9)
    assert np.max(np.abs(qd)) > 0.9 * np.pi  # The 1 rad joint reaches the speed limit.
    # Acceleration over >= 20 ms windows (the samples jitter by a cycle) stays within the limit.
    later = np.searchsorted(t, t + 0.02)
    window = np.flatnonzero(later < len(t))
    qdd = (qd[later[window]] - qd[window]) / (t[later[window]] - t[window])[:, None]
    assert 0.5 * JOINT_ACCELERATION_LIMIT < np.max(np.abs(qdd)) <= 1.15 * JOINT_ACCELERATION_LIMIT
    # servoStop: 4 rad/s^2 from ~pi rad/s stops in ~0.8 s, short of the far target.
    assert r["speed_before_stop"] > 1.0 and r["servo_stop"] and r["rest"]
    assert 0.3 < r["stop_s"] < 1.5
    assert np.max(np.abs(np.array(r["q_after_stop"]) - r["far"])) > 0.3
    X = ur5e_forward_kinematics(r["q_after_stop"])  # The TCP pose followed the joints.
    np.testing.assert_allclose(r["tcp_after_stop"][:3], X[:3, 3], atol=1e-9)
    assert not r["running_after_stop"] and r["runtime_state"] == 1
    assert r["servo_after_stop"] is False
    assert "program stopped by stopScript" in r["events"]


def test_control_watchdog_stops_the_program(loopback_host):
    """setWatchdog(2 Hz), kicked, then not: the program stops 500 ms after the last kick
    arrived (the emulator's own measure), servoJ fails."""
    r = _run_scenario("watchdog", loopback_host)
    assert r["set"], r
    assert r["running_while_kicked"] and r["expired_while_kicked"] == 0, r
    assert r["stopped"] and r["stop_after_s"] > 0.45
    gaps = [int(e.split()[3]) for e in r["events"] if e.startswith("input_int_register_0 unwr")]
    # 500 ms plus the emulator's 2 ms cycle, and what a loaded machine adds to its loop.
    assert len(gaps) == 1 and 500 <= gaps[0] < 800, r["events"]
    assert not r["running"] and r["expired"] == 1, r
    assert r["servo"] is False
    assert "watchdog expired" in r["events"]


@pytest.mark.parametrize("lag", ["0", "0.3"])  # 0.3: the receive side lags from each stop on.
def test_control_protective_stop_unlock_and_reupload(lag, loopback_host):
    """Protective stop halts the arm and refuses commands; unlock, re-upload, move again."""
    r = _run_scenario("protective", loopback_host, lag)
    assert r["moving"] > 0.5 and r["halted"]
    assert r["protective"] and r["bits"] & 0b100 and r["safety_mode"] == 3
    assert r["control_saw_stop"]
    assert not any(r["servo_results"]) and r["q_drift"] == 0.0
    assert not r["running_stopped"]
    assert "Cannot unlock" in r["early_unlock"] and r["unlockable"]
    assert not r["protective_after_unlock"] and r["bits_after_unlock"] == 1
    assert not r["running_after_unlock"] and r["servo_after_unlock"] is False
    assert r["reupload"] and r["running_after_reupload"]
    assert r["servo_after_reupload"] and r["moved_after_reupload"] > 0.05
    estopped, mode, bits, running = r["estop"]
    assert estopped and mode == 3 and bits & (1 << 7) and not running
    assert r["released"] == [False, 7, 1]
    assert "protective stop unlock refused: too soon after the stop" in r["events"]
    assert "protective stop" in r["events"] and "emergency stop" in r["events"]


def test_control_drop_connections_reconnect_and_packet_delay(loopback_host):
    """drop_connections: clients notice, a new client takes over; the delay shows in latency."""
    r = _run_scenario("reconnect", loopback_host)
    assert r["dropped"] == 2  # The receiver's RTDE and the dashboard.
    assert r["receiver_noticed"] and r["dashboard_noticed"] and r["emulator_running"]
    assert r["script_running"]
    assert r["reconstruct_s"] < 5.0 and r["running"] and r["receiver_reconnect"]
    assert r["servo"] and r["moved"] > 0.02
    latencies = r["latencies"]
    # Without delay a change shows within a few packets (one of two tries: a loaded machine can
    # stall either for 0.1 s or more); with 0.2 s of delay, not before 0.2 s.
    assert min(latencies["0"], latencies["2"]) < 0.1
    assert 0.18 < latencies["1"] < 0.6
    assert r["frozen"] and r["resumed"]
    started = [e for e in r["events"] if e == "program rtde_control started"]
    assert len(started) == 2


if __name__ == "__main__":
    _scenario_main(*sys.argv[1:])


def test_emergency_stop_release_through_the_dashboard():
    """E-stop powers the arm off; after release, dashboard power on + brake release run it."""
    with UrEmulator(**EPHEMERAL) as emulator, socket.create_connection(
            ("127.0.0.1", emulator.dashboard_port), timeout=2.0) as s:
        f = s.makefile("rwb")
        f.readline()

        def ask(command):
            f.write(command.encode() + b"\n")
            f.flush()
            return f.readline().decode().rstrip("\n")

        emulator.trigger_emergency_stop(True)
        assert emulator.safety_status_bits & (1 << 7) and emulator.robot_mode == 3
        assert ask("safetystatus") == "Safetystatus: ROBOT_EMERGENCY_STOP"
        ask("power on")
        assert ask("robotmode") == "Robotmode: POWER_OFF"  # Refused while pressed.
        emulator.trigger_emergency_stop(False)
        assert ask("safetystatus") == "Safetystatus: NORMAL"
        assert ask("robotmode") == "Robotmode: POWER_OFF"  # Released, still off.
        ask("power on")
        assert ask("robotmode") == "Robotmode: IDLE"
        ask("brake release")
        assert ask("robotmode") == "Robotmode: RUNNING"
        assert emulator.events == ["emergency stop", "emergency stop released"]
