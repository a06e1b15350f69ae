"""``mirage sweep``: one of this project's choices at several values, a small study at each,
and one table of every effect at every value.

A simulated study's effects may hang on choices the paper does not fix (the admittance's M, C,
K, its minimum distance and offset cap; the simulated operator's height tolerance, correction
threshold, look delay). A sweep runs the same small study (participants, blocks, seed) once per
value of one such parameter and writes ``sweep.csv``: for every value, metric and effect, the
test, F, p, the generalised eta squared, whether it is significant, its direction (a main
effect: the mean with the factor minus without) and the paper's answer, so a reader sees which
conclusions depend on the choice. Every value is reported; none is picked.

The parameter is a scenario field by its path (``teleop.admittance.stiffness``) or, under
``operator.``, a field of the operator profile (``operator.reach.height_tolerance``). Each
value's study is a folder of its own in the sweep's folder (``teleop.admittance.stiffness=30``),
resumed like any study: the same command after a stop runs only what is missing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from mirage_drake.core.errors import StudyError
from mirage_drake.operator_model.profile import LoadOperatorProfile
from mirage_drake.scenario import DEFAULT_SCENARIO_FILE, LoadScenario, PackagedScenarioFile
from mirage_drake.study.report import comparison_with_paper
from mirage_drake.study.runner import RunStudy
from mirage_drake.study.statistics import CONDITIONS, analyze_table

SWEEP_TABLE = "sweep.csv"
SWEEP_SETTINGS = "sweep.json"
OPERATOR_PREFIX = "operator."
SWEEP_COLUMNS = ("parameter", "value", "metric", "effect", "test", "F", "p", "eta2",
                 "significant", "direction", "paper", "agree", "baseline", "va", "mmipn",
                 "mirage")


def ParseSetting(text: str) -> tuple[str, list]:
    """``PATH=V1,V2,...`` as the path and the values (each read as YAML: 30 is a number).

    Raises:
        StudyError: not of that form, or fewer than two values.
    """
    path, separator, values = text.partition("=")
    parsed = [yaml.safe_load(v) for v in values.split(",") if v.strip()]
    if not separator or not path.strip() or len(parsed) < 2:
        raise StudyError(f"--set {text!r}: give one parameter and at least two values, e.g. "
                         "--set teleop.admittance.stiffness=30,60,120 or --set "
                         "operator.reach.height_tolerance=0.01,0.02,0.04.")
    return path.strip(), parsed


def _Nested(path: str, value) -> dict:
    document = value
    for name in reversed(path.split(".")):
        document = {name: document}
    return document


def ValueFolder(out: Path, path: str, value) -> Path:
    """The study folder of one value."""
    return Path(out) / f"{path}={value}"


def _Study(path: str, value, scenario_file, operator: str, folder: Path):
    """The scenario and the operator (a name or a profile file) of one value's study."""

    base = scenario_file or PackagedScenarioFile(DEFAULT_SCENARIO_FILE.removesuffix(".yaml"))
    if not path.startswith(OPERATOR_PREFIX):
        return LoadScenario(filename=base, data=yaml.safe_dump(_Nested(path, value))), operator
    folder.mkdir(parents=True, exist_ok=True)
    profile = folder / "operator.yaml"
    text = yaml.safe_dump({"base": operator, **_Nested(path.removeprefix(OPERATOR_PREFIX),
                                                       value)}, sort_keys=False)
    profile.write_text(f"# The sweep's operator: {operator} with {path} = {value}.\n{text}")
    LoadOperatorProfile(str(profile))  # A bad field fails here, naming it.
    return LoadScenario(filename=base), str(profile)


def _Direction(table, metric: str, effect: str):
    if effect not in ("va", "mmipn"):
        return None
    values = table[[effect, metric]].dropna()
    return float(values[values[effect] == 1][metric].mean()
                 - values[values[effect] == 0][metric].mean())


def _Rows(path: str, value, table) -> list[dict]:
    """One value's effects, with the paper's answer beside each it reports."""

    results = analyze_table(table)
    paper = comparison_with_paper(results.table, results).set_index(["metric", "effect"])
    means = results.table.groupby("condition")
    rows = []
    for _, stat in results.statistics.iterrows():
        key = (stat["metric"], stat["effect"])
        rows.append({
            "parameter": path, "value": value, "metric": stat["metric"],
            "effect": stat["effect"], "test": stat["test"], "F": stat["F"], "p": stat["p"],
            "eta2": stat["eta2"], "significant": bool(stat["significant"]),
            "direction": _Direction(results.table, stat["metric"], stat["effect"]),
            "paper": paper.loc[key, "paper"] if key in paper.index else "",
            "agree": paper.loc[key, "agree"] if key in paper.index else "",
            **{c: float(means[stat["metric"]].mean().get(c, float("nan")))
               for c in CONDITIONS}})
    return rows


def RunSweep(path: str, values: list, out: str | os.PathLike, *, scenario_file=None,
             participants: int = 8, blocks: int = 2, seed: int = 0, operator: str = "novice",
             workers: int = 1, ray: str | None = None, show_progress: bool = True):
    """Runs (or resumes) the sweep into ``out``; returns its table (a pandas DataFrame) and
    writes it to ``out/sweep.csv``.

    Raises:
        StudyError: a folder holding another sweep, bad settings, or failed runs (the finished
            ones are kept; the same command resumes).
    """
    # Lazy: pandas (half a second) loads only to write or read the table.
    import pandas as pd

    out = Path(out)
    settings = {"parameter": path, "values": values, "participants": participants,
                "blocks": blocks, "seed": seed, "operator": operator,
                "scenario": str(scenario_file) if scenario_file else None}
    stored = out / SWEEP_SETTINGS
    if stored.exists() and json.loads(stored.read_text()) != settings:
        raise StudyError(f"{out} holds another sweep ({stored}: "
                         f"{json.loads(stored.read_text())}); give another --out, or delete "
                         "the folder to start again.")
    out.mkdir(parents=True, exist_ok=True)
    stored.write_text(json.dumps(settings, indent=1))
    rows = []
    for value in values:
        folder = ValueFolder(out, path, value)
        scenario, value_operator = _Study(path, value, scenario_file, operator, folder)
        if show_progress:
            print(f"mirage sweep: {path} = {value} -> {folder}", flush=True)
        table = RunStudy(scenario, folder, participants=participants, blocks=blocks, seed=seed,
                         operator=value_operator, workers=workers, ray=ray,
                         show_progress=show_progress)
        rows += _Rows(path, value, table)
    frame = pd.DataFrame(rows, columns=list(SWEEP_COLUMNS))
    frame.to_csv(out / SWEEP_TABLE, index=False)
    return frame
