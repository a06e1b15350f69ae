"""A study's plan: its runs (participant x condition, with their seeds) and its folder's names.

The runner executes the plan; reuse, reproduction and sweeps read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirage_drake.core.conditions import CONDITIONS
from mirage_drake.core.errors import StudyError
from mirage_drake.study.latin_square import ConditionOrder

__all__ = ["StudyRun", "PlanStudy", "STUDY_TABLE", "SETTINGS_FILE", "RUNS_FOLDER"]

STUDY_TABLE = "study.csv"
SETTINGS_FILE = "study.json"
RUNS_FOLDER = "runs"


@dataclass(frozen=True)
class StudyRun:
    """One participant x condition: what a worker needs to run it."""

    participant: int  # From 1.
    order: tuple[str, ...]  # The participant's condition order (its Latin-square row).
    condition: str
    task_seed: int  # Cube layouts, prompts and motor noise: the same in every condition.
    participant_seed: int  # Who the participant is: the same in every condition.
    blocks: int
    operator: str

    @property
    def position(self) -> int:
        """Where the condition comes in the participant's order (from 1)."""
        return self.order.index(self.condition) + 1

    @property
    def name(self) -> str:
        return f"p{self.participant:02d}_{self.position}_{self.condition}"


def PlanStudy(*, participants: int, blocks: int, seed: int, operator: str,
              conditions: tuple[str, ...] = CONDITIONS) -> list[StudyRun]:
    """Every run of the study, participant by participant, each in its condition order."""
    if participants < 1 or blocks < 1:
        raise StudyError(f"--participants and --blocks must be at least 1, got "
                         f"{participants} and {blocks}.")
    runs = []
    for participant in range(1, participants + 1):
        task_seed, participant_seed = (
            int(x) for x in np.random.SeedSequence([seed, participant]).generate_state(2))
        order = tuple(ConditionOrder(conditions, participant))
        runs += [StudyRun(participant, order, condition, task_seed, participant_seed, blocks,
                          operator) for condition in order]
    return runs
