"""MMIPN: dataset format, model variants, training, checkpoints, metrics and baselines."""

import argparse
import json

import numpy as np
import pytest
import torch

from mirage_drake.cli.mmipn import add_ablation_parser, add_evaluate_parser, add_train_parser
from mirage_drake.core.errors import MirageError
from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.mmipn import dataset as ds
from mirage_drake.mmipn.estimator import MmipnEstimator
from mirage_drake.mmipn.evaluate import (
    BASELINES,
    METRIC_KEYS,
    baselines,
    evaluate,
    format_table,
    metrics,
    nearest_gaze_baseline,
    vertical_baseline,
)
from mirage_drake.mmipn.model import MMIPN, MODALITIES, MMIPNSelect, ModelConfigError
from mirage_drake.mmipn.train import (
    load_checkpoint,
    predict,
    save_checkpoint,
    split_indices,
    train,
    train_restarts,
)

SMALL_IMAGE = 32  # pixels; the real input is 160 x 160, the model takes any size


@pytest.fixture(scope="module")
def tiny():
    return ds.MakeSyntheticDataset(40, seed=1, image_size=SMALL_IMAGE)


@pytest.fixture(scope="module")
def medium():
    return ds.MakeSyntheticDataset(200, seed=2, image_size=SMALL_IMAGE)


def _batch(arrays, n=4):
    return ds.MmipnDataset(arrays).batch(np.arange(n))


def _inputs(b):
    return [b["image"], b["robot_positions"], b["objects_positions"], b["gaze"]]


@pytest.mark.parametrize("cls", [MMIPN, MMIPNSelect])
@pytest.mark.parametrize("drop", [None, *MODALITIES])
def test_dropped_modality_does_not_influence_output(tiny, cls, drop):
    """Every variant outputs (B, 3), and changing a dropped modality's input changes nothing."""
    if cls is MMIPNSelect and drop == "objects":
        with pytest.raises(ModelConfigError):
            MMIPNSelect([m for m in MODALITIES if m != "objects"])
        return
    torch.manual_seed(0)
    model = cls([m for m in MODALITIES if m != drop], ds.ComputeNormalisation(tiny)).eval()
    if cls is MMIPNSelect:
        model.train()  # the soft-weighted output; eval mode returns one object's position
    inputs = _inputs(_batch(tiny))
    with torch.no_grad():
        out = model(*inputs)
    assert out.shape == (4, 3)
    for k, name in enumerate(("image", "robot", "objects", "gaze")):
        changed = list(inputs)
        changed[k] = inputs[k] + 0.3 * torch.randn_like(inputs[k])
        with torch.no_grad():
            out_changed = model(*changed)
        if name == drop:
            torch.testing.assert_close(out_changed, out, rtol=0, atol=0)
        else:
            assert not torch.allclose(out_changed, out), name


def test_object_order_does_not_matter(tiny):
    """The object branch is permutation-invariant: reordering the objects keeps the estimate."""
    torch.manual_seed(0)
    model = MMIPN(normalisation=ds.ComputeNormalisation(tiny)).eval()
    inputs = _inputs(_batch(tiny))
    permuted = list(inputs)
    permuted[2] = inputs[2][:, [2, 0, 3, 1]]
    with torch.no_grad():
        torch.testing.assert_close(model(*permuted), model(*inputs), rtol=1e-5, atol=1e-6)


def test_training_lowers_the_loss(tiny):
    """A few epochs on a tiny synthetic set lower the training MAE."""
    _, history = train(tiny, epochs=6, seed=0, progress=False)
    assert history["train_loss"][-1] < 0.5 * history["train_loss"][0]
    assert len(history["val_loss"]) == 6


def test_training_is_reproducible(tiny):
    """The same seed gives the same weights and losses; another seed differs."""
    a, ha = train(tiny, epochs=2, seed=3, progress=False, variant="select")
    b, hb = train(tiny, epochs=2, seed=3, progress=False, variant="select")
    c, _ = train(tiny, epochs=2, seed=4, progress=False, variant="select")
    assert ha["train_loss"] == hb["train_loss"]
    for key, value in a.state_dict().items():
        torch.testing.assert_close(b.state_dict()[key], value, rtol=0, atol=0)
    assert any(not torch.equal(c.state_dict()[k], v) for k, v in a.state_dict().items())


@pytest.mark.parametrize("variant,drop", [("mmipn", None), ("mmipn", "gaze"), ("select", None)])
def test_checkpoint_round_trip(tiny, tmp_path, variant, drop):
    """A saved checkpoint loads with weights_only=True and gives the same outputs."""
    model, history = train(tiny, epochs=1, seed=0, progress=False, variant=variant, drop=drop)
    path = save_checkpoint(tmp_path / "m.pt", model, model.config, history["normalisation"])
    raw = torch.load(path, weights_only=True)
    assert raw["config"]["modalities"] == list(model.config.modalities)
    loaded, config, _ = load_checkpoint(path)
    assert config == model.config
    np.testing.assert_array_equal(predict(loaded, tiny), predict(model, tiny))
    estimator = MmipnEstimator(path)
    estimator.warmup()
    estimate = estimator.estimate(tiny["image"][0], tiny["robot_positions"][0],
                                  tiny["objects_positions"][0], tiny["gaze"][0])
    assert estimate.shape == (3,)
    np.testing.assert_allclose(estimate, predict(model, tiny, [0])[0], atol=1e-6)


def test_checkpoint_errors(tmp_path):
    """A missing or foreign checkpoint raises a MirageError naming the file."""
    with pytest.raises(MirageError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    torch.save({"hello": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(MirageError, match="not an MMIPN checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def test_dataset_write_load_round_trip(tiny, tmp_path):
    """Written samples read back identically; a second writer appends after them."""
    meta = ds.DefaultMeta(creator="test", seed=1, profiles=["synthetic"], synthetic=True)
    ds.WriteDataset(tmp_path, tiny, meta)
    loaded = ds.load_dataset(tmp_path)
    for name in ds.SAMPLE_ARRAYS:
        np.testing.assert_array_equal(loaded[name], tiny[name])
        assert loaded[name].dtype == tiny[name].dtype
    np.testing.assert_array_equal(loaded["headset_to_robot_matrix"],
                                  ds.DEFAULT_HEADSET_TO_ROBOT_MATRIX)
    with ds.DatasetWriter(tmp_path, meta=meta) as writer:
        for i in range(3):
            writer.add({name: tiny[name][i] for name in ds.SAMPLE_ARRAYS})
    again = ds.load_dataset(tmp_path)
    assert len(again["subject"]) == len(tiny["subject"]) + 3
    np.testing.assert_array_equal(again["gaze"][-3:], tiny["gaze"][:3])
    assert json.loads((tmp_path / "meta.json").read_text())["format_version"] == 1
    assert not list(tmp_path.glob("*.tmp"))


def test_dataset_errors_name_what_is_missing(tiny, tmp_path):
    """Missing directory, meta, samples or arrays, and bad samples raise clear DatasetErrors."""
    with pytest.raises(ds.DatasetError, match="does not exist"):
        ds.load_dataset(tmp_path / "nowhere")
    with pytest.raises(ds.DatasetError, match="meta.json"):
        ds.load_dataset(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps(ds.DefaultMeta(creator="test")))
    with pytest.raises(ds.DatasetError, match="no samples.npz"):
        ds.load_dataset(tmp_path)
    np.savez(tmp_path / "samples.npz", image=tiny["image"], gaze=tiny["gaze"])
    with pytest.raises(ds.DatasetError, match="robot_positions"):
        ds.load_dataset(tmp_path)
    writer = ds.DatasetWriter(tmp_path / "w")
    sample = {name: tiny[name][0] for name in ds.SAMPLE_ARRAYS}
    with pytest.raises(ds.DatasetError, match="gaze"):
        writer.add({**sample, "gaze": np.zeros((3, 6))})
    with pytest.raises(ds.DatasetError, match="lacks subject"):
        writer.add({k: v for k, v in sample.items() if k != "subject"})


def test_synthetic_dataset_is_shaped_like_the_real_one():
    """The synthetic maker gives the documented shapes, dtypes and table region."""
    arrays = ds.MakeSyntheticDataset(6, seed=0, n_objects=5)
    assert arrays["image"].shape == (6, 160, 160, 3) and arrays["image"].dtype == np.uint8
    assert arrays["robot_positions"].shape == (6, 3, 3)
    assert arrays["objects_positions"].shape == (6, 5, 3)
    assert arrays["gaze"].shape == (6, 3, 12)
    objects = arrays["objects_positions"]
    assert objects[..., 0].min() >= -0.4 and objects[..., 0].max() <= 0.4
    assert objects[..., 1].min() >= 0.3 and objects[..., 1].max() <= 0.65
    np.testing.assert_allclose(objects[..., 2], 0.025)
    np.testing.assert_array_equal(
        arrays["target_position"], objects[np.arange(6), arrays["target_index"]])


def test_nearest_gaze_baseline_finds_the_target(medium):
    """With the headset-to-robot calibration applied, the gaze rays pick the target cube."""
    result = metrics(nearest_gaze_baseline(medium), medium)
    assert result["selection_accuracy"] > 0.9


def test_split_by_subject_holds_out_whole_subjects(medium):
    """The subject split tests on subjects never seen in training; both splits are seeded."""
    train_idx, test_idx = split_indices(medium, "subject", 0.2, seed=0)
    assert not set(medium["subject"][train_idx]) & set(medium["subject"][test_idx])
    assert len(train_idx) + len(test_idx) == 200
    a = split_indices(medium, "sample", 0.2, seed=5)
    b = split_indices(medium, "sample", 0.2, seed=5)
    np.testing.assert_array_equal(a[1], b[1])
    assert len(a[1]) == 40


def test_trained_model_beats_vertical_descent(medium):
    """On held-out synthetic samples the trained MMIPN has a lower MAE than vertical descent."""
    model, history = train(medium, epochs=30, seed=0, progress=False)
    test = ds.SubsetArrays(medium, history["val_indices"])
    model_mae = metrics(predict(model, test), test)["mae_mm"]
    vertical_mae = metrics(vertical_baseline(test), test)["mae_mm"]
    assert model_mae < vertical_mae


def test_evaluate_json_has_the_documented_keys(tiny, tmp_path):
    """evaluate returns exactly the model and three baselines, each with the four metrics."""
    model, history = train(tiny, epochs=1, seed=0, progress=False)
    path = save_checkpoint(tmp_path / "m.pt", model, model.config, history["normalisation"])
    result = evaluate(tiny, path)
    assert set(result) == {"model", "baselines"}
    assert set(result["model"]) == set(METRIC_KEYS)
    assert set(result["baselines"]) == set(BASELINES)
    for values in result["baselines"].values():
        assert set(values) == set(METRIC_KEYS)
    json.dumps(result)


def test_evaluate_without_default_checkpoint_says_how_to_make_it(tiny, tmp_path, monkeypatch):
    """Without --model and no packaged checkpoint, evaluate explains how to train one."""
    import mirage_drake.mmipn.evaluate as evaluate_module
    from mirage_drake.mmipn import names

    monkeypatch.setitem(names.PACKAGED_CHECKPOINTS, "clutter_cues", tmp_path / "none.pt")
    with pytest.raises(MirageError, match="mirage train"):
        evaluate_module.evaluate(tiny)


def test_packaged_checkpoints_load_by_name_and_an_unknown_name_lists_them(tmp_path):
    """Each packaged checkpoint ships and loads by its name (what `teleop.mmipn.checkpoint` and
    `mirage evaluate --model` take); a path is itself; anything else names the packaged ones."""
    from mirage_drake.mmipn.names import (
        DEFAULT_CHECKPOINT,
        PACKAGED_CHECKPOINTS,
        ResolveCheckpoint,
    )

    assert ResolveCheckpoint(None) == ResolveCheckpoint("") == DEFAULT_CHECKPOINT
    variants = {}
    for name in PACKAGED_CHECKPOINTS:
        path = ResolveCheckpoint(name)
        assert path.is_file(), name
        model, config, _ = load_checkpoint(path)
        variants[name] = config.variant
    assert variants == {"clutter_cues": "select", "clutter_mmipn": "mmipn"}
    mine = tmp_path / "mine.pt"
    mine.write_bytes(b"")
    assert ResolveCheckpoint(str(mine)) == mine
    names = "clutter_cues, clutter_mmipn"
    with pytest.raises(FileNotFoundError, match=names):
        ResolveCheckpoint("clutter")
    images = ds.MakeSyntheticDataset(6, seed=3, n_objects=8)  # The view at its real 160 px.
    result = evaluate(images, "clutter_cues")
    assert np.isfinite(result["model"]["mae_mm"])


def test_merged_datasets_keep_each_subject_whole(tmp_path):
    """mirage dataset --merge: the samples in order, each source's subjects renumbered after
    the previous ones'; what cannot be one dataset is refused, saying why."""
    from mirage_drake.cli.main import main

    a = ds.MakeSyntheticDataset(12, seed=4, image_size=SMALL_IMAGE, n_subjects=3)
    b = ds.MakeSyntheticDataset(8, seed=5, image_size=SMALL_IMAGE, n_subjects=2)
    for name, arrays in (("a", a), ("b", b)):
        ds.WriteDataset(tmp_path / name, arrays, ds.DefaultMeta(creator=name, profiles=[name]))
    assert main(["dataset", "--merge", str(tmp_path / "a"), str(tmp_path / "b"),
                 "--out", str(tmp_path / "ab")]) == 0
    merged = ds.load_dataset(tmp_path / "ab")
    np.testing.assert_array_equal(merged["subject"],
                                  np.concatenate([a["subject"], b["subject"] + 3]))
    for name in ("image", "gaze", "target_position"):
        np.testing.assert_array_equal(merged[name], np.concatenate([a[name], b[name]]))
    meta = json.loads((tmp_path / "ab" / "meta.json").read_text())
    assert meta["profiles"] == ["a", "b"] and meta["creator"].startswith("mirage dataset --merge")
    with pytest.raises(ds.DatasetError, match="one of the datasets merged"):
        ds.MergeDatasets([tmp_path / "a", tmp_path / "b"], tmp_path / "a")
    with pytest.raises(ds.DatasetError, match="at least two"):
        ds.MergeDatasets([tmp_path / "a"], tmp_path / "c")
    ds.WriteDataset(tmp_path / "big", ds.MakeSyntheticDataset(
        4, seed=6, image_size=2 * SMALL_IMAGE), ds.DefaultMeta(creator="big"))
    with pytest.raises(ds.DatasetError, match="image size"):
        ds.MergeDatasets([tmp_path / "a", tmp_path / "big"], tmp_path / "c")
    assert not (tmp_path / "c").exists()
    mirrored = ds.DefaultMeta(creator="m", headset_to_robot_matrix=-np.eye(3))
    ds.WriteDataset(tmp_path / "m", b, mirrored)
    with pytest.raises(ds.DatasetError, match="calibration"):
        ds.MergeDatasets([tmp_path / "a", tmp_path / "m"], tmp_path / "c")


def test_metrics_of_a_perfect_estimate(tiny):
    """The true positions score 0 error and full selection; the table prints every row."""
    perfect = metrics(tiny["target_position"], tiny)
    assert perfect == {"mae_mm": 0.0, "mse_mm2": 0.0, "mape_pct": 0.0, "selection_accuracy": 1.0}
    rows = [{"model": n, "modality": "baseline (no learning)", "kind": "baseline", **v}
            for n, v in baselines(tiny).items()]
    table = format_table(rows)
    assert all(name in table for name in BASELINES)


def test_cli_hooks_train_and_evaluate(tiny, tmp_path, capsys):
    """The train and evaluate hooks parse their flags and run end to end on a tiny dataset."""
    ds.WriteDataset(tmp_path / "data", tiny, ds.DefaultMeta(creator="test"))
    parser = argparse.ArgumentParser(prog="mirage")
    commands = parser.add_subparsers(dest="command", required=True)
    add_train_parser(commands)
    add_evaluate_parser(commands)
    add_ablation_parser(commands)
    args = parser.parse_args(["train", "--data", str(tmp_path / "data"), "--out",
                              str(tmp_path / "m.pt"), "--drop", "image", "--epochs", "1",
                              "--quiet"])
    assert args.run(args) == 0
    args = parser.parse_args(["evaluate", "--data", str(tmp_path / "data"), "--model",
                              str(tmp_path / "m.pt"), "--json"])
    capsys.readouterr()
    assert args.run(args) == 0
    assert set(json.loads(capsys.readouterr().out)) == {"model", "baselines"}
    args = parser.parse_args(["ablation", "--data", str(tmp_path / "data"), "--epochs", "1"])
    assert args.epochs == 1 and args.split == "sample"


def test_per_subject_files_are_concatenated(tiny, tmp_path):
    """A directory with one .npz per subject loads as one dataset, in file-name order."""
    for subject in (0, 1):
        rows = np.flatnonzero(tiny["subject"] == subject)
        part = ds.SubsetArrays(tiny, rows)
        np.savez(tmp_path / f"subject_{subject}.npz",
                 **{name: part[name] for name in ds.SAMPLE_ARRAYS})
    (tmp_path / "meta.json").write_text(json.dumps(ds.DefaultMeta(creator="test")))
    loaded = ds.load_dataset(tmp_path)
    rows = np.flatnonzero(tiny["subject"] <= 1)
    np.testing.assert_array_equal(loaded["gaze"], tiny["gaze"][rows])


def test_grasp_planner_uses_the_estimate(tiny, tmp_path):
    """The MMIPN GraspPlanner returns the estimator's position, at the grasp height if given."""
    from pydrake.math import RigidTransform

    from mirage_drake.core.grasp_planning import GraspRequest
    from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner

    model, history = train(tiny, epochs=1, seed=0, progress=False)
    path = save_checkpoint(tmp_path / "m.pt", model, model.config, history["normalisation"])
    request = GraspRequest(time=0.0, X_RT=RigidTransform(tiny["robot_positions"][0, -1]),
                           objects_positions=tiny["objects_positions"][0],
                           robot_positions=tiny["robot_positions"][0], gaze=tiny["gaze"][0],
                           camera_image=lambda: tiny["image"][0])
    p = MmipnGraspPlanner(path, grasp_height=0.02).Plan(request)
    expected = predict(model, tiny, [0])[0]
    np.testing.assert_allclose(p[:2], expected[:2], atol=1e-6)
    assert p[2] == 0.02


@pytest.fixture(scope="module")
def five_subjects():
    return ds.MakeSyntheticDataset(100, seed=3, image_size=SMALL_IMAGE, n_subjects=5)


def test_early_stopping_validates_on_training_subjects_only(five_subjects):
    """Split by subject with patience: the validation samples are whole subjects of the
    training part, never held-out ones, and are not fitted; the normalisation sees only the
    fitted samples."""
    model, history = train(five_subjects, epochs=4, seed=0, split="subject", patience=2,
                           progress=False)
    subjects = five_subjects["subject"]
    fitted = set(subjects[history["train_indices"]])
    validation = set(subjects[history["validation_indices"]])
    held_out = set(subjects[history["val_indices"]])
    assert validation and fitted and held_out
    assert not validation & held_out and not validation & fitted and not fitted & held_out
    n = len(subjects)
    assert (len(history["train_indices"]) + len(history["validation_indices"])
            + len(history["val_indices"])) == n
    expected = ds.ComputeNormalisation(ds.SubsetArrays(five_subjects, history["train_indices"]))
    for key, value in expected.items():
        np.testing.assert_allclose(history["normalisation"][key], value)


def test_the_ablation_validates_on_whole_training_subjects_as_train_does(five_subjects):
    """mirage ablation --split subject --patience N carves the same whole training subjects
    for validation as mirage train (it once carved samples of them)."""
    from mirage_drake.mmipn.evaluate import ablation

    _, history = train(five_subjects, epochs=1, seed=0, split="subject", patience=1,
                       progress=False)
    result = ablation(five_subjects, epochs=1, seed=0, split="subject", patience=1,
                      include_select=False)
    assert result["n_validation"] == len(history["validation_indices"])
    subjects = five_subjects["subject"]
    validation = subjects[history["validation_indices"]]
    assert len(validation) == np.isin(subjects, np.unique(validation)).sum()  # Whole subjects.


def test_the_ablation_with_restarts_keeps_each_models_best_draw(five_subjects):
    """mirage ablation --restarts N: each model is train_restarts' choice on the one split."""
    from mirage_drake.mmipn.evaluate import ablation

    kwargs = dict(epochs=4, seed=0, split="subject", patience=1)
    result = ablation(five_subjects, include_select=False, restarts=3, **kwargs)
    assert result["restarts"] == 3
    full = next(row for row in result["rows"] if row["model"] == "MMIPN")
    train_idx, test_idx = split_indices(five_subjects, "subject", 0.2, seed=0)
    model, _ = train_restarts(five_subjects, 3, indices=(train_idx, test_idx), progress=False,
                              **kwargs)
    test = ds.SubsetArrays(five_subjects, test_idx)
    assert full["mae_mm"] == pytest.approx(metrics(predict(model, test), test)["mae_mm"])
    once = ablation(five_subjects, include_select=False, **kwargs)
    assert once["restarts"] == 1


def test_early_stopping_keeps_the_epoch_of_lowest_validation_mae(five_subjects):
    """The kept weights are those of the epoch with the lowest validation MAE; training stops
    `patience` epochs after it (or at the last epoch)."""
    model, history = train(five_subjects, epochs=40, seed=0, lr=0.02, patience=3,
                           progress=False)
    losses = history["validation_loss"]
    best = history["best_epoch"]
    assert len(losses) == history["epochs_run"] == len(history["train_loss"])
    assert losses[best - 1] == min(losses)
    assert history["epochs_run"] == min(40, best + 3)
    validation = ds.SubsetArrays(five_subjects, history["validation_indices"])
    kept = metrics(predict(model, validation), validation)["mae_mm"] / 1000
    assert kept == pytest.approx(min(losses), rel=1e-5)


def test_the_held_out_samples_never_choose_the_epoch(five_subjects):
    """Held-out targets moved by a metre: the same epoch is kept and the same weights."""
    corrupted = {k: v.copy() for k, v in five_subjects.items()}
    _, test_idx = split_indices(five_subjects, "sample", 0.2, seed=0)
    corrupted["target_position"][test_idx] += 1.0
    a, history_a = train(five_subjects, epochs=12, seed=0, patience=2, progress=False)
    b, history_b = train(corrupted, epochs=12, seed=0, patience=2, progress=False)
    assert history_a["best_epoch"] == history_b["best_epoch"]
    assert history_a["val_loss"] != history_b["val_loss"]  # The held-out MAE did change.
    for key, value in a.state_dict().items():
        torch.testing.assert_close(value, b.state_dict()[key])


def test_the_progress_line_names_the_validation_and_the_held_out_mae_apart(five_subjects,
                                                                          capsys):
    """The epoch line shows the MAE that chooses the epoch as "validation" and the held-out
    one as "held-out" (it once called the held-out MAE "val", which read as the chooser)."""
    _, history = train(five_subjects, epochs=3, seed=0, patience=2, progress=True)
    lines = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()
    assert len(lines) == history["epochs_run"]
    for line, validation, held_out in zip(lines, history["validation_loss"],
                                          history["val_loss"], strict=True):
        assert f"validation MAE {validation * 1000:7.2f} mm" in line
        assert f"held-out MAE {held_out * 1000:7.2f} mm" in line
        assert " val MAE" not in line


def test_restarts_keep_the_draw_of_lowest_validation_mae_and_the_held_out_chooses_nothing(
        five_subjects):
    """--restarts N: the same split and validation part N times, each its own weights; the
    kept one has the lowest validation MAE; restart 0 is the plain run; held-out targets moved
    by a metre keep the same restart and weights."""
    kwargs = dict(epochs=8, seed=0, lr=0.02, patience=2, progress=False)
    model, history = train_restarts(five_subjects, 3, **kwargs)
    runs = [train(five_subjects, restart=r, **kwargs)[1] for r in range(3)]
    for run in runs:
        np.testing.assert_array_equal(run["validation_indices"], history["validation_indices"])
        np.testing.assert_array_equal(run["val_indices"], history["val_indices"])
    scores = [run["validation_loss"][run["best_epoch"] - 1] for run in runs]
    assert history["restart_validation_mae"] == pytest.approx(scores)
    assert len(set(scores)) == 3  # The draws differ, so the choice means something.
    assert history["restart"] == int(np.argmin(scores))
    plain, plain_history = train(five_subjects, **kwargs)
    assert plain_history["validation_loss"] == runs[0]["validation_loss"]

    corrupted = {k: v.copy() for k, v in five_subjects.items()}
    corrupted["target_position"][history["val_indices"]] += 1.0
    other, other_history = train_restarts(corrupted, 3, **kwargs)
    assert other_history["restart"] == history["restart"]
    for key, value in model.state_dict().items():
        torch.testing.assert_close(value, other.state_dict()[key])
    with pytest.raises(MirageError, match="--patience"):
        train_restarts(five_subjects, 2, epochs=1, patience=0, progress=False)
    with pytest.raises(MirageError, match="restarts must be >= 1"):
        train_restarts(five_subjects, 0, epochs=1, patience=2, progress=False)


def test_early_stopping_without_enough_training_subjects_says_what_to_do(tiny):
    two = {k: v.copy() for k, v in tiny.items()}
    two["subject"] = np.arange(len(two["subject"])) % 2  # One trains, one is held out.
    with pytest.raises(MirageError, match="patience 0"):
        train(two, epochs=1, split="subject", patience=2, progress=False)
    with pytest.raises(MirageError, match="patience must be >= 0"):
        train(tiny, epochs=1, patience=-1, progress=False)


def test_cli_train_draws_the_curves(five_subjects, tmp_path, capsys):
    """mirage train --patience N --plot FILE.png: the chosen epoch on stdout, a PNG drawn."""
    import cv2

    ds.WriteDataset(tmp_path / "data", five_subjects, ds.DefaultMeta(creator="test"))
    parser = argparse.ArgumentParser(prog="mirage")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", "--data", str(tmp_path / "data"), "--out",
                              str(tmp_path / "m.pt"), "--epochs", "6", "--patience", "2",
                              "--split", "subject", "--plot", str(tmp_path / "curves.png"),
                              "--quiet"])
    assert args.run(args) == 0
    out = capsys.readouterr().out
    assert "samples carved from the training subjects" in out and "held-out MAE" in out
    # The held-out selection is the checkpoint's own on the held-out subjects.
    import re

    share = float(re.search(r"nearest the true cube in ([\d.]+) %", out).group(1))
    _, held = split_indices(five_subjects, "subject", 0.2, seed=0)
    held_out = ds.SubsetArrays(five_subjects, held)
    expected = evaluate(held_out, str(tmp_path / "m.pt"))["model"]["selection_accuracy"]
    assert share == pytest.approx(100 * expected, abs=0.05)
    args = parser.parse_args(["train", "--data", str(tmp_path / "data"), "--out",
                              str(tmp_path / "r.pt"), "--epochs", "3", "--patience", "2",
                              "--split", "subject", "--restarts", "2", "--quiet"])
    assert args.run(args) == 0
    assert "of 2 (validation MAE of each: " in capsys.readouterr().out
    image = cv2.imread(str(tmp_path / "curves.png"))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 600
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20  # Curves, not a blank canvas.
    args = parser.parse_args(["train", "--data", str(tmp_path / "data"), "--out",
                              str(tmp_path / "m.pt"), "--plot", str(tmp_path / "c.svg")])
    with pytest.raises(MirageError, match="PNG"):
        args.run(args)


@pytest.mark.parametrize("variant", ["mmipn", "select"])
def test_the_label_is_never_an_input(tiny, variant):
    """The estimate depends on the four modalities only: a dataset whose labels (the target's
    position and index) are changed gives the same estimates, and the planner System has no
    input through which a label could reach it."""
    from mirage_drake.systems.grasp_planner_system import PLANNER_INPUTS
    from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner

    model, _ = train(tiny, epochs=1, seed=0, progress=False, variant=variant)
    relabelled = dict(tiny)
    relabelled["target_position"] = tiny["target_position"] + 1.0
    relabelled["target_index"] = (tiny["target_index"] + 1) % tiny["objects_positions"].shape[1]
    np.testing.assert_array_equal(predict(model, tiny), predict(model, relabelled))
    assert not any("target" in name and name != "grasp_target" for name in PLANNER_INPUTS)
    planner = MmipnGraspPlanner()  # The packaged checkpoint.
    inputs = {planner.get_input_port(i).get_name() for i in range(planner.num_input_ports())}
    assert inputs <= set(PLANNER_INPUTS)


def test_the_selection_loss_trains_the_select_variant_only(tiny, tmp_path):
    """``mirage train --variant select --selection-loss-weight W`` adds the cross-entropy on
    the target cube (the weights differ from L1 alone); with the regression variant the flag is
    refused, saying what to do, rather than ignored."""
    ds.WriteDataset(tmp_path / "data", tiny, ds.DefaultMeta(creator="test"))
    parser = argparse.ArgumentParser(prog="mirage")
    add_train_parser(parser.add_subparsers(dest="command", required=True))

    def run(*flags):
        args = parser.parse_args(["train", "--data", str(tmp_path / "data"), "--out",
                                  str(tmp_path / "m.pt"), "--epochs", "2", "--quiet",
                                  "--patience", "0", *flags])
        args.run(args)
        return load_checkpoint(tmp_path / "m.pt")[0]

    l1 = predict(run("--variant", "select"), tiny)
    with_selection = predict(run("--variant", "select", "--selection-loss-weight", "1"), tiny)
    assert not np.allclose(l1, with_selection)
    with pytest.raises(MirageError, match="--variant select"):
        run("--selection-loss-weight", "1")


def test_layouts_of_four_and_six_cubes_merge_padded_and_the_padding_changes_no_answer(tmp_path):
    """--merge of two layouts pads the fewer cubes with copies of the first, flagged in
    objects_valid; the rules answer as before, the normalisation ignores the copies, and a
    model gives a padded sample exactly what it gives the sample unpadded (the flags matter:
    without them the pooling sees the copies)."""
    from mirage_drake.mmipn.evaluate import baselines
    from mirage_drake.mmipn.model import BuildModel, MmipnConfig

    four = ds.MakeSyntheticDataset(12, seed=4, image_size=SMALL_IMAGE, n_subjects=3)
    six = ds.MakeSyntheticDataset(8, seed=6, n_objects=6, image_size=SMALL_IMAGE, n_subjects=2)
    ds.WriteDataset(tmp_path / "four", four, ds.DefaultMeta(creator="four"))
    ds.WriteDataset(tmp_path / "six", six, ds.DefaultMeta(creator="six"))
    assert ds.MergeDatasets([tmp_path / "four", tmp_path / "six"], tmp_path / "both") == {
        "samples": 20, "subjects": 5}
    both = ds.load_dataset(tmp_path / "both")
    assert both["objects_positions"].shape == (20, 6, 3)
    np.testing.assert_array_equal(both["objects_valid"][:12], np.tile([1, 1, 1, 1, 0, 0], (12, 1)))
    assert both["objects_valid"][12:].all()
    np.testing.assert_array_equal(both["objects_positions"][:12, 4:],
                                  np.repeat(four["objects_positions"][:, :1], 2, axis=1))
    padded = ds.SubsetArrays(both, np.arange(12))
    assert baselines(padded) == baselines(four)
    norm_padded, norm_four = ds.ComputeNormalisation(padded), ds.ComputeNormalisation(four)
    for key in ("objects_positions_mean", "objects_positions_std"):
        torch.testing.assert_close(norm_padded[key], norm_four[key])

    for variant in ("mmipn", "select"):
        torch.manual_seed(0)
        model = BuildModel(MmipnConfig(variant=variant, object_cues=True), norm_four).eval()
        plain, flagged = _batch(four, 12), ds.MmipnDataset(padded).batch(np.arange(12))
        assert "objects_valid" not in plain and flagged["objects_valid"].shape == (12, 6)
        with torch.no_grad():
            unpadded = model(*_inputs(plain))
            torch.testing.assert_close(model(*_inputs(flagged), flagged["objects_valid"]),
                                       unpadded, rtol=1e-5, atol=1e-6)
            h_unpadded, _ = model.branches(*_inputs(plain))
            h_unflagged, _ = model.branches(*_inputs(flagged))
            assert not torch.allclose(h_unflagged, h_unpadded, rtol=1e-5, atol=1e-6)
            if variant == "select":
                logits = model.scores(*_inputs(flagged), flagged["objects_valid"])
                assert torch.isinf(logits[:, 4:]).all() and torch.isfinite(logits[:, :4]).all()

    bad = {**padded, "target_index": np.full(12, 5)}
    with pytest.raises(ds.DatasetError, match="padded object"):
        ds.WriteDataset(tmp_path / "bad", bad, ds.DefaultMeta(creator="bad"))


def test_a_model_trains_on_merged_layouts_and_chooses_only_real_cubes(tmp_path):
    """Training and prediction carry the flags: on padded data the select variant never
    answers with a copy's row, and its estimates are real cubes of each sample."""
    four = ds.MakeSyntheticDataset(24, seed=4, image_size=SMALL_IMAGE, n_subjects=3)
    six = ds.MakeSyntheticDataset(24, seed=6, n_objects=6, image_size=SMALL_IMAGE, n_subjects=3)
    ds.WriteDataset(tmp_path / "four", four, ds.DefaultMeta(creator="four"))
    ds.WriteDataset(tmp_path / "six", six, ds.DefaultMeta(creator="six"))
    ds.MergeDatasets([tmp_path / "four", tmp_path / "six"], tmp_path / "both")
    both = ds.load_dataset(tmp_path / "both")
    model, history = train(both, epochs=3, variant="select", selection_loss_weight=1.0,
                           object_cues=True, progress=False, seed=0)
    estimate = predict(model, both)
    d = np.linalg.norm(both["objects_positions"] - estimate[:, None], axis=-1)
    assert (d.min(axis=1) < 1e-6).all()
    assert both["objects_valid"][np.arange(len(d)), d.argmin(axis=1)].all()


def _cue_model(tiny, variant, modalities=MODALITIES):
    from mirage_drake.mmipn.model import BuildModel, MmipnConfig

    torch.manual_seed(0)
    config = MmipnConfig(variant=variant, modalities=modalities, object_cues=True)
    return BuildModel(config, ds.ComputeNormalisation(tiny))


@pytest.mark.parametrize("variant", ["mmipn", "select"])
@pytest.mark.parametrize("drop", ["image", "robot", "gaze"])
def test_object_cues_leave_a_dropped_modality_out(tiny, variant, drop):
    """With object cues (each object's distances to the gripper and the gaze rays), a dropped
    modality still cannot reach the output: its cues are not computed either."""
    model = _cue_model(tiny, variant, [m for m in MODALITIES if m != drop]).train()
    inputs = _inputs(_batch(tiny))
    with torch.no_grad():
        out = model(*inputs)
        for k, name in enumerate(("image", "robot", "objects", "gaze")):
            changed = list(inputs)
            changed[k] = inputs[k] + 0.3 * torch.randn_like(inputs[k])
            if name == drop:
                torch.testing.assert_close(model(*changed), out, rtol=0, atol=0)
            else:
                assert not torch.allclose(model(*changed), out), name
    with pytest.raises(ModelConfigError, match="objects"):
        _cue_model(tiny, "mmipn", ("image", "robot", "gaze"))


def test_object_cues_measure_what_the_rules_measure(tiny):
    """The cues are the rules' own quantities in the robot frame: the gaze cue is
    ``nearest_gaze``'s mean ray distance (with a calibration other than the default, offset
    included), the gripper cue the horizontal distance to the last TCP position; the margins
    are 0 for the object each rule would pick."""
    from mirage_drake.mmipn.evaluate import gaze_ray_distances
    from mirage_drake.mmipn.model import ObjectCues

    arrays = dict(tiny)
    A = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) @ np.diag([1, 1, -1.0])
    offset = np.array([0.1, -0.2, 0.05])
    # The same rays (robot frame) expressed in this headset frame: p_H = A^T (p_R - offset).
    origins, directions = ds.GazeRaysInRobotFrame(tiny)
    rays = np.concatenate([(origins - offset) @ A, directions @ A], axis=-1)
    arrays["gaze"] = rays.reshape(tiny["gaze"].shape).astype(np.float32)
    arrays["headset_to_robot_matrix"], arrays["headset_to_robot_offset"] = A, offset
    np.testing.assert_allclose(gaze_ray_distances(arrays), gaze_ray_distances(tiny), atol=1e-5)
    b = ds.MmipnDataset(arrays).batch(np.arange(len(arrays["subject"])))
    cues = ObjectCues(MODALITIES, b["robot_positions"], b["objects_positions"], b["gaze"],
                      torch.tensor(A, dtype=torch.float32),
                      torch.tensor(offset, dtype=torch.float32)).numpy()
    assert cues.shape == (len(arrays["subject"]), 7, arrays["objects_positions"].shape[1])
    gaze_mean = cues[:, 4] * 0.02
    expected = gaze_ray_distances(tiny)
    unclipped = cues[:, 4] < 10.0
    np.testing.assert_allclose(gaze_mean[unclipped], expected[unclipped], atol=1e-5)
    horizontal = np.linalg.norm(arrays["robot_positions"][:, None, -1, :2]
                                - arrays["objects_positions"][..., :2], axis=-1)
    unclipped = cues[:, 0] < 10.0
    np.testing.assert_allclose(cues[:, 0][unclipped] * 0.05, horizontal[unclipped], atol=1e-5)
    n = np.arange(len(cues))
    assert np.all(cues[n, 5, expected.argmin(axis=1)] == 0.0)
    assert np.all(cues[n, 1, horizontal.argmin(axis=1)] == 0.0)


def test_a_cue_model_keeps_its_training_calibration_and_takes_the_deployments(tiny, tmp_path):
    """The calibration of the training data travels in the checkpoint; the estimator (and so
    the planner) can give it the deployment's instead, which changes what the gaze cues
    measure; a model without cues has none to set; a non-finite one is refused."""
    from mirage_drake.mmipn.model import SetHeadsetToRobot

    model, history = train(tiny, epochs=1, seed=0, progress=False, variant="select",
                           object_cues=True)
    path = save_checkpoint(tmp_path / "cues.pt", model, model.config, history["normalisation"])
    loaded, config, _ = load_checkpoint(path)
    assert config.object_cues
    np.testing.assert_array_equal(loaded.branches.headset_to_robot_matrix.numpy(),
                                  tiny["headset_to_robot_matrix"])
    np.testing.assert_array_equal(predict(loaded, tiny), predict(model, tiny))
    sample = (tiny["image"][0], tiny["robot_positions"][0], tiny["objects_positions"][0],
              tiny["gaze"][0])
    same = MmipnEstimator(path, headset_to_robot=HeadsetToRobot(tiny["headset_to_robot_matrix"]))
    np.testing.assert_allclose(same.estimate(*sample), predict(model, tiny, [0])[0], atol=1e-6)
    turned = MmipnEstimator(path, headset_to_robot=HeadsetToRobot(np.diag([1.0, 1.0, -1.0]),
                                                                  [0.1, -0.2, 0.3]))
    np.testing.assert_array_equal(turned.model.branches.headset_to_robot_matrix.numpy(),
                                  np.diag([1.0, 1.0, -1.0]))
    np.testing.assert_allclose(turned.model.branches.headset_to_robot_offset.numpy(),
                               [0.1, -0.2, 0.3])
    b = _batch(tiny)
    with torch.no_grad():
        assert not torch.allclose(turned.model.scores(*_inputs(b)), loaded.scores(*_inputs(b)))
    plain, _ = train(tiny, epochs=1, seed=0, progress=False, variant="select")
    assert not SetHeadsetToRobot(plain, np.eye(3))
    with pytest.raises(ModelConfigError, match="finite"):
        SetHeadsetToRobot(loaded, np.full((3, 3), np.nan))


def test_the_ablation_with_object_cues_gives_them_to_every_model_that_keeps_the_objects(
        tiny, tmp_path, capsys):
    """mirage ablation --object-cues: the same split and seeds, every model that keeps the
    objects trained with cues (its figures move), the one without the objects trained exactly
    as without the flag; the JSON and the header say so."""
    from mirage_drake.mmipn.evaluate import ablation

    plain = ablation(tiny, epochs=1, seed=0)
    cues = ablation(tiny, epochs=1, seed=0, object_cues=True)
    assert cues["object_cues"] and not plain["object_cues"]
    for a, b in zip(plain["rows"], cues["rows"], strict=True):
        assert a["model"] == b["model"]
        if a["kind"] == "baseline" or a["model"] == "MMIPN-3":
            assert a["mae_mm"] == b["mae_mm"], a["model"]
        else:
            assert a["mae_mm"] != b["mae_mm"], a["model"]
    ds.WriteDataset(tmp_path / "data", tiny, ds.DefaultMeta(creator="test"))
    parser = argparse.ArgumentParser(prog="mirage")
    add_ablation_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["ablation", "--data", str(tmp_path / "data"), "--epochs", "1",
                              "--patience", "0", "--no-select", "--object-cues"])
    assert args.run(args) == 0
    assert "object cues (but MMIPN-3, without the objects)" in capsys.readouterr().out


def test_evaluate_on_several_sets_gives_each_set_the_pooled_figures_and_verdicts(tmp_path,
                                                                                 capsys):
    """`mirage evaluate --data A B --model M N`: each set's figures are what `evaluate` gives
    it alone, the pooled ones are over all samples of both (four objects and six, as the two
    layouts), and each model's verdict says on which sets it beats every rule."""
    from mirage_drake.cli.main import main
    from mirage_drake.mmipn.evaluate import _Verdict, evaluate_sets, mcnemar_exact_p

    a = tmp_path / "four"
    b = tmp_path / "six"
    ds.WriteSyntheticDataset(a, 24, seed=7, image_size=SMALL_IMAGE)
    ds.WriteSyntheticDataset(b, 16, seed=8, n_objects=6, image_size=SMALL_IMAGE)
    paths = []
    for seed in (0, 1):
        model, history = train(ds.load_dataset(a), epochs=1, seed=seed, progress=False)
        paths.append(save_checkpoint(tmp_path / f"m{seed}.pt", model, model.config,
                                     history["normalisation"]))
    result = evaluate_sets([a, b], paths)
    labels = [str(p) for p in paths]
    assert result["estimators"] == labels + list(BASELINES)
    for entry, data in zip(result["sets"], (a, b), strict=True):
        alone = evaluate(data, paths[1])
        assert entry["n"] == len(ds.load_dataset(data)["target_position"])
        assert entry["metrics"][labels[1]] == alone["model"]
        assert {k: entry["metrics"][k] for k in BASELINES} == alone["baselines"]
    for estimator in result["estimators"]:
        for key in METRIC_KEYS:
            pooled = result["pooled"]["metrics"][estimator][key]
            weighted = (24 * result["sets"][0]["metrics"][estimator][key]
                        + 16 * result["sets"][1]["metrics"][estimator][key]) / 40
            assert pooled == pytest.approx(weighted)
    for label in labels:  # Every set, and pooled, in exactly one of the three lists.
        verdict = result["verdicts"][label]
        assert sorted(sum(verdict.values(), [])) == sorted([str(a), str(b), "pooled"])
    for label in labels:  # The paired counts are the selections' differences.
        for rule in BASELINES:
            for entry in result["sets"]:
                v = result["paired"][label][rule][entry["data"]]
                n, figures = entry["n"], entry["metrics"]
                assert v["only_model"] - v["only_rule"] == round(n * (
                    figures[label]["selection_accuracy"] - figures[rule]["selection_accuracy"]))
            pooled = result["paired"][label][rule]["pooled"]
            assert pooled["only_model"] == sum(result["paired"][label][rule][str(d)]["only_model"]
                                               for d in (a, b))
    assert mcnemar_exact_p(0, 0) == 1.0 and mcnemar_exact_p(1, 0) == 1.0
    assert mcnemar_exact_p(6, 0) == pytest.approx(2 / 64)  # all six discordant one way
    assert mcnemar_exact_p(10, 5) == pytest.approx(mcnemar_exact_p(5, 10))
    assert mcnemar_exact_p(10, 5) == pytest.approx(0.30175781)  # binomial(15, 1/2) tail x 2
    rule = {"mae_mm": 2.0, "selection_accuracy": 0.9}
    assert _Verdict({"mae_mm": 1.0, "selection_accuracy": 0.95}, [rule]) == "beats"
    assert _Verdict({"mae_mm": 1.0, "selection_accuracy": 0.9}, [rule]) == "ties"
    assert _Verdict({"mae_mm": 0.5, "selection_accuracy": 0.85}, [rule]) == "loses"
    assert main(["evaluate", "--data", str(a), str(b), "--model", *map(str, paths)]) == 0
    out = capsys.readouterr().out
    assert "pooled" in out and f"{labels[0]}: beats every rule" in out
    assert f"{labels[0]}, decision by decision" in out and "McNemar" in out
    assert main(["evaluate", "--data", str(a), str(b), "--model", str(paths[0]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pooled"]["n"] == 40
    with pytest.raises(ValueError, match="each checkpoint once"):
        evaluate_sets([a], [paths[0], paths[0]])
