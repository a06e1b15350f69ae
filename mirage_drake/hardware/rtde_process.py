"""ur-rtde in a child process: a crash there is a fault here, never the end of this process.

ur-rtde 1.6.5 can segfault when the robot's RTDE link drops while it streams (its native stack
is in its ``disconnect`` and socket code, even after ``isConnected()`` said True), which took
``mirage hardware`` (and a whole pytest run) down with it. So ``RTDEControlInterface`` and
``RTDEReceiveInterface`` live in a child process (``python -m
mirage_drake.hardware.rtde_process``), and this process holds proxies with the methods that
``UrRtdeDriver`` and the connection code call:

- ``ChildControl``: ``isConnected``, ``servoJ``, ``servoStop``, ``setWatchdog``,
  ``kickWatchdog``, ``stopScript``, ``isProgramRunning``, ``reuploadScript``, ``reconnect``,
  ``disconnect``, and ``servo_j_checked`` (isConnected then servoJ, one round trip);
- ``ChildReceive``: ``isConnected``, ``getActualQ``, ``getActualQd``, ``getSafetyStatusBits``,
  ``getTimestamp``, ``reconnect``, ``disconnect``, and ``read_state`` (isConnected, q, qd, the
  safety bits and the timestamp in one round trip).

The driver's 500 Hz tick makes two requests (``read_state``, ``servo_j_checked``) instead of
seven ur-rtde calls, and waits on the child once: servoJ is pipelined (sent without waiting; its
reply, read with the next request's, answers the next ``servo_j_checked``). Every reply is
awaited with a timeout; a child that died (a segfault, a
kill) or stopped answering makes every later call raise ``RtdeProcessError``, whose message
names how it died (``the ur-rtde process died (SIGSEGV)``): the driver reports that as a lost
connection. A child that stops answering is killed (the robot then sees its link drop and its
watchdog stops the program). ``reconnect()`` after a death starts a fresh child (a re-arm).

The child ignores Ctrl-C (this process decides when it ends), dies with this process
(``PR_SET_PDEATHSIG``), and exits when its pipe closes.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
from multiprocessing.connection import Connection

from mirage_drake.core.errors import HardwareError
from mirage_drake.core.interrupts import SignalName
from mirage_drake.core.realtime import DropRealtimePriority, RequestRealtimePriority
from mirage_drake.hardware import ur_connection as uc

__all__ = [
    "COMMAND_REPLY_TIMEOUT",
    "STREAM_REPLY_TIMEOUT",
    "START_TIMEOUT",
    "ChildControl",
    "ChildReceive",
    "RtdeProcessError",
    "UrRtdeProcess",
]

# s: the longest wait for a reply to a streaming call (read_state, servoJ, the watchdog kick,
# isConnected). The child answers those in tens of us; a 2-core machine under load was seen to
# stall a process for several 100 ms, which must not count as a dead link. A child that has
# died is seen at once (its pipe closes); this bound only catches one blocked inside ur-rtde.
# The robot is safe meanwhile: its watchdog stops the program once no command comes.
STREAM_REPLY_TIMEOUT = 2.0
# s: commands that wait for the control script's "done" (servoStop, setWatchdog, stopScript,
# disconnect, isProgramRunning).
COMMAND_REPLY_TIMEOUT = 5.0
# s: the child's start (a fresh Python importing ur-rtde: seconds on a loaded machine).
START_TIMEOUT = 60.0
# s on top of a connection step's own timeout (which the child enforces with SIGALRM).
_CONNECT_MARGIN = 10.0
_STREAMING = frozenset({"isConnected", "kickWatchdog", "servoJ", "getActualQ", "getActualQd",
                        "getSafetyStatusBits", "getTimestamp"})


class RtdeProcessError(HardwareError):
    """The ur-rtde child process died or stopped answering; the message says how."""


def _Describe(returncode: int | None) -> str:
    if returncode is None:
        return "the ur-rtde process stopped answering"
    if returncode < 0:
        return f"the ur-rtde process died ({SignalName(-returncode)})"
    return f"the ur-rtde process exited (code {returncode})"


class UrRtdeProcess:
    """The child process that owns ur-rtde's interfaces, and its pipe.

    Args:
        host, frequency, connect_timeout: The controller, the RTDE rate (Hz) and each
            connection step's timeout (s), as ``ur_connection.ConnectUrRtde`` takes them.
        realtime_priority: The child's SCHED_FIFO priority (0: normal), set by the child
            before ur-rtde starts its threads (they inherit it); a refusal leaves it normal.
    """

    def __init__(self, host: str, frequency: float, connect_timeout: float,
                 realtime_priority: int = 0):
        self.host, self.frequency = host, float(frequency)
        self.realtime_priority = int(realtime_priority)
        self.connect_timeout = float(connect_timeout)
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._failure: str | None = None  # Set once the child died or was given up on.
        self._ready = False

    # ------------------------------------------------------------ lifetime

    def Start(self) -> UrRtdeProcess:
        """Starts the child (without waiting for it: ``WaitReady``)."""
        if importlib.util.find_spec("rtde_control") is None:
            raise HardwareError("The hardware station needs ur-rtde: pip install "
                                "'mirage-drake[hardware]' (ur-rtde 1.6.5).")
        ours, theirs = socket.socketpair()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "mirage_drake.hardware.rtde_process",
                 str(theirs.fileno()), str(self.realtime_priority)],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        except BaseException:
            ours.close()
            raise
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._failure, self._ready = None, False
        self._posted: str | None = None  # A request sent whose reply is not read yet.
        self._posted_reply: tuple | None = None  # The last posted request's reply, once read.
        self.connected: set[str] = set()  # The interfaces made in this child.
        return self

    def WaitReady(self) -> None:
        """Waits until the child has imported ur-rtde.

        Raises:
            RtdeProcessError: it died or did not start within ``START_TIMEOUT``.
        """
        if self._ready:
            return
        kind, value = self._Receive("start", START_TIMEOUT)
        if kind != "ready":
            self._GiveUp(f"the ur-rtde process did not start: {value}")
        self._ready = True

    @property
    def alive(self) -> bool:
        return self._failure is None and self._process is not None

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    def Close(self, timeout: float = 2.0) -> None:
        """Ends the child (asks, then kills after ``timeout`` s); never raises."""
        with self._lock:
            if self._conn is not None and self._failure is None:
                with contextlib.suppress(OSError, ValueError):
                    self._conn.send(("exit", ()))
            if self._process is not None:
                try:
                    self._process.wait(timeout)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self._process.wait(timeout)
            if self._conn is not None:
                self._conn.close()
            self._conn = None
            self._failure = self._failure or "the ur-rtde process was closed"

    def Restart(self) -> None:
        """A fresh child in place of this one, which is killed (a re-arm after a lost link:
        ur-rtde's own reconnect on a broken session was seen to segfault or block); the new
        child's interfaces are connected by ``Connect``."""
        with self._lock:
            if self._process is not None and self._process.poll() is None:
                self._process.kill()
        self.Close(1.0)
        self.Start().WaitReady()

    def Connect(self, which: str) -> None:
        """Makes ur-rtde's ``which`` interface ("control" or "receive") in the child, each
        step within ``connect_timeout`` (the child enforces it; ur_connection's errors).

        Raises:
            ConnectionStepError: a step failed. RtdeProcessError: the child died meanwhile.
        """
        timeout = self.connect_timeout + _CONNECT_MARGIN
        if which == "control":
            timeout += uc.UR_RTDE_SCRIPT_START_WAIT  # ur-rtde's wait for the uploaded program.
        self.ForgetPosted()
        self.Request("connect", which, self.host, self.frequency, self.connect_timeout,
                     timeout=timeout)
        self.connected.add(which)

    # ------------------------------------------------------------ requests

    def Request(self, op: str, *args, timeout: float):
        """Sends one request and returns the child's answer; re-raises its RuntimeError.

        Raises:
            RtdeProcessError: the child is dead, died now, or gave no reply within
                ``timeout`` s (it is then killed).
        """
        with self._lock:
            self._SendLocked(op, args)
            label = f"{args[0]}.{args[1]}" if op == "call" else op
            kind, value = self._Receive(label, timeout)
        return _Unpack(kind, value)

    def Post(self, op: str, *args) -> tuple | None:
        """Sends one request without waiting for its reply (read before the next request's,
        within ``STREAM_REPLY_TIMEOUT``); returns the reply of the request posted before it
        (``(kind, value)``; None if there was none).

        Raises:
            RtdeProcessError: the child is dead or died now.
        """
        with self._lock:
            self._DrainLocked()
            previous, self._posted_reply = self._posted_reply, None
            self._SendLocked(op, args)
            self._posted = op
        return previous

    def ForgetPosted(self) -> None:
        """Drops the posted request's reply: after a command that stops or restarts the
        stream (servoStop, setWatchdog, a re-upload), a servoJ refused before it must not
        count against the servoJ after it (a cause still there shows in that one's reply).

        Raises:
            RtdeProcessError: the child is dead or died now.
        """
        with self._lock:
            if self._failure is not None:
                raise RtdeProcessError(self._failure)
            self._DrainLocked()
            self._posted_reply = None

    def _SendLocked(self, op: str, args: tuple) -> None:
        if self._failure is not None:
            raise RtdeProcessError(self._failure)
        self.WaitReady()
        self._DrainLocked()
        try:
            self._conn.send((op, args))
        except (OSError, ValueError):
            self._Died()

    def _DrainLocked(self) -> None:
        """Reads the reply of the posted request, if one is outstanding (replies come in
        order)."""
        if self._posted is not None:
            op, self._posted = self._posted, None
            self._posted_reply = self._Receive(op, STREAM_REPLY_TIMEOUT)

    def _Receive(self, op: str, timeout: float):
        try:
            if not self._conn.poll(timeout):
                self._GiveUp(f"the ur-rtde process gave no reply to {op} within {timeout:g} s "
                             "(it was stopped)")
            return self._conn.recv()
        except (EOFError, OSError):
            self._Died()

    def _Died(self):
        """The pipe closed: the child is gone (or going); names how."""
        returncode = None
        if self._process is not None:
            try:
                returncode = self._process.wait(1.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
        self._failure = _Describe(returncode)
        raise RtdeProcessError(self._failure)

    def _GiveUp(self, why: str):
        if self._process is not None:
            self._process.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(1.0)
        self._failure = why
        raise RtdeProcessError(why)


def _Unpack(kind: str, value):
    """A reply's value, or what the child raised, raised here."""
    if kind == "ok":
        return value
    if kind == "step":  # A ConnectionStepError's parts, raised here as it was there.
        raise uc.ConnectionStepError(*value)
    if kind == "hardware":
        raise HardwareError(value)
    raise RuntimeError(value)  # What ur-rtde raised (the driver's dead-link case).


class _Proxy:
    """ur-rtde's interface ``which`` ("control" or "receive") in the child."""

    _which = ""

    def __init__(self, process: UrRtdeProcess):
        self.process = process

    def _Call(self, method: str, *args):
        if method in _STREAMING:
            timeout = STREAM_REPLY_TIMEOUT
        else:
            timeout = COMMAND_REPLY_TIMEOUT
            self.process.ForgetPosted()
        return self.process.Request("call", self._which, method, args, timeout=timeout)

    def isConnected(self) -> bool:  # noqa: N802 - ur-rtde's names, here and below.
        return self._Call("isConnected")

    def disconnect(self) -> None:
        self._Call("disconnect")

    def reconnect(self) -> bool:
        """A new session, as ur-rtde's reconnect, in a fresh child if this interface's session
        is in the current one or it died (ur-rtde's reconnect on a session whose link dropped
        was seen to segfault, or to block its next call): the other interface then reports
        itself disconnected until its own ``reconnect``."""
        process = self.process
        if not process.alive or self._which in process.connected:
            process.Restart()
        process.Connect(self._which)
        return True


class ChildControl(_Proxy):
    """``RTDEControlInterface`` in the child (the methods the driver calls)."""

    _which = "control"

    def servoJ(self, q, speed, acceleration, time_s, lookahead_time, gain) -> bool:  # noqa: N802
        return self._Call("servoJ", list(q), speed, acceleration, time_s, lookahead_time, gain)

    # True: servo_j_checked does not wait for its reply (it answers with the previous one's).
    pipelined = True

    def servo_j_checked(self, q, speed, acceleration, time_s, lookahead_time,
                        gain) -> tuple[bool, bool]:
        """(connected, accepted): isConnected, then servoJ only if connected.

        Pipelined (the default), it sends the target and returns at once, answering with the
        previous target's reply (read meanwhile, by the next tick's ``read_state``): a refusal
        or a lost control link is reported one tick (2 ms) later, as ur-rtde's own servoJ
        reports the program's state from the last data package it received. The tick then
        waits on the child once (``read_state``) instead of twice. Else one round trip.
        """
        args = (list(q), speed, acceleration, time_s, lookahead_time, gain)
        if not self.pipelined:
            return self.process.Request("servoJ", *args, timeout=STREAM_REPLY_TIMEOUT)
        previous = self.process.Post("servoJ", *args)
        if previous is None:
            return True, True  # The first: nothing is known against it yet.
        try:
            return tuple(_Unpack(*previous))
        except RuntimeError:  # ur-rtde raised in servoJ: a refusal.
            return True, False

    def servoStop(self, deceleration: float = 10.0) -> bool:  # noqa: N802
        return self._Call("servoStop", deceleration)

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:  # noqa: N802
        return self._Call("setWatchdog", min_frequency)

    def kickWatchdog(self) -> bool:  # noqa: N802
        return self._Call("kickWatchdog")

    def stopScript(self) -> None:  # noqa: N802
        self._Call("stopScript")

    def isProgramRunning(self) -> bool:  # noqa: N802
        return self._Call("isProgramRunning")

    def reuploadScript(self) -> bool:  # noqa: N802
        self.process.ForgetPosted()
        return self.process.Request("call", "control", "reuploadScript", (),
                                    timeout=self.process.connect_timeout + _CONNECT_MARGIN + 5)


class ChildReceive(_Proxy):
    """``RTDEReceiveInterface`` in the child (the methods the driver calls)."""

    _which = "receive"

    def read_state(self):
        """(connected, q, qd, safety_status_bits, timestamp) in one round trip; q, qd, bits
        and timestamp are None when not connected."""
        return self.process.Request("read_state", timeout=STREAM_REPLY_TIMEOUT)

    def getActualQ(self) -> list[float]:  # noqa: N802
        return self._Call("getActualQ")

    def getActualQd(self) -> list[float]:  # noqa: N802
        return self._Call("getActualQd")

    def getSafetyStatusBits(self) -> int:  # noqa: N802
        return self._Call("getSafetyStatusBits")

    def getTimestamp(self) -> float:  # noqa: N802
        return self._Call("getTimestamp")


def ConnectInChild(host: str, frequency: float, timeout: float,
                   realtime_priority: int = 0) -> tuple[ChildControl, ChildReceive]:
    """``ur_connection.ConnectUrRtde`` with ur-rtde in a child process: the protocol checks
    here (the child starts meanwhile), ur-rtde's sessions there, with the same errors.

    Raises:
        HardwareError: ur-rtde is missing, or the child would not start.
        ConnectionStepError: a step failed; the message says which, where and what to check.
    """
    process = UrRtdeProcess(host, frequency, timeout, realtime_priority).Start()
    try:
        uc.CheckRtdeHandshake(host, uc.RTDE_PORT, timeout)
        uc.CheckDashboard(host, uc.DASHBOARD_PORT, timeout)
        uc.CheckScriptPort(host, uc.SCRIPT_PORT, timeout)
        process.Connect("receive")
        process.Connect("control")
    except BaseException:  # Ctrl-C included: the child and its sessions go.
        process.Close(0.5)
        raise
    return ChildControl(process), ChildReceive(process)


# ---------------------------------------------------------------- the child


def _DieWithParent() -> None:
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PDEATHSIG


def _ChildMain(fd: int, realtime_priority: int = 0) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # The parent decides when this ends.
    _DieWithParent()
    # A child started from the real-time loop (a re-arm) inherits its policy: 0 means normal.
    DropRealtimePriority()
    RequestRealtimePriority(realtime_priority)  # Refused: as the parent's loop, it says why.
    conn = Connection(fd)
    try:
        # Lazy: optional: ur-rtde (the [hardware] extra) only on the real robot.
        import rtde_control
        import rtde_receive
    except ImportError as e:
        conn.send(("error", f"cannot import ur-rtde ({e})"))
        return
    conn.send(("ready", os.getpid()))
    interfaces: dict[str, object] = {"control": None, "receive": None}

    def connect(which: str, host: str, frequency: float, timeout: float):
        if which == "receive":
            return uc._UrRtde("UR5e RTDE receive session", f"{host}:{uc.RTDE_PORT}", timeout,
                              uc.RTDE_HINT,
                              lambda: rtde_receive.RTDEReceiveInterface(host, frequency))
        return uc._UrRtde(
            "UR5e RTDE control session", host, timeout + uc.UR_RTDE_SCRIPT_START_WAIT,
            uc.CONTROL_HINT, lambda: rtde_control.RTDEControlInterface(host, frequency),
            lambda text: uc._DescribeControlError(host, text))

    def handle(op: str, args: tuple):
        if op == "read_state":
            receive = interfaces["receive"]
            if receive is None or not receive.isConnected():
                return (False, None, None, None, None)
            return (True, receive.getActualQ(), receive.getActualQd(),
                    receive.getSafetyStatusBits(), receive.getTimestamp())
        if op == "servoJ":
            control = interfaces["control"]
            if control is None or not control.isConnected():
                return (False, False)
            return (True, bool(control.servoJ(*args)))
        if op == "call":
            which, method, call_args = args
            interface = interfaces[which]
            if interface is None:  # A fresh child after a death: nothing connected yet.
                if method == "isConnected":
                    return False
                raise RuntimeError(f"ur-rtde's {which} interface is not connected")
            return getattr(interface, method)(*call_args)
        if op == "connect":
            interfaces[args[0]] = connect(*args)
            return True
        raise ValueError(f"unknown request {op!r}")

    while True:
        try:
            op, args = conn.recv()
        except (EOFError, OSError):
            break
        if op == "exit":
            break
        try:
            reply = ("ok", handle(op, args))
        except uc.ConnectionStepError as e:
            reply = ("step", e.parts)
        except HardwareError as e:
            reply = ("hardware", str(e))
        except Exception as e:  # noqa: BLE001 - ur-rtde raises RuntimeError and more.
            reply = ("error", f"{e}")
        conn.send(reply)


if __name__ == "__main__":
    _ChildMain(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 0)
