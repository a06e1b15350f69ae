"""The committed-results check: it finds a drifted cell and passes rows that reproduce."""

from pathlib import Path

import pandas as pd
import pytest

from mirage_drake.core.errors import StudyError
from mirage_drake.study.reproduce import CheckStudyFolder, main
from mirage_drake.study.runner import StudyRun

STUDY = Path(__file__).resolve().parents[1] / "docs" / "results" / "study_novice_16x1_cues"


def _committed_rows():
    table = pd.read_csv(STUDY / "study.csv")
    return {(int(r.participant), r.condition): r._asdict() for r in table.itertuples()}


def _replaying(changes=None):
    """A stand-in for running a job: the committed row, with ``changes`` applied to one run."""
    rows = _committed_rows()

    def execute(job):
        run = StudyRun(**{**job[0], "order": tuple(job[0]["order"])})
        row = dict(rows[(run.participant, run.condition)])
        if changes and run.condition in changes:
            row.update(changes[run.condition])
        return row

    return execute


def test_rows_that_reproduce_give_no_differences():
    """Every run of participant 1 returning its committed row: nothing differs."""
    assert CheckStudyFolder(STUDY, participant=1, execute=_replaying()) == []


def test_a_drifted_cell_is_reported_with_both_values():
    """One metric of one run changed (as issue 16 found: mmipn 6 attempts, 2 successes against
    the committed 5 and 4): exactly those cells are reported, committed beside today."""
    committed = _committed_rows()[(1, "mmipn")]
    differences = CheckStudyFolder(STUDY, participant=1, execute=_replaying(
        {"mmipn": {"attempts": committed["attempts"] + 1,
                   "successes": committed["successes"] - 2}}))
    assert [(d.column, d.today) for d in differences] == [
        ("attempts", committed["attempts"] + 1), ("successes", committed["successes"] - 2)]
    assert all(d.run.endswith("_mmipn") for d in differences)


def test_the_command_exits_1_on_drift_and_refuses_a_folder_that_is_no_study(tmp_path, capsys,
                                                                            monkeypatch):
    """scripts/check_results's entry point: exit 1 and the cells on drift; 2 and what a study
    folder needs on a wrong folder."""
    import mirage_drake.study.reproduce as reproduce

    real = reproduce.CheckStudyFolder
    monkeypatch.setattr(reproduce, "CheckStudyFolder", lambda folder, **kw: real(
        folder, participant=kw["participant"], execute=_replaying({"va": {"sim_time_s": -1}})))
    assert main([str(STUDY)]) == 1
    assert "does NOT reproduce" in capsys.readouterr().out
    monkeypatch.setattr(reproduce, "CheckStudyFolder", real)
    assert main([str(tmp_path)]) == 2
    assert "study.json" in capsys.readouterr().err
    with pytest.raises(StudyError, match="participants 1 to 16"):
        CheckStudyFolder(STUDY, participant=17)


def test_a_missing_value_matches_only_a_missing_value():
    """A CSV's empty cell (no successful grasp: no distance per success) equals today's None or
    NaN, and nothing else."""
    from mirage_drake.study.reproduce import _Same

    assert _Same("", None) and _Same("", float("nan")) and _Same("nan", None)
    assert not _Same("", 0.0) and not _Same("1.5", None)
    assert _Same("1.5", 1.5) and not _Same("1.5", 1.6)
