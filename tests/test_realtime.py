"""Real-time scheduling of the live loop (``mirage_drake/core/realtime.py``): granted where the
system allows it, restored after the loop, refused with a line that says how to allow it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading

import pytest

from mirage_drake.core.errors import ScenarioError
from mirage_drake.core.realtime import (
    DropRealtimePriority,
    RealtimePriority,
    RequestRealtimePriority,
)
from mirage_drake.scenario import LoadScenario

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux only")


def CanRunRealtime() -> bool:
    """Whether this process may put a thread under SCHED_FIFO (tried in a throwaway thread:
    a thread's policy is its own)."""
    result = []

    def attempt():
        result.append(RequestRealtimePriority(10)[0])

    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    return result[0]


def _InThread(function):
    out = []
    thread = threading.Thread(target=lambda: out.append(function()))
    thread.start()
    thread.join()
    return out[0]


@pytest.mark.skipif(not CanRunRealtime(), reason="this user may not set SCHED_FIFO")
def test_the_loop_s_block_runs_its_thread_fifo_and_restores_it_after():
    def run():
        before = os.sched_getscheduler(0)
        lines = []
        with RealtimePriority(42, say=lines.append):
            inside = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            worker_policy = []
            worker = threading.Thread(target=lambda: (DropRealtimePriority(),
                                                      worker_policy.append(
                                                          os.sched_getscheduler(0))))
            worker.start()
            worker.join()
        return before, inside, os.sched_getscheduler(0), lines, worker_policy

    before, inside, after, lines, worker_policy = _InThread(run)
    assert before == os.SCHED_OTHER
    assert inside == (os.SCHED_FIFO, 42)
    assert after == os.SCHED_OTHER
    assert lines == ["the control loop: real-time priority SCHED_FIFO 42"]
    assert worker_policy == [os.SCHED_OTHER]  # A worker started inside dropped what it inherited.


def test_a_refused_priority_says_how_to_allow_it_and_leaves_the_loop_running():
    code = ("from mirage_drake.core.realtime import RequestRealtimePriority as R; "
            "import os; ok, line = R(80); print(ok, os.sched_getscheduler(0)); print(line)")
    if os.geteuid() == 0 or CanRunRealtime():
        # Without the capability and with no rtprio limit, as an ordinary user would be.
        if not (shutil.which("setpriv") and shutil.which("prlimit")):
            pytest.skip("needs util-linux's setpriv and prlimit to drop the permission")
        command = ["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice",
                   "prlimit", "--rtprio=0", sys.executable, "-c", code]
    else:
        command = [sys.executable, "-c", code]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    first, line = done.stdout.splitlines()
    assert first == f"False {os.SCHED_OTHER}"
    assert "normal priority: SCHED_FIFO 80 was refused" in line
    assert "ulimit -r 99" in line and "cap_sys_nice" in line
    assert "teleop.realtime_priority: 0" in line


def test_priority_zero_changes_nothing_and_out_of_range_is_refused():
    assert _InThread(lambda: (RequestRealtimePriority(0), os.sched_getscheduler(0))) == (
        (False, "the control loop: normal priority (teleop.realtime_priority: 0)"),
        os.SCHED_OTHER)
    with pytest.raises(ValueError, match="0 \\(off\\) or 1-99"):
        RequestRealtimePriority(100)
    with pytest.raises(ScenarioError, match="realtime_priority"):
        LoadScenario(data="teleop: {realtime_priority: 100}")
