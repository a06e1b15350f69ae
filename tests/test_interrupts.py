"""The one Ctrl-C mechanism (``mirage_drake.core.interrupts``) and the pool workers' start-up."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from mirage_drake.core.errors import StudyError
from mirage_drake.core.execution import RunJobs

# A clean-up that never ends: the first Ctrl-C is caught, then the program hangs on purpose.
HANGING_CLEANUP = textwrap.dedent("""
    import sys, time
    from mirage_drake.core.interrupts import InstallCtrlC, OnImmediateExit
    InstallCtrlC()
    with OnImmediateExit(lambda: "the emergency action ran"):
        try:
            print("running", flush=True)  # Inside: a Ctrl-C right after it is caught.
            time.sleep(600)
        except KeyboardInterrupt:
            print("stopping", flush=True)
            while True:  # A clean-up that hangs.
                time.sleep(0.1)
""")


def _start(script: str) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    assert process.stdout.readline().strip() == "running"
    return process


def test_the_second_ctrl_c_exits_at_once_after_the_emergency_actions():
    """A clean-up that never returns: the second press still ends the process (130), after
    the registered action, with one line and no traceback."""
    process = _start(HANGING_CLEANUP)
    try:
        process.send_signal(signal.SIGINT)
        assert process.stdout.readline().strip() == "stopping"
        assert process.poll() is None  # The first press only began the stop.
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 130, output
    assert "mirage: the emergency action ran" in output
    assert "mirage: interrupted again: exiting now" in output
    assert "Traceback" not in output


def test_a_slow_stop_says_where_it_waits():
    """Still stopping a while after the first press: every thread's stack is printed once
    (faulthandler), so a hang names its cause; the process goes on stopping."""
    script = HANGING_CLEANUP.replace("InstallCtrlC()", "import mirage_drake.core.interrupts as i\n"
                                     "i.SLOW_STOP_REPORT_S = 0.5\nInstallCtrlC()")
    process = _start(script)
    try:
        process.send_signal(signal.SIGINT)
        deadline, lines = time.monotonic() + 30, []
        while time.monotonic() < deadline:
            lines.append(process.stdout.readline())
            if "most recent call first" in lines[-1]:
                break
        assert any("most recent call first" in line for line in lines), lines
        assert process.poll() is None
    finally:
        process.kill()
        process.communicate()


def _ctrl_c_disposition(job):
    """What a pool worker's SIGINT is, from Python and from the kernel's view."""
    with open("/proc/self/status") as status:
        ignored = next(int(line.split()[1], 16) for line in status if line.startswith("SigIgn"))
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN, bool(ignored & (1 << 1))


def test_pool_workers_start_with_ctrl_c_ignored():
    """Each worker's SIGINT is ignored from its first instruction (inherited at spawn), so a
    Ctrl-C while it imports Python cannot kill it; the parent keeps its own handler."""
    before = signal.getsignal(signal.SIGINT)
    outcomes = [value for _, value in RunJobs(_ctrl_c_disposition, [1, 2, 3], workers=2,
                                              show_progress=False)]
    assert outcomes == [(True, True)] * 3
    assert signal.getsignal(signal.SIGINT) is before


def _ctrl_c_at_start_up(job):
    """The worker's start-up as a terminal's Ctrl-C finds it: the signal, to itself."""
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.2)
    return job


def test_a_ctrl_c_reaching_a_worker_does_not_kill_it():
    assert sorted(value for _, value in RunJobs(_ctrl_c_at_start_up, [1, 2], workers=2,
                                                show_progress=False)) == [1, 2]


def _die_on_two(job):
    if job == 2:
        os._exit(3)  # A crash in native code, the out-of-memory killer: no exception.
    time.sleep(0.5)
    return job


def test_a_worker_that_dies_is_reported_by_run_name_not_a_traceback():
    """A worker that dies breaks the pool: the runs that finished come back, the others are
    named with the worker's exit, and no BrokenProcessPool escapes."""
    finished = []
    with pytest.raises(StudyError) as raised:
        for _, value in RunJobs(_die_on_two, [1, 2, 3, 4], workers=2, show_progress=False,
                                  label=lambda job: f"run {job}"):
            finished.append(value)
    message = str(raised.value)
    assert "run 2 failed" in message and "exit status 3" in message, message
    assert "BrokenProcessPool" not in message and "Traceback" not in message, message
    assert all(f"run {job} failed" in message for job in {1, 2, 3, 4} - set(finished))


def _quick_or_slow(job):
    time.sleep(0.1 if job == 1 else 60)
    return job


def test_a_stopped_pool_leaves_nothing_for_the_exit_hook_to_trip_on(monkeypatch):
    """A pool stopped with runs in progress (Ctrl-C, or the caller leaving) has ended its
    manager thread and closed its wake-up pipe before it returns: Python 3.11's exit hook
    writes to that pipe unlocked, and one closed meanwhile printed an OSError traceback. (The
    manager thread is made slow to end, as on a loaded machine.)"""
    from concurrent.futures import process

    tidy_up = process._ExecutorManagerThread.join_executor_internals

    def slowly(self):
        time.sleep(1.0)
        tidy_up(self)

    monkeypatch.setattr(process._ExecutorManagerThread, "join_executor_internals", slowly)
    started = time.monotonic()
    runs = RunJobs(_quick_or_slow, [1, 2, 3], workers=2, show_progress=False)
    assert next(runs) == (1, 1)
    runs.close()  # As a Ctrl-C in the caller's loop does: the pool ends its runs.
    assert time.monotonic() - started < 55  # The slow runs were ended, not waited for.
    # Every pool's manager thread has ended (a live one is still registered for the hook).
    assert not any(thread.is_alive() for thread in list(process._threads_wakeups))
    assert all(wakeup._closed for wakeup in list(process._threads_wakeups.values()))
