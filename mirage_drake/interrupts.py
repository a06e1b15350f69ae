"""Ctrl-C while a command stops: once a command has begun to stop, more Ctrl-C presses are
ignored, so the clean-up (servers closed, the arm stopped, files finished) runs to the end and
no traceback is left behind."""

from __future__ import annotations

import contextlib
import signal
import threading


def IgnoreFurtherInterrupts() -> None:
    """From now on SIGINT does nothing in this process (called once a command is stopping).
    Only the main thread can change signal handlers; elsewhere this does nothing."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def InterruptsDeferred():
    """Ctrl-C waits until the block has run: a start-up or clean-up that must not stop half
    way (a process pool spawning its workers or ending them) runs to its end, and a Ctrl-C
    pressed meanwhile is raised (as KeyboardInterrupt) right after it. For library use: unlike
    ``IgnoreFurtherInterrupts`` the handler is restored. Only the main thread receives SIGINT;
    elsewhere the block just runs."""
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
            previous(signal.SIGINT, None)  # Python's default raises KeyboardInterrupt.
