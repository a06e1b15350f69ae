"""The paper's metrics on a hand-worked block: grasp time per attempt, direct-control path."""

import numpy as np
import pytest

from mirage_drake.task.logic import TaskLogic
from mirage_drake.task.metrics import ComputeMetrics, HandSamples, attempt_windows, grasp_times

CUBES = ["red", "green", "blue", "yellow"]

# One block, as `RunTask` plays it: (prompt, grasp decision, outcome judged, outcome), in s.
# Between a decision and its outcome the supervised grasp runs, then a 0.5 s hold; then a
# 0.5 s pause before the next prompt. The third attempt times out after a (synthetic) 4 s.
ATTEMPTS = [
    (0.0, 2.0, 3.0, "miss"),
    (3.5, 4.5, 6.0, "success"),
    (6.5, None, 10.5, "timeout"),
    (11.0, 12.0, 13.0, "success"),
    (13.5, 15.5, 16.5, "success"),
    (17.0, 18.0, 19.0, "success"),
]
END = 19.0
HOLD = 0.5  # s after the supervised grasp, before the outcome.


def _events(attempts=ATTEMPTS):
    task = TaskLogic(CUBES, 1, np.random.default_rng(0))
    events = task.StartBlock(0.0)
    for prompt, decision, judged, outcome in attempts:
        events += task.StartAttempt(prompt)
        events += task.RecordAttempt(judged, outcome, decision_time=decision)
    return events


def _hand(attempts=ATTEMPTS, end=END):
    """10 Hz samples. Under direct control the hand moves along x at 0.1 m/s; between a grasp
    decision and the next prompt (the supervised grasp, the hold, the pause) it wanders along
    y at 1 m/s, which the paper's metric must not count."""
    times = np.round(np.arange(int(round(end * 10)) + 1) * 0.1, 10)
    away = [(judged if decision is None else decision, prompt)  # A timeout: its pause only.
            for (_, decision, judged, _), (prompt, _, _, _)
            in zip(attempts, attempts[1:], strict=False)]
    supervised = np.zeros(len(times), dtype=bool)
    for _, decision, judged, _ in attempts:
        if decision is not None:
            supervised |= (times >= decision - 1e-9) & (times < judged - HOLD - 1e-9)
    y = np.array([sum(min(max(t - a, 0.0), b - a) for a, b in away) for t in times])
    positions = np.column_stack([0.1 * times, 1.0 * y, np.zeros(len(times))])
    return HandSamples(times, positions, supervised)


def test_grasp_time_is_every_attempts_prompt_to_its_decision():
    """Per attempt, not per trial: 2, 1, 4 (the timeout's whole limit), 1, 2, 1 s."""
    events = _events()
    np.testing.assert_allclose(grasp_times(events), [2.0, 1.0, 4.0, 1.0, 2.0, 1.0])
    m = ComputeMetrics(events, _hand(), END, "baseline")
    # The trial's prompt to its successful decision would give (4.5 + 6 + 2.5 + 1.5) / 4.
    assert m["mean_grasp_time_s"] == pytest.approx(11.0 / 6.0)
    assert m["mean_block_time_s"] == pytest.approx(19.0)
    assert m["attempts"] == 6 and m["successes"] == 4
    assert m["success_rate"] == pytest.approx(4 / 6)
    assert m["perfect_blocks"] == 0 and m["bad_blocks"] == 0


def test_hand_path_keeps_only_direct_shared_control_samples():
    """Supervised grasps, holds and pauses are left out, and the path never jumps across them.

    Each attempt is traced from its prompt to the sample before its decision (that sample is
    supervised): 1.9 + 0.9 + 4.0 (the timeout, to its end) + 0.9 + 1.9 + 0.9 = 10.5 s at
    0.1 m/s, so 1.05 m; the hand's 1 m/s wander in between (7.5 m) is not counted.
    """
    hand = _hand()
    m = ComputeMetrics(_events(), hand, END, "baseline")
    assert m["hand_path_length_m"] == pytest.approx(1.05)
    assert m["distance_per_success_m"] == pytest.approx(1.05 / 4)
    assert m["hand_speed_m_s"] == pytest.approx(0.1)  # 1.05 m over the 10.5 s it took.
    whole_run = np.linalg.norm(np.diff(hand.positions, axis=0), axis=1).sum()
    assert whole_run > 1.05 + 7.0  # What the whole-run path would have said.


def test_a_run_cut_short_ends_its_open_attempt_at_the_first_supervised_sample():
    """A killed run: the attempt prompted at 3.5 s has no outcome yet; its decision at 4.5 s
    (the first supervised sample) still ends its path: 0.19 m + 0.09 m."""
    events = _events(ATTEMPTS[:1])
    task_end = 5.2
    events += [{"type": "attempt_start", "time": 3.5, "block": 1, "trial": 1,
                "target": events[1]["target"], "attempt": 2}]
    assert attempt_windows(events, task_end) == [(0.0, 2.0), (3.5, task_end)]
    hand = _hand(ATTEMPTS[:2], end=task_end)
    m = ComputeMetrics(events, hand, task_end, "baseline")
    assert m["hand_path_length_m"] == pytest.approx(0.28)
    assert m["hand_speed_m_s"] == pytest.approx(0.1)
    assert m["mean_grasp_time_s"] == pytest.approx(2.0)  # Only the decided attempt.


def test_lost_tracking_samples_are_dropped_from_the_attempts_path():
    """A NaN sample inside an attempt is skipped: its neighbours are joined."""
    events = _events(ATTEMPTS[:1])
    hand = HandSamples(np.array([0.0, 0.5, 1.0, 2.0]),
                       np.array([[0, 0, 0], [np.nan, 0, 0], [0.3, 0.4, 0], [5, 5, 5]]),
                       np.array([False, False, False, True]))
    m = ComputeMetrics(events, hand, 3.0, "baseline")
    assert m["hand_path_length_m"] == pytest.approx(0.5)
    assert m["hand_speed_m_s"] == pytest.approx(0.5)


def test_a_recording_without_attempt_prompts_is_refused_by_name(tmp_path):
    """`mirage metrics` on a recording made before per-attempt timing says to record again."""
    from mirage_drake.core.errors import RecordingError
    from mirage_drake.recording.mcap import RecordingWriter
    from mirage_drake.task.runner import MetricsFromRecording

    path = tmp_path / "old.mcap"
    writer = RecordingWriter(str(path), metadata={"condition": "baseline"})
    writer.write("/task/events", 1.0, {"type": "attempt", "time": 1.0, "block": 1,
                                       "outcome": "miss", "decision_time": 1.0})
    writer.write("/task/hand_position", 1.0, {"position": [0.0, 0.0, 0.0]})
    writer.close()
    with pytest.raises(RecordingError, match="record the run again|Record the run again"):
        MetricsFromRecording(str(path))


def test_the_other_readings_of_grasp_time_and_hand_path():
    """Per first attempt: each trial's first, 2, 4 (the timeout), 2 and 1 s; per success: the
    whole operation time, 11 s, over four successes; the path with the clutch held leaves out
    the seven 1 cm segments that touch the samples of a re-centring (clutch off, 0.5-1.0 s);
    without clutch states it is None."""
    events = _events()
    plain = _hand()
    m = ComputeMetrics(events, plain, END, "baseline")
    assert m["first_attempt_grasp_time_s"] == pytest.approx((2 + 4 + 2 + 1) / 4)
    assert m["grasp_time_per_success_s"] == pytest.approx(11.0 / 4)
    assert m["hand_path_clutched_m"] is None  # No clutch states in the samples.
    clutch = ~((plain.times >= 0.5 - 1e-9) & (plain.times <= 1.0 + 1e-9))
    held = HandSamples(plain.times, plain.positions, plain.supervised, clutch)
    m = ComputeMetrics(events, held, END, "baseline")
    assert m["hand_path_clutched_m"] == pytest.approx(m["hand_path_length_m"] - 0.07)
    everywhere = HandSamples(plain.times, plain.positions, plain.supervised,
                             np.ones(len(plain.times), dtype=bool))
    m = ComputeMetrics(events, everywhere, END, "baseline")
    assert m["hand_path_clutched_m"] == pytest.approx(m["hand_path_length_m"])


def test_the_run_summary_gives_the_mechanics_per_attempt():
    """Two attempts carrying mechanics (a simulated operator's): three strokes, two of them
    height, 30 mm on average; one of four looks at a moving TCP; the seconds per attempt. A run
    whose attempts carry none (a person) gives None for each."""
    from mirage_drake.operator_model.mechanics import MECHANICS_METRICS

    def mechanics(kinds, sizes, judgments, moving, seconds):
        return {"corrections": [{"time": 0.0, "kind": k, "size_m": s, "tcp_speed_m_s": 0.0}
                                for k, s in zip(kinds, sizes, strict=True)],
                "judgments": judgments, "judged_moving": moving,
                "seconds": dict(zip(("react", "transport", "correcting", "verifying"),
                                    seconds, strict=True))}

    events = _events(ATTEMPTS[:2])
    attempts = [e for e in events if e["type"] == "attempt"]
    attempts[0]["mechanics"] = mechanics(["height", "depth"], [0.02, 0.04], 3, 1, [1, 2, 3, 1])
    attempts[1]["mechanics"] = mechanics(["height"], [0.03], 1, 0, [1, 1, 0, 1])
    m = ComputeMetrics(events, _hand(ATTEMPTS[:2], 6.0), 6.0, "va")
    assert m["corrections_per_attempt"] == 1.5
    assert (m["height_corrections_per_attempt"], m["depth_corrections_per_attempt"],
            m["sideways_corrections_per_attempt"]) == (1.0, 0.5, 0.0)
    assert m["mean_correction_mm"] == pytest.approx(30.0)
    assert m["judged_moving_fraction"] == 0.25
    assert (m["react_s_per_attempt"], m["transport_s_per_attempt"],
            m["correcting_s_per_attempt"], m["verifying_s_per_attempt"]) == (1.0, 1.5, 1.5, 1.0)
    bare = ComputeMetrics(_events(ATTEMPTS[:2]), _hand(ATTEMPTS[:2], 6.0), 6.0, "va")
    assert all(bare[key] is None for key in MECHANICS_METRICS)
