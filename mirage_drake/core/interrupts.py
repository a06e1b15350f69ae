"""Ctrl-C, the same way in every command.

- **Once**: Python raises ``KeyboardInterrupt`` in the main thread; the command stops at its
  next safe point (the run it is in, the servers it opened, the arm), says what it kept and
  exits 130 (0 where its documentation says so).
- **Twice**: the process exits at once with status 130 and no traceback, after the actions
  registered with ``OnImmediateExit`` (on hardware: the robot told to stop).

The second press is seen by a watcher thread, not by the main thread. Python runs signal
handlers only in the main thread and only between bytecodes, so a main thread that waits
inside a C++ call, a join or a clean-up that does not return would never see it. The C-level
handler also writes every signal's number to a wakeup descriptor (``signal.set_wakeup_fd``);
the watcher reads it there and needs nothing from the main thread.

A command that takes long to stop after the first press prints where its threads are
(``faulthandler``) once, so that a hang names its cause; ``kill -USR1 PID`` prints it at any
time.

Workers of a process pool do not take part: they start with SIGINT ignored
(``WorkersIgnoreCtrlC``) and their parent decides what happens to them.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator

__all__ = ["InstallCtrlC", "SignalName", "OnImmediateExit", "InterruptsDeferred",
           "WorkersIgnoreCtrlC",
           "IMMEDIATE_EXIT_STATUS", "SLOW_STOP_REPORT_S"]

IMMEDIATE_EXIT_STATUS = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C.
SLOW_STOP_REPORT_S = 20.0  # s after the first Ctrl-C: still running, say where it waits.

_lock = threading.Lock()
_installed = False
_presses = 0  # Counted by the watcher thread.
_first_press_raised = False  # The main thread has raised KeyboardInterrupt once.
_on_immediate_exit: list[Callable[[], str | None]] = []


def SignalName(number: int) -> str:
    """``SIGKILL`` for 9: the name of a signal that ended a process (``-returncode``)."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def InstallCtrlC() -> None:
    """Ctrl-C as this module describes, for the rest of this process's life. Call it once
    from the main thread at a command's start (``mirage`` does); later calls do nothing.
    Elsewhere than in the main thread it does nothing (signal handlers live there)."""
    global _installed
    if _installed or threading.current_thread() is not threading.main_thread():
        return
    reader, writer = socket.socketpair()
    writer.setblocking(False)  # The C handler must never block in write().
    signal.signal(signal.SIGINT, _OnInterrupt)
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    threading.Thread(target=_Watch, args=(reader, writer), name="Ctrl-C watcher",
                     daemon=True).start()
    _installed = True


def _OnInterrupt(signum, frame) -> None:
    """The main thread's handler: the first press stops the command where it is; later ones
    are the watcher's (it exits the process)."""
    global _first_press_raised
    if not _first_press_raised:
        _first_press_raised = True
        raise KeyboardInterrupt


def _Watch(reader: socket.socket, writer: socket.socket) -> None:
    """Counts the presses. ``writer`` is the wakeup descriptor: held here, it stays open as
    long as the process lives."""
    global _presses
    while writer.fileno() >= 0:
        try:
            data = reader.recv(64)
        except OSError:
            return
        if not data:
            return
        for signum in data:
            if signum != signal.SIGINT:
                continue
            with _lock:
                _presses += 1
                presses = _presses
            if presses == 1:
                # Still stopping this long after: tell where each thread waits (one report).
                faulthandler.dump_traceback_later(SLOW_STOP_REPORT_S, exit=False)
            else:
                _ExitNow()


def _ExitNow() -> None:
    """The second press: the registered emergency actions, one line, exit 130."""
    faulthandler.cancel_dump_traceback_later()
    with _lock:
        actions = list(reversed(_on_immediate_exit))
    for action in actions:
        try:
            said = action()
            if said:
                _Say(f"mirage: {said}")
        except Exception as e:  # noqa: BLE001 - exiting regardless; say what failed.
            _Say(f"mirage: while exiting: {type(e).__name__}: {e}")
    _Say("mirage: interrupted again: exiting now")
    os._exit(IMMEDIATE_EXIT_STATUS)


def _Say(line: str) -> None:
    # os.write, not print: the main thread may hold sys.stderr's lock at this moment.
    with contextlib.suppress(OSError):
        os.write(sys.stderr.fileno() if sys.stderr else 2, f"\n{line}\n".encode())


@contextlib.contextmanager
def OnImmediateExit(action: Callable[[], str | None]) -> Iterator[None]:
    """Inside the block, a second Ctrl-C runs ``action`` before the process exits, and
    prints the line it returns (if any).

    ``action`` runs in the watcher thread while the main thread may be anywhere: it must be
    safe to call from another thread and end within a second or so (a stop command on a socket
    of its own, say, never a call on a connection the main thread is using)."""
    with _lock:
        _on_immediate_exit.append(action)
    try:
        yield
    finally:
        with _lock:
            _on_immediate_exit.remove(action)


@contextlib.contextmanager
def InterruptsDeferred() -> Iterator[None]:
    """A first Ctrl-C waits until the block has run: a start-up or clean-up that must not stop
    half way (a process pool spawning its workers, or ending them) runs to its end, and the
    press is raised (as KeyboardInterrupt) right after it. A second press still exits at once.
    Only the main thread receives SIGINT; elsewhere the block just runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pressed = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if pressed and callable(previous):
            previous(signal.SIGINT, None)  # Raises KeyboardInterrupt (unless already raised).


@contextlib.contextmanager
def WorkersIgnoreCtrlC() -> Iterator[None]:
    """Processes started inside the block begin with SIGINT ignored, from their first
    instruction: a disposition set to "ignore" survives ``exec``, and Python keeps it (it
    installs its own handler only over the default). A terminal's Ctrl-C goes to the whole
    process group; this way it reaches the parent alone, which decides what the workers do.
    A press in this process while the block runs (a few milliseconds per spawn) is not seen:
    the next one is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
