"""Task rules and metrics on synthetic event streams (no simulation)."""

import numpy as np
import pytest

from mirage_drake.task.logic import TaskLogic
from mirage_drake.task.metrics import ComputeMetrics, HandSamples, hand_path_length

CUBES = ["red", "green", "blue", "yellow"]


def _task(blocks=2, seed=0):
    return TaskLogic(CUBES, blocks, np.random.default_rng(seed))


def _play(task, outcomes, t0=0.0):
    """Starts a block and feeds it attempts of one second each (prompt to decision)."""
    events = task.StartBlock(t0)
    t = t0
    for outcome in outcomes:
        events += task.StartAttempt(t)
        t += 1.0
        events += task.RecordAttempt(t, outcome)
    return events


def test_a_block_of_four_successes_is_perfect_and_grasps_every_cube_once():
    """Four successes in four attempts: a perfect block, each cube once, random order."""
    task = _task()
    events = _play(task, ["success"] * 4)
    end = [e for e in events if e["type"] == "block_end"][0]
    assert end["perfect"] and not end["bad"] and end["successes"] == 4
    targets = [e["target"] for e in events if e["type"] == "attempt"]
    assert sorted(targets) == sorted(CUBES)
    assert task.target is None  # Between blocks.


def test_failures_keep_the_target_and_six_attempts_end_the_block_as_bad():
    """A failed attempt retries the same cube; the sixth attempt ends an unfinished block."""
    task = _task()
    events = _play(task, ["success", "miss", "wrong_cube", "success", "drop", "timeout"])
    attempts = [e for e in events if e["type"] == "attempt"]
    assert attempts[1]["target"] == attempts[2]["target"] == attempts[3]["target"]
    end = [e for e in events if e["type"] == "block_end"][0]
    assert end["bad"] and not end["perfect"] and end["attempts"] == 6 and end["successes"] == 2
    assert len(attempts) == 6


def test_a_block_finished_in_five_or_six_attempts_is_neither_perfect_nor_bad():
    """Four successes within six attempts, with failures: neither perfect nor bad."""
    task = _task()
    events = _play(task, ["miss", "success", "success", "miss", "success", "success"])
    end = [e for e in events if e["type"] == "block_end"][0]
    assert not end["perfect"] and not end["bad"] and end["successes"] == 4


def test_the_task_ends_after_the_last_block_and_refuses_more_attempts():
    """After the configured number of blocks a task_end event comes; no trial runs after."""
    task = _task(blocks=1)
    events = _play(task, ["success"] * 4)
    assert events[-1]["type"] == "task_end" and task.done
    with pytest.raises(RuntimeError):
        task.StartAttempt(10.0)
    with pytest.raises(RuntimeError):
        task.RecordAttempt(10.0, "success")


def test_every_attempt_starts_at_its_prompt_and_carries_it():
    """An attempt_start per attempt, numbered as the attempt; the attempt keeps its prompt."""
    task = _task(blocks=1)
    events = _play(task, ["miss", "success", "timeout", "success", "success", "success"],
                   t0=2.0)
    starts = [e for e in events if e["type"] == "attempt_start"]
    attempts = [e for e in events if e["type"] == "attempt"]
    assert [e["attempt"] for e in starts] == [e["attempt"] for e in attempts] == [1, 2, 3, 4,
                                                                                 5, 6]
    assert [e["target"] for e in starts] == [e["target"] for e in attempts]
    assert [e["start_time"] for e in attempts] == [e["time"] for e in starts] == [
        2.0, 3.0, 4.0, 5.0, 6.0, 7.0]


def test_an_attempt_must_be_started_before_its_outcome_and_only_once():
    """RecordAttempt without StartAttempt, or two StartAttempt calls, is a caller's bug."""
    task = _task()
    task.StartBlock(0.0)
    with pytest.raises(RuntimeError, match="before StartAttempt"):
        task.RecordAttempt(1.0, "miss")
    task.StartAttempt(0.0)
    with pytest.raises(RuntimeError, match="running"):
        task.StartAttempt(0.5)


def test_grasp_orders_are_seeded():
    """The same seed gives the same grasp order; another seed (usually) another."""
    orders = [_task(seed=s).StartBlock(0.0)[0]["order"] for s in (1, 1, 2, 3)]
    assert orders[0] == orders[1]
    assert any(o != orders[0] for o in orders[2:])


def test_metrics_from_a_synthetic_stream():
    """Success rate, perfect and bad blocks, grasp and block times, path, speed."""
    task = _task(blocks=2)
    events = _play(task, ["success"] * 4, t0=0.0)  # Block 1: 0..4 s, perfect.
    events += _play(task, ["miss"] * 6, t0=10.0)  # Block 2: 10..16 s, bad.
    # Three samples in the first attempt (0..1 s), under direct control: 0.3 + 0.4 m in 1 s.
    hand = HandSamples(np.array([0.0, 0.5, 1.0]),
                       np.array([[0, 0, 0], [0.3, 0, 0], [0.3, 0.4, 0]]),
                       np.zeros(3, dtype=bool))
    m = ComputeMetrics(events, hand, sim_time=20.0, condition="baseline")
    assert m["blocks"] == 2 and m["attempts"] == 10 and m["successes"] == 4
    assert m["success_rate"] == pytest.approx(0.4)
    assert m["perfect_blocks"] == 1 and m["bad_blocks"] == 1
    assert m["mean_grasp_time_s"] == pytest.approx(1.0)  # Each attempt: prompt to decision 1 s.
    assert m["mean_block_time_s"] == pytest.approx((4.0 + 6.0) / 2)
    assert m["hand_path_length_m"] == pytest.approx(0.7)
    assert m["distance_per_success_m"] == pytest.approx(0.7 / 4)
    assert m["hand_speed_m_s"] == pytest.approx(0.7 / 1.0)  # Over the 1 s the path took.


def test_hand_path_ignores_lost_samples():
    """NaN samples (tracking lost) are dropped from the path, not summed as NaN."""
    assert hand_path_length([[0, 0, 0], [np.nan, 0, 0], [1, 0, 0]]) == pytest.approx(1.0)
