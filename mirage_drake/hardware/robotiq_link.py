"""What every Robotiq 2F-85 link shares, whatever carries its bytes (URCap socket, Modbus RTU).

Each request to the gripper is a round trip, too slow for a 500 Hz loop, so a background thread
owns the transport: it sends the latest requested move and polls the gripper's state, and the
caller exchanges both with it through a lock. ``move`` and the state getters only touch memory.
A subclass supplies the transport: open and close it, send a reset, an activation and a move,
and read the status (``_open``, ``_close_transport``, ``_send_reset``, ``_send_activate``,
``_send_move``, ``_read_status``).

Position is the gripper's 0-255 scale (0 open, 255 closed); ``opening`` converts it to metres,
linear over the 2F-85's ``GRIPPER_MAX_OPENING``.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Self

from mirage_drake.core.errors import HardwareError
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING

__all__ = [
    "OBJECT_AT_TARGET",
    "OBJECT_DETECTED_CLOSING",
    "OBJECT_DETECTED_OPENING",
    "OBJECT_MOVING",
    "STATUS_ACTIVE",
    "GripperState",
    "RobotiqGripperBase",
    "opening_to_position",
    "position_to_opening",
]

# OBJ (gOBJ), the object detection status.
OBJECT_MOVING = 0
OBJECT_DETECTED_OPENING = 1
OBJECT_DETECTED_CLOSING = 2
OBJECT_AT_TARGET = 3
STATUS_ACTIVE = 3  # STA (gSTA) once activation is complete.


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


class RobotiqGripperBase:
    """A Robotiq 2F-85 whose ``move`` and getters never block; subclasses add the transport.

    ``timeout`` bounds the connection and every reply (s); ``poll_period`` is how often the
    worker thread refreshes the state (s). Use as a context manager or call ``connect()`` and
    ``close()``. When the link fails the worker stops, ``state().error`` says why and the
    getters raise ``HardwareError``.
    """

    def __init__(self, timeout: float = 1.0, poll_period: float = 0.01):
        self.timeout = float(timeout)
        self.poll_period = float(poll_period)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._values: dict[str, int] = {}
        self._polled_at = -float("inf")
        self._error: HardwareError | None = None
        self._pending_move: tuple[int, int, int] | None = None
        self._last_move: tuple[int, int, int] | None = None
        self._pending_steps: list = []  # Reset and activation requests, sent before moves.

    # ---------------------------------------------------------------- the transport

    @property
    def _where(self) -> str:
        """The link in words, for error messages ("Robotiq gripper socket host:port")."""
        raise NotImplementedError

    def _open(self) -> None:
        """Opens the transport; raises HardwareError saying what to check."""
        raise NotImplementedError

    def _close_transport(self) -> None:
        """Closes the transport; never raises."""
        raise NotImplementedError

    def _send_reset(self) -> None:
        """Clears the activation (ACT 0, ATR 0)."""
        raise NotImplementedError

    def _send_activate(self) -> None:
        """Sets ACT 1 (the gripper then opens and closes to find its stroke)."""
        raise NotImplementedError

    def _send_move(self, position: int, speed: int, force: int) -> None:
        """Requests a move (GTO 1) to a 0-255 position at a 0-255 speed and force."""
        raise NotImplementedError

    def _read_status(self) -> dict[str, int]:
        """The gripper's POS, OBJ, STA, ACT, PRE and FLT."""
        raise NotImplementedError

    # ---------------------------------------------------------------- lifecycle

    def connect(self) -> Self:
        """Connects and starts the worker; raises HardwareError when the gripper is unreachable."""
        name = type(self).__name__
        if self._thread is not None:
            raise HardwareError(f"{name} is already connected; close() it first")
        self._open()
        self._error = None
        self._closing.clear()
        try:
            self._poll_once()  # Fail here, not later, if the other end does not speak it.
        except HardwareError:
            self._close_transport()
            raise
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stops the worker and closes the transport (the gripper keeps its last command)."""
        self._closing.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0 + self.timeout)
        self._thread = None
        self._close_transport()

    def __enter__(self) -> Self:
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
            self._pending_steps += [self._send_reset, self._send_activate]
            self._last_move = None
        self._wake.set()
        deadline = time.monotonic() + timeout
        reset_seen = False
        while time.monotonic() < deadline:
            self._check()
            with self._lock:
                values = dict(self._values)
                queued = bool(self._pending_steps)
            if not queued:
                reset_seen = True
            if reset_seen and values.get("ACT") == 1 and values.get("STA") == STATUS_ACTIVE:
                return
            time.sleep(self.poll_period)
        raise HardwareError(f"the {self._where} did not finish activating within {timeout:g} s "
                            f"(STA {values.get('STA')}): check that nothing blocks its fingers "
                            f"and that it is powered")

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
            activated=v.get("ACT") == 1 and v.get("STA") == STATUS_ACTIVE,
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
        if self._thread is None:
            raise HardwareError(f"{type(self).__name__} is not connected: call connect() first")

    # ---------------------------------------------------------------- the worker

    def _run(self) -> None:
        try:
            while not self._closing.is_set():
                with self._lock:
                    steps = self._pending_steps[:1]
                    move = None if steps else self._pending_move  # Kept for after the steps.
                    if not steps:
                        self._pending_move = None
                if steps:
                    steps[0]()
                    with self._lock:
                        self._pending_steps.pop(0)
                    self._poll_once()
                    continue
                if move is not None and move != self._last_move:
                    self._send_move(*move)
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
                    self._error = HardwareError(f"lost the {self._where}: {exc}")

    def _poll_once(self) -> None:
        values = self._read_status()
        with self._lock:
            self._values = values
            self._polled_at = time.monotonic()
