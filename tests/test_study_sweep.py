"""`mirage sweep`: a small study per value of one choice, resumed, and one table of effects."""

import json

import pandas as pd
import pytest

from mirage_drake.core.errors import StudyError
from mirage_drake.study.sweep import SWEEP_TABLE, ParseSetting, RunSweep, ValueFolder

ONE_CUBE = "cubes:\n  cubes:\n    - {name: red, rgba: [0.85, 0.10, 0.10, 1.0]}\n"


def test_a_setting_is_one_path_and_two_or_more_values():
    assert ParseSetting("teleop.admittance.stiffness=30,60") == ("teleop.admittance.stiffness",
                                                                 [30, 60])
    for bad in ("teleop.admittance.stiffness=30", "=1,2", "stiffness"):
        with pytest.raises(StudyError, match="at least two values"):
            ParseSetting(bad)


def test_a_sweep_runs_a_study_per_value_resumes_and_writes_one_table(tmp_path):
    """An operator field at two values, three participants (the fewest the analysis takes) of
    one block with one cube: a study folder per value with its operator profile, and one table
    with every metric and effect at each value; the same call again runs nothing (every run's
    file untouched) and gives the same table; another sweep in the folder is refused."""
    scenario = tmp_path / "one_cube.yaml"
    scenario.write_text(ONE_CUBE)
    out = tmp_path / "sweep"
    settings = dict(scenario_file=scenario, participants=3, blocks=1, seed=2, operator="expert",
                    workers=2, show_progress=False)
    table = RunSweep("operator.reach.height_tolerance", [0.01, 0.04], out, **settings)
    for value in (0.01, 0.04):
        folder = ValueFolder(out, "operator.reach.height_tolerance", value)
        assert "height_tolerance: " + str(value) in (folder / "operator.yaml").read_text()
        assert len(list((folder / "runs").glob("*.json"))) == 12
        rows = table[table["value"] == value]
        assert {"success_rate", "mean_grasp_time_s"} <= set(rows["metric"])
        assert set(rows["effect"]) == {"va", "mmipn", "va:mmipn"}
    written = pd.read_csv(out / SWEEP_TABLE)
    assert len(written) == len(table) and set(written["value"]) == {0.01, 0.04}
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("runs/*.json")}
    again = RunSweep("operator.reach.height_tolerance", [0.01, 0.04], out, **settings)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("runs/*.json")} == stamps
    pd.testing.assert_frame_equal(again, table)
    assert json.loads((out / "sweep.json").read_text())["values"] == [0.01, 0.04]
    with pytest.raises(StudyError, match="holds another sweep"):
        RunSweep("operator.reach.height_tolerance", [0.01, 0.02], out, **settings)
