"""Real-time scheduling (Linux SCHED_FIFO) for the threads that keep the 500 Hz servoJ stream.

On a busy machine, a browser drawing the Meshcat page or a study running beside the session
takes the CPU from the control loop at normal priority: servoJ targets leave late and a stall
past the watchdog's period stops the robot's program (issue 12). Under SCHED_FIFO the loop runs
whenever it is ready, ahead of every normal-priority process; it sleeps between ticks, so it
takes no more CPU than before. Linux keeps 5 % of each second for normal tasks
(``sched_rt_runtime_us``) whatever a real-time thread does.

``teleop.realtime_priority`` (1-99, 0: off) sets it for the live loop's thread (``mirage
hardware``, ``mirage teleop``) and for ur-rtde's child process; ``mirage emulate-ur
--realtime-priority`` for the emulator. Threads and processes that a real-time thread starts
inherit its policy: the worker threads that may start later (the camera reader, the marker
detection) and ur-rtde's child call ``DropRealtimePriority`` first; Meshcat's server and the
recorder's writer start before the loop.
"""

from __future__ import annotations

import contextlib
import os
import resource

__all__ = ["RequestRealtimePriority", "RealtimePriority", "DropRealtimePriority",
           "SchedulingPolicyKept", "MAX_PRIORITY"]

MAX_PRIORITY = 99  # Linux's SCHED_FIFO range is 1-99.

_HOW_TO_ALLOW = (
    "allow it: raise the real-time priority limit (`ulimit -r 99` in the shell that starts "
    "mirage; permanently, a line `@realtime - rtprio 99` in /etc/security/limits.conf and the "
    "user in group realtime), or give the interpreter the capability (`sudo setcap "
    "cap_sys_nice+ep $(readlink -f .venv/bin/python)`); or set "
    "teleop.realtime_priority: 0 to run at normal priority without this message")


def _Supported() -> bool:
    return hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")


def _Policy() -> tuple[int, int] | None:
    """The calling thread's (policy, priority); None where there is no such thing."""
    if not _Supported():
        return None
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def RequestRealtimePriority(priority: int, *, pid: int = 0,
                            who: str = "the control loop") -> tuple[bool, str]:
    """Puts thread ``pid`` (0: the calling one; a process id: that process's main thread)
    under SCHED_FIFO at ``priority``, or at the highest priority this user may set if that is
    lower. ``priority`` 0 leaves it as it is.

    Returns:
        (whether it now runs real-time, a line saying what happened and, when refused, how to
        allow it). Never raises for a refusal: the loop still runs, at normal priority.
    """
    priority = int(priority)
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"a real-time priority is 0 (off) or 1-{MAX_PRIORITY}, got {priority}")
    if priority == 0:
        return False, f"{who}: normal priority (teleop.realtime_priority: 0)"
    if not _Supported():
        return False, f"{who}: normal priority (real-time scheduling is Linux-only here)"
    tried = [priority]
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if 0 < soft < priority:  # An unprivileged user may go up to its limit.
        tried.append(int(soft))
    for value in tried:
        try:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(value))
        except PermissionError:
            continue
        except OSError as e:  # ESRCH (gone) and the like: say it, run on.
            return False, f"{who}: normal priority (SCHED_FIFO refused: {e})"
        lowered = "" if value == priority else f" (asked {priority}; this user's limit)"
        return True, f"{who}: real-time priority SCHED_FIFO {value}{lowered}"
    return False, (f"{who}: normal priority: SCHED_FIFO {priority} was refused (no permission; "
                   f"RLIMIT_RTPRIO {soft}); a busy machine can then delay servoJ targets and "
                   f"trip the watchdog; {_HOW_TO_ALLOW}")


@contextlib.contextmanager
def SchedulingPolicyKept():
    """The calling thread's scheduling policy after the block as it was before it, whatever
    the block did: SVT-AV1 (PyAV's ``libsvtav1``, LeRobot's video codec) run as root leaves
    the thread that used it under SCHED_FIFO 99, and every thread or process it starts after
    inherits that."""
    previous = _Policy()
    try:
        yield
    finally:
        if previous is not None and _Policy() != previous:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, previous[0], os.sched_param(previous[1]))


@contextlib.contextmanager
def RealtimePriority(priority: int, *, who: str = "the control loop", say=None):
    """The calling thread real-time (``RequestRealtimePriority``) inside the block, its former
    policy restored after it; ``say`` gets the line saying what happened (nothing for
    ``priority`` 0: nothing was asked)."""
    with SchedulingPolicyKept():
        _, line = RequestRealtimePriority(priority, who=who)
        if say is not None and priority:
            say(line)
        yield


def DropRealtimePriority() -> None:
    """The calling thread back to normal scheduling, if it inherited a real-time policy (a
    worker thread started by the loop's thread must not compete with it)."""
    if _Supported() and os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
