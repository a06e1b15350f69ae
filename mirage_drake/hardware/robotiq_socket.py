"""A client of the Robotiq URCap's gripper socket (port 63352) that never blocks a control loop.

The URCap speaks ASCII lines: ``GET VAR`` is answered ``VAR value`` and ``SET V1 x V2 y ...``
exactly ``ack`` (see ``shared/UR_PROTOCOLS.md``). The worker thread, the non-blocking ``move``
and the state getters are ``RobotiqGripperBase``'s (``robotiq_link``, shared with the Modbus RTU
link); this module is the socket transport. Each poll is six ``GET`` round trips.
"""

from __future__ import annotations

import contextlib
import re
import socket
import time

from mirage_drake.core.errors import HardwareError
from mirage_drake.hardware.robotiq_link import (
    OBJECT_AT_TARGET,
    OBJECT_DETECTED_CLOSING,
    OBJECT_DETECTED_OPENING,
    OBJECT_MOVING,
    GripperState,
    RobotiqGripperBase,
    opening_to_position,
    position_to_opening,
)

__all__ = [
    "OBJECT_AT_TARGET",
    "OBJECT_DETECTED_CLOSING",
    "OBJECT_DETECTED_OPENING",
    "OBJECT_MOVING",
    "GripperState",
    "RobotiqSocketGripper",
    "opening_to_position",
    "position_to_opening",
]

# One GET each, so a poll is not one snapshot: the status first, the position last, so that a
# poll that reads "at the target" (OBJ 3) or "stopped on an object" also has the final position.
_POLLED = ("OBJ", "STA", "ACT", "PRE", "FLT", "POS")
_REPLY = re.compile(r"([A-Z]{3}) (-?\d+)")


class RobotiqSocketGripper(RobotiqGripperBase):
    """The Robotiq 2F-85 through the URCap socket; ``move`` and the getters never block.

    ``timeout`` bounds the connection and every reply (s); ``poll_period`` is how often the
    worker thread refreshes the state (s). Use as a context manager or call ``connect()`` and
    ``close()``. When the link fails the worker stops, ``state().error`` says why and the
    getters raise ``HardwareError``.
    """

    def __init__(self, host: str, port: int = 63352, timeout: float = 1.0,
                 poll_period: float = 0.01):
        super().__init__(timeout=timeout, poll_period=poll_period)
        self.host = host
        self.port = int(port)
        self._sock: socket.socket | None = None
        self._buffer = b""

    # ---------------------------------------------------------------- the transport

    @property
    def _where(self) -> str:
        return f"Robotiq gripper socket {self.host}:{self.port}"

    def _open(self) -> None:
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

    def _close_transport(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def _send_reset(self) -> None:
        self._set("SET ACT 0 ATR 0")

    def _send_activate(self) -> None:
        self._set("SET ACT 1")

    def _send_move(self, position: int, speed: int, force: int) -> None:
        self._set(f"SET POS {position} SPE {speed} FOR {force} GTO 1")

    def _read_status(self) -> dict[str, int]:
        return {name: self._get(name) for name in _POLLED}

    def _request(self, line: str) -> None:
        try:
            self._sock.sendall(line.encode("ascii") + b"\n")
        except OSError as exc:
            raise HardwareError(f"cannot send {line!r} to the Robotiq gripper socket "
                                f"{self.host}:{self.port}: {exc}") from exc

    def _read_until(self, request: str, done, quiet_complete=None) -> str:
        """Reads until done(buffer) gives the length of one reply to ``request``; returns it.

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
                    f"to {request!r} within {self.timeout:g} s (got {self._buffer[:80]!r}): "
                    f"check that the Robotiq URCap runs on the controller with the gripper "
                    f"enabled (PolyScope: Installation > URCaps) and that port {self.port} is "
                    f"its socket (63352 by default)")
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
        reply = self._read_until(line, lambda b: 3 if b.startswith(b"ack") else (
            b.index(b"\n") + 1 if b"\n" in b else 0))
        if reply != "ack":
            raise HardwareError(f"the Robotiq gripper refused {line!r}: it answered {reply!r}")

    def _get(self, name: str) -> int:
        self._request(f"GET {name}")
        reply = self._read_until(
            f"GET {name}", lambda b: b.index(b"\n") + 1 if b"\n" in b else 0,
            lambda b: _REPLY.fullmatch(b.decode("ascii", "replace")) is not None)
        match = _REPLY.fullmatch(reply)
        if match is None or match.group(1) != name:
            raise HardwareError(f"garbled reply {reply!r} from the Robotiq gripper socket to "
                                f"'GET {name}' (expected '{name} <number>')")
        return int(match.group(2))
