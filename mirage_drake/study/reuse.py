"""Runs a study can take from another study folder instead of simulating them again.

Comparing two MMIPN checkpoints (or snap radii) is two studies that differ in one scenario
line, ``teleop.mmipn``, which acts only in the MMIPN planner: the ``baseline`` and ``va`` runs
of the two are the same simulation. And a study grown from 8 to 16 participants repeats the
first 8's runs. ``ReusableRows`` finds, for each planned run, a finished one of another folder
that is the same computation, so ``mirage study --reuse-runs-from DIR`` runs only the rest.

A run is reused only when it is the same run (participant, condition order, seeds, blocks,
operator: ``StudyRun``) under the same scenario, or the same scenario but for ``teleop.mmipn``
when the condition has no MMIPN planner. The condition itself is not compared: each run sets
it. Nothing else is trusted: the physics, the cubes, the operator profile file and everything
in ``teleop`` but ``mmipn`` must be equal.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from mirage_drake.core.errors import StudyError
from mirage_drake.core.yaml_schema import LoadYamlKeepingTags
from mirage_drake.mmipn.names import CheckpointRecord
from mirage_drake.scenario import LoadScenario, UpgradeStoredScenario
from mirage_drake.study.plan import RUNS_FOLDER, SETTINGS_FILE, STUDY_TABLE, PlanStudy


def _ScenarioWithout(scenario_text: str, *, keep_mmipn: bool) -> dict:
    """The scenario as today's code reads it (keys added since a folder was written take their
    defaults, as ``study.reproduce`` reruns it), without the condition (each run sets it) and,
    unless ``keep_mmipn``, without ``teleop.mmipn``."""
    scenario = LoadYamlKeepingTags(yaml_dump_typed(LoadScenario(data=scenario_text))) or {}
    teleop = dict(scenario.get("teleop") or {})
    teleop.pop("condition", None)
    if not keep_mmipn:
        teleop.pop("mmipn", None)
    return {**scenario, "teleop": teleop}


def _SourceRows(source: Path, source_plan) -> dict[str, dict]:
    """The finished runs of ``source`` by run name: ``runs/<run>.json`` where it is kept, else
    the row of ``study.csv`` (committed folders keep only the table), named by its plan."""
    names = {(run.participant, run.condition): run.name for run in source_plan}
    rows = {}
    table = source / STUDY_TABLE
    if table.exists():
        # Lazy: pandas (half a second) loads only to write or read the table.
        import pandas as pd

        # round_trip: the floats come back exactly as written, so a reused row is the same text.
        frame = pd.read_csv(table, float_precision="round_trip")
        for record in frame.to_dict(orient="records"):
            record = {k: (v.item() if hasattr(v, "item") else v) for k, v in record.items()}
            name = names.get((record["participant"], record["condition"]))
            if name is not None:
                rows[name] = {"row": record, "wall_time_s": None}
    runs = source / RUNS_FOLDER
    if runs.is_dir():
        for path in runs.glob("*.json"):
            rows[path.stem] = json.loads(path.read_text())
    return rows


def ReusableRows(source: str | os.PathLike, plan, scenario_text: str, out: str | os.PathLike,
                 mmipn_conditions) -> dict[str, dict]:
    """The runs of ``plan`` that ``source`` has finished as the same computation (see the
    module docstring), each as the content of its ``runs/<run>.json`` here: the source's row
    (its recording's path made relative to ``out``), its wall time, and ``reused_from``.

    Raises:
        StudyError: ``source`` is not a study folder, or nothing of it can be reused (other
            settings: the message says which).
    """
    source = Path(source)
    settings_file = source / SETTINGS_FILE
    if not settings_file.exists():
        raise StudyError(f"--reuse-runs-from {source}: no {SETTINGS_FILE} there; give a "
                         "folder that `mirage study` wrote.")
    try:
        settings = json.loads(settings_file.read_text())
        source_plan = PlanStudy(participants=settings["participants"],
                                blocks=settings["blocks"], seed=settings["seed"],
                                operator=settings["operator"])
        source_scenario = UpgradeStoredScenario(settings["scenario"])
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise StudyError(f"--reuse-runs-from {source}: {settings_file} is not a study's "
                         f"settings ({e}).") from e
    # The same MMIPN settings run the same network only if the checkpoint's content is too.
    same_network = settings.get("checkpoint") == CheckpointRecord(
        LoadScenario(data=scenario_text).teleop.mmipn.checkpoint)
    same_scenario = same_network and (_ScenarioWithout(scenario_text, keep_mmipn=True)
                                      == _ScenarioWithout(source_scenario, keep_mmipn=True))
    same_but_mmipn = (_ScenarioWithout(scenario_text, keep_mmipn=False)
                      == _ScenarioWithout(source_scenario, keep_mmipn=False))
    if not same_but_mmipn:
        raise StudyError(f"--reuse-runs-from {source}: its scenario differs from this study's "
                         "in more than teleop.mmipn (and the condition), so none of its runs is "
                         "this study's: run without --reuse-runs-from.")
    source_runs = {run.name: run for run in source_plan}
    finished = _SourceRows(source, source_plan)
    reused = {}
    for run in plan:
        theirs = source_runs.get(run.name)
        if theirs is None or asdict(theirs) != asdict(run) or run.name not in finished:
            continue
        if not same_scenario and run.condition in mmipn_conditions:
            continue  # The planner these runs have is the part that differs.
        content = finished[run.name]
        row = dict(content["row"])
        recording = row.get("recording")
        if isinstance(recording, str) and recording:
            row["recording"] = os.path.relpath(source / recording, Path(out))
        reused[run.name] = {"row": row, "wall_time_s": content.get("wall_time_s"),
                            "reused_from": str(source / RUNS_FOLDER / run.name)}
    if not reused:
        raise StudyError(f"--reuse-runs-from {source}: none of its runs is one of this study's "
                         "(other participants, seed, blocks or operator, or not finished).")
    return reused
