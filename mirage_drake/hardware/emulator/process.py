"""``UrEmulatorProcess``: a ``UrEmulator`` in a child process, its state calls over a pipe.

The ur-rtde Python bindings hold the GIL while they block (the ``RTDEReceiveInterface``
constructor waits for the handshake replies), so a ur-rtde client in the same process as a
threaded ``UrEmulator`` deadlocks. Run the client in another process, or run the emulator in one
with ``UrEmulatorProcess`` (same constructor, state calls go over a pipe).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import threading

import numpy as np

from mirage_drake.core.realtime import DropRealtimePriority, RequestRealtimePriority
from mirage_drake.hardware.emulator.emulator import UrEmulator

__all__ = ["UrEmulatorProcess"]


def _emulator_process_main(conn, kwargs) -> None:
    """Child process of UrEmulatorProcess: runs a UrEmulator and answers calls over the pipe."""
    DropRealtimePriority()  # Started from a real-time thread: 0 means normal here too.

    # Before the emulator's threads start: they inherit it (a real controller is a machine of
    # its own; on a shared one the emulated robot then keeps its 500 Hz beside a busy client).
    RequestRealtimePriority(kwargs.pop("realtime_priority", 0), who="the UR emulator")
    try:
        emulator = UrEmulator(**kwargs).start()
    except Exception as exc:  # Reported to the parent, which raises it.
        conn.send(("error", exc))
        return
    conn.send(("ok", (emulator.rtde_port, emulator.dashboard_port, emulator.script_ports,
                      emulator.gripper_port, emulator.rs485_port)))
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:
                break
            kind, name, args = request
            if kind == "stop":
                break
            try:
                attribute = getattr(emulator, name)
                result = attribute(*args) if kind == "call" else attribute
                conn.send(("ok", result))
            except Exception as exc:
                conn.send(("error", exc))
    finally:
        emulator.stop()
        with contextlib.suppress(OSError):
            conn.send(("ok", None))


class UrEmulatorProcess:
    """A UrEmulator in a child process, for ur-rtde clients in this process (see the docstring).

    Takes UrEmulator's arguments, and ``realtime_priority`` (the child's SCHED_FIFO priority,
    0: normal; ``mirage_drake/core/realtime.py``). ``call(name, *args)`` and ``get(name)`` reach the
    emulator's methods and properties; the common ones have wrappers. ``start_timeout`` (s)
    only guards against a child that never comes up (a loaded machine takes seconds to import
    it).
    """

    def __init__(self, start_timeout: float = 120.0, **kwargs):
        self._kwargs = kwargs
        self._start_timeout = start_timeout
        self._process = None
        self._conn = None
        self._pipe_lock = threading.Lock()
        self.host = kwargs.get("host", "127.0.0.1")
        self.rtde_port = self.dashboard_port = self.gripper_port = self.rs485_port = None
        self.script_ports: tuple[int, ...] = ()

    def start(self) -> UrEmulatorProcess:
        """Starts the child and waits until its ports are bound; raises what the child raised."""
        context = multiprocessing.get_context("spawn")
        parent, child = context.Pipe()
        self._process = context.Process(target=_emulator_process_main, args=(child, self._kwargs),
                                        name="UrEmulatorProcess", daemon=True)
        self._process.start()
        child.close()
        self._conn = parent
        if not parent.poll(self._start_timeout):
            self._kill()
            raise TimeoutError("UrEmulatorProcess did not start in time")
        status, value = parent.recv()
        if status == "error":
            self._kill()
            raise value
        (self.rtde_port, self.dashboard_port, self.script_ports, self.gripper_port,
         self.rs485_port) = value
        return self

    def _request(self, kind: str, name: str = "", args: tuple = ()):
        if self._conn is None:
            raise RuntimeError("UrEmulatorProcess is not running")
        with self._pipe_lock:
            self._conn.send((kind, name, args))
            status, value = self._conn.recv()
        if status == "error":
            raise value
        return value

    def call(self, name: str, *args):
        """Calls an emulator method in the child and returns its result."""
        return self._request("call", name, args)

    def get(self, name: str):
        """Reads an emulator property in the child."""
        return self._request("get", name)

    def set_actual_q(self, q) -> None:
        self.call("set_actual_q", [float(v) for v in q])

    @property
    def actual_q(self) -> np.ndarray:
        return self.get("actual_q")

    @property
    def events(self) -> list[str]:
        return self.get("events")

    def stop(self, timeout: float = 5.0) -> None:
        """Stops the emulator (its ports close) and ends the child."""
        if self._conn is not None:
            with contextlib.suppress(OSError, EOFError):
                with self._pipe_lock:
                    self._conn.send(("stop", "", ()))
                    if self._conn.poll(timeout):
                        self._conn.recv()
        if self._process is not None:
            self._process.join(timeout)
        self._kill()

    def _kill(self) -> None:
        if self._process is not None and self._process.is_alive():
            self._process.kill()
            self._process.join(1.0)
        if self._conn is not None:
            self._conn.close()
        self._process = None
        self._conn = None

    def __enter__(self) -> UrEmulatorProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
