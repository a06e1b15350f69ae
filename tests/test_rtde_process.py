# ruff: noqa: F811 - the ``robot`` fixture is test_hardware_station's, imported by name.
"""ur-rtde in a child process (``hardware/rtde_process.py``): its death is a fault, never ours.

Against the UR emulator through the real ur-rtde 1.6.5 client, as in test_hardware_station
(whose tests all go through the child process, the default). Here the child is killed (SIGKILL,
or SIGSEGV as ur-rtde's own crash would end it) or frozen (SIGSTOP) while the station streams.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from polling import wait_until

pytest.importorskip("rtde_control", reason="needs ur-rtde (pip install ur-rtde==1.6.5)")
from test_hardware_station import Q0, HardwareRig, _forward, _scenario, robot  # noqa: E402, F401
from test_realtime import CanRunRealtime  # noqa: E402

from mirage_drake.hardware.rtde_process import (  # noqa: E402
    STREAM_REPLY_TIMEOUT,
    ChildControl,
    RtdeProcessError,
)
from mirage_drake.station.hardware import ConnectUr5e, MakeHardwareStation  # noqa: E402


class EmulatorRecord:
    """Samples, from the emulator's side, every servoJ target it holds (``target_q``) and how
    many it received, in a thread, until ``stop()``."""

    def __init__(self, robot):
        self._robot, self.samples = robot, []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._done.is_set():
            received = self._robot.get("commands_received")
            self.samples.append((received, np.array(self._robot.get("target_q"))))
            time.sleep(0.002)

    def stop(self):
        self._done.set()
        self._thread.join()


def _child_pid(rig) -> int:
    control = rig.driver._control
    assert isinstance(control, ChildControl)
    return control.process.pid


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGSEGV])
def test_the_ur_rtde_process_dying_mid_stream_is_a_fault_naming_it(robot, signum):
    """The child dies while the station streams: a fault naming its signal, this process goes
    on, nothing non-finite or jumping reached the robot, Stop() returns at once, and a re-arm
    starts a fresh child that streams again."""
    rig = HardwareRig(robot, _forward((0.3, 3.0)))
    record = EmulatorRecord(robot)
    pid = _child_pid(rig)

    def kill_once_streaming():  # Mid-stream: while the simulator ticks in this thread's peer.
        if wait_until(lambda: robot.get("commands_received") >= 300, timeout=60):
            os.kill(pid, signum)
    killer = threading.Thread(target=kill_once_streaming, daemon=True)
    killer.start()
    try:
        for _ in range(600):  # 60 s at most; a loaded machine ticks late, never early.
            rig.advance_by(0.1)
            if rig.status().mode == "fault":
                break
        killer.join()
        status = rig.status()
        assert status.mode == "fault", status.message
        name = signal.Signals(signum).name
        assert f"lost the connection to the robot: the ur-rtde process died ({name})" in \
            status.message, status.message
        sent = status.commands_sent
        rig.advance_by(0.5)
        assert rig.status().commands_sent == sent  # Nothing more is sent until re-armed.
        # Its link gone, the robot's watchdog stops the control program (it never hangs).
        assert wait_until(lambda: robot.get("program_running") is False, timeout=10), \
            robot.events
        received = robot.get("commands_received")
        assert wait_until(lambda: len(record.samples) > 2 and
                          record.samples[-1][0] == received)
        record.stop()
        targets = np.array([q for _, q in record.samples])
        assert np.all(np.isfinite(targets))
        # Between two samples (2 ms apart, or later on a loaded machine) the driver's steps
        # are each at most 180 deg/s x 2 ms; the teleop moves far slower: no jump anywhere.
        steps = np.abs(np.diff(targets, axis=0)).max(axis=1)
        assert steps.max() < 0.02, f"a jump of {steps.max():.4f} rad reached the robot"
        assert np.abs(targets[-1] - Q0).max() < 0.2  # Near the start: the 3 cm path.

        # Re-armed: a fresh child, a new session, streaming again from the measured pose.
        rig.driver.Rearm(rig.driver_context)
        assert _child_pid(rig) != pid
        rig.advance_by(0.5)
        assert rig.status().mode == "streaming", (rig.status().message, robot.events)
        assert rig.status().faults[-1].endswith(f"died ({name})")
    finally:
        record.stop()
        start = time.monotonic()
        rig.close()
        assert time.monotonic() - start < 5.0  # Stop() never waits on a dead or live child.


def test_a_frozen_ur_rtde_process_is_given_up_on_within_the_reply_timeout(robot):
    """A child that stops answering (SIGSTOP: ur-rtde blocked for good) is killed after
    STREAM_REPLY_TIMEOUT; the station faults naming it; Stop() returns at once."""
    rig = HardwareRig(robot, _forward((0.3, 3.0)))
    try:
        rig.advance_by(0.3)
        assert rig.status().mode == "streaming", rig.status().message
        os.kill(_child_pid(rig), signal.SIGSTOP)
        start = time.monotonic()
        rig.advance_by(0.01)
        waited = time.monotonic() - start
        status = rig.status()
        assert status.mode == "fault", status.message
        # The reply waited on: read_state's, or the pipelined servoJ's before it.
        assert re.search(f"gave no reply to (read_state|servoJ) within "
                         f"{STREAM_REPLY_TIMEOUT:g} s", status.message), status.message
        assert STREAM_REPLY_TIMEOUT <= waited < STREAM_REPLY_TIMEOUT + 10.0
    finally:
        start = time.monotonic()
        rig.close()
        assert time.monotonic() - start < 5.0


@pytest.mark.skipif(not CanRunRealtime(), reason="this user may not set SCHED_FIFO")
def test_the_child_runs_at_the_scenario_s_realtime_priority(robot):
    """teleop.realtime_priority: the child (and the threads ur-rtde starts in it) under
    SCHED_FIFO at that priority; 0: normal priority."""
    for priority, policy in ((80, os.SCHED_FIFO), (0, os.SCHED_OTHER)):
        scenario = _scenario(robot.host, gripper=False)
        scenario.teleop.realtime_priority = priority
        control, receive = ConnectUr5e(scenario)
        try:
            pid = control.process.pid
            threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
            assert len(threads) > 1  # ur-rtde's own threads, started after the request.
            for tid in threads:
                assert os.sched_getscheduler(tid) == policy, (priority, tid)
                assert os.sched_getparam(tid).sched_priority == priority
        finally:
            control.stopScript()
            control.process.Close()


def test_every_call_on_a_dead_process_raises_at_once_and_names_its_death(robot):
    scenario = _scenario(robot.host, gripper=False)
    control, receive = ConnectUr5e(scenario)
    try:
        connected, q, qd, bits, stamp = receive.read_state()
        assert connected and len(q) == 6 and len(qd) == 6 and stamp >= 0
        assert control.servo_j_checked(Q0, 0.0, 0.0, 0.002, 0.1, 300.0) == (True, True)
        os.kill(control.process.pid, signal.SIGSEGV)
        for call in (receive.read_state, receive.isConnected, control.isConnected,
                     control.servoStop, control.stopScript, control.disconnect):
            with pytest.raises(RtdeProcessError, match=r"the ur-rtde process died \(SIGSEGV\)"):
                call()
    finally:
        control.process.Close()


def test_the_in_process_path_is_still_selectable(robot):
    """hardware.ur5e.rtde_process: in_process: ur-rtde's own interfaces, streaming."""
    import rtde_control

    scenario = _scenario(robot.host, gripper=False)
    scenario.hardware.ur5e.rtde_process = "in_process"
    station = MakeHardwareStation(scenario)
    driver = station.GetSubsystemByName("ur5e_driver")
    assert isinstance(driver._control, rtde_control.RTDEControlInterface)
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(station)
    simulator.set_target_realtime_rate(1.0)  # As mirage hardware runs it (the driver's clock).
    context = simulator.get_mutable_context()
    station.GetInputPort("ur5e.position").FixValue(context, Q0)
    station.GetInputPort("gripper.command").FixValue(context, [0.085])
    try:
        simulator.Initialize()
        driver_context = driver.GetMyContextFromRoot(context)
        # Streaming: 50 commands, at 500 Hz once the script has settled (wall time). A stalled
        # process catches up in sim time without sleeping, so wait on the count, not on 0.1 s.
        deadline = time.monotonic() + 5.0
        while (driver.GetStatus(driver_context).commands_sent < 50
               and time.monotonic() < deadline):
            simulator.AdvanceTo(context.get_time() + 0.01)
        status = driver.GetStatus(driver_context)
        assert status.mode == "streaming" and status.commands_sent >= 50, status.message
    finally:
        driver.Stop()


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(p) for p in text]
    return found


def test_mirage_hardware_reports_a_dead_ur_rtde_process_and_exits_cleanly(robot, tmp_path):
    """The CLI's ur-rtde child segfaults while streaming: one fault line naming SIGSEGV, exit
    1 at --duration, no traceback."""
    relaxed = tmp_path / "relaxed_watchdog.yaml"
    relaxed.write_text("hardware: {ur5e: {watchdog_min_frequency: 2.0, max_state_age: 0.5}}\n")
    process = subprocess.Popen(
        [sys.executable, "-m", "mirage_drake.cli.main", "hardware", "--robot-ip", robot.host,
         "--no-gripper", "--source", "replay", "--replay", str(_still_hand(tmp_path)),
         "--duration", "3", "--scenario", str(relaxed)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in process.stderr:
            lines.append(line)
            if "arm streaming" in line:
                break
        assert any("arm streaming" in line for line in lines), "".join(lines)
        (child,) = [p for p in _children(process.pid) if b"rtde_process" in
                    Path(f"/proc/{p}/cmdline").read_bytes()]
        os.kill(child, signal.SIGSEGV)
        _, rest = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    stderr = "".join(lines) + rest
    assert process.returncode == 1, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    assert "arm fault: fault: lost the connection to the robot: the ur-rtde process died " \
           "(SIGSEGV)" in stderr, stderr[-2000:]
    assert "type r + Enter to re-arm" in stderr


def _still_hand(tmp_path) -> Path:
    """A recorded operator: the hand still, clutch off (a replay for ``mirage hardware``)."""
    from mirage_drake.core.operator_input import OperatorInput
    from mirage_drake.recording.encoding import encode_operator_input
    from mirage_drake.recording.mcap import RecordingWriter
    from mirage_drake.recording.schemas import OPERATOR_INPUT_SCHEMA

    log = tmp_path / "hand.mcap"
    with RecordingWriter(str(log), metadata={"condition": "baseline"}) as writer:
        for k in range(4 * 90):
            t = k / 90
            writer.write("/operator/input", t, encode_operator_input(OperatorInput(
                controller_position=np.array([0.0, 1.2, 0.3]), time=t)),
                schema=OPERATOR_INPUT_SCHEMA)
    return log



def test_a_pipelined_servo_j_reports_a_refusal_with_the_next_target(robot):
    """servo_j_checked answers with the previous target's reply: a stopped program's refusal
    shows one call later; a command in between (servoStop) drops a stale one."""
    control, receive = ConnectUr5e(_scenario(robot.host, gripper=False))
    try:
        assert control.pipelined
        servo = (Q0, 0.0, 0.0, 0.002, 0.1, 300.0)
        assert control.servo_j_checked(*servo) == (True, True)
        assert control.servo_j_checked(*servo) == (True, True)
        robot.call("trigger_protective_stop")  # The program stops: servoJ is refused.
        assert wait_until(lambda: not control.isProgramRunning())
        control.servo_j_checked(*servo)  # Refused; answered with the one before.
        assert control.servo_j_checked(*servo) == (True, False)
        control.servo_j_checked(*servo)
        control.servoStop()  # The refusal before it no longer counts.
        assert control.servo_j_checked(*servo) == (True, True)
        assert control.servo_j_checked(*servo) == (True, False)  # The cause is still there.
    finally:
        control.process.Close()
