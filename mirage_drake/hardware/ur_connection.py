"""Connecting to a UR controller in steps that each end within a timeout, with one clear error.

ur-rtde 1.6.5 waits without a timeout on a controller that accepts a connection and then says
nothing: its RTDE handshake reads forever, and its Python bindings hold the GIL meanwhile, so no
Python thread can give up on it. So each service is first checked here, at the protocol level
and with a socket timeout, before ur-rtde connects:

- RTDE (30004): the protocol-version request (version 2) and the controller-version request
  are answered (``CheckRtdeHandshake``);
- dashboard (29999): the server sends its greeting (``CheckDashboard``);
- script port (30003, where ur-rtde uploads its control program): it accepts a connection
  (``CheckScriptPort``; the port sends nothing a client must wait for).

ur-rtde's constructors then run under ``InterruptAfter``: past their time, SIGALRM interrupts
the system call they block in and ur-rtde raises, so a controller that passed the checks and
stalls afterwards still ends in an error. (ur-rtde itself gives the uploaded program 5 s to
start, ``UR_RTDE_SCRIPT_START_WAIT``.)

Every failure is a ``ConnectionStepError``: one line naming the step, the address, what
happened and what to check.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator

from mirage_drake.core.errors import HardwareError
from mirage_drake.hardware.rtde_protocol import HEADER, Command, pack_packet

__all__ = [
    "DASHBOARD_PORT",
    "RTDE_PORT",
    "SCRIPT_PORT",
    "UR_RTDE_SCRIPT_START_WAIT",
    "CheckDashboard",
    "CheckRtdeHandshake",
    "CheckScriptPort",
    "ConnectUrRtde",
    "ConnectUrRtdeReceive",
    "ConnectionStepError",
    "DashboardStop",
    "DisconnectUrRtde",
    "InterruptAfter",
]

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003  # ur-rtde's ScriptClient: the real-time port.
UR_RTDE_SCRIPT_START_WAIT = 5.0  # s: ur-rtde's own wait for its uploaded program to run.
_DASHBOARD_GREETING = "Connected: Universal Robots Dashboard Server"
_RTDE_PROTOCOL_VERSION = 2  # What ur-rtde 1.6.5 asks for.
_MAX_HANDSHAKE_PACKET = 4096  # bytes; the replies checked here are a few bytes long.
_REPEAT_ALARM_S = 0.2  # After the deadline, SIGALRM again this often until the call returns.

UNREACHABLE_HINT = ("Check that the robot is on, on this network (ping it) and in remote "
                    "control; for a dry run, start `mirage emulate-ur` and use --robot-ip "
                    "127.0.0.1")
RTDE_HINT = ("Check that this is the UR controller's address (not another device), that the "
             "controller has finished booting and that RTDE is enabled (PolyScope: Settings > "
             "Security > Services); a firewall that lets the connection through but not the "
             "data does this too")
DASHBOARD_HINT = ("Check that the dashboard server is enabled (PolyScope: Settings > Security "
                  "> Services) and that the robot is in remote control")
SCRIPT_HINT = ("Check that the robot is in remote control, powered on with its brakes "
               "released, out of any stop and with no popup on the teach pendant")
CONTROL_HINT = ("Check that the robot is in remote control with its brakes released and that "
                "no other program holds RTDE (another ur-rtde client, or a URCap using RTDE "
                "input registers)")


class ConnectionStepError(HardwareError):
    """A connection step failed or timed out; ``step`` and ``address`` name it."""

    def __init__(self, step: str, address: str, what: str, hint: str = ""):
        self.step, self.address = step, address
        self.parts = (step, address, what, hint)  # Rebuilds it (from ur-rtde's child process).
        what = " ".join(str(what).split()).rstrip(".")  # One line, whatever ur-rtde says.
        super().__init__(f"{step} at {address}: {what}." + (f" {hint}." if hint else ""))


# ---------------------------------------------------------------- protocol-level checks

def _Open(step: str, host: str, port: int, timeout: float) -> socket.socket:
    try:
        return socket.create_connection((host, port), timeout=timeout)
    except TimeoutError as e:
        raise ConnectionStepError(step, f"{host}:{port}", f"no connection within {timeout:g} s "
                                  f"({e})", UNREACHABLE_HINT) from e
    except OSError as e:
        raise ConnectionStepError(step, f"{host}:{port}", f"cannot connect ({e})",
                                  UNREACHABLE_HINT) from e


def _ReadPacket(sock: socket.socket, deadline: float) -> tuple[int, bytes]:
    """One RTDE packet; TimeoutError past ``deadline`` (monotonic s), EOFError on a close."""

    def read(n: int) -> bytes:
        data = b""
        while len(data) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            sock.settimeout(left)
            chunk = sock.recv(n - len(data))  # No further: the next packet stays queued.
            if not chunk:
                raise EOFError
            data += chunk
        return data

    header = read(HEADER.size)
    size, command = HEADER.unpack(header)
    if not HEADER.size <= size <= _MAX_HANDSHAKE_PACKET:  # Not RTDE (a text greeting?).
        raise ValueError(f"{header!r} is no RTDE packet header")
    return command, read(size - HEADER.size)


def _Request(sock: socket.socket, command: int, payload: bytes, deadline: float) -> bytes:
    """Sends one RTDE request and returns its reply's payload (other packets are skipped)."""
    sock.sendall(pack_packet(command, payload))
    while True:
        reply, body = _ReadPacket(sock, deadline)
        if reply == command:
            return body


def CheckRtdeHandshake(host: str, port: int = RTDE_PORT,
                       timeout: float = 3.0) -> tuple[int, int, int, int]:
    """Asks the RTDE server for protocol version 2 and its controller version, each within
    ``timeout`` s; returns the version (major, minor, bugfix, build).

    Raises:
        ConnectionStepError: unreachable, silent, closed, or not an RTDE server.
    """
    step, address = "UR5e RTDE handshake", f"{host}:{port}"
    with _Open(step, host, port, timeout) as sock:
        asked = "the protocol-version request"
        try:
            deadline = time.monotonic() + timeout
            accepted = _Request(sock, Command.REQUEST_PROTOCOL_VERSION,
                                struct.pack(">H", _RTDE_PROTOCOL_VERSION), deadline)
            if accepted[:1] != b"\x01":
                raise ConnectionStepError(
                    step, address, f"the controller refused RTDE protocol version "
                    f"{_RTDE_PROTOCOL_VERSION}", "ur-rtde 1.6.5 needs PolyScope 3.10 / 5.4 or "
                    "newer: update the controller's software")
            asked = "the controller-version request"
            deadline = time.monotonic() + timeout
            version = _Request(sock, Command.GET_URCONTROL_VERSION, b"", deadline)
            return struct.unpack(">IIII", version[:16])
        except TimeoutError as e:
            raise ConnectionStepError(step, address, f"no reply to {asked} within {timeout:g} s",
                                      RTDE_HINT) from e
        except (EOFError, ConnectionError) as e:
            raise ConnectionStepError(step, address, f"the controller closed the connection at "
                                      f"{asked}", RTDE_HINT) from e
        except (OSError, ValueError, struct.error) as e:
            raise ConnectionStepError(step, address, f"a broken reply to {asked} ({e})",
                                      RTDE_HINT) from e


def _ReadLine(sock: socket.socket, deadline: float, data: bytes = b"") -> tuple[bytes, bytes]:
    """One line of the dashboard server's and what came after it; TimeoutError past
    ``deadline`` (monotonic s), EOFError on a close."""
    while b"\n" not in data and len(data) < 4096:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError(data)
        sock.settimeout(left)
        chunk = sock.recv(4096)
        if not chunk:
            raise EOFError
        data += chunk
    line, _, rest = data.partition(b"\n")
    return line, rest


def _OpenDashboard(host: str, port: int,
                   timeout: float) -> tuple[socket.socket, str, bytes]:
    """A dashboard connection past its greeting, the greeting, and what came after it.

    Raises:
        ConnectionStepError: unreachable, silent, or something else answering.
    """
    step, address = "UR5e dashboard server", f"{host}:{port}"
    sock = _Open(step, host, port, timeout)
    try:
        try:
            line, rest = _ReadLine(sock, time.monotonic() + timeout)
        except TimeoutError as e:
            got = f" (got {e.args[0][:80]!r})" if e.args and e.args[0] else ""
            raise ConnectionStepError(step, address, f"no greeting within {timeout:g} s{got}",
                                      DASHBOARD_HINT) from e
        except (EOFError, OSError) as e:
            raise ConnectionStepError(step, address, "the controller closed the connection "
                                      "before its greeting", DASHBOARD_HINT) from e
        greeting = line.decode("utf-8", "replace").strip()
        if not greeting.startswith(_DASHBOARD_GREETING):
            raise ConnectionStepError(step, address, f"it greeted {greeting[:80]!r}, not the UR "
                                      "dashboard server", DASHBOARD_HINT)
    except BaseException:
        sock.close()
        raise
    return sock, greeting, rest


def CheckDashboard(host: str, port: int = DASHBOARD_PORT, timeout: float = 3.0) -> str:
    """Waits ``timeout`` s for the dashboard server's greeting; returns it.

    Raises:
        ConnectionStepError: unreachable, silent, or something else answering.
    """
    sock, greeting, _ = _OpenDashboard(host, port, timeout)
    sock.close()
    return greeting


def DashboardStop(host: str, port: int = DASHBOARD_PORT, timeout: float = 1.0) -> str:
    """Tells the controller to stop its running program, on a dashboard connection of its own
    (safe beside a session that uses RTDE from another thread); returns the reply ("Stopped").
    The arm decelerates to a halt as the program ends.

    Raises:
        ConnectionStepError: the dashboard server did not answer within ``timeout`` s.
    """
    step, address = "UR5e dashboard stop", f"{host}:{port}"
    deadline = time.monotonic() + timeout
    sock, _, rest = _OpenDashboard(host, port, timeout)
    with sock:
        try:
            sock.settimeout(max(1e-3, deadline - time.monotonic()))
            sock.sendall(b"stop\n")
            reply, _ = _ReadLine(sock, deadline, rest)
        except (TimeoutError, EOFError, OSError) as e:
            raise ConnectionStepError(step, address, f"no reply to stop ({e!r})",
                                      DASHBOARD_HINT) from e
    return reply.decode("utf-8", "replace").strip()


def CheckScriptPort(host: str, port: int = SCRIPT_PORT, timeout: float = 3.0) -> None:
    """Connects to the script port within ``timeout`` s (it is where the program is uploaded).

    Raises:
        ConnectionStepError: unreachable.
    """
    _Open("UR5e script upload", host, port, timeout).close()


# ---------------------------------------------------------------- ur-rtde, abandonable

@contextlib.contextmanager
def InterruptAfter(seconds: float) -> Iterator[Callable[[], bool]]:
    """Interrupts the system call the main thread blocks in once ``seconds`` have passed
    (SIGALRM, then again every 0.2 s until the block ends); yields whether it fired.

    The alarm needs no GIL, so it ends a C++ call that holds it (ur-rtde's reads fail with
    EINTR, and ur-rtde raises RuntimeError). Outside the main thread it does nothing (Python
    signal handlers live there). It takes over SIGALRM and the real-time interval timer
    while it runs and gives them back after; not reentrant.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    fired: list[float] = []
    previous = signal.signal(signal.SIGALRM, lambda signum, frame: fired.append(1.0))
    signal.setitimer(signal.ITIMER_REAL, max(float(seconds), 1e-3), _REPEAT_ALARM_S)
    try:
        yield lambda: bool(fired)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _UrRtde(step: str, address: str, seconds: float, hint: str, make: Callable[[], object],
            describe: Callable[[str], tuple[str, str, str, str]] | None = None):
    """``make()`` (a ur-rtde constructor) abandoned after ``seconds``; its RuntimeError becomes
    a ConnectionStepError (``describe(text)`` may name a more precise step for it)."""
    with InterruptAfter(seconds) as fired:
        try:
            return make()
        except RuntimeError as e:
            if fired():
                raise ConnectionStepError(step, address, f"no answer within {seconds:g} s "
                                          f"(ur-rtde: {e})", hint) from e
            named = describe(str(e)) if describe is not None else None
            raise ConnectionStepError(*(named or (step, address, f"ur-rtde: {e}", hint))) \
                from e


def _DescribeControlError(host: str, text: str) -> tuple[str, str, str, str] | None:
    if "Failed to start control script" in text:
        return ("UR5e script upload", f"{host}:{SCRIPT_PORT}", "the uploaded control program "
                f"did not start within {UR_RTDE_SCRIPT_START_WAIT:g} s", SCRIPT_HINT)
    if "Operation canceled" in text or "dashboard" in text.lower():
        return ("UR5e dashboard server", f"{host}:{DASHBOARD_PORT}",
                f"ur-rtde's dashboard client gave up ({text})", DASHBOARD_HINT)
    return None


def _Quietly(method: Callable[[], object]) -> None:
    with contextlib.suppress(Exception):
        method()


def ConnectUrRtde(host: str, frequency: float, timeout: float):
    """Checks RTDE, the dashboard and the script port, then opens ur-rtde's receive and control
    interfaces in this process (the control program is uploaded); each step ends within about
    ``timeout`` s. Returns ``(control, receive)``. ``rtde_process.ConnectInChild`` does the same
    with ur-rtde in a child process (a crash of ur-rtde is then a fault, not the end of this
    one).

    Raises:
        HardwareError: ur-rtde is missing.
        ConnectionStepError: a step failed; the message says which, where and what to check.
    """
    try:
        # Lazy: optional: ur-rtde (the [hardware] extra) only on the real robot.
        import rtde_control
        import rtde_receive
    except ImportError as e:
        raise HardwareError("The hardware station needs ur-rtde: pip install "
                            "'mirage-drake[hardware]' (ur-rtde 1.6.5).") from e
    CheckRtdeHandshake(host, RTDE_PORT, timeout)
    CheckDashboard(host, DASHBOARD_PORT, timeout)
    CheckScriptPort(host, SCRIPT_PORT, timeout)
    receive = _UrRtde("UR5e RTDE receive session", f"{host}:{RTDE_PORT}", timeout, RTDE_HINT,
                      lambda: rtde_receive.RTDEReceiveInterface(host, frequency))
    try:
        # Its RTDE session, the dashboard, the upload, then ur-rtde's wait for the program.
        control = _UrRtde(
            "UR5e RTDE control session", host, timeout + UR_RTDE_SCRIPT_START_WAIT,
            CONTROL_HINT, lambda: rtde_control.RTDEControlInterface(host, frequency),
            lambda text: _DescribeControlError(host, text))
    except BaseException:  # Ctrl-C included: the receive session is closed either way.
        with InterruptAfter(timeout):
            _Quietly(receive.disconnect)
        raise
    return control, receive


def ConnectUrRtdeReceive(host: str, frequency: float, timeout: float):
    """Checks RTDE, then opens ur-rtde's receive interface alone, in this process (reading the
    robot's state moves nothing: no dashboard, no uploaded program, the robot may be in local
    control or freedrive); each step ends within about ``timeout`` s. Returns the interface.

    Raises:
        HardwareError: ur-rtde is missing.
        ConnectionStepError: a step failed; the message says which, where and what to check.
    """
    try:
        # Lazy: optional: ur-rtde (the [hardware] extra) only on the real robot.
        import rtde_receive
    except ImportError as e:
        raise HardwareError("Reading the robot needs ur-rtde: pip install "
                            "'mirage-drake[hardware]' (ur-rtde 1.6.5).") from e
    CheckRtdeHandshake(host, RTDE_PORT, timeout)
    return _UrRtde("UR5e RTDE receive session", f"{host}:{RTDE_PORT}", timeout, RTDE_HINT,
                   lambda: rtde_receive.RTDEReceiveInterface(host, frequency))


def DisconnectUrRtde(control, receive, timeout: float) -> None:
    """Stops the uploaded program and closes both sessions (after a later step failed);
    never raises, and gives up after about ``timeout`` s."""
    with InterruptAfter(timeout):
        for method in (control.stopScript, control.disconnect, receive.disconnect):
            _Quietly(method)
    process = getattr(control, "process", None)  # ur-rtde's child process (rtde_process).
    if process is not None:
        process.Close()
