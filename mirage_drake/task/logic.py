"""The multi-object tele-grasping task of the paper's study, as plain logic.

Blocks of four cubes placed at random; a random grasp order; four trials per block (one per
cube); at most six attempts per block, then the next block. An attempt is one grasp decision.
Its outcome comes from the plant (see ``mirage_drake.task.runner``): ``success`` (the target cube
lifted at least 5 cm and held between the fingers for 0.5 s), ``wrong_cube``, ``miss``,
``drop`` or ``timeout`` (no decision within the trial time limit). A failed attempt keeps the
trial's target; a success moves to the next trial. An attempt starts at its prompt
(``StartAttempt``: the target shown, the operator in direct shared control) and ends at its
grasp decision; its outcome is recorded once the plant has judged the grasp.

``TaskLogic`` knows nothing of Drake: it turns outcomes into events, so it is tested on
synthetic streams, and the metrics are computed from the same events.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TRIALS_PER_BLOCK = 4
MAX_ATTEMPTS_PER_BLOCK = 6
OUTCOMES = ("success", "wrong_cube", "miss", "drop", "timeout")


@dataclass
class TaskLogic:
    """Blocks, trials and attempts; every change is returned as an event dict.

    Events (all have ``type``, ``time`` (s) and ``block`` (1-based)):
        ``block_start`` (``order``: cube names in grasp order), ``trial_start`` (``trial``,
        ``target``), ``attempt_start`` (the prompt of an attempt: ``trial``, ``target``,
        ``attempt``), ``attempt`` (its outcome: ``trial``, ``target``, ``attempt`` (1-based in
        the block), ``outcome``, ``grasped`` (the cube lifted, or None), ``start_time`` (its
        prompt), ``decision_time`` (its grasp decision; a timeout's: the time limit)),
        ``block_end`` (``successes``, ``attempts``, ``perfect``, ``bad``), ``task_end``.
    """

    cube_names: list[str]
    blocks: int
    rng: np.random.Generator
    trials_per_block: int = TRIALS_PER_BLOCK
    max_attempts: int = MAX_ATTEMPTS_PER_BLOCK
    block: int = 0
    trial: int = 0
    attempts: int = 0
    successes: int = 0
    order: list[str] = field(default_factory=list)
    done: bool = False
    attempt_start_time: float | None = None  # s: the running attempt's prompt, or None.

    @property
    def target(self) -> str | None:
        """The cube to grasp now, or None between blocks and after the task."""
        if self.done or not self.order or self.trial < 1:
            return None
        return self.order[self.trial - 1]

    def StartBlock(self, time: float) -> list[dict]:
        """Starts the next block: a new random grasp order, trial 1."""
        self.block += 1
        self.trial, self.attempts, self.successes = 1, 0, 0
        count = min(self.trials_per_block, len(self.cube_names))
        self.order = [str(c) for c in self.rng.permutation(self.cube_names)[:count]]
        return [
            {"type": "block_start", "time": time, "block": self.block, "order": self.order},
            self._trial_start(time),
        ]

    def _trial_start(self, time: float) -> dict:
        return {"type": "trial_start", "time": time, "block": self.block, "trial": self.trial,
                "target": self.target}

    def StartAttempt(self, time: float) -> list[dict]:
        """Starts an attempt at its prompt: the operator sees the target and is in control."""
        if self.done or self.target is None:
            raise RuntimeError("StartAttempt called with no trial running.")
        if self.attempt_start_time is not None:
            raise RuntimeError("StartAttempt called while an attempt is running.")
        self.attempt_start_time = time
        return [{"type": "attempt_start", "time": time, "block": self.block,
                 "trial": self.trial, "target": self.target, "attempt": self.attempts + 1}]

    def RecordAttempt(self, time: float, outcome: str, grasped: str | None = None,
                      decision_time: float | None = None) -> list[dict]:
        """Records the running attempt's outcome; advances the trial or block as the rules say.

        Args:
            time: When the outcome was judged (s).
            outcome: One of ``OUTCOMES``.
            grasped: The cube lifted, if any.
            decision_time: The grasp decision (s); None (a timeout): ``time``.
        """
        if self.done or self.target is None:
            raise RuntimeError("RecordAttempt called with no trial running.")
        if self.attempt_start_time is None:
            raise RuntimeError("RecordAttempt called before StartAttempt.")
        if outcome not in OUTCOMES:
            raise ValueError(f"Unknown outcome '{outcome}'; expected one of {OUTCOMES}.")
        self.attempts += 1
        events = [{"type": "attempt", "time": time, "block": self.block, "trial": self.trial,
                   "target": self.target, "attempt": self.attempts, "outcome": outcome,
                   "grasped": grasped, "start_time": self.attempt_start_time,
                   "decision_time": time if decision_time is None else decision_time}]
        self.attempt_start_time = None
        if outcome == "success":
            self.successes += 1
            self.trial += 1
        block_complete = self.trial > len(self.order)
        if block_complete or self.attempts >= self.max_attempts:
            events.append({
                "type": "block_end", "time": time, "block": self.block,
                "successes": self.successes, "attempts": self.attempts,
                "perfect": block_complete and self.attempts == len(self.order),
                "bad": not block_complete})
            self.order, self.trial = [], 0
            if self.block >= self.blocks:
                self.done = True
                events.append({"type": "task_end", "time": time, "block": self.block})
            return events
        if outcome == "success":
            events.append(self._trial_start(time))
        return events
