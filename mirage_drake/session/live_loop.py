"""The one real-time loop: every live command (``mirage view``, ``mirage teleop``,
``mirage hardware``) advances its simulator here.

The loop advances in short slices (``STEP``) so that the caller's ``on_step`` (a status line,
the arm's status and re-arming) runs between them, with the loop's thread under SCHED_FIFO
where the scenario asks and the system allows (``core/realtime.py``). The first Ctrl-C ends
the loop at the end of the slice under way; what a second one does is ``core/interrupts.py``'s.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context

from mirage_drake.core.realtime import RealtimePriority

__all__ = ["RunLive", "STEP"]

STEP = 0.05  # s of simulated time between calls of on_step.


def _Say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def RunLive(simulator: Simulator, duration: float | None = None, *,
            on_step: Callable[[Context], None] | None = None, realtime_priority: int = 0,
            who: str = "the live loop", say: Callable[[str], None] = _Say) -> bool:
    """Advances ``simulator`` until ``duration`` simulated seconds (None: until Ctrl-C), at the
    pace its SimulatorConfig set (live commands: real time), calling ``on_step`` with the
    root context after each slice.

    Returns:
        True when a Ctrl-C ended the loop, False when it reached ``duration``.
    """
    context = simulator.get_context()
    end = float("inf") if duration is None else duration
    try:
        with RealtimePriority(realtime_priority, who=who, say=say):
            while context.get_time() < end:
                simulator.AdvanceTo(min(end, context.get_time() + STEP))
                if on_step is not None:
                    on_step(context)
    except KeyboardInterrupt:  # The first Ctrl-C ends the loop; a second exits at once.
        return True
    return False
