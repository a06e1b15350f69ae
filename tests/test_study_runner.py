"""`mirage study`: the counterbalancing, the seeds, and a study killed midway then resumed.

The end-to-end runs use a one-cube scenario (a block is one trial) so that a study of one
participant x four conditions takes about a minute; the code path is the full one.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mirage_drake.errors import StudyError
from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.study.execution import RunJobs
from mirage_drake.study.latin_square import BalancedLatinSquare, ConditionOrder
from mirage_drake.study.runner import STUDY_TABLE, PlanStudy, RunStudy

ONE_CUBE = """
cubes:
  cubes:
    - {name: red, rgba: [0.85, 0.10, 0.10, 1.0]}
"""


def test_latin_square_is_balanced_over_16_participants():
    orders = [ConditionOrder(CONDITIONS, p) for p in range(1, 17)]
    assert all(sorted(order) == sorted(CONDITIONS) for order in orders)
    for position in range(4):  # Every condition 4 times in every position.
        assert Counter(order[position] for order in orders) == {c: 4 for c in CONDITIONS}
    # Every condition directly follows every other one equally often (carry-over balance).
    pairs = Counter((a, b) for order in orders for a, b in itertools.pairwise(order))
    assert pairs == {(a, b): 4 for a in CONDITIONS for b in CONDITIONS if a != b}


def test_odd_latin_square_uses_its_mirror_to_balance_carry_over():
    rows = BalancedLatinSquare(["a", "b", "c"])
    assert len(rows) == 6
    pairs = Counter((x, y) for row in rows for x, y in itertools.pairwise(row))
    assert set(pairs.values()) == {2}
    with pytest.raises(ValueError, match="distinct"):
        BalancedLatinSquare(["a", "a"])


def test_plan_keeps_each_participant_the_same_across_conditions():
    plan = PlanStudy(participants=3, blocks=2, seed=5, operator="novice")
    assert plan == PlanStudy(participants=3, blocks=2, seed=5, operator="novice")
    assert plan != PlanStudy(participants=3, blocks=2, seed=6, operator="novice")
    assert len(plan) == 12
    for participant in (1, 2, 3):
        runs = [r for r in plan if r.participant == participant]
        assert [r.condition for r in runs] == list(runs[0].order)
        assert [r.position for r in runs] == [1, 2, 3, 4]
        assert len({(r.task_seed, r.participant_seed) for r in runs}) == 1
    assert len({r.participant_seed for r in plan}) == 3
    with pytest.raises(StudyError, match="at least 1"):
        PlanStudy(participants=0, blocks=1, seed=0, operator="novice")


def _fails_on_two(x):
    if x == 2:
        raise RuntimeError("run two broke")
    return x * 10


def test_a_failed_run_does_not_lose_the_others():
    done = []
    with pytest.raises(StudyError, match=r"1 of 3 runs failed(.|\n)*run two broke"):
        for job, result in RunJobs(_fails_on_two, [1, 2, 3], show_progress=False):
            done.append((job, result))
    assert done == [(1, 10), (3, 30)]
    with pytest.raises(StudyError, match="--workers"):
        list(RunJobs(_fails_on_two, [1], workers=0))


def test_resuming_with_other_settings_is_refused(tmp_path):
    scenario = LoadScenario(data=ONE_CUBE)
    (tmp_path / "study.json").write_text('{"participants": 2}')
    with pytest.raises(StudyError, match="other settings"):
        RunStudy(scenario, tmp_path, participants=1, blocks=1, operator="expert",
                 show_progress=False)
    with pytest.raises(Exception, match="nonexistent"):
        RunStudy(scenario, tmp_path / "new", participants=1, operator="nonexistent")


def _mirage_study(out: Path, scenario: Path, *execution: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mirage_drake.cli", "study", "--participants", "1", "--blocks",
         "1", "--seed", "3", "--operator", "expert", "--scenario", str(scenario), "--out",
         str(out), *execution],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(process: subprocess.Popen, timeout: float = 400) -> str:
    stdout, stderr = process.communicate(timeout=timeout)
    assert process.returncode == 0, stderr[-3000:]
    return stdout


def test_a_killed_study_resumes_to_the_same_table_as_one_run_straight_through(tmp_path):
    scenario = tmp_path / "one_cube.yaml"
    scenario.write_text(ONE_CUBE)

    # Killed (SIGKILL, the whole process group) once its first run is written.
    killed = tmp_path / "killed"
    process = _mirage_study(killed, scenario)
    deadline = time.monotonic() + 300
    while not list((killed / "runs").glob("*.json")):
        assert process.poll() is None, process.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "no run finished in 300 s"
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished = sorted(p.name for p in (killed / "runs").glob("*.json"))
    assert 1 <= len(finished) < 4 and not (killed / STUDY_TABLE).exists()
    before = {name: (killed / "runs" / name).read_text() for name in finished}

    # Resumed, in a pool of two workers: only the missing runs run.
    stdout = _finish(_mirage_study(killed, scenario, "--workers", "2"))
    assert "baseline" in stdout and "success_rate" in stdout
    assert {name: (killed / "runs" / name).read_text() for name in finished} == before
    resumed = pd.read_csv(killed / STUDY_TABLE)

    # Straight through, on a local Ray cluster when Ray is installed (else in this process).
    straight = tmp_path / "straight"
    try:
        import ray  # noqa: F401

        execution = ("--ray", "auto")
    except ImportError:
        execution = ()
    _finish(_mirage_study(straight, scenario, *execution))
    table = pd.read_csv(straight / STUDY_TABLE)

    pd.testing.assert_frame_equal(resumed, table)
    assert list(table["condition"]) == ConditionOrder(CONDITIONS, 1)
    assert list(table["position"]) == [1, 2, 3, 4]
    assert table.loc[table.condition == "mirage", ["va", "mmipn"]].values.tolist() == [[1, 1]]
    assert np.all(table["attempts"] >= 1)
    for recording in table["recording"]:
        assert (straight / recording).stat().st_size > 0
    assert not list((straight / "runs").glob(".*"))  # No partial files left behind.
