"""The paper's performance measures, computed from task events and the 10 Hz hand samples.

The same function serves a live run and a recording (``mirage metrics``), so the two agree.

What the paper says (Study Design, "Measurements", objective metrics), and what each key of
``ComputeMetrics`` is here:

    "we record the outcome (success or failure) of each grasp attempt. Performance metrics
    were calculated across 10 experimental blocks, including grasp success rate ((Number of
    successful grasps / Number of grasp attempts) x 100%) and absolute successful grasp count."

- ``attempts``: grasp attempts, one per grasp decision (the A press), plus the attempts that
  ran out of time (``timeout``: no decision within the trial's time limit; the paper has no
  limit, this one stands for a participant who never decides, and counts as a failure).
- ``successes``: the absolute successful grasp count.
- ``success_rate``: successes / attempts, a fraction (the paper's x 100 % is left to the
  reader).

    "We defined two specific performance categories: Bad Blocks (failure to grasp 4 objects
    within 6 attempts in a single block) and Perfect Blocks (completion using exactly 4
    attempts in a single block)."

- ``perfect_blocks``, ``bad_blocks``: counted from the ``block_end`` events, which
  ``TaskLogic`` judges by exactly these words.

    "Additionally, we measured temporal efficiency by recording operation duration at both the
    individual attempt and complete block levels, allowing calculation of mean grasp time and
    mean block completion time."

- ``mean_grasp_time_s``: the mean over *every attempt* (the individual attempt level, not
  the trial: a retried cube gives one time per attempt) of the attempt's operation duration,
  from its prompt (``start_time``: the target shown, the operator in control) to its grasp
  decision (``decision_time``: the A press that hands control to the supervised grasp). The
  supervised grasp, the 0.5 s hold that judges it and the pause between attempts are the
  system's time, not the operator's operation, and are left out. A ``timeout`` counts with its
  whole time limit (the operator operated that long without deciding; the value is censored).
- ``mean_block_time_s``: a block's start (its cubes placed, the first prompt) to its end (the
  outcome of its last attempt), averaged over blocks; a bad block ends at its sixth attempt.

    "To assess operator motion behavior, we tracked participants' hand kinematics by capturing
    controller position data during direct shared control operations at a 10 Hz sampling
    rate. From these trajectory data, we derived several quantitative metrics: total movement
    distance, movement efficiency (distance per successful grasp), and movement velocity
    (distance per unit time (s))."

- The trajectory: the controller positions sampled at 10 Hz (``HandSamples``) that were taken
  *during direct shared control*: inside an attempt's span, from its prompt to its grasp
  decision, and with the supervised flag off. Samples during a supervised grasp, the hold and
  put-back after it, and the pause between attempts are left out, and the path does not jump
  across them: it is the sum, over attempts, of each attempt's own path. Within direct control
  the clutch (grip button) may be off while the operator re-centres the hand; those samples
  count (it is still the direct mode, and the hand still moves).
- ``hand_path_length_m``: total movement distance, the summed distance (m) between consecutive
  direct-control samples of the same attempt.
- ``distance_per_success_m``: movement efficiency, hand path / successes (None without one).
- ``hand_speed_m_s``: movement velocity, hand path / the time it was traced over (the summed
  time between the same consecutive samples, s), so pauses and supervised grasps do not dilute
  it.
- ``sim_time_s``: the run's simulated length (bookkeeping, not a paper metric).

Where the paper's words allow more than one reading, the other readings are reported beside
the one above (the docs' page "The paper's definitions beside ours" says why each):

- ``first_attempt_grasp_time_s``: the mean operation duration of each trial's *first* attempt
  (a retry starts near the cube it missed, so it is short; per attempt, retries pull the mean
  down where there are many).
- ``grasp_time_per_success_s``: the operator's whole operation time (every attempt's, timeouts
  included) over the successful grasps: the time a successful grasp costs.
- ``hand_path_clutched_m``: the hand path over the same direct-control samples, counting only
  the segments with the clutch (grip button) held at both ends: the hand moving the robot,
  not re-centring. None where the samples carry no clutch state (an older recording).

Last, what the simulated operator did (``mirage_drake.operator_model.mechanics``): its
corrective strokes per attempt, by kind, their size, how often it judged a TCP still moving,
and the seconds of each attempt's parts; None for a run without a simulated operator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirage_drake.operator_model.mechanics import MechanicsSummary

HAND_SAMPLE_PERIOD = 0.1  # s: the paper logs hand kinematics at 10 Hz for its metrics.
# s: a sample taken at an attempt's prompt or decision time belongs to the attempt. Times are
# the same floats live and in a recording (the samples carry their own time); the tolerance
# only forgives arithmetic.
_TIME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class HandSamples:
    """The controller sampled at 10 Hz through a run, with the mode at each sample."""

    times: np.ndarray  # (n,) s, simulated time of each sample.
    positions: np.ndarray  # (n, 3) m, the controller position (NaN where tracking was lost).
    supervised: np.ndarray  # (n,) bool, True while the supervised grasp runs.
    clutch: np.ndarray | None = None  # (n,) bool, the grip held; None: not recorded.

    @staticmethod
    def Empty() -> HandSamples:
        return HandSamples(np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=bool),
                           np.zeros(0, dtype=bool))


def hand_path_length(hand_positions: np.ndarray) -> float:
    """Summed distance (m) between consecutive positions; non-finite samples are dropped."""
    p = np.asarray(hand_positions, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def attempt_windows(events: list[dict], end_time: float) -> list[tuple[float, float]]:
    """Each attempt's span of direct shared control (s): its prompt to its grasp decision.

    An attempt that timed out spans its whole time limit. An attempt started but not yet
    decided (a recording cut short) runs to ``end_time``.
    """
    windows = []
    open_start = None
    for event in events:
        if event["type"] == "attempt_start":
            open_start = event["time"]
        elif event["type"] == "attempt":
            windows.append((event["start_time"], event["decision_time"]))
            open_start = None
    if open_start is not None:
        windows.append((open_start, end_time))
    return windows


def direct_control_path(hand: HandSamples, windows: list[tuple[float, float]],
                        clutched_only: bool = False) -> tuple[float, float]:
    """The hand path (m) over direct-control samples, and the time (s) it was traced over.

    A sample counts when it lies in a window (ends included) before the window's first sample
    with the supervised flag on (the grasp decision: for a window left open by a recording cut
    short, that is where direct control ended). The path of each window is summed on its own,
    so nothing between windows is counted; non-finite samples (tracking lost) are dropped.
    ``clutched_only``: only the segments between two samples with the clutch held count (the
    samples must carry ``clutch``).
    """
    times = np.asarray(hand.times, dtype=float)
    positions = np.asarray(hand.positions, dtype=float).reshape(-1, 3)
    supervised = np.asarray(hand.supervised, dtype=bool)
    finite = np.all(np.isfinite(positions), axis=1)
    length, duration = 0.0, 0.0
    for start, end in windows:
        inside = np.flatnonzero((times >= start - _TIME_TOLERANCE)
                                & (times <= end + _TIME_TOLERANCE))
        handed_over = np.flatnonzero(supervised[inside])
        if handed_over.size:
            inside = inside[:handed_over[0]]
        inside = inside[finite[inside]]
        if len(inside) < 2:
            continue
        if not clutched_only:
            length += hand_path_length(positions[inside])
            duration += float(times[inside[-1]] - times[inside[0]])
            continue
        held = np.asarray(hand.clutch, dtype=bool)[inside]
        counted = held[:-1] & held[1:]
        steps = np.linalg.norm(np.diff(positions[inside], axis=0), axis=1)
        length += float(steps[counted].sum())
        duration += float(np.diff(times[inside])[counted].sum())
    return length, duration


def grasp_times(events: list[dict]) -> list[float]:
    """Every attempt's operation duration (s): its prompt to its grasp decision."""
    return [e["decision_time"] - e["start_time"] for e in events if e["type"] == "attempt"]


def first_attempt_grasp_times(events: list[dict]) -> list[float]:
    """The operation duration (s) of each trial's first attempt."""
    first = {}
    for e in events:
        if e["type"] == "attempt":
            first.setdefault((e["block"], e["trial"]), e["decision_time"] - e["start_time"])
    return list(first.values())


def ComputeMetrics(events: list[dict], hand: HandSamples, sim_time: float,
                   condition: str) -> dict:
    """The run summary: the keys ``mirage sim --json`` prints (except ``wall_time_s``).

    Args:
        events: ``TaskLogic``'s events, in order (see ``mirage_drake.task.logic``).
        hand: The 10 Hz controller samples with the supervised flag.
        sim_time: The run's simulated length (s).
        condition: The condition's name, copied to the summary.

    The definitions, beside the paper's words, are in this module's docstring.
    """
    attempts = [e for e in events if e["type"] == "attempt"]
    successes = [e for e in attempts if e["outcome"] == "success"]
    block_ends = [e for e in events if e["type"] == "block_end"]
    block_starts = {e["block"]: e["time"] for e in events if e["type"] == "block_start"}
    block_times = [e["time"] - block_starts[e["block"]] for e in block_ends
                   if e["block"] in block_starts]
    windows = attempt_windows(events, sim_time)
    path, path_time = direct_control_path(hand, windows)
    clutched = (direct_control_path(hand, windows, clutched_only=True)[0]
                if hand.clutch is not None else None)

    def mean(values):
        return float(np.mean(values)) if values else None

    return {
        "condition": condition,
        "blocks": len(block_ends),
        "attempts": len(attempts),
        "successes": len(successes),
        "success_rate": len(successes) / len(attempts) if attempts else 0.0,
        "perfect_blocks": sum(bool(e["perfect"]) for e in block_ends),
        "bad_blocks": sum(bool(e["bad"]) for e in block_ends),
        "mean_grasp_time_s": mean(grasp_times(events)),
        "mean_block_time_s": mean(block_times),
        "hand_path_length_m": path,
        "distance_per_success_m": path / len(successes) if successes else None,
        "hand_speed_m_s": path / path_time if path_time > 0 else 0.0,
        "sim_time_s": float(sim_time),
        "first_attempt_grasp_time_s": mean(first_attempt_grasp_times(events)),
        "grasp_time_per_success_s": (float(np.sum(grasp_times(events))) / len(successes)
                                     if successes else None),
        "hand_path_clutched_m": clutched,
        **MechanicsSummary(events),
    }
