"""Ctrl-C ends each long-running command cleanly: once, at its next safe point (status 0 or
130, what it kept said); twice, at once (status 130). Never a traceback.

Each command runs in a process group of its own; the test waits for the text that says it is
running, then sends SIGINT to the group, as a terminal does when a user presses Ctrl-C (twice:
50 ms apart, a user pressing again while it stops). Workers of a pool get it too.

The limits are what a clean stop meets with a wide margin on a loaded machine (a few seconds
of work). A command still running past its limit is asked where its threads are (SIGUSR1,
``faulthandler``) and the answer is in the failure's message.
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from mirage_command import RUNNING_LINE_TIMEOUT_S, Command, wait_for

STOP_AFTER_ONE_PRESS_S = 45  # The clean stop: a few seconds of work, on a loaded machine.
STOP_AFTER_TWO_PRESSES_S = 15  # Exiting at once: the interpreter's own exit.


def _interrupt(arguments, running_text, presses) -> tuple[int, str]:
    command = Command(arguments)
    try:
        command.wait_for_text(running_text)
        command.interrupt(presses)
        returncode = command.wait(STOP_AFTER_ONE_PRESS_S if presses == 1
                                  else STOP_AFTER_TWO_PRESSES_S)
    finally:
        command.close()
    output = command.output
    assert "Traceback" not in output, output
    if presses == 1:
        assert returncode in (0, 130), output
    else:  # At once: 130, or the default SIGINT death if the interpreter was already
        # finishing (it restores the default handler last; a shell shows both as 130); or
        # the first press's clean stop had ended before the second came.
        assert (returncode in (130, -signal.SIGINT)
                or returncode in (0, 130) and "exiting now" not in output), output
    return returncode, output


COMMANDS = [
    (["view"], "Meshcat:"),
    (["teleop", "--duration", "600"], "Meshcat:"),
    (["sim", "--blocks", "3", "--record", "{tmp}/run.mcap"], "trial 1"),
    (["study", "--participants", "3", "--blocks", "1", "--workers", "2", "--out", "{tmp}"],
     "study runs"),
]


@pytest.mark.parametrize("presses", [1, 2], ids=["once", "twice"])
@pytest.mark.parametrize("arguments, running_text", COMMANDS,
                         ids=["view", "teleop", "sim", "study"])
def test_ctrl_c_stops_a_command_cleanly(arguments, running_text, presses, tmp_path):
    returncode, output = _interrupt([a.format(tmp=tmp_path) for a in arguments], running_text,
                                    presses)
    if arguments[0] == "study" and presses == 1:  # Says what it kept and how to go on.
        assert returncode == 130 and "the finished runs are kept" in output, output
    if arguments[0] == "sim" and presses == 1:  # The recording so far, closed and whole.
        from mirage_drake.recording.mcap import read_recording

        assert returncode == 130 and "complete in" in output, output
        assert not read_recording(tmp_path / "run.mcap").truncated


@pytest.mark.parametrize("presses", [1, 2], ids=["once", "twice"])
def test_ctrl_c_stops_the_emulator_cleanly(loopback_host, presses):
    _interrupt(["emulate-ur", "--host", loopback_host], "Ctrl-C to stop", presses)


def test_ctrl_c_while_a_study_starts_its_workers(tmp_path):
    """A Ctrl-C in the first moments of a study, while its workers are still importing
    Python: it reaches the parent alone (the workers start with SIGINT ignored), which says
    the finished runs are kept and exits 130; no worker prints a traceback."""
    command = Command(["study", "--participants", "1", "--blocks", "1", "--workers", "2",
                       "--out", str(tmp_path / "study")])
    try:
        command.wait_for_text("mirage study:")  # Printed just before the pool starts.
        workers: set[int] = set()

        def two_workers_spawned() -> bool:
            workers.update(_pool_workers(command.process.pid))
            return len(workers) >= 2 or command.process.poll() is not None

        assert wait_for(two_workers_spawned, RUNNING_LINE_TIMEOUT_S) and len(workers) == 2
        command.interrupt(1)  # The workers are seconds from their first instruction of a run.
        returncode = command.wait(STOP_AFTER_ONE_PRESS_S)
    finally:
        command.close()
    assert returncode == 130, command.output
    assert "the finished runs are kept" in command.output, command.output
    assert "Traceback" not in command.output and "BrokenProcessPool" not in command.output
    assert wait_for(lambda: not any(_alive(pid) for pid in workers), 60), "workers outlived it"


@pytest.fixture
def ur5e(loopback_host):
    """An emulated UR5e on the standard ports of a loopback address of its own (no gripper),
    in a process of its own, to be asked afterwards what it saw."""
    from mirage_drake.hardware.emulator import UrEmulatorProcess
    from mirage_drake.models.ur5e import UR5E_HOME_POSITIONS

    emulator = UrEmulatorProcess(host=loopback_host, initial_q=UR5E_HOME_POSITIONS,
                                 protective_stop_unlock_delay=0.0, gripper_port=None,
                                 rs485_port=None).start()
    try:
        yield emulator
    finally:
        emulator.stop()


def test_two_ctrl_c_on_hardware_stop_the_arm_before_the_exit(ur5e, tmp_path):
    """mirage hardware against the UR emulator: the second Ctrl-C exits at once, but only
    after the controller was told to stop its program (the dashboard's stop, on a connection
    of its own, whatever the main thread is doing)."""
    command, returncode = _hardware_interrupted(ur5e, tmp_path, presses=2)
    assert returncode in (130, -signal.SIGINT), command.output
    assert "stop" in [line.lower() for line in ur5e.get("dashboard_commands")], ur5e.events
    assert "the arm's program stopped" in command.output, command.output
    assert ur5e.get("program_running") is False


def test_one_ctrl_c_on_hardware_stops_the_arm_and_its_program(ur5e, tmp_path):
    """One Ctrl-C: the session's own stop (servoStop, then stopScript) before it exits 0,
    not the RTDE watchdog noticing that the stream ended."""
    command, returncode = _hardware_interrupted(ur5e, tmp_path, presses=1)
    assert returncode == 0, command.output
    stops = [e for e in ur5e.events if e.startswith("program stopped")]
    assert stops == ["program stopped by stopScript"], (ur5e.events, command.output)


def _hardware_interrupted(ur5e, tmp_path, presses):
    """``mirage hardware`` streaming to ``ur5e``, then ``presses`` Ctrl-C: the command and
    its exit status."""
    # A watchdog that a loaded machine cannot trip between the last target and the stop.
    relaxed = tmp_path / "relaxed_watchdog.yaml"
    relaxed.write_text("hardware: {ur5e: {watchdog_min_frequency: 2.0, max_state_age: 0.5}}\n")
    command = Command(["hardware", "--robot-ip", ur5e.host, "--no-gripper", "--scenario",
                       str(relaxed)])
    try:
        command.wait_for_text("arm streaming")
        command.interrupt(presses)
        returncode = command.wait(STOP_AFTER_ONE_PRESS_S if presses == 1
                                  else STOP_AFTER_TWO_PRESSES_S)
    finally:
        command.close()
    assert "Traceback" not in command.output, command.output
    return command, returncode


@pytest.mark.parametrize("command_name, ran", [("sim", "trial 1"), ("demo", "grasp:")])
def test_a_run_waits_for_a_browser_and_keeps_the_final_scene(command_name, ran, tmp_path):
    """`mirage sim --meshcat --wait` and `mirage demo --meshcat --wait` start their run only
    once a client has the Meshcat page open, and after the run keep running (the scene stays)
    until Ctrl-C, then exit 0."""
    import re

    from websockets.sync.client import connect

    command = Command([command_name, "--meshcat", "--wait", "--scenario",
                       str(_one_cube_scenario(tmp_path))])
    try:
        command.wait_for_text("waiting for a browser")
        assert ran not in command.output  # Nothing ran before a browser came.
        url = re.search(r"Meshcat: (http://\S+)", command.output).group(1)
        with connect(url.replace("http://", "ws://"), open_timeout=60):
            command.wait_for_text("stays in Meshcat")
        assert ran in command.output and command.process.poll() is None  # Still there.
        command.interrupt(1)
        assert command.wait(STOP_AFTER_ONE_PRESS_S) == 0, command.output
    finally:
        command.close()
    assert "Traceback" not in command.output


def _one_cube_scenario(tmp_path):
    """A task of one cube (one trial): the quickest whole run."""
    path = tmp_path / "one_cube.yaml"
    path.write_text("cubes: {cubes: [{name: red, rgba: [0.85, 0.10, 0.10, 1.0]}]}\n")
    return path


def _children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:  # Gone meanwhile.
                continue
            if int(fields[1]) == pid:
                found.add(int(entry))
    return found


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as cmdline:
            return cmdline.read()
    except OSError:  # Gone meanwhile.
        return b""


def _pool_workers(pid: int) -> set[int]:
    """The process pool workers of ``pid`` (not multiprocessing's resource tracker)."""
    return {child for child in _children(pid) if b"spawn_main" in _cmdline(child)
            and b"resource_tracker" not in _cmdline(child)}


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"  # A zombie has ended.
    except OSError:
        return False


def test_a_killed_study_leaves_no_workers_behind(tmp_path):
    """SIGKILL to `mirage study` (no chance to stop its pool): its workers end by themselves
    instead of finishing their runs as orphans."""
    process = subprocess.Popen(
        [sys.executable, "-m", "mirage_drake", "study", "--participants", "3", "--blocks", "1",
         "--workers", "2", "--out", str(tmp_path / "study")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    workers: set[int] = set()  # The pool's workers (not its resource tracker).
    try:
        deadline = time.monotonic() + RUNNING_LINE_TIMEOUT_S
        while len(workers) < 2 and time.monotonic() < deadline and process.poll() is None:
            workers = _pool_workers(process.pid)
            time.sleep(0.2)
        assert len(workers) == 2, "the study did not start two workers"
        process.kill()
        process.wait(timeout=30)
        deadline = time.monotonic() + 60  # They end at once; a loaded machine is slow.
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(pid) for pid in workers), "workers outlived the killed study"
    finally:
        if process.poll() is None:
            process.kill()
        for pid in workers:  # Nothing left running after a failure either.
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
