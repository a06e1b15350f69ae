"""Metrics, baselines, the modality ablation (the paper's Table 1) and checkpoint evaluation.

Metrics, on estimates and true target positions (m in, mm out):

- ``mae_mm``: mean absolute error over samples *and coordinates*, mean |e_xyz| (mm): the
  training loss (L1), as Keras' MAE that the paper's numbers appear to use.
- ``mse_mm2``: mean squared error over samples and coordinates (mm^2).
- ``mape_pct``: mean over samples of |e| / |p_true| (Euclidean norms, robot base frame), in %.
  The paper does not define its MAPE; its values (11.8 % at 15.2 mm MAE) are far above
  |e| / |p| for targets ~0.5 m from the base, so it is probably Keras' per-coordinate
  mean |e_i| / |p_i|, which explodes when a coordinate is near 0 (x crosses 0 on the table, the
  cubes' z is 2.5 cm). We report the norm-based ratio, which stays finite; the per-coordinate
  one is ``per_coordinate_mape_pct`` for comparison, not in the JSON.
- ``selection_accuracy``: the share of samples whose estimate is nearer the true target cube than
  any other candidate object.

Baselines (no learning): ``vertical`` (straight below the gripper: the last robot x, y and the
objects' mean height, what the system does without MMIPN), ``nearest_gripper`` (the object
nearest the last robot position), ``nearest_gaze`` (the object with the least mean distance to
the gaze rays, both eyes and all T frames, rays taken to the robot frame with the dataset's
headset-to-robot calibration).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch

from mirage_drake.mmipn.dataset import DEFAULT_HEADSET_TO_ROBOT_MATRIX, SubsetArrays, load_dataset
from mirage_drake.mmipn.model import MODALITIES, GazeRayDistances
from mirage_drake.mmipn.names import DEFAULT_CHECKPOINT_NAME, ResolveCheckpoint
from mirage_drake.mmipn.selection import selection_accuracy, selection_correct
from mirage_drake.mmipn.train import load_checkpoint, predict, split_indices, train_restarts

METRIC_KEYS = ("mae_mm", "mse_mm2", "mape_pct", "selection_accuracy")
BASELINES = ("vertical", "nearest_gripper", "nearest_gaze")
_PAPER_NAMES = {None: ("MMIPN", "all modalities"), "gaze": ("MMIPN-1", "without gaze"),
                "robot": ("MMIPN-2", "without robot's action"),
                "objects": ("MMIPN-3", "without object positions"),
                "image": ("MMIPN-4", "without observing image")}


def per_coordinate_mape_pct(estimate: np.ndarray, true: np.ndarray) -> float:
    """Keras-style MAPE, mean |e_i| / max(|p_i|, 1e-7) over samples and coordinates (%)."""
    true = np.asarray(true, dtype=float)
    return float(100 * np.mean(np.abs(np.asarray(estimate) - true)
                               / np.maximum(np.abs(true), 1e-7)))


def mcnemar_exact_p(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar test: the chance, if both pick right equally often, of
    discordant decisions split at least this unevenly (a binomial test at 1/2 on them)."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_first, only_second) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def _Paired(model_correct: np.ndarray, rule_correct: np.ndarray) -> dict:
    """The decisions only the model or only the rule picks right, and McNemar's p."""
    return _PairedCounts(int(np.sum(model_correct & ~rule_correct)),
                         int(np.sum(rule_correct & ~model_correct)))


def _PairedCounts(only_model: int, only_rule: int) -> dict:
    return {"only_model": only_model, "only_rule": only_rule,
            "p": mcnemar_exact_p(only_model, only_rule)}


def metrics(estimate: np.ndarray, arrays: dict) -> dict:
    """The four metrics of ``estimate`` (N, 3) (m) against ``arrays`` (see the module docs)."""
    true = np.asarray(arrays["target_position"], dtype=float)
    error = np.asarray(estimate, dtype=float) - true
    return {
        "mae_mm": float(np.abs(error).mean() * 1000),
        "mse_mm2": float((error ** 2).mean() * 1e6),
        "mape_pct": float(100 * np.mean(np.linalg.norm(error, axis=1)
                                        / np.maximum(np.linalg.norm(true, axis=1), 1e-9))),
        "selection_accuracy": selection_accuracy(estimate, arrays["objects_positions"],
                                                 arrays["target_index"]),
    }


def vertical_baseline(arrays: dict) -> np.ndarray:
    """Straight below the last robot position, at the objects' mean height (N, 3)."""
    estimate = np.array(arrays["robot_positions"][:, -1], dtype=float)
    estimate[:, 2] = np.asarray(arrays["objects_positions"])[:, :, 2].mean(axis=1)
    return estimate


def nearest_gripper_baseline(arrays: dict) -> np.ndarray:
    """The object nearest the last robot position (N, 3)."""
    objects = np.asarray(arrays["objects_positions"], dtype=float)
    d = np.linalg.norm(objects - np.asarray(arrays["robot_positions"])[:, -1:], axis=-1)
    return objects[np.arange(len(objects)), d.argmin(axis=1)]


def gaze_ray_distances(arrays: dict) -> np.ndarray:
    """Mean distance (m) of each object to the gaze rays (both eyes, all frames): (N, n).

    A point behind a ray's origin is measured to the origin. The rays go to the robot frame
    with the arrays' calibration; the same function gives MMIPN's object cues.
    """
    def tensor(x):
        return torch.as_tensor(np.asarray(x, dtype=np.float64))

    distances = GazeRayDistances(
        tensor(arrays["objects_positions"]), tensor(arrays["gaze"]),
        tensor(arrays.get("headset_to_robot_matrix", DEFAULT_HEADSET_TO_ROBOT_MATRIX)),
        tensor(arrays.get("headset_to_robot_offset", np.zeros(3))))
    return distances.mean(dim=(2, 3)).numpy()


def nearest_gaze_baseline(arrays: dict) -> np.ndarray:
    """The object nearest the gaze rays (N, 3)."""
    objects = np.asarray(arrays["objects_positions"], dtype=float)
    return objects[np.arange(len(objects)), gaze_ray_distances(arrays).argmin(axis=1)]


def BaselineEstimates(arrays: dict) -> dict:
    """The three baselines' estimates (N, 3) on ``arrays``, by name (``BASELINES``)."""
    return {"vertical": vertical_baseline(arrays),
            "nearest_gripper": nearest_gripper_baseline(arrays),
            "nearest_gaze": nearest_gaze_baseline(arrays)}


def baselines(arrays: dict) -> dict:
    """The metrics of the three baselines on ``arrays``."""
    return {name: metrics(estimate, arrays)
            for name, estimate in BaselineEstimates(arrays).items()}


def _arrays(data) -> dict:
    return data if isinstance(data, dict) else load_dataset(data)


def evaluate(data, model_path=None) -> dict:
    """A checkpoint (a path, or a packaged one's name: ``PACKAGED_CHECKPOINTS``; None: the
    default) and the baselines on every sample of ``data`` (a directory or arrays).

    Returns:
        ``{"model": {mae_mm, mse_mm2, mape_pct, selection_accuracy}, "baselines":
        {"vertical": {...}, "nearest_gripper": {...}, "nearest_gaze": {...}}}``.
    """
    arrays = _arrays(data)
    model, _, _ = load_checkpoint(ResolveCheckpoint(model_path))
    return {"model": metrics(predict(model, arrays), arrays), "baselines": baselines(arrays)}


def evaluate_sets(data_dirs, models) -> dict:
    """Several checkpoints and the baselines on several datasets, each set apart and pooled.

    Args:
        data_dirs: Dataset directories (or arrays), evaluated one by one.
        models: Checkpoints (paths or packaged names; None: the default), each a column.

    Returns:
        ``{"estimators": [names], "sets": [{"data", "n", "metrics": {estimator: {...}}}],
        "pooled": {"n", "metrics": {...}}, "verdicts": {model: {"beats": [...], "ties":
        [...], "loses": [...]}}, "paired": {model: {baseline: {data or "pooled":
        {"only_model", "only_rule", "p"}}}}}``: every estimator has the four metrics
        (``METRIC_KEYS``);
        the pooled figures are over all samples of all sets (each metric is a mean over
        samples, so the sets weigh by their size); a verdict lists the sets (by ``data``,
        then "pooled") where the model beats every baseline in both MAE and selection, where
        no baseline is better in either but one equals it (a tie), and where one is better.
        ``paired`` compares the selections decision by decision: how many only the model
        picks right, how many only the rule, and the exact McNemar p of that split (pooled:
        the counts of all sets summed), so a verdict decided by one decision reads as such.
    """
    labels = [_ModelLabel(m) for m in models]
    if len(set(labels)) != len(labels):
        raise ValueError(f"Give each checkpoint once; got {', '.join(labels)}.")
    loaded = {label: load_checkpoint(ResolveCheckpoint(m))[0]
              for label, m in zip(labels, models, strict=True)}
    sets, correct = [], []
    for data in data_dirs:
        arrays = _arrays(data)
        estimates = {label: predict(model, arrays) for label, model in loaded.items()}
        estimates.update(BaselineEstimates(arrays))
        figures = {name: metrics(estimate, arrays) for name, estimate in estimates.items()}
        correct.append({name: selection_correct(estimate, arrays["objects_positions"],
                                                arrays["target_index"])
                        for name, estimate in estimates.items()})
        sets.append({"data": str(data), "n": int(len(arrays["target_position"])),
                     "metrics": figures})
    n = sum(s["n"] for s in sets)
    estimators = labels + list(BASELINES)
    pooled = {"n": n, "metrics": {e: {k: sum(s["n"] * s["metrics"][e][k] for s in sets) / n
                                      for k in METRIC_KEYS} for e in estimators}}
    verdicts = {}
    for label in labels:
        verdict = {"beats": [], "ties": [], "loses": []}
        for name, figures in [(s["data"], s["metrics"]) for s in sets] + [
                ("pooled", pooled["metrics"])]:
            verdict[_Verdict(figures[label], [figures[b] for b in BASELINES])].append(name)
        verdicts[label] = verdict
    paired = {}
    for label in labels:
        paired[label] = {}
        for rule in BASELINES:
            per_set = {s["data"]: _Paired(c[label], c[rule]) for s, c in zip(sets, correct,
                                                                           strict=True)}
            per_set["pooled"] = _PairedCounts(
                sum(v["only_model"] for v in per_set.values()),
                sum(v["only_rule"] for v in per_set.values()))
            paired[label][rule] = per_set
    return {"estimators": estimators, "sets": sets, "pooled": pooled, "verdicts": verdicts,
            "paired": paired}


def _ModelLabel(model) -> str:
    return DEFAULT_CHECKPOINT_NAME if model is None or str(model) == "" else str(model)


def _Verdict(model: dict, rules: list[dict]) -> str:
    """"beats" (lower MAE and higher selection than every rule), "loses" (a rule is better in
    either), else "ties"."""
    mae, selection = model["mae_mm"], model["selection_accuracy"]
    if any(r["mae_mm"] < mae or r["selection_accuracy"] > selection for r in rules):
        return "loses"
    if all(r["mae_mm"] > mae and r["selection_accuracy"] < selection for r in rules):
        return "beats"
    return "ties"


def _P(p: float) -> str:
    return "p<0.001" if p < 0.001 else f"p={p:.3f}"


def _Cell(figures: dict) -> str:
    return f"{figures['mae_mm']:5.1f} mm {100 * figures['selection_accuracy']:5.1f} %"


def format_sets_table(result: dict) -> str:
    """``evaluate_sets``'s result as a grid: a row per set (and pooled), "MAE mm  select %" per
    estimator, then each model's verdict."""
    estimators = result["estimators"]
    width = max(len(e) for e in estimators + ["0.0 mm 100.0 %"]) + 2
    name_width = max(len("pooled"), *(len(s["data"]) for s in result["sets"])) + 2
    header = f"{'set':<{name_width}}{'n':>5}  " + "".join(f"{e:<{width}}" for e in estimators)
    lines = [header]
    for name, entry in [(s["data"], s) for s in result["sets"]] + [("pooled", result["pooled"])]:
        cells = "".join(_Cell(entry["metrics"][e]).ljust(width) for e in estimators)
        lines.append(f"{name:<{name_width}}{entry['n']:>5}  {cells}".rstrip())
    total = len(result["sets"])
    for label, verdict in result["verdicts"].items():
        on_sets = [v for v in verdict["beats"] if v != "pooled"]
        line = (f"{label}: beats every rule (lower MAE and higher selection) on {len(on_sets)} "
                f"of {total} set(s)" + (", and pooled" if "pooled" in verdict["beats"] else ""))
        for kind in ("ties", "loses"):
            if verdict[kind]:
                line += f"; {kind} on " + ", ".join(verdict[kind])
        lines.append(line)
    for label, rules in result.get("paired", {}).items():
        lines += ["", f"{label}, decision by decision: +right only with {label} / -right only "
                  "with the rule (exact McNemar p)"]
        lines.append(f"{'set':<{name_width}}{'':>5}  " + "".join(
            f"{rule:<{width}}" for rule in rules))
        for name in [s["data"] for s in result["sets"]] + ["pooled"]:
            cells = "".join(
                f"+{v['only_model']} -{v['only_rule']} {_P(v['p'])}".ljust(width)
                for v in (rules[rule][name] for rule in rules))
            lines.append(f"{name:<{name_width}}{'':>5}  {cells}".rstrip())
    return "\n".join(lines)


def ablation(data, epochs: int = 100, seed: int = 0, *, split: str = "sample",
             val_fraction: float = 0.2, batch: int = 8, lr: float = 0.005,
             include_select: bool = True, progress: bool = False, patience: int = 0,
             validation_fraction: float = 0.2, restarts: int = 1,
             object_cues: bool = False) -> dict:
    """The paper's modality ablation: the full model and the four pruned ones (and the select
    variant) trained with the same settings on the same split, tested on the held-out part.
    With ``patience`` each model keeps its epoch of lowest MAE on the same validation part,
    carved from the training part (see ``train``), and with ``restarts`` > 1 the draw of its
    weights of lowest validation MAE (see ``train_restarts``). With ``object_cues`` every model
    that keeps the objects gets each object's distances to the gripper and the gaze rays
    (``MmipnConfig.object_cues``), of the modalities it keeps; the model without the objects
    has none to get.

    Returns:
        ``{"rows": [...], "split": ..., "n_train": ..., "n_test": ..., "epochs": ...,
        "seed": ...}``; each row has ``model``, ``modality``, ``kind`` ("model" or
        "baseline"), ``wall_s`` (training, s; None for baselines) and the four metrics. The
        baselines are rows too, on the same held-out samples.
    """
    arrays = _arrays(data)
    train_idx, test_idx = split_indices(arrays, split, val_fraction, seed)
    test = SubsetArrays(arrays, test_idx)
    rows = []
    runs = [(drop, "mmipn") for drop in (None, "gaze", "robot", "objects", "image")]
    if include_select:
        runs.append((None, "select"))
    for drop, variant in runs:
        name, modality = _PAPER_NAMES[drop]
        if variant == "select":
            name, modality = "MMIPN-select", "all modalities, attention over the objects"
        # split: with "subject" the validation part is whole training subjects, as in train.
        model, history = train_restarts(
            arrays, restarts, drop=drop, epochs=epochs, batch=batch, lr=lr, seed=seed,
            variant=variant, indices=(train_idx, test_idx), split=split, progress=progress,
            patience=patience, validation_fraction=validation_fraction,
            object_cues=object_cues and drop != "objects")
        rows.append({"model": name, "modality": modality, "kind": "model",
                     "wall_s": history["wall_s"], "best_epoch": history["best_epoch"],
                     **metrics(predict(model, arrays, test_idx), test)})
    for name, values in baselines(test).items():
        rows.append({"model": name, "modality": "baseline (no learning)", "kind": "baseline",
                     "wall_s": None, **values})
    return {"rows": rows, "split": split, "n_train": int(len(train_idx)),
            "n_test": int(len(test_idx)), "epochs": epochs, "seed": seed,
            "patience": patience, "restarts": restarts, "object_cues": object_cues,
            "n_validation": int(len(history["validation_indices"]))}


def format_table(rows) -> str:
    """The paper-style table (Model, Modality, MAE, MSE, MAPE, plus selection accuracy).

    ``rows``: the list ``ablation(...)["rows"]`` or the whole ``ablation`` result.
    """
    if isinstance(rows, dict):
        rows = rows["rows"]
    header = f"{'Model':<16} {'Modality':<44} {'MAE (mm)':>9} {'MSE (mm^2)':>11} " \
             f"{'MAPE':>8} {'select':>7}"
    lines = [header, "-" * len(header)]
    for i, row in enumerate(rows):
        if i and row["kind"] == "baseline" and rows[i - 1]["kind"] != "baseline":
            lines.append("-" * len(header))
        lines.append(f"{row['model']:<16} {row['modality'][:44]:<44} {row['mae_mm']:9.1f} "
                     f"{row['mse_mm2']:11.1f} {row['mape_pct']:7.2f}% "
                     f"{100 * row['selection_accuracy']:6.1f}%")
    return "\n".join(lines)


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------------
# CLI hooks.

def run_ablation(args: argparse.Namespace) -> int:
    result = ablation(args.data, epochs=args.epochs, seed=args.seed, split=args.split,
                      include_select=not args.no_select, progress=not args.json,
                      patience=args.patience, validation_fraction=args.validation_fraction,
                      restarts=args.restarts, object_cues=args.object_cues)
    if args.json:
        print(json.dumps(_json_safe(result)))
    else:
        stopping = (f"early stopping (patience {result['patience']}, {result['n_validation']} "
                    "of the training samples for validation"
                    + (f", best of {result['restarts']} restarts" if result["restarts"] > 1
                       else "") + "; epochs kept: "
                    + ", ".join(f"{row['model']} {row['best_epoch']}"
                                for row in result["rows"] if row["kind"] == "model") + ")"
                    if result["patience"] else "every epoch, the last kept")
        print(f"held-out by {result['split']}: {result['n_train']} training, "
              f"{result['n_test']} test samples, {result['epochs']} epochs, seed {result['seed']}, "
              f"{stopping}" + (", object cues (but MMIPN-3, without the objects)"
                               if result["object_cues"] else ""))
        print(format_table(result["rows"]))
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
    models = args.model or [None]
    if len(args.data) > 1 or len(models) > 1:
        result = evaluate_sets(args.data, models)
        print(json.dumps(_json_safe(result)) if args.json else format_sets_table(result))
        return 0
    args.data, args.model = args.data[0], models[0]
    result = evaluate(args.data, args.model)
    if args.json:
        print(json.dumps(_json_safe(result)))
        return 0
    rows = [{"model": "model", "modality": str(args.model or DEFAULT_CHECKPOINT_NAME),
             "kind": "model", **result["model"]}]
    rows += [{"model": name, "modality": "baseline (no learning)", "kind": "baseline", **values}
             for name, values in result["baselines"].items()]
    print(format_table(rows))
    return 0


__all__ = ["MODALITIES", "METRIC_KEYS", "BASELINES", "ablation", "evaluate", "evaluate_sets",
           "format_sets_table", "format_table",
           "metrics", "selection_accuracy", "selection_correct", "mcnemar_exact_p", "baselines"]
