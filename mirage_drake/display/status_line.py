"""One status line on the terminal while the operator drives (``mirage teleop``, ``mirage
hardware``): clutch, mode, TCP, grasp target, IK status, input age and the real-time factor.

On a terminal the line is rewritten in place about 5 times a second; written to a file or a
pipe it becomes one line per second (a log to read later). With a ``board`` the same state,
the prompt first, is also drawn in the Meshcat scene (``MeshcatStatusBoard``) about 5 times a
second, from the same wall-clock loop: never from a control tick.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

import numpy as np

from mirage_drake.systems.ur_analytic_ik import IK_BRANCH_JUMP, IK_OK, IK_UNREACHABLE

IK_STATUS_NAMES = {IK_OK: "ok", IK_UNREACHABLE: "unreachable",
                   IK_BRANCH_JUMP: "branch jump refused"}


class TeleopStatusLine:
    """Reads the teleop diagram's exported outputs and writes the status line.

    Args:
        diagram: From ``MakeTeleopDiagram`` (its ``clutch_engaged``, ``supervised``,
            ``X_RT_measured``, ``grasp_target``, ``ik_status`` and ``operator_input`` outputs).
        stream: Where to write (default: stderr).
        period_s: Wall seconds between lines on a terminal; 1 s otherwise.
        extra: Returns more text for the line (the hardware session adds the arm's mode).
        board: Shows the state in the Meshcat scene too (a ``MeshcatStatusBoard``), redrawn
            every ``board_period_s`` of wall time.
        prompt: The board's first line (what the operator is to do).
        keys: Returns the board's last line (e.g. ``KeyPressCounter.Text``: the key presses
            that reached Drake).
        board_period_s: Wall seconds between board redraws.
    """

    def __init__(self, diagram, stream: TextIO | None = None, period_s: float = 0.2,
                 extra=None, *, board=None, prompt: str = "", keys=None,
                 board_period_s: float = 0.2):
        self._diagram = diagram
        self._stream = stream if stream is not None else sys.stderr
        self._live = bool(getattr(self._stream, "isatty", lambda: False)())
        self._period_s = period_s if self._live else 1.0
        self._extra = extra
        self._last_wall: float | None = None
        self._last_sim = 0.0
        self._written = False
        self._board = board
        self._prompt = prompt
        self._keys = keys
        self._board_period_s = board_period_s
        self._last_line_wall: float | None = None
        self._last_board_wall: float | None = None

    def Text(self, root_context) -> str:
        """The status line for the diagram's state in ``root_context``."""
        return " | ".join(self._Parts(root_context))

    def BoardLines(self, root_context) -> list[str]:
        """The board's lines: the prompt, the state (as on the terminal), the keys."""
        return self._BoardLines(self._Parts(root_context))

    def _BoardLines(self, parts: list[str]) -> list[str]:
        lines = [self._prompt or "mirage teleop", " | ".join(parts[:3]),
                 " | ".join(parts[3:5]), " | ".join(parts[5:])]
        if self._keys is not None:
            lines.append(self._keys())
        return lines

    def _Parts(self, root_context) -> list[str]:
        d, context = self._diagram, self._diagram.GetMyContextFromRoot(root_context)
        now = context.get_time()
        clutch = d.GetOutputPort("clutch_engaged").Eval(context)[0] > 0.5
        supervised = d.GetOutputPort("supervised").Eval(context)[0] > 0.5
        p = d.GetOutputPort("X_RT_measured").Eval(context).translation()
        target = d.GetOutputPort("grasp_target").Eval(context)
        ik = IK_STATUS_NAMES.get(int(d.GetOutputPort("ik_status").Eval(context)[0]), "?")
        frame = d.GetOutputPort("operator_input").Eval(context)
        age = now - frame.time if np.isfinite(frame.time) else float("nan")
        wall = time.monotonic()
        rtf = ((now - self._last_sim) / (wall - self._last_wall)
               if self._last_wall is not None and wall > self._last_wall else float("nan"))
        self._last_wall, self._last_sim = wall, now
        parts = [f"t {now:7.1f} s", "clutch " + ("on " if clutch else "off"),
                 "grasping" if supervised else "direct  ",
                 f"TCP ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m",
                 ("target ({:+.3f}, {:+.3f}, {:+.3f})".format(*target)
                  if np.all(np.isfinite(target)) else "target -"),
                 f"IK {ik}", f"input age {1000 * age:4.0f} ms", f"RTF {rtf:4.2f}"]
        if self._extra is not None:
            parts.append(self._extra(root_context))
        return parts

    def Update(self, root_context) -> None:
        """Writes the line (and redraws the board) if its period has passed (call it often)."""
        wall = time.monotonic()
        board_due = self._board is not None and (
            self._last_board_wall is None or wall - self._last_board_wall >= self._board_period_s)
        line_due = self._last_line_wall is None or wall - self._last_line_wall >= self._period_s
        if not (board_due or line_due):
            return
        parts = self._Parts(root_context)  # Once: the real-time factor is over the interval.
        if board_due:
            self._last_board_wall = wall
            self._board.Show(self._BoardLines(parts))
        if not line_due:
            return
        self._last_line_wall = wall
        text = " | ".join(parts)
        if self._live:
            self._stream.write("\r\x1b[2K" + text)
        else:
            self._stream.write(text + "\n")
        self._stream.flush()
        self._written = True

    def Finish(self) -> None:
        """Ends the line (so what follows starts on a fresh one)."""
        if self._live and self._written:
            self._stream.write("\n")
            self._stream.flush()
        self._written = False
