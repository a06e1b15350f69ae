"""`mirage dataset` resumes a killed run: finished subjects are kept, only missing ones run.

The collector of one subject is the real simulated task elsewhere (tests/test_sim.py); here it
is replaced by synthetic samples, since what is tested is the bookkeeping around it.
"""

import numpy as np
import pytest

from mirage_drake.core.errors import MirageError
from mirage_drake.mmipn import dataset as ds
from mirage_drake.scenario import LoadScenario
from mirage_drake.task import dataset_generation


class _Interrupted(Exception):
    pass


@pytest.fixture
def collector(monkeypatch):
    """Synthetic samples per subject (the subject's seed decides them); records the calls."""
    calls = []

    def collect(job):
        subject, subject_seed, _, samples_per_subject, _, _ = job
        calls.append(subject)
        arrays = ds.MakeSyntheticDataset(samples_per_subject, seed=subject_seed % 1000,
                                         image_size=16)
        keys = [key for key in dataset_generation._SAMPLE_KEYS if key != "subject"]
        return [{**{key: arrays[key][i] for key in keys}, "subject": subject}
                for i in range(samples_per_subject)]

    monkeypatch.setattr(dataset_generation, "_CollectSubject", collect)
    return calls


def _generate(out, **overrides):
    settings = dict(subjects=3, samples_per_subject=4, seed=7, operator="novice")
    settings.update(overrides)
    return dataset_generation.GenerateDataset(LoadScenario(), out, **settings)


def test_a_killed_dataset_resumes_with_the_missing_subjects_and_equals_a_whole_run(
        tmp_path, collector):
    def stop_after_first(line):
        if line.startswith("subject"):
            raise _Interrupted  # Killed once the first subject is kept.

    with pytest.raises(_Interrupted):
        _generate(tmp_path / "resumed", progress=stop_after_first)
    parts = tmp_path / "resumed" / dataset_generation.PARTS_FOLDER
    assert sorted(p.name for p in parts.glob("subject_*.npz")) == ["subject_0000.npz"]
    assert collector == [0]
    said = []
    _generate(tmp_path / "resumed", progress=said.append)
    assert collector == [0, 1, 2]  # Subject 0 was not run again.
    assert said[0] == "resuming: 1 of 3 subjects already done"
    assert not parts.exists()
    _generate(tmp_path / "whole")
    resumed, whole = ds.load_dataset(tmp_path / "resumed"), ds.load_dataset(tmp_path / "whole")
    assert resumed.keys() == whole.keys()
    for key in whole:
        np.testing.assert_array_equal(resumed[key], whole[key], err_msg=key)
    np.testing.assert_array_equal(whole["subject"], np.repeat([0, 1, 2], 4))


def test_a_dataset_in_progress_refuses_other_settings(tmp_path, collector):
    with pytest.raises(_Interrupted):
        _generate(tmp_path / "d", progress=lambda line: (_ for _ in ()).throw(_Interrupted))
    with pytest.raises(MirageError, match="other settings.*--samples-per-subject 4"):
        _generate(tmp_path / "d", samples_per_subject=5)
    assert collector == [0]


def test_a_subject_short_of_the_decisions_asked_is_said(tmp_path, monkeypatch):
    """A subject whose task ended before enough decisions is reported, with what was asked."""
    def collect(job):
        subject, subject_seed, _, samples_per_subject, _, _ = job
        n = samples_per_subject - (2 if subject == 1 else 0)
        arrays = ds.MakeSyntheticDataset(n, seed=subject_seed % 1000, image_size=16)
        keys = [key for key in dataset_generation._SAMPLE_KEYS if key != "subject"]
        return [{**{key: arrays[key][i] for key in keys}, "subject": subject} for i in range(n)]

    monkeypatch.setattr(dataset_generation, "_CollectSubject", collect)
    said = []
    _generate(tmp_path / "d", progress=said.append)
    assert said == ["subject 1/3: 4 samples",
                    "subject 2/3: 2 samples (of 4 asked: its budget of blocks ended first)",
                    "subject 3/3: 4 samples"]


@pytest.mark.parametrize("scenario", ["default", "clutter6", "clutter8"])
@pytest.mark.parametrize("samples_per_subject", [1, 4, 25, 40, 125])
def test_a_subject_that_grasps_every_cube_at_once_fills_its_samples(scenario, samples_per_subject):
    """The blocks budgeted for a subject (``BlockBudget``) hold the decisions asked with room
    to spare, counted by the task's own rules: a block is four trials whatever the number of
    cubes (an earlier budget divided by the cubes, and clutter datasets came out short)."""
    from mirage_drake.task.logic import TaskLogic

    cubes = LoadScenario(filename=scenario).cubes.cubes
    blocks = dataset_generation.BlockBudget(samples_per_subject, len(cubes))
    task = TaskLogic([f"cube{i}" for i in range(len(cubes))], blocks, np.random.default_rng(0))
    decisions, time = 0, 0.0
    task.StartBlock(time)
    while not task.done:
        task.StartAttempt(time)
        events = task.RecordAttempt(time + 1.0, "success")
        decisions, time = decisions + 1, time + 1.0
        if any(event["type"] == "block_end" for event in events) and not task.done:
            task.StartBlock(time)
    assert decisions >= samples_per_subject + 4  # A block to spare, at least.


def test_a_subject_reports_its_progress_about_ten_times(capsys):
    """A worker says how far its subject is (a subject of 125 takes most of an hour): at each
    ``asked // 10`` decisions, before the last (which the run reports)."""
    report = dataset_generation.SubjectProgress(1, 3, 25)
    for count in range(1, 26):
        report(count)
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(" (")[0] for line in lines] == [
        f"subject 2/3: {n} of 25 decisions" for n in range(2, 25, 2)]
    assert all(line.endswith(" min)") for line in lines)
    few = dataset_generation.SubjectProgress(0, 1, 3)
    for count in (1, 2, 3):
        few(count)
    assert [line.split(" (")[0] for line in capsys.readouterr().err.splitlines()] == [
        "subject 1/1: 1 of 3 decisions", "subject 1/1: 2 of 3 decisions"]
