"""bench_study's estimate of the full study: start-up counted once per run, blocks scaled."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_study import FULL_STUDY_BLOCKS_PER_RUN, FULL_STUDY_RUNS, FullStudyHours  # noqa: E402


def _Runs(folder: Path, simulated_s: list[float]) -> None:
    (folder / "runs").mkdir(parents=True)
    for i, seconds in enumerate(simulated_s):
        (folder / "runs" / f"p{i:02d}.json").write_text(json.dumps({"wall_time_s": seconds}))


def test_the_estimate_counts_each_runs_start_up_once(tmp_path):
    # Four one-block runs of 20 s simulation each, on two workers, in 50 s of wall time: the
    # workers spent 100 s, 80 of them simulating, so 5 s per run went to start-up.
    _Runs(tmp_path, [20.0, 20.0, 20.0, 20.0])
    hours, startup = FullStudyHours(50.0, 2, tmp_path, blocks=1)
    assert startup == pytest.approx(5.0)
    expected_s = FULL_STUDY_RUNS * (5.0 + FULL_STUDY_BLOCKS_PER_RUN * 20.0) / 2
    assert hours == pytest.approx(expected_s / 3600)
    # Scaling the whole 25 s per run by ten blocks would have counted the start-up ten times.
    assert hours < FULL_STUDY_RUNS * FULL_STUDY_BLOCKS_PER_RUN * 25.0 / 2 / 3600


def test_the_estimate_divides_by_the_blocks_each_run_had(tmp_path):
    _Runs(tmp_path, [40.0, 40.0])  # Two-block runs: 20 s per block.
    hours, startup = FullStudyHours(84.0, 1, tmp_path, blocks=2)
    assert startup == pytest.approx(2.0)
    assert hours == pytest.approx(FULL_STUDY_RUNS * (2.0 + FULL_STUDY_BLOCKS_PER_RUN * 20.0)
                                  / 3600)
