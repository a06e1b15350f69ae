"""Ctrl-C while a command stops: once a command has begun to stop, more Ctrl-C presses are
ignored, so the clean-up (servers closed, the arm stopped, files finished) runs to the end and
no traceback is left behind."""

from __future__ import annotations

import signal
import threading


def IgnoreFurtherInterrupts() -> None:
    """From now on SIGINT does nothing in this process (called once a command is stopping).
    Only the main thread can change signal handlers; elsewhere this does nothing."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
