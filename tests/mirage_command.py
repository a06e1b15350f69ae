"""A command line run as a user runs it, in a process group of its own (so a Ctrl-C sent to the
group reaches it and its workers as a terminal's does), its output collected as it comes."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

RUNNING_LINE_TIMEOUT_S = 240  # Starting Drake on a loaded machine takes long.


def wait_for(condition, timeout_s=RUNNING_LINE_TIMEOUT_S) -> bool:
    """Whether ``condition()`` holds within ``timeout_s`` s (tried every 50 ms)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


class Command:
    """``mirage ARGUMENTS`` (this interpreter's), or with ``shell=LINE`` a bash command line as
    pasted, run from ``cwd`` with ``env`` (None: this process's)."""

    def __init__(self, arguments=(), *, shell: str | None = None, cwd=None, env=None):
        argv = (["bash", "-c", shell] if shell is not None
                else [sys.executable, "-m", "mirage_drake", *arguments])
        self.process = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True, cwd=cwd, env=env)
        self.chunks = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):  # In chunks: a progress bar ends its updates with \r, not a new line.
        while chunk := self.process.stdout.read1(4096):
            self.chunks.append(chunk.decode(errors="replace"))

    @property
    def output(self) -> str:
        return "".join(self.chunks)

    def wait_for_text(self, text, timeout_s=RUNNING_LINE_TIMEOUT_S):
        assert wait_for(lambda: text in self.output or self.process.poll() is not None,
                        timeout_s), self.output
        assert text in self.output, self.output

    def interrupt(self, presses: int = 1):
        for press in range(presses):
            if press:
                time.sleep(0.05)
            os.killpg(self.process.pid, signal.SIGINT)

    def wait(self, timeout_s) -> int:
        """The exit status; a process still running after ``timeout_s`` fails the test with
        where its threads wait."""
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.kill(self.process.pid, signal.SIGUSR1)  # faulthandler: every thread's stack.
            time.sleep(2)
            pytest.fail(f"still running {timeout_s} s after Ctrl-C:\n{self.output[-12000:]}")

    def close(self):
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self.reader.join(timeout=10)
