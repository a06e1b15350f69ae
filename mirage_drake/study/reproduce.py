"""Keeps committed study results honest: rerun one participant of a study folder, compare rows.

A study folder (``mirage study --out DIR``, and those committed under ``docs/results/``) holds
its settings (``study.json``: participants, blocks, seed, operator and the full scenario) and
its table (``study.csv``). With today's code the same settings must give the same rows. This
module reruns one participant's four runs from the stored settings, in a temporary folder,
and lists every cell that differs. ``scripts/check_results`` runs it on every committed study;
run it before committing code that could change results, and regenerate what it reports.

    python -m mirage_drake.study.reproduce docs/results/study_novice_16x1_cues [--participant 1]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

from mirage_drake.core.errors import StudyError
from mirage_drake.core.execution import RunJobs
from mirage_drake.mmipn.names import CheckpointRecord
from mirage_drake.scenario import LoadScenario, UpgradeStoredScenario
from mirage_drake.study.runner import (
    READING_METRICS,
    RUNS_FOLDER,
    SETTINGS_FILE,
    STUDY_TABLE,
    TABLE_METRICS,
    CheckCheckpoint,
    PlanStudy,
    StudyRun,
    _ExecuteRun,
)

# Relative tolerance on metric values: the table is written as CSV text (shortest round-trip
# floats), so equal runs give equal values to the last digit; this only absorbs the parsing.
RELATIVE_TOLERANCE = 1e-9
COMPARED_COLUMNS = ("participant", "order", "position", "condition", "va", "mmipn", "blocks",
                    *TABLE_METRICS)


@dataclass(frozen=True)
class Difference:
    """One cell of the committed table that today's code does not give again."""

    run: str  # e.g. p01_3_mmipn
    column: str
    committed: object
    today: object


def _Missing(value) -> bool:
    """No value: an empty CSV cell, None, or NaN (e.g. distance per success without one)."""
    if value is None:
        return True
    if isinstance(value, str):
        return value.strip() in ("", "nan", "NaN")
    return isinstance(value, float) and math.isnan(value)


def _Same(committed, today) -> bool:
    if _Missing(committed) or _Missing(today):
        return _Missing(committed) and _Missing(today)
    try:
        a, b = float(committed), float(today)
    except (TypeError, ValueError):
        return str(committed) == str(today)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=RELATIVE_TOLERANCE, abs_tol=1e-12)


def CheckStudyFolder(folder: str | Path, *, participant: int = 1, workers: int = 1,
                     execute=_ExecuteRun, show_progress: bool = False) -> list[Difference]:
    """Reruns ``participant``'s runs of the study in ``folder`` and compares them with its table.

    Args:
        folder: A study folder with ``study.json`` and ``study.csv``.
        participant: Which participant to rerun (from 1).
        workers: Processes for its four runs.
        execute: The function that runs one job (the study's own; tests replace it).
        show_progress: A progress bar on stderr.

    Returns:
        Every differing cell (empty: the committed rows reproduce).

    Raises:
        StudyError: the folder is not a study folder, or has no such participant.
    """
    # Lazy: pandas (half a second) loads only to write or read the table.
    import pandas as pd

    folder = Path(folder)
    settings_path, table_path = folder / SETTINGS_FILE, folder / STUDY_TABLE
    if not settings_path.exists() or not table_path.exists():
        raise StudyError(f"{folder} is not a study folder: it needs {SETTINGS_FILE} and "
                         f"{STUDY_TABLE} (as `mirage study --out DIR` writes them).")
    settings = json.loads(settings_path.read_text())
    settings["scenario"] = UpgradeStoredScenario(settings["scenario"])
    CheckCheckpoint(folder, settings, CheckpointRecord(
        LoadScenario(data=settings["scenario"]).teleop.mmipn.checkpoint))
    if not 1 <= participant <= settings["participants"]:
        raise StudyError(f"{folder} has participants 1 to {settings['participants']}; "
                         f"--participant {participant} is not one of them.")
    operator = settings["operator"]
    plan = [run for run in PlanStudy(participants=settings["participants"],
                                     blocks=settings["blocks"], seed=settings["seed"],
                                     operator=operator,
                                     conditions=tuple(settings["conditions"]))
            if run.participant == participant]
    table = pd.read_csv(table_path, dtype=str, keep_default_na=False)
    committed = {run.name: None for run in plan}
    for _, row in table[table["participant"] == str(participant)].iterrows():
        name = StudyRun(participant, tuple(row["order"].split("-")), row["condition"], 0, 0,
                        int(row["blocks"]), operator).name
        committed[name] = row
    differences = []
    with tempfile.TemporaryDirectory(prefix="mirage-reproduce-") as out:
        (Path(out) / RUNS_FOLDER).mkdir()
        jobs = [(asdict(run), settings["scenario"], out) for run in plan]
        for job, row in RunJobs(execute, jobs, workers=workers, description="reproduce runs",
                                show_progress=show_progress,
                                label=lambda job: StudyRun(**job[0]).name):
            name = StudyRun(**{**job[0], "order": tuple(job[0]["order"])}).name
            stored = committed.get(name)
            if stored is None:
                differences.append(Difference(name, "(row)", "missing", "present"))
                continue
            # The other readings where the committed table has them (one made before they
            # were measured lacks them).
            readings = [c for c in READING_METRICS if c in stored.index]
            for column in (*COMPARED_COLUMNS, *readings):
                if not _Same(stored[column], row[column]):
                    differences.append(Difference(name, column, stored[column], row[column]))
    return sorted(differences, key=lambda d: (d.run, COMPARED_COLUMNS.index(d.column)
                                              if d.column in COMPARED_COLUMNS else -1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="scripts/check_results",
        description="Rerun one participant of each study folder from its stored settings and "
                    "compare the rows with its study.csv; exit 1 if any cell differs.")
    parser.add_argument("folders", nargs="+", help="study folders (docs/results/*)")
    parser.add_argument("--participant", type=int, default=1,
                        help="the participant to rerun (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=2,
                        help="processes for the runs (default: %(default)s)")
    args = parser.parse_args(argv)
    failed = False
    for folder in args.folders:
        try:
            differences = CheckStudyFolder(folder, participant=args.participant,
                                           workers=args.workers, show_progress=True)
        except StudyError as e:
            print(f"check_results: {e}", file=sys.stderr)
            return 2
        if differences:
            failed = True
            print(f"{folder}: participant {args.participant} does NOT reproduce "
                  f"({len(differences)} cells differ); regenerate it with the command in its "
                  "README:")
            for d in differences:
                print(f"  {d.run:16s} {d.column:24s} committed {d.committed!s:>22s}   "
                      f"today {d.today!s:>22s}")
        else:
            print(f"{folder}: participant {args.participant} reproduces "
                  f"({len(COMPARED_COLUMNS)} columns x 4 runs equal)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
