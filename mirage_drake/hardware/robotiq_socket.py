"""A client of the Robotiq URCap's gripper socket (port 63352) that never blocks a control loop.

The URCap speaks ASCII lines: ``GET VAR`` is answered ``VAR value`` and ``SET V1 x V2 y ...``
exactly ``ack`` (see ``shared/UR_PROTOCOLS.md``). Each request is a network round trip, too slow
for a 500 Hz loop, so a background thread owns the socket: it sends the latest requested move
and polls the gripper's state, and the caller exchanges both with it through a lock. ``move``
and the state getters only touch memory.

Position is the gripper's 0-255 scale (0 open, 255 closed); ``opening`` converts it to metres,
linear over the 2F-85's ``GRIPPER_MAX_OPENING``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import socket
import threading
import time

from mirage_drake.errors import HardwareError
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING

__all__ = [
    "OBJECT_AT_TARGET",
    "OBJECT_DETECTED_CLOSING",
    "OBJECT_DETECTED_OPENING",
    "OBJECT_MOVING",
    "GripperState",
    "RobotiqSocketGripper",
]

# OBJ, the object detection status.
OBJECT_MOVING = 0
OBJECT_DETECTED_OPENING = 1
OBJECT_DETECTED_CLOSING = 2
OBJECT_AT_TARGET = 3
_STATUS_ACTIVE = 3
_POLLED = ("POS", "OBJ", "STA", "ACT", "PRE", "FLT")
_REPLY = re.compile(r"([A-Z]{3}) (-?\d+)")


@dataclasses.dataclass(frozen=True)
class GripperState:
    """The latest polled gripper state; ``age_s`` is how old it is (inf: never polled)."""

    position: int = 0
    opening_m: float = GRIPPER_MAX_OPENING
    object_status: int = OBJECT_MOVING
    activated: bool = False
    requested: int = 0
    fault: int = 0
    age_s: float = float("inf")
    connected: bool = False
    error: str | None = None


def position_to_opening(position: float) -> float:
    """The 2F-85 opening (m) at a 0-255 position (linear model)."""
    return GRIPPER_MAX_OPENING * (1.0 - min(max(position, 0.0), 255.0) / 255.0)


def opening_to_position(opening_m: float) -> int:
    """The 0-255 position that gives an opening (m), clipped to the stroke."""
    fraction = min(max(opening_m / GRIPPER_MAX_OPENING, 0.0), 1.0)
    return int(round(255.0 * (1.0 - fraction)))


class RobotiqSocketGripper:
    """The Robotiq 2F-85 through the URCap socket; ``move`` and the getters never block.

    ``timeout`` bounds the connection and every reply (s); ``poll_period`` is how often the
    worker thread refreshes the state (s). Use as a context manager or call ``connect()`` and
    ``close()``. When the link fails the worker stops, ``state().error`` says why and the
    getters raise ``HardwareError``.
    """

    def __init__(self, host: str, port: int = 63352, timeout: float = 1.0,
                 poll_period: float = 0.01):
        self.host = host
        self.port = int(port)
        self.timeout = float(timeout)
        self.poll_period = float(poll_period)
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._values: dict[str, int] = {}
        self._polled_at = -float("inf")
        self._error: HardwareError | None = None
        self._pending_move: tuple[int, int, int] | None = None
        self._last_move: tuple[int, int, int] | None = None
        self._pending_sets: list[str] = []

    # ---------------------------------------------------------------- lifecycle

    def connect(self) -> RobotiqSocketGripper:
        """Connects and starts the worker; raises HardwareError when the gripper is unreachable."""
        if self._thread is not None:
            raise HardwareError("RobotiqSocketGripper is already connected; close() it first")
        where = f"{self.host}:{self.port}"
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except ConnectionRefusedError as exc:
            raise HardwareError(
                f"Robotiq gripper socket {where} refused the connection: is the robot on, the "
                f"Robotiq URCap installed and the gripper enabled in its settings?") from exc
        except (TimeoutError, OSError) as exc:
            raise HardwareError(f"cannot reach the Robotiq gripper socket {where} within "
                                f"{self.timeout:g} s ({exc}): check the robot's address") from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self.timeout)
        self._sock = sock
        self._buffer = b""
        self._error = None
        self._closing.clear()
        try:
            self._poll_once()  # Fail here, not later, if the other end does not speak it.
        except HardwareError:
            self._sock = None
            sock.close()
            raise
        self._thread = threading.Thread(target=self._run, name="RobotiqSocketGripper",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stops the worker and closes the socket (the gripper keeps its last command)."""
        self._closing.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0 + self.timeout)
        self._thread = None
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def __enter__(self) -> RobotiqSocketGripper:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- commands

    def activate(self, timeout: float = 5.0) -> None:
        """Resets and activates the gripper, blocking until it reports active (STA 3).

        Call once before the control loop starts; raises HardwareError after timeout seconds.
        """
        self._check()
        with self._lock:
            self._pending_sets += ["SET ACT 0 ATR 0", "SET ACT 1"]
            self._last_move = None
        self._wake.set()
        deadline = time.monotonic() + timeout
        reset_seen = False
        while time.monotonic() < deadline:
            self._check()
            with self._lock:
                values = dict(self._values)
                queued = bool(self._pending_sets)
            if not queued:
                reset_seen = True
            if reset_seen and values.get("ACT") == 1 and values.get("STA") == _STATUS_ACTIVE:
                return
            time.sleep(self.poll_period)
        raise HardwareError(f"the Robotiq gripper at {self.host}:{self.port} did not finish "
                            f"activating within {timeout:g} s (STA {values.get('STA')}): check "
                            f"that nothing blocks its fingers and that it is powered")

    def move(self, position: float | None = None, speed: int = 255, force: int = 255, *,
             opening_m: float | None = None) -> None:
        """Requests a move to a 0-255 position, or to ``opening_m`` metres; returns at once.

        Speed and force are 0-255. Repeating the latest request sends nothing.
        """
        if (position is None) == (opening_m is None):
            raise ValueError("give exactly one of position (0-255) and opening_m (m)")
        target = opening_to_position(opening_m) if opening_m is not None else position
        command = tuple(min(max(int(round(float(v))), 0), 255) for v in (target, speed, force))
        with self._lock:
            self._pending_move = command
        self._wake.set()

    # ---------------------------------------------------------------- state

    def state(self) -> GripperState:
        """The latest polled state; never raises (a failed link shows in ``error``)."""
        with self._lock:
            v = dict(self._values)
            polled_at = self._polled_at
            error = self._error
        position = v.get("POS", 0)
        return GripperState(
            position=position, opening_m=position_to_opening(position),
            object_status=v.get("OBJ", OBJECT_MOVING),
            activated=v.get("ACT") == 1 and v.get("STA") == _STATUS_ACTIVE,
            requested=v.get("PRE", 0), fault=v.get("FLT", 0),
            age_s=time.monotonic() - polled_at,
            connected=self._thread is not None and error is None,
            error=None if error is None else str(error))

    def position(self) -> int:
        """The latest position, 0 (open) to 255 (closed); HardwareError if the link failed."""
        self._check()
        return self.state().position

    def opening(self) -> float:
        """The latest opening between the pads (m)."""
        self._check()
        return self.state().opening_m

    def object_status(self) -> int:
        """OBJ: 0 moving, 1 or 2 stopped on an object (opening or closing), 3 at the target."""
        self._check()
        return self.state().object_status

    def _check(self) -> None:
        if self._error is not None:
            raise self._error
        if self._sock is None:
            raise HardwareError("RobotiqSocketGripper is not connected: call connect() first")

    # ---------------------------------------------------------------- the worker

    def _run(self) -> None:
        try:
            while not self._closing.is_set():
                with self._lock:
                    sets = self._pending_sets[:1]
                    move = self._pending_move
                    self._pending_move = None
                if sets:
                    self._set(sets[0])
                    with self._lock:
                        self._pending_sets.pop(0)
                    self._poll_once()
                    continue
                if move is not None and move != self._last_move:
                    self._set("SET POS {} SPE {} FOR {} GTO 1".format(*move))
                    self._last_move = move
                self._poll_once()
                self._wake.wait(self.poll_period)
                self._wake.clear()
        except HardwareError as exc:
            with self._lock:
                self._error = exc
        except OSError as exc:  # Closed under us by close().
            if not self._closing.is_set():
                with self._lock:
                    self._error = HardwareError(
                        f"lost the Robotiq gripper socket {self.host}:{self.port}: {exc}")

    def _poll_once(self) -> None:
        values = {name: self._get(name) for name in _POLLED}
        with self._lock:
            self._values = values
            self._polled_at = time.monotonic()

    def _request(self, line: str) -> None:
        try:
            self._sock.sendall(line.encode("ascii") + b"\n")
        except OSError as exc:
            raise HardwareError(f"cannot send {line!r} to the Robotiq gripper socket "
                                f"{self.host}:{self.port}: {exc}") from exc

    def _read_until(self, done, quiet_complete=None) -> str:
        """Reads until done(buffer) gives the length of one reply; returns that reply.

        A buffer that satisfies quiet_complete is taken whole once the line goes quiet (a
        URCap that ends a reply without a newline).
        """
        deadline = time.monotonic() + self.timeout
        while True:
            self._buffer = self._buffer.lstrip(b"\r\n ")
            length = done(self._buffer)
            if not length and quiet_complete is not None and quiet_complete(self._buffer):
                with contextlib.suppress(TimeoutError):
                    self._sock.settimeout(0.005)
                    data = self._sock.recv(4096)
                    if data:
                        self._buffer += data
                        continue
                length = len(self._buffer)
            if length:
                reply, self._buffer = self._buffer[:length], self._buffer[length:]
                return reply.decode("ascii", "replace").strip()
            left = deadline - time.monotonic()
            if left <= 0 or len(self._buffer) > 4096:
                raise HardwareError(
                    f"the Robotiq gripper socket {self.host}:{self.port} sent no complete reply "
                    f"within {self.timeout:g} s (got {self._buffer[:80]!r}): is it the URCap?")
            try:
                self._sock.settimeout(left)
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                raise HardwareError(f"lost the Robotiq gripper socket {self.host}:{self.port}: "
                                    f"{exc}") from exc
            if not data:
                raise HardwareError(f"the Robotiq gripper socket {self.host}:{self.port} closed "
                                    f"the connection")
            self._buffer += data

    def _set(self, line: str) -> None:
        self._request(line)
        reply = self._read_until(lambda b: 3 if b.startswith(b"ack") else (
            b.index(b"\n") + 1 if b"\n" in b else 0))
        if reply != "ack":
            raise HardwareError(f"the Robotiq gripper refused {line!r}: it answered {reply!r}")

    def _get(self, name: str) -> int:
        self._request(f"GET {name}")
        reply = self._read_until(
            lambda b: b.index(b"\n") + 1 if b"\n" in b else 0,
            lambda b: _REPLY.fullmatch(b.decode("ascii", "replace")) is not None)
        match = _REPLY.fullmatch(reply)
        if match is None or match.group(1) != name:
            raise HardwareError(f"garbled reply {reply!r} from the Robotiq gripper socket to "
                                f"'GET {name}' (expected '{name} <number>')")
        return int(match.group(2))
