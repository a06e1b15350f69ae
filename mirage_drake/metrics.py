"""The paper's performance measures, computed from task events and the hand path.

The same function serves a live run and a recording (``mirage metrics``), so the two agree.
"""

from __future__ import annotations

import numpy as np

HAND_SAMPLE_PERIOD = 0.1  # s: the paper logs hand kinematics at 10 Hz for its metrics.


def hand_path_length(hand_positions: np.ndarray) -> float:
    """Summed distance (m) between consecutive 10 Hz controller positions."""
    p = np.asarray(hand_positions, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def ComputeMetrics(events: list[dict], hand_positions: np.ndarray, sim_time: float,
                   condition: str) -> dict:
    """The run summary: the keys ``mirage sim --json`` prints (except ``wall_time_s``).

    - ``success_rate``: successes / attempts.
    - ``perfect_blocks``: blocks done in exactly four attempts; ``bad_blocks``: blocks not
      finished within six.
    - ``mean_grasp_time_s``: from a trial's prompt to its successful grasp decision, averaged
      over successful trials.
    - ``mean_block_time_s``: block start to block end.
    - ``hand_path_length_m``: controller path at 10 Hz; ``distance_per_success_m`` = path /
      successes; ``hand_speed_m_s`` = path / simulated time.
    """
    attempts = [e for e in events if e["type"] == "attempt"]
    successes = [e for e in attempts if e["outcome"] == "success"]
    block_ends = [e for e in events if e["type"] == "block_end"]
    block_starts = {e["block"]: e["time"] for e in events if e["type"] == "block_start"}
    trial_starts = {(e["block"], e["trial"]): e["time"] for e in events
                    if e["type"] == "trial_start"}
    grasp_times = [e["decision_time"] - trial_starts[(e["block"], e["trial"])]
                   for e in successes if (e["block"], e["trial"]) in trial_starts]
    block_times = [e["time"] - block_starts[e["block"]] for e in block_ends
                   if e["block"] in block_starts]
    path = hand_path_length(hand_positions)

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
        "mean_grasp_time_s": mean(grasp_times),
        "mean_block_time_s": mean(block_times),
        "hand_path_length_m": path,
        "distance_per_success_m": path / len(successes) if successes else None,
        "hand_speed_m_s": path / sim_time if sim_time > 0 else 0.0,
        "sim_time_s": float(sim_time),
    }
