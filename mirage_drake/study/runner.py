"""``mirage study``: the paper's 2x2 within-subjects study, run with simulated participants.

Each virtual participant is drawn from the operator population (``ParticipantProfile``) from
its own seed and runs the four conditions in its row of a balanced Latin square, ``blocks``
blocks of four trials each. A participant sees the same cube layouts and prompts in every
condition (common random numbers: one task seed per participant), so the differences between
its conditions come from the systems alone. The operator model never learns the condition.

Layout of ``--out``::

    study.json            the settings (a resumed study must use the same)
    runs/<run>.mcap       every modality of one participant x condition
    runs/<run>.json       its row of the table, written atomically when the run has finished
                          (or taken from another folder: ``reuse_runs_from``, ``study.reuse``)
    study.csv             the tidy table: one row per participant x condition

A run is the unit of work: a killed study loses only the runs in flight, and the same command
on the same ``--out`` runs only what is missing.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from mirage_drake.core.conditions import CONDITIONS, MMIPN_CONDITIONS, VA_CONDITIONS
from mirage_drake.core.errors import StudyError
from mirage_drake.core.execution import RunJobs
from mirage_drake.core.provenance import CodeVersion
from mirage_drake.mmipn.names import CheckpointRecord, DescribeCheckpoint
from mirage_drake.operator_model.mechanics import MECHANICS_METRICS
from mirage_drake.operator_model.profile import LoadOperatorProfile
from mirage_drake.scenario import LoadScenario, Scenario, UpgradeStoredScenario
from mirage_drake.study.plan import RUNS_FOLDER, SETTINGS_FILE, STUDY_TABLE, PlanStudy, StudyRun
from mirage_drake.study.reuse import ReusableRows
from mirage_drake.task.runner import RunTask

__all__ = ["StudyRun", "PlanStudy", "RunStudy", "CheckCheckpoint", "STUDY_TABLE", "TABLE_METRICS"]

# The run summary's task metrics, in the order of ``mirage sim --json``. Wall time is left out
# of the table: it measures this machine, not the participant (it stays in runs/<run>.json).
TABLE_METRICS = ("attempts", "successes", "success_rate", "perfect_blocks", "bad_blocks",
                 "mean_grasp_time_s", "mean_block_time_s", "hand_path_length_m",
                 "distance_per_success_m", "hand_speed_m_s", "sim_time_s")
# The other readings of the paper's words (``mirage_drake.task.metrics``), in the row after them; a
# table made before they were measured lacks them, and is checked without them.
READING_METRICS = ("first_attempt_grasp_time_s", "grasp_time_per_success_s",
                   "hand_path_clutched_m", *MECHANICS_METRICS)


def _WriteAtomically(path: Path, text: str) -> None:
    """Readers see the old file or the whole new one, never a part (crash or kill)."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temporary, path)


def _ExecuteRun(job: tuple[dict, str, str]) -> dict:
    """Runs one participant x condition in a worker, records it, and writes its row."""

    run_fields, scenario_text, out = job
    run = StudyRun(**{**run_fields, "order": tuple(run_fields["order"])})
    scenario = LoadScenario(data=scenario_text, overrides={"teleop": {"condition": run.condition}})
    runs = Path(out) / RUNS_FOLDER
    recording = runs / f"{run.name}.mcap"
    partial = runs / f".{run.name}.mcap.partial"
    result = RunTask(scenario, blocks=run.blocks, operator=run.operator, seed=run.task_seed,
                     participant_seed=run.participant_seed, record=str(partial))
    os.replace(partial, recording)
    summary = result.summary
    row = {"participant": run.participant, "order": "-".join(run.order),
           "position": run.position, "condition": run.condition,
           "va": int(run.condition in VA_CONDITIONS),
           "mmipn": int(run.condition in MMIPN_CONDITIONS),
           "operator": run.operator, "blocks": run.blocks,
           **{key: summary[key] for key in (*TABLE_METRICS, *READING_METRICS)},
           "recording": f"{RUNS_FOLDER}/{recording.name}"}
    _WriteAtomically(runs / f"{run.name}.json",
                     json.dumps({"row": row, "wall_time_s": summary["wall_time_s"]}, indent=1))
    return row


def _Settings(participants, blocks, seed, operator, scenario_text) -> dict:
    """``study.json``: what the runs are (compared on resume), the checkpoint the MMIPN
    conditions run by name and content hash, and the code that made the folder."""
    scenario = LoadScenario(data=scenario_text)
    return {"participants": participants, "blocks": blocks, "seed": seed,
            "operator": operator, "conditions": list(CONDITIONS), "scenario": scenario_text,
            "checkpoint": CheckpointRecord(scenario.teleop.mmipn.checkpoint),
            "made_by": CodeVersion()}


# Not compared on resume: a study may be resumed by a later commit (its rows say nothing of it).
_UNCOMPARED_SETTINGS = ("made_by",)


def CheckCheckpoint(folder: Path, stored: dict, today: dict) -> None:
    """Refuses a study folder whose stored checkpoint is not the one its scenario names
    today (a packaged checkpoint retrained, or the name pointing elsewhere).

    Raises:
        StudyError: naming both.
    """
    recorded = stored.get("checkpoint")
    if recorded is not None and recorded != today:
        raise StudyError(
            f"{folder} was made with the MMIPN checkpoint {DescribeCheckpoint(recorded)}, but "
            f"its scenario names {DescribeCheckpoint(today)} today: its mmipn and mirage runs "
            "would come from another network. Restore that checkpoint file (git keeps the "
            "packaged ones), or start a new --out.")


def _CheckOrWriteSettings(out: Path, settings: dict) -> None:
    path = out / SETTINGS_FILE
    if path.exists():
        try:
            stored = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise StudyError(f"{path} is not valid JSON ({e}); it is not a mirage study folder, "
                             "or it was edited: use a new --out.") from e
        CheckCheckpoint(out, stored, settings["checkpoint"])
        if "scenario" in stored:  # A folder from before fields moved into Drake's configs.
            stored["scenario"] = UpgradeStoredScenario(stored["scenario"])
        changed = [key for key in settings if key not in _UNCOMPARED_SETTINGS + ("checkpoint",)
                   and stored.get(key) != settings[key]]
        if changed:
            raise StudyError(f"{out} holds a study with other settings ({', '.join(changed)} "
                             "differ). Resume it with the same settings, or use a new --out.")
        return
    _WriteAtomically(path, json.dumps(settings, indent=1))


def _FinishedRow(out: Path, run: StudyRun) -> dict | None:
    path = out / RUNS_FOLDER / f"{run.name}.json"
    if not path.exists():
        return None
    return json.loads(path.read_text())["row"]


def RunStudy(scenario: Scenario, out: str | os.PathLike, *, participants: int = 16,
             blocks: int = 10, seed: int = 0, operator: str = "novice", workers: int = 1,
             ray: str | None = None, show_progress: bool = True,
             reuse_runs_from: str | os.PathLike | None = None):
    """Runs (or resumes) the study into ``out`` and returns its table (a pandas DataFrame).

    Args:
        scenario: Everything but the condition, which each run sets.
        out: The study folder (see the module's docstring); resumed when it exists.
        participants: Virtual participants, drawn from ``operator``'s population.
        blocks: Blocks of four trials per condition (the paper: 10).
        seed: The study's seed: the same seed gives the same table.
        operator: An operator profile name or a YAML file.
        workers, ray: Where the runs go (see ``RunJobs``).
        show_progress: A progress bar with an ETA on stderr.
        reuse_runs_from: Another study folder whose finished runs that are the same
            computation are taken instead of run (``study.reuse``: the same runs and scenario,
            or for ``baseline`` and ``va`` the same but for ``teleop.mmipn``); each such
            ``runs/<run>.json`` names where it came from (``reused_from``).

    Raises:
        StudyError: bad settings, a folder holding another study, or failed runs (the others
            are kept; running again retries the failed ones).
    """
    # Lazy: pandas (half a second) loads only to write or read the table.
    import pandas as pd

    LoadOperatorProfile(operator)  # A bad profile fails here, not in every worker.
    if Path(operator).suffix in (".yaml", ".yml"):
        operator = str(Path(operator).resolve())
    out = Path(out)
    plan = PlanStudy(participants=participants, blocks=blocks, seed=seed, operator=operator)
    scenario_text = yaml_dump_typed(scenario)
    reusable = {}
    if reuse_runs_from is not None:  # Refused before anything is written.
        reusable = ReusableRows(reuse_runs_from, plan, scenario_text, out, MMIPN_CONDITIONS)
    (out / RUNS_FOLDER).mkdir(parents=True, exist_ok=True)
    _CheckOrWriteSettings(out, _Settings(participants, blocks, seed, operator, scenario_text))
    for run in plan:
        if run.name in reusable and _FinishedRow(out, run) is None:
            _WriteAtomically(out / RUNS_FOLDER / f"{run.name}.json",
                             json.dumps(reusable[run.name], indent=1))
    rows = {run.name: _FinishedRow(out, run) for run in plan}
    todo = [run for run in plan if rows[run.name] is None]
    jobs = [(asdict(run), scenario_text, str(out)) for run in todo]
    for job, row in RunJobs(_ExecuteRun, jobs, workers=workers, ray=ray, description="study runs",
                            already_done=len(plan) - len(todo), show_progress=show_progress,
                            label=lambda job: StudyRun(**job[0]).name):
        rows[StudyRun(**job[0]).name] = row
    table = pd.DataFrame([rows[run.name] for run in plan])
    # A folder begun before the other readings were measured mixes rows with and without them:
    # the table keeps only the readings every row has, so none is analysed half-filled.
    partial = [c for c in READING_METRICS if c in table.columns
               and any(c not in rows[run.name] for run in plan)]
    table = table.drop(columns=partial)
    _WriteAtomically(out / STUDY_TABLE, table.to_csv(index=False))
    return table
