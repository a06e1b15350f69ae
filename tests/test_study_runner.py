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

from mirage_drake.core.errors import StudyError
from mirage_drake.core.execution import RunJobs
from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.study.latin_square import BalancedLatinSquare, ConditionOrder
from mirage_drake.study.runner import STUDY_TABLE, TABLE_METRICS, PlanStudy, RunStudy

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
        [sys.executable, "-m", "mirage_drake.cli.main", "study", "--participants", "1", "--blocks",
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


def _FakeFinishedStudy(folder: Path, scenario_text: str, **settings) -> None:
    """A study folder as `mirage study` leaves it, with made-up rows (attempts 99) that no
    simulation gives, so a reused row is told from a run one."""
    import json

    from mirage_drake.core.conditions import MMIPN_CONDITIONS, VA_CONDITIONS
    from mirage_drake.study.runner import _Settings

    (folder / "runs").mkdir(parents=True)
    (folder / "study.json").write_text(json.dumps(_Settings(
        settings["participants"], settings["blocks"], settings["seed"], settings["operator"],
        scenario_text)))
    for run in PlanStudy(**settings):
        row = {"participant": run.participant, "order": "-".join(run.order),
               "position": run.position, "condition": run.condition,
               "va": int(run.condition in VA_CONDITIONS),
               "mmipn": int(run.condition in MMIPN_CONDITIONS), "operator": run.operator,
               "blocks": run.blocks, **{key: 99 for key in TABLE_METRICS},
               "recording": f"runs/{run.name}.mcap"}
        (folder / "runs" / f"{run.name}.json").write_text(json.dumps({"row": row,
                                                                      "wall_time_s": 1.0}))


def test_a_study_with_another_checkpoint_reuses_the_runs_without_mmipn(tmp_path):
    """--reuse-runs-from: with only teleop.mmipn changed, baseline and va are taken from the
    other folder (saying where from) and only mmipn and mirage run; with nothing changed every
    run is taken; a folder of another scenario or seed gives nothing and says why."""
    import json

    from pydrake.common.yaml import yaml_dump_typed

    settings = {"participants": 1, "blocks": 1, "seed": 3, "operator": "expert"}
    scenario = LoadScenario(data=ONE_CUBE)
    source = tmp_path / "source"
    _FakeFinishedStudy(source, yaml_dump_typed(scenario), **settings)

    same = RunStudy(scenario, tmp_path / "same", reuse_runs_from=source, show_progress=False,
                    **settings)
    assert list(same["attempts"]) == [99] * 4
    assert list(same["recording"]) == [f"../source/runs/{name}.mcap" for name in (
        run.name for run in PlanStudy(**settings))]

    other_checkpoint = LoadScenario(data=ONE_CUBE + "teleop:\n  mmipn: {snap_radius: 0.02}\n")
    table = RunStudy(other_checkpoint, tmp_path / "snap", reuse_runs_from=source,
                     show_progress=False, **settings)
    reused = table["condition"].isin(["baseline", "va"])
    assert (table.loc[reused, "attempts"] == 99).all()
    ran = table.loc[~reused, "attempts"]
    assert ((ran >= 1) & (ran < 99)).all()
    for run in PlanStudy(**settings):
        content = json.loads((tmp_path / "snap" / "runs" / f"{run.name}.json").read_text())
        assert ("reused_from" in content) == (run.condition in ("baseline", "va"))

    other_physics = LoadScenario(data=ONE_CUBE + "table: {friction: 0.4}\n")
    with pytest.raises(StudyError, match="more than teleop.mmipn"):
        RunStudy(other_physics, tmp_path / "physics", reuse_runs_from=source,
                 show_progress=False, **settings)
    with pytest.raises(StudyError, match="none of its runs"):
        RunStudy(scenario, tmp_path / "seed", reuse_runs_from=source, show_progress=False,
                 **{**settings, "seed": 4})
    with pytest.raises(StudyError, match="no study.json"):
        RunStudy(scenario, tmp_path / "nowhere", reuse_runs_from=tmp_path / "empty",
                 show_progress=False, **settings)
    assert not any((tmp_path / name).exists() for name in ("physics", "seed", "nowhere"))


def test_a_study_names_its_checkpoint_by_name_and_content_and_refuses_another(tmp_path):
    """study.json records the MMIPN checkpoint by packaged name and sha256 (an empty name is
    the packaged default `clutter_cues`, never ''), and the code that made it; resuming the
    folder, or re-checking it, with a checkpoint of other content is refused, naming both."""
    import hashlib
    import json

    from pydrake.common.yaml import yaml_dump_typed

    from mirage_drake.mmipn.names import PACKAGED_CHECKPOINTS
    from mirage_drake.study.reproduce import CheckStudyFolder

    settings = {"participants": 1, "blocks": 1, "seed": 3, "operator": "expert"}
    scenario = LoadScenario(data=ONE_CUBE + "teleop: {mmipn: {checkpoint: ''}}\n")
    folder = tmp_path / "study"
    _FakeFinishedStudy(folder, yaml_dump_typed(scenario), **settings)
    stored = json.loads((folder / "study.json").read_text())
    default_bytes = PACKAGED_CHECKPOINTS["clutter_cues"].read_bytes()
    assert stored["checkpoint"] == {"name": "clutter_cues",
                                    "sha256": hashlib.sha256(default_bytes).hexdigest()}
    assert set(stored["made_by"]) == {"version", "commit", "modified"}
    assert len(RunStudy(scenario, folder, show_progress=False, **settings)) == 4  # Resumes.

    # The same name, other content (a retrained packaged checkpoint): refused, both named.
    stored["checkpoint"]["sha256"] = "0" * 64
    (folder / "study.json").write_text(json.dumps(stored))
    (folder / "study.csv").write_text("participant\n")
    for attempt in (lambda: RunStudy(scenario, folder, show_progress=False, **settings),
                    lambda: CheckStudyFolder(folder)):
        with pytest.raises(StudyError) as refused:
            attempt()
        message = str(refused.value)
        assert "clutter_cues (sha256 000000000000" in message, message
        assert f"clutter_cues (sha256 {hashlib.sha256(default_bytes).hexdigest()[:12]}" in message


def test_a_run_gives_the_same_row_whatever_worker_or_order_it_runs_in(tmp_path):
    """A run's row depends on its seed and settings only: a short VA study run in this
    process in plan order (each run after the others in one process), and in a pool of two
    workers in reverse order (each run first in a fresh worker), gives the same rows."""
    from dataclasses import asdict

    from pydrake.common.yaml import yaml_dump_typed

    from mirage_drake.study.runner import StudyRun, _ExecuteRun

    plan = PlanStudy(participants=1, blocks=2, seed=11, operator="novice",
                     conditions=("baseline", "va"))
    scenario_text = yaml_dump_typed(LoadScenario(data=ONE_CUBE))

    def rows(folder, order, workers):
        (folder / "runs").mkdir(parents=True)
        jobs = [(asdict(run), scenario_text, str(folder)) for run in order]
        return {StudyRun(**{**job[0], "order": tuple(job[0]["order"])}).name: row
                for job, row in RunJobs(_ExecuteRun, jobs, workers=workers,
                                        show_progress=False)}

    in_process = rows(tmp_path / "here", plan, workers=1)
    in_pool = rows(tmp_path / "pool", list(reversed(plan)), workers=2)
    assert in_process == in_pool
    assert all(row["attempts"] >= 1 for row in in_process.values())


def test_a_table_keeps_only_the_readings_every_row_has(tmp_path):
    """A study folder begun before the other readings were measured: a finished run's stored
    row without them, the others with them; the table leaves them out rather than analyse
    them half-filled, and keeps the paper's metrics."""
    import json

    from mirage_drake.study.runner import READING_METRICS, RUNS_FOLDER

    scenario = LoadScenario(data=ONE_CUBE)
    settings = {"participants": 1, "blocks": 1, "seed": 4, "operator": "expert"}
    out = tmp_path / "study"
    full = RunStudy(scenario, out, show_progress=False, **settings)
    assert set(READING_METRICS) <= set(full.columns)
    stored = sorted((out / RUNS_FOLDER).glob("*.json"))[0]
    record = json.loads(stored.read_text())
    record["row"] = {k: v for k, v in record["row"].items() if k not in READING_METRICS}
    stored.write_text(json.dumps(record))
    mixed = RunStudy(scenario, out, show_progress=False, **settings)
    assert not set(READING_METRICS) & set(mixed.columns)
    assert set(TABLE_METRICS) <= set(mixed.columns) and len(mixed) == 4
