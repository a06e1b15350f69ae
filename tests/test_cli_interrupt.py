"""Repeated Ctrl-C ends each long-running command cleanly: status 0 or 130, no traceback.

Each command runs in a process group of its own; the test waits for the text that says it is
running, then sends SIGINT to the group twice in quick succession, as a terminal does when a user
presses Ctrl-C and again while it stops (workers of a pool get it too).
"""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

RUNNING_LINE_TIMEOUT_S = 240  # Starting Drake on a loaded machine takes long.


def _interrupt_twice(arguments, running_text):
    process = subprocess.Popen([sys.executable, "-m", "mirage_drake", *arguments],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               start_new_session=True)
    lines, running = [], threading.Event()

    def read():  # In chunks: a progress bar ends its updates with \r, not a new line.
        while chunk := process.stdout.read1(4096):
            lines.append(chunk.decode(errors="replace"))
            if running_text in "".join(lines):
                running.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert running.wait(RUNNING_LINE_TIMEOUT_S), "".join(lines)
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)
        returncode = process.wait(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    reader.join(timeout=10)
    output = "".join(lines)
    assert returncode in (0, 130), output
    assert "Traceback" not in output, output


@pytest.mark.parametrize("arguments, running_text", [
    (["view"], "Meshcat:"),
    (["teleop", "--duration", "600"], "Meshcat:"),
    (["sim", "--blocks", "3"], "trial 1"),
    (["study", "--participants", "3", "--blocks", "1", "--workers", "2", "--out", "{tmp}"],
     "study runs"),
], ids=["view", "teleop", "sim", "study"])
def test_repeated_ctrl_c_stops_a_command_cleanly(arguments, running_text, tmp_path):
    _interrupt_twice([a.format(tmp=tmp_path) for a in arguments], running_text)


def test_repeated_ctrl_c_stops_the_emulator_cleanly(loopback_host):
    _interrupt_twice(["emulate-ur", "--host", loopback_host], "Ctrl-C to stop")


def test_sim_waits_for_a_browser_and_keeps_the_final_scene(tmp_path):
    """`mirage sim --meshcat --wait` starts the task only once a client has the Meshcat page
    open, and after the summary keeps running (the scene stays) until Ctrl-C, then exits 0."""
    import re

    from websockets.sync.client import connect

    process = subprocess.Popen(
        [sys.executable, "-m", "mirage_drake", "sim", "--meshcat", "--wait", "--scenario",
         str(_one_cube_scenario(tmp_path))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    chunks = []

    def text():
        return "".join(chunks)

    def read():
        while chunk := process.stdout.read1(4096):
            chunks.append(chunk.decode(errors="replace"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert wait_for(lambda: "waiting for a browser" in text()), text()
        assert "trial 1" not in text()  # Nothing ran before a browser came.
        url = re.search(r"Meshcat: (http://\S+)", text()).group(1)
        with connect(url.replace("http://", "ws://"), open_timeout=60):
            assert wait_for(lambda: "stays in Meshcat" in text()), text()
        assert "trial 1" in text() and process.poll() is None  # Still there, holding the scene.
        os.killpg(process.pid, signal.SIGINT)
        assert process.wait(timeout=120) == 0, text()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    reader.join(timeout=10)
    assert "Traceback" not in text()


def wait_for(condition, timeout_s=RUNNING_LINE_TIMEOUT_S):
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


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
            workers = {pid for pid in _children(process.pid)
                       if b"spawn_main" in _cmdline(pid) and b"resource_tracker" not in
                       _cmdline(pid)}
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
