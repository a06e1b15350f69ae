"""Waiting on another thread or process (the emulator, a link's worker) in tests."""

import time


def wait_until(predicate, timeout: float = 5.0, interval: float = 0.005) -> bool:
    """Whether ``predicate()`` holds within ``timeout`` s of wall time (it is tried once more at
    the end, so a slow machine that wakes late still sees the final state)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
