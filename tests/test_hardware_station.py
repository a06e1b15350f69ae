"""The hardware station and the teleop diagram on it, end to end against the UR emulator.

Everything between the diagram and the wire is real: the station's systems, ur-rtde 1.6.5's
``RTDEControlInterface`` and ``RTDEReceiveInterface`` (RTDE, dashboard, script upload, the
control script's register protocol, the watchdog) and the Robotiq URCap socket. The emulator
(``mirage emulate-ur``, in a child process: ur-rtde's bindings hold the GIL while they block)
stands in for the controller; what it leaves untested is listed in docs/testing.md. Each
emulator listens on a loopback address of its own (127.x.y.z): ur-rtde fixes the robot's ports,
not its address, so nothing else on 127.0.0.1 can take them from a test.
"""

from __future__ import annotations

import faulthandler
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from polling import wait_until
from pydrake.systems.analysis import Simulator
from test_realtime import CanRunRealtime

from mirage_drake.core.errors import HardwareError
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.hardware.robotiq_link import opening_to_position
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.hardware import MakeHardwareStation
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

pytest.importorskip("rtde_control", reason="needs ur-rtde (pip install ur-rtde==1.6.5)")
from mirage_drake.hardware.emulator import UrEmulatorProcess  # noqa: E402

HAND_START = np.array([0.0, 1.2, 0.3])
# The watchdog's period is tested in test_ur_emulator; here a 2-core machine under load can stall
# a process for several 100 ms, which must not end a test about something else: the watchdog
# and the stale-state limit allow 0.5 s.
def _scenario(host: str, gripper: bool | str = True, condition: str = "baseline",
              rs485_port: int = 0):
    """The robot at ``host``; ``gripper``: True (the URCap socket), False (none) or
    "modbus" (Modbus RTU over TCP at ``rs485_port``)."""
    link = {True: "!RobotiqSocketLink {}", False: "!NoGripper {}",
            "modbus": f"!RobotiqModbusLink {{rs485_port: {rs485_port}}}"}[gripper]
    return LoadScenario(data=f"hardware: {{ur5e: {{robot_ip: '{host}', "
                        "watchdog_min_frequency: 2.0, max_state_age: 0.5}, "
                        f"gripper: {{link: {link}}}}}\n"
                        f"teleop: {{condition: {condition}}}")
Q0 = [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]  # The scenario's start pose.


@pytest.fixture
def robot(loopback_host):
    """An emulated UR5e + 2F-85 on the standard ports of a loopback address of its own
    (``robot.host``)."""
    # ur-rtde's control constructor waits without a timeout: a hang must fail the run, loudly.
    faulthandler.dump_traceback_later(240, exit=True)
    emulator = UrEmulatorProcess(host=loopback_host, initial_q=Q0,
                                 protective_stop_unlock_delay=0.0,
                                 gripper_activation_time=0.05, rs485_port=0).start()
    try:
        yield emulator
    finally:
        emulator.stop()
        faulthandler.cancel_dump_traceback_later()


class HardwareRig:
    """The teleop diagram on the hardware station, run in real time (the emulator is live)."""

    def __init__(self, robot, script, gripper=False, condition="baseline", rs485_port=0):
        self.scenario = _scenario(robot.host, gripper, condition, rs485_port)
        self.station = MakeHardwareStation(self.scenario)
        self.diagram = MakeTeleopDiagram(self.scenario, source=ScriptedOperatorSource(script),
                                         station=self.station)
        self.driver = self.station.GetSubsystemByName("ur5e_driver")
        self.simulator = Simulator(self.diagram)
        self.simulator.set_target_realtime_rate(1.0)
        self.context = self.simulator.get_mutable_context()
        self.driver_context = self.driver.GetMyMutableContextFromRoot(self.context)
        self.simulator.Initialize()

    def status(self):
        return self.driver.GetStatus(self.driver_context)

    def advance_by(self, seconds):
        self.simulator.AdvanceTo(self.context.get_time() + seconds)

    def advance_until(self, predicate, timeout: float = 2.0) -> bool:
        """Advances one driver tick (2 ms) at a time until ``predicate()`` holds, for at most
        ``timeout`` s of wall time. The driver's settling is wall time, and a simulator that fell
        behind real time (a stalled process) catches up without sleeping: advancing sim time by
        the settle period does not mean that much wall time passed."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.advance_by(0.002)
        return True

    def close(self):
        self.driver.Stop()
        if self.station.HasSubsystemNamed("gripper_driver"):
            self.station.GetSubsystemByName("gripper_driver").Close()


def _forward(hand_at):
    """Clutch held from 0.1 s; the hand moves 10 cm forward (robot +y: 3 cm) over ``hand_at``."""
    t0, t1 = hand_at

    def script(t):
        s = float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))
        return OperatorInput(controller_position=HAND_START + [0, 0, 0.1 * s], grip=t > 0.1)
    return script


def _flange(q):
    return ur5e_forward_kinematics(np.asarray(q))[:3, 3]


def _readme_ports() -> dict[str, dict[str, str]]:
    """The port table (docs/python.md): {port: {column: cell}} for the three diagrams'
    columns."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "python.md").read_text()
    section = page[page.index("## Ports: the two stations and the teleop diagram"):]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    table = {}
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        port = cells[0].strip("`")
        assert port not in table, f"{port} is listed twice in the port table"
        table[port] = {"direction": cells[1], "simulated station": cells[2],
                       "hardware station": cells[3], "teleop diagram": cells[4]}
    return table


def _assert_ports_as_the_readme_lists(system, column: str, on_hardware=False) -> None:
    """Each port of ``system`` is in the port table (docs/python.md) with ✓ (or a condition)
    in ``column``, the direction right; each ✓ in that column is a port of ``system``."""
    table = _readme_ports()
    ports = {system.get_input_port(i).get_name(): "in" for i in range(system.num_input_ports())}
    ports |= {system.get_output_port(i).get_name(): "out"
              for i in range(system.num_output_ports())}
    for port, direction in ports.items():
        assert port in table, f"{column} port {port} is missing from docs/python.md's table"
        assert table[port]["direction"] == direction, port
        assert table[port][column] != "—", f"the port table says the {column} has no {port}"
    for port, cells in table.items():
        if cells[column] == "✓" or (on_hardware and cells[column] == "on the hardware station"):
            assert port in ports, f"the port table lists {port} for the {column}; it has none"


def test_hardware_station_exports_the_simulated_ports_and_streams_from_the_measured_pose(
        robot, station):
    rig = HardwareRig(robot, _forward((0.3, 1.3)), gripper=True)
    try:
        names = {"inputs": set(), "outputs": set()}
        for system, key in ((rig.station, "hw"), (station, "sim")):
            ins = {system.get_input_port(i).get_name() for i in range(system.num_input_ports())}
            outs = {system.get_output_port(i).get_name()
                    for i in range(system.num_output_ports())}
            names["inputs"].add((key, frozenset(ins)))
            names["outputs"].add((key, frozenset(outs)))
        hw_in, sim_in = (dict(names["inputs"])[k] for k in ("hw", "sim"))
        hw_out, sim_out = (dict(names["outputs"])[k] for k in ("hw", "sim"))
        assert sim_in <= hw_in and hw_in - sim_in == {"ur5e.hold"}
        # No camera configured: no camera.rgb_image; the driver adds its status.
        assert sim_out - hw_out == {"camera.rgb_image"}
        assert hw_out - sim_out == {"ur5e.status", "ur5e.halted"}
        _assert_ports_as_the_readme_lists(rig.station, "hardware station")
        _assert_ports_as_the_readme_lists(rig.diagram, "teleop diagram", on_hardware=True)
        _assert_ports_as_the_readme_lists(station, "simulated station")

        # Initialized, nothing sent yet; the first tick sets the watchdog, and nothing moves
        # until the control script is ready again (SCRIPT_SETTLE_S of wall time); the first
        # target is the measured pose.
        assert rig.status().mode == "waiting" and rig.status().commands_sent == 0
        rig.advance_by(0.001)
        assert rig.status().mode == "streaming", rig.status().message
        assert rig.status().commands_sent == 0
        assert "watchdog set to 2 Hz" in robot.events
        assert rig.advance_until(lambda: rig.status().commands_sent >= 1), rig.status()
        # The emulator is another process: give it a moment to read the command off the socket.
        assert wait_until(lambda: robot.get("commands_received") >= 1)
        np.testing.assert_allclose(robot.get("target_q"), Q0, atol=1e-9)
        rig.advance_by(3.0)
        status = rig.status()
        assert status.mode == "streaming", (status.message, robot.events)
        assert status.commands_sent >= 1400  # 500 Hz for 3 s, in real time.
        assert wait_until(lambda: robot.get("commands_received") >= status.commands_sent - 5)
        moved = _flange(robot.actual_q) - _flange(Q0)
        np.testing.assert_allclose(moved, [0, 0.03, 0], atol=3e-3)
        measured = rig.diagram.GetOutputPort("ur5e.position_measured").Eval(rig.context)
        np.testing.assert_allclose(measured, robot.actual_q, atol=2e-3)
        # The gripper went through the URCap socket: the mode switcher holds it open.
        gripper = robot.get("gripper_state")
        assert gripper["ACT"] == 1
        opening = rig.diagram.GetOutputPort("gripper.position_measured").Eval(rig.context)[0]
        assert abs(opening - gripper["opening_m"]) < 0.002
        assert opening > 0.08  # Held open, as commanded.
    finally:
        rig.close()


def test_a_dropped_connection_stops_the_station_and_says_so(robot):
    rig = HardwareRig(robot, _forward((0.3, 3.0)))
    try:
        rig.advance_by(0.8)
        assert rig.status().mode == "streaming"
        robot.call("drop_connections", ["rtde"])
        rig.advance_by(0.5)  # No exception: the driver reports it.
        status = rig.status()
        assert status.mode == "fault"
        assert "connection" in status.message or "stale" in status.message or \
            "refused" in status.message, status.message
        assert rig.diagram.GetOutputPort("ur5e.status").Eval(rig.context).mode == "fault"
        sent = status.commands_sent
        rig.advance_by(1.5)
        assert rig.status().commands_sent == sent  # Nothing more is sent until re-armed.
        rig.driver.Rearm(rig.driver_context)  # The controller is still there: reconnects.
        rig.advance_by(0.5)
        assert rig.status().mode == "streaming", (rig.status().message, robot.events)
    finally:
        rig.close()


@pytest.mark.parametrize("condition", ["baseline", "va"])  # va: the admittance pauses too.
def test_after_an_emergency_stop_nothing_moves_until_rearmed_and_then_no_jump(robot, condition):
    rig = HardwareRig(robot, _forward((0.3, 2.5)), condition=condition)
    try:
        rig.advance_by(1.0)
        robot.call("trigger_emergency_stop", True)
        rig.advance_by(0.3)
        assert rig.status().mode == "fault" and "emergency" in rig.status().message
        q_stopped = robot.actual_q
        rig.advance_by(2.0)  # The operator's hand goes on moving: the arm must not.
        np.testing.assert_allclose(robot.actual_q, q_stopped, atol=1e-9)
        with pytest.raises(HardwareError, match="emergency"):
            rig.driver.Rearm(rig.driver_context)  # Still pressed.
        robot.call("release_emergency_stop")
        rig.driver.Rearm(rig.driver_context)
        before = robot.get("commands_received")
        sent_before = rig.status().commands_sent
        rig.advance_by(0.004)
        assert rig.status().mode == "streaming", (rig.status().message, robot.events)
        # The script settles after the watchdog's set (SCRIPT_SETTLE_S of wall time).
        assert rig.advance_until(lambda: rig.status().commands_sent > sent_before), rig.status()
        sent = rig.status().commands_sent - sent_before
        # Re-armed, streaming restarts at the measured pose, not at the hand's target: each
        # target sent since is at most one speed-limited step (pi rad/s * 2 ms) further.
        # The emulator (another process, on a loaded machine) may take a moment to read the
        # targets off the socket.
        assert wait_until(lambda: robot.get("commands_received") >= before + sent)
        np.testing.assert_allclose(robot.get("target_q"), q_stopped,
                                   atol=sent * np.pi * 0.002)
        rig.advance_by(1.0)
        assert rig.status().mode == "streaming", rig.status().message
        # The target was re-anchored while the arm stood still: no catch-up toward where the
        # hand went meanwhile (robot +y, about 2 cm). With VA the admittance's pull toward the
        # nearest cube (down) starts again from zero, as after any halt: that motion is its own.
        moved = _flange(robot.actual_q) - _flange(q_stopped)
        assert moved[1] < 0.003, f"the arm caught up {moved[1] * 1e3:.1f} mm toward the hand"
        if condition == "baseline":
            step = np.abs(robot.actual_q - q_stopped).max()
            assert step < 0.02, f"the arm moved {step:.3f} rad after re-arming"
        assert rig.status().faults == ("emergency stop",)
    finally:
        rig.close()


def test_the_gripper_over_modbus_rtu_drives_the_same_port(robot):
    """link: !RobotiqModbusLink (the tool's RS-485 over TCP, as the RS485 URCap forwards it)."""
    rig = HardwareRig(robot, _forward((0.3, 1.0)), gripper="modbus",
                      rs485_port=robot.rs485_port)
    try:
        assert rig.station.HasSubsystemNamed("gripper_driver")
        rig.advance_by(0.5)
        assert rig.status().mode == "streaming", (rig.status().message, robot.events)
        gripper = robot.get("gripper_state")
        assert gripper["ACT"] == 1 and gripper["STA"] == 3  # Activated over Modbus.
        # The mode switcher's opening reached the gripper, and its measured opening came back.
        command = rig.diagram.GetSubsystemByName("station").GetInputPort(
            "gripper.command").Eval(rig.station.GetMyContextFromRoot(rig.context))[0]
        assert gripper["PRE"] == opening_to_position(command)
        assert wait_until(lambda: abs(robot.get("gripper_state")["opening_m"] - rig.diagram
                                       .GetOutputPort("gripper.position_measured")
                                       .Eval(rig.context)[0]) < 0.002)
    finally:
        rig.close()


def test_a_protective_stop_is_reported_and_needs_a_rearm(robot):
    rig = HardwareRig(robot, _forward((0.3, 1.0)))
    try:
        rig.advance_by(0.5)
        robot.call("trigger_protective_stop")
        rig.advance_by(0.3)
        assert rig.status().mode == "fault" and "protective" in rig.status().message
        assert robot.get("program_running") is False
        robot.call("unlock_protective_stop")
        rig.driver.Rearm(rig.driver_context)  # Re-uploads the control program.
        # Re-armed, the measured pose is already there for the diagram to re-anchor on.
        measured = rig.diagram.GetOutputPort("ur5e.position_measured").Eval(rig.context)
        np.testing.assert_allclose(measured, robot.actual_q, atol=1e-6)
        rig.advance_by(0.5)
        assert rig.status().mode == "streaming", rig.status().message
        assert robot.get("program_running") is True
    finally:
        rig.close()


def test_a_stale_operator_stream_stops_the_arm_and_holds_it(robot):
    scenario = _scenario(robot.host, gripper=False)
    station = MakeHardwareStation(scenario)
    diagram = MakeTeleopDiagram(scenario, source=ScriptedOperatorSource(_forward((0.3, 3.0))),
                                station=station)
    driver = station.GetSubsystemByName("ur5e_driver")
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()
    hold = diagram.GetSubsystemByName("station").GetInputPort("ur5e.hold")
    station_context = station.GetMyMutableContextFromRoot(context)
    hold.FixValue(station_context, [0.0])  # What NetworkOperatorSource's stale would say.
    try:
        simulator.Initialize()
        simulator.AdvanceTo(1.5)
        assert np.abs(robot.get("actual_qd")).max() > 1e-3, robot.events  # Moving with the hand.
        hold.FixValue(station_context, [1.0])  # The stream went stale.
        simulator.AdvanceTo(2.0)
        status = driver.GetStatus(driver.GetMyContextFromRoot(context))
        assert status.mode == "holding", (status.message, robot.events)
        assert wait_until(lambda: np.abs(robot.get("actual_qd")).max() < 1e-6), robot.events
        q_held = robot.actual_q
        simulator.AdvanceTo(2.5)
        np.testing.assert_allclose(robot.actual_q, q_held, atol=1e-6)
        assert robot.get("program_running") is True, robot.events  # The watchdog was kept fed.
        hold.FixValue(station_context, [0.0])  # The stream is back: streaming resumes.
        simulator.AdvanceTo(3.0)
        status = driver.GetStatus(driver.GetMyContextFromRoot(context))
        assert status.mode == "streaming", (status.message, robot.events)
    finally:
        driver.Stop()


def test_mirage_hardware_with_an_unreachable_robot_says_what_to_do():
    done = subprocess.run(
        [sys.executable, "-m", "mirage_drake.cli.main", "hardware", "--robot-ip", "127.0.0.2",
         "--no-gripper", "--duration", "1"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    error = _one_error_line(done.stderr)
    assert "UR5e RTDE handshake at 127.0.0.2:30004: cannot connect" in error
    assert "ping it" in error and "mirage emulate-ur" in error


# ------------------------------------------------------------------------------------------------
# Connection steps against a controller that accepts and then says nothing: each step ends
# within its timeout with one line naming it. The silent listeners and the emulators here take a
# loopback address of their own, as the ``robot`` fixture does.

def _one_error_line(stderr: str) -> str:
    """The single ``mirage: error:`` line; no traceback."""
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("mirage: error:")]
    assert len(errors) == 1, stderr
    return errors[0]


def _mirage_hardware(*argv, tmp_path, scenario="", interrupt_after=None, timeout=90.0):
    """Runs ``mirage hardware``; returns (exit code, stderr, seconds from its banner to its
    exit). ``interrupt_after``: SIGINT (Ctrl-C) that many seconds after the banner."""
    import signal

    settings = tmp_path / "scenario.yaml"
    settings.write_text(scenario or "{}\n")
    # A shell's background job ignores SIGINT, and a child inherits that (Python then installs
    # no KeyboardInterrupt): the child gets the default whatever runs these tests.
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "mirage_drake.cli.main", "hardware", *argv, "--duration", "1",
             "--scenario", str(settings)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    lines, banner_at = [], None
    try:
        deadline = time.monotonic() + timeout
        while banner_at is None and time.monotonic() < deadline:
            line = process.stderr.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("mirage hardware:"):
                banner_at = time.monotonic()
        assert banner_at is not None, "".join(lines)
        if interrupt_after is not None:
            time.sleep(interrupt_after)
            process.send_signal(signal.SIGINT)
        _, rest = process.communicate(timeout=max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        process.kill()
        _, rest = process.communicate()
        pytest.fail(f"mirage hardware {' '.join(argv)} still ran after {timeout} s:\n"
                    f"{''.join(lines)}{rest}")
    return process.returncode, "".join(lines) + rest, time.monotonic() - banner_at


def test_mirage_hardware_against_a_silent_rtde_port_ends_naming_the_handshake(
        silent_listener, tmp_path):
    """A listener on 30004 that accepts and never answers: one error line, in seconds."""
    host, _ = silent_listener(30004)
    code, stderr, seconds = _mirage_hardware("--robot-ip", host, "--no-gripper",
                                             tmp_path=tmp_path)
    assert code == 2
    error = _one_error_line(stderr)
    assert f"UR5e RTDE handshake at {host}:30004: no reply to the protocol-version request " \
           "within 3 s" in error  # hardware.ur5e.connect_timeout's default.
    assert "Check that this is the UR controller's address" in error
    assert seconds < 15.0  # 3 s, then the exit; a loaded machine is slow to exit.


def test_ctrl_c_while_connecting_exits_at_once_without_a_traceback(silent_listener, tmp_path):
    host, _ = silent_listener(30004)
    code, stderr, seconds = _mirage_hardware(
        "--robot-ip", host, "--no-gripper", tmp_path=tmp_path, interrupt_after=1.0,
        scenario="hardware: {ur5e: {connect_timeout: 60}}")
    assert code == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert f"stopped (Ctrl-C) while connecting to the UR5e at {host}" in stderr
    assert seconds < 10.0  # Ctrl-C at 1 s, not the 60 s timeout.


@pytest.fixture
def hang_guard():
    """ur-rtde in this process blocks without a timeout: a hang must fail the run, loudly."""
    faulthandler.dump_traceback_later(120, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def _private_emulator(host, **kwargs):
    """The emulated controller on the standard ports of a loopback address of its own."""
    return UrEmulatorProcess(host=host, initial_q=Q0, gripper_activation_time=0.05, **kwargs)


def test_a_silent_dashboard_is_named(silent_listener, hang_guard):
    """RTDE answers, the dashboard (29999) accepts and never greets: its step is named."""
    from mirage_drake.hardware.ur_connection import ConnectionStepError
    from mirage_drake.station.hardware import ConnectUr5e

    host, _ = silent_listener(29999)
    with _private_emulator(host, dashboard_port=0, gripper_port=0):
        scenario = LoadScenario(data=f"hardware: {{ur5e: {{robot_ip: '{host}', "
                                "connect_timeout: 1.0}}")
        start = time.monotonic()
        with pytest.raises(ConnectionStepError) as error:
            ConnectUr5e(scenario)
        assert time.monotonic() - start < 5.0
    assert (error.value.step, error.value.address) == ("UR5e dashboard server", f"{host}:29999")
    assert "no greeting within 1 s" in str(error.value) and "remote control" in str(error.value)


def test_a_script_port_that_never_runs_the_program_is_named(silent_listener, hang_guard):
    """Everything answers but the uploaded program never starts (a silent 30003): ur-rtde's
    5 s wait ends in the script-upload step."""
    from mirage_drake.hardware.ur_connection import ConnectionStepError
    from mirage_drake.station.hardware import ConnectUr5e

    host, _ = silent_listener(30003)
    with _private_emulator(host, script_ports=(30001, 30002, 0), gripper_port=0) as emulator:
        scenario = LoadScenario(data=f"hardware: {{ur5e: {{robot_ip: '{host}'}}}}")
        start = time.monotonic()
        with pytest.raises(ConnectionStepError) as error:
            ConnectUr5e(scenario)
        assert time.monotonic() - start < 20.0
        assert error.value.step == "UR5e script upload", error.value
        assert error.value.address == f"{host}:30003"
        assert "did not start within 5 s" in str(error.value)
        assert "brakes released" in str(error.value)
        assert not emulator.get("program_running")


def test_interrupt_after_ends_a_ur_rtde_call_blocked_on_a_silent_peer(silent_listener,
                                                                       hang_guard):
    """The backstop behind the checks: ur-rtde's handshake, blocked for good (holding the GIL),
    is interrupted once the time is up."""
    import rtde_receive

    from mirage_drake.hardware.ur_connection import InterruptAfter

    host, _ = silent_listener(30004)
    start = time.monotonic()
    with InterruptAfter(0.5) as fired, pytest.raises(RuntimeError):
        rtde_receive.RTDEReceiveInterface(host)
    assert fired() and 0.4 < time.monotonic() - start < 5.0


def test_mirage_hardware_with_a_silent_gripper_socket_names_it_and_stops_the_arm(
        silent_listener, tmp_path):
    """The arm connects (its program uploaded), the gripper's port accepts and never answers:
    one error line naming the gripper step, and the arm's program is stopped again."""
    host, (port,) = silent_listener(0)
    with _private_emulator(host, gripper_port=None) as emulator:
        code, stderr, seconds = _mirage_hardware(
            "--robot-ip", host, "--gripper-port", str(port), tmp_path=tmp_path,
            scenario="hardware: {gripper: {reply_timeout: 0.5}}")
        assert code == 2
        error = _one_error_line(stderr)
        assert f"Robotiq gripper connection (URCap socket) at {host}:{port}:" in error
        assert "no complete reply to 'GET OBJ' within 0.5 s" in error
        assert "Robotiq URCap" in error and f"port {port}" in error
        assert seconds < 20.0
        assert "program rtde_control started" in emulator.events
        assert wait_until(lambda: emulator.get("program_running") is False), emulator.events


def test_a_replayed_session_drives_the_emulated_robot_from_the_cli(robot, tmp_path):
    """mirage hardware --source replay: a recorded operator drives the arm; the CLI ends
    cleanly after --duration, stopping the arm and its program."""
    from dataclasses import replace

    from mirage_drake.recording.encoding import encode_operator_input
    from mirage_drake.recording.mcap import RecordingWriter
    from mirage_drake.recording.schemas import OPERATOR_INPUT_SCHEMA

    log = tmp_path / "hand.mcap"
    script = _forward((0.3, 1.3))
    with RecordingWriter(str(log), metadata={"condition": "baseline"}) as writer:
        for k in range(int(2.5 * 90)):
            t = k / 90
            writer.write("/operator/input", t, encode_operator_input(replace(script(t), time=t)),
                         schema=OPERATOR_INPUT_SCHEMA)
    relaxed = tmp_path / "relaxed_watchdog.yaml"
    relaxed.write_text("hardware: {ur5e: {watchdog_min_frequency: 2.0, max_state_age: 0.5}}\n")
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "mirage_drake.cli.main", "hardware", "--robot-ip", robot.host,
         "--no-gripper", "--source", "replay", "--replay", str(log), "--duration", "3",
         "--scenario", str(relaxed)],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr[-2000:]
    assert time.monotonic() - start >= 3.0  # Real time.
    assert "arm streaming" in done.stderr
    # The loop's thread under SCHED_FIFO 80 (the default) where this user may, else the line
    # that says how to allow it.
    assert ("the 500 Hz loop: real-time priority SCHED_FIFO 80" if CanRunRealtime() else
            "the 500 Hz loop: normal priority: SCHED_FIFO 80 was refused") in done.stderr
    # The status line (one a wall-clock second without a terminal): clutch, mode, TCP, IK,
    # arm. Which moment of the replay the last line catches depends on the machine's load (the
    # clutch is held from 0.1 s to the replay's end at 2.5 s): some line shows it held.
    status = [line for line in done.stderr.splitlines() if line.startswith("t ")]
    assert status and all(f in status[-1] for f in ("direct", "TCP (", "IK ok", "input age",
                                                      "RTF", "arm streaming")), status
    assert any("clutch on" in line for line in status), status
    np.testing.assert_allclose(_flange(robot.actual_q) - _flange(Q0), [0, 0.03, 0], atol=4e-3)
    assert wait_until(lambda: robot.get("program_running") is False)  # stopScript at the end.


def test_a_configured_camera_feeds_camera_rgb_image_and_mmipn_needs_one(robot, tmp_path):
    import cv2

    from mirage_drake.core.errors import ScenarioError

    video = tmp_path / "view.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    for k in range(30):  # A red frame with a moving white square (OpenCV frames are BGR).
        frame = np.zeros((240, 320, 3), np.uint8)
        frame[:, :, 2] = 200
        frame[100:140, 10 * k % 280:10 * k % 280 + 40] = 255
        writer.write(frame)
    writer.release()
    scenario = LoadScenario(data=f"hardware: {{camera: '{video}', "
                            "gripper: {link: !NoGripper {}}, "
                            f"ur5e: {{robot_ip: '{robot.host}'}}}}")
    station = MakeHardwareStation(scenario)
    try:
        simulator = Simulator(station)
        context = simulator.get_mutable_context()
        station.GetInputPort("ur5e.position").FixValue(context, Q0)
        station.GetInputPort("gripper.command").FixValue(context, [0.085])
        simulator.Initialize()
        deadline = time.monotonic() + 10
        image = station.GetOutputPort("camera.rgb_image").Eval(context).data
        while image.max() == 0 and time.monotonic() < deadline:
            simulator.AdvanceTo(context.get_time() + 0.1)
            image = station.GetOutputPort("camera.rgb_image").Eval(context).data
        assert image.shape == (160, 160, 3)
        red = image[:, :, 0].astype(int) - image[:, :, 2]
        assert np.median(red) > 150  # Converted to RGB, resized to the scenario's camera.
    finally:
        station.GetSubsystemByName("ur5e_driver").Stop()
        station.GetSubsystemByName("camera").Close()

    no_camera = _scenario(robot.host, gripper=False)
    no_camera.teleop.condition = "mmipn"
    station = MakeHardwareStation(no_camera)
    try:
        with pytest.raises(ScenarioError, match="hardware.camera"):
            MakeTeleopDiagram(no_camera, source=ScriptedOperatorSource(_forward((0.3, 1.0))),
                              station=station)
    finally:
        station.GetSubsystemByName("ur5e_driver").Stop()


def test_a_fault_during_a_supervised_grasp_ends_it_and_rearming_does_not_resume_it(robot):
    def script(t):  # Hand still, clutch off; the grasp button at 0.5 s: a vertical descent.
        return OperatorInput(controller_position=HAND_START, button_a=0.5 < t < 0.7)

    rig = HardwareRig(robot, script)
    try:
        rig.advance_by(1.5)
        supervised = rig.diagram.GetOutputPort("supervised")
        assert supervised.Eval(rig.context)[0] == 1.0  # Descending.
        robot.call("trigger_protective_stop")
        rig.advance_by(0.3)
        assert rig.status().mode == "fault"
        assert supervised.Eval(rig.context)[0] == 0.0  # The grasp ended where it was.
        q_stopped = robot.actual_q
        rig.advance_by(1.5)  # The descent would have gone on meanwhile.
        robot.call("unlock_protective_stop")
        rig.driver.Rearm(rig.driver_context)
        rig.advance_by(1.0)
        assert rig.status().mode == "streaming", rig.status().message
        assert supervised.Eval(rig.context)[0] == 0.0
        step = np.abs(robot.actual_q - q_stopped).max()
        assert step < 0.02, f"the arm moved {step:.3f} rad after re-arming"
    finally:
        rig.close()

