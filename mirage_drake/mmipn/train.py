"""Training MMIPN as the paper does (L1 loss, Adam, lr 0.005, batch 8, 100 epochs), seeded.

``train`` splits the data (by sample or by subject), fits the normalisation on the training part,
trains, and records the training and held-out MAE per epoch. With ``patience`` it also carves a
validation part out of the training part (whole training subjects with the subject split, never
a held-out one), selects the epoch by the validation MAE and stops after ``patience`` epochs
without a better one; the held-out MAE is recorded per epoch but never chooses anything.
``save_checkpoint`` / ``load_checkpoint`` store the configuration, normalisation and weights as
plain tensors, dicts, lists and strings, so ``torch.load(path, weights_only=True)`` reads them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from mirage_drake.core.errors import MirageError
from mirage_drake.mmipn.dataset import (
    ComputeNormalisation,
    DatasetError,
    MmipnDataset,
    SubsetArrays,
    load_dataset,
)
from mirage_drake.mmipn.model import (
    BuildModel,
    MmipnConfig,
    ModalitiesWithout,
    ModelConfigError,
    ModelInputs,
)
from mirage_drake.mmipn.names import SPLITS
from mirage_drake.mmipn.selection import selection_accuracy

CHECKPOINT_FORMAT = "mirage_drake.mmipn.checkpoint"
CHECKPOINT_VERSION = 1


def _arrays(data) -> dict:
    if isinstance(data, dict):
        return data
    return load_dataset(data)


def split_indices(arrays: dict, split: str = "sample", val_fraction: float = 0.2,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Training and held-out sample indices (sorted), reproducible from ``seed``.

    ``"sample"`` holds out round(val_fraction N) random samples; ``"subject"`` holds out whole
    subjects: round(val_fraction S) of the S subjects, at least one, at most S - 1.
    """
    if split not in SPLITS:
        raise MirageError(f"split must be one of {SPLITS}, got {split!r}.")
    if not 0.0 < val_fraction < 1.0:
        raise MirageError(f"val_fraction must be in (0, 1), got {val_fraction}.")
    n = len(arrays["subject"])
    rng = np.random.default_rng(seed)
    if split == "sample":
        n_test = min(max(1, int(round(val_fraction * n))), n - 1)
        if n < 2:
            raise DatasetError("A held-out split needs at least 2 samples.")
        test = rng.permutation(n)[:n_test]
    else:
        subjects = np.unique(arrays["subject"])
        if len(subjects) < 2:
            raise DatasetError("The by-subject split needs at least 2 subjects; the data has "
                               f"{len(subjects)}. Use split='sample'.")
        n_test = min(max(1, int(round(val_fraction * len(subjects)))), len(subjects) - 1)
        held_out = rng.permutation(subjects)[:n_test]
        test = np.flatnonzero(np.isin(arrays["subject"], held_out))
    is_test = np.zeros(n, bool)
    is_test[test] = True
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)


def carve_validation(arrays: dict, train_idx: np.ndarray, split: str, fraction: float,
                     seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(the samples to fit, the validation samples) out of the training part ``train_idx``:
    by subject (whole training subjects) or by sample, as ``split`` holds out; seeded apart
    from the held-out split.

    Raises:
        MirageError: the training part is too small to carve from (what to do instead).
    """
    train_idx = np.asarray(train_idx, dtype=np.int64)
    part = SubsetArrays(arrays, train_idx)
    try:
        fit, validation = split_indices(part, split, fraction, seed + _VALIDATION_SEED_OFFSET)
    except DatasetError as e:
        subjects = len(np.unique(arrays["subject"][train_idx]))
        raise MirageError(
            f"Early stopping needs a validation part carved from the training part, which has "
            f"{len(train_idx)} samples of {subjects} subject(s): {e} Give more subjects or "
            "samples, split by sample, or train every epoch without it (patience 0).") from e
    return train_idx[fit], train_idx[validation]


_VALIDATION_SEED_OFFSET = 7919  # The validation carve's own random stream.


@contextlib.contextmanager
def _deterministic(threads: int | None):
    """Deterministic algorithms and (if given) a torch thread count, both restored after.

    One thread is the default: this small network trains 20-40x faster on one thread than on
    two when the cores are shared (measured under load), and one thread fixes the reduction
    order.
    """
    previous = torch.are_deterministic_algorithms_enabled()
    previous_threads = torch.get_num_threads()
    torch.use_deterministic_algorithms(True)
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous)
        torch.set_num_threads(previous_threads)


def _Mae(model: torch.nn.Module, arrays: dict, indices: np.ndarray) -> float:
    """The model's MAE (m) on the samples at ``indices``."""
    estimate = predict(model, arrays, indices)
    return float(np.abs(estimate - arrays["target_position"][indices]).mean())


def _progress(epoch: int, epochs: int, train_loss: float, validation_loss: float | None,
              held_out_loss: float | None, start: float, stream, final: bool = False) -> None:
    # Two names, two sets: the validation MAE (carved from the training subjects) chooses the
    # epoch; the held-out MAE is shown to watch, and chooses nothing.
    width = 30
    done = int(width * epoch / epochs)
    validation = ("" if validation_loss is None
                  else f" validation MAE {validation_loss * 1000:7.2f} mm")
    held_out = "" if held_out_loss is None else f" held-out MAE {held_out_loss * 1000:7.2f} mm"
    stream.write(f"\r[{'#' * done}{'.' * (width - done)}] epoch {epoch:3d}/{epochs} "
                 f"train MAE {train_loss * 1000:7.2f} mm{validation}{held_out} "
                 f"{time.perf_counter() - start:5.1f} s")
    if epoch == epochs or final:
        stream.write("\n")
    stream.flush()


def predict(model: torch.nn.Module, arrays: dict, indices=None, batch: int = 64) -> np.ndarray:
    """The model's estimates (m, robot frame) for the samples at ``indices`` (default: all).

    Images of another size than the model was trained on are resized to it first.
    """
    size = model.config.image_size
    if "image" in model.config.modalities and arrays["image"].shape[1:3] != (size, size):
        arrays = {**arrays, "image": np.stack([
            cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in arrays["image"]])}
    dataset = MmipnDataset(arrays)
    indices = np.arange(len(dataset)) if indices is None else np.asarray(indices)
    was_training = model.training
    model.eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(indices), batch):
            b = dataset.batch(indices[start:start + batch])
            out.append(model(*ModelInputs(model, b)).numpy())
    model.train(was_training)
    return np.concatenate(out) if out else np.zeros((0, 3))


def train(data, *, drop: str | None = None, epochs: int = 100, batch: int = 8,
          lr: float = 0.005, seed: int = 0, split: str = "sample", val_fraction: float = 0.2,
          progress: bool = True, variant: str = "mmipn", modalities=None,
          selection_loss_weight: float = 0.0, indices=None, config: MmipnConfig | None = None,
          threads: int | None = 1, patience: int = 0,
          validation_fraction: float = 0.2, restart: int = 0,
          object_cues: bool = False) -> tuple[torch.nn.Module, dict]:
    """Trains one MMIPN model with the L1 (MAE) loss and Adam.

    Args:
        data: A dataset directory or the dict ``load_dataset`` / ``MakeSyntheticDataset`` return.
        drop: A modality to leave out (the ablation's pruned models), or None.
        epochs, batch, lr: The paper's 100, 8, 0.005 by default.
        seed: Seeds the split, the initial weights and the batch order.
        restart: Another draw of the initial weights and the batch order on the same split
            and validation part (0: the weights ``seed`` gives; see ``train_restarts``).
        split: Held-out part by "sample" or by "subject" (see ``split_indices``).
        val_fraction: Share of samples (or subjects) held out.
        progress: A plain-text progress bar on stderr.
        variant: "mmipn" (the paper) or "select" (attention over the objects).
        modalities: Explicit modality subset (overrides ``drop``).
        selection_loss_weight: Select variant only: weight of a cross-entropy term on
            ``target_index`` added to the L1 loss (0: L1 on the soft-weighted position only).
        indices: (train, test) index arrays to use instead of splitting (the ablation passes
            the same split to every model).
        config: A full architecture config (overrides variant / modalities / drop).
        threads: torch threads while training (restored after); None keeps the current count.
        patience: 0 trains every epoch and keeps the last; N > 0 carves a validation part out
            of the training part (``carve_validation``), keeps the weights of the epoch with
            the lowest validation MAE and stops after N epochs without a lower one.
        validation_fraction: The share of the training part's samples (or subjects) carved
            out for validation, with ``patience``.
        object_cues: Give each object its distances to the gripper and to the gaze rays
            (``MmipnConfig.object_cues``; needs the objects).

    Returns:
        The trained model (eval mode) and the history: ``train_loss``, ``val_loss`` (the
        held-out MAE; never used to choose) and ``validation_loss`` (empty without patience),
        m, per epoch run; ``train_indices`` (the samples fitted), ``val_indices`` (held out),
        ``validation_indices``, ``best_epoch`` (the epoch whose weights were kept, 1-based),
        ``epochs_run``, ``config``, ``normalisation``, ``wall_s``, ``restart``.
    """
    arrays = _arrays(data)
    if restart < 0:
        raise MirageError(f"restart must be >= 0, got {restart}.")
    if epochs < 1 or batch < 1 or lr <= 0:
        raise MirageError("epochs and batch must be >= 1 and lr > 0.")
    if indices is None:
        train_idx, val_idx = split_indices(arrays, split, val_fraction, seed)
    else:
        train_idx, val_idx = (np.asarray(i, dtype=np.int64) for i in indices)
    if patience < 0:
        raise MirageError(f"patience must be >= 0 epochs (0: no early stopping), got {patience}.")
    validation_idx = np.zeros(0, dtype=np.int64)
    if patience:
        train_idx, validation_idx = carve_validation(arrays, train_idx, split,
                                                     validation_fraction, seed)
    if config is None:
        chosen = tuple(modalities) if modalities is not None else ModalitiesWithout(drop)
        config = MmipnConfig(variant=variant, modalities=chosen,
                             image_size=int(arrays["image"].shape[1]),
                             time_window=int(arrays["robot_positions"].shape[1]),
                             object_cues=object_cues)
    if not selection_loss_weight >= 0.0 or (selection_loss_weight and config.variant != "select"):
        raise MirageError(f"selection_loss_weight must be >= 0 and is for the select variant "
                          f"(it weighs a cross-entropy on the chosen cube), got "
                          f"{selection_loss_weight} with variant {config.variant!r}: use "
                          "--variant select, or leave the weight at 0.")
    normalisation = ComputeNormalisation(SubsetArrays(arrays, train_idx))
    dataset = MmipnDataset(arrays, normalisation)
    start = time.perf_counter()
    history = {"train_loss": [], "val_loss": [], "validation_loss": [],
               "train_indices": train_idx, "val_indices": val_idx,
               "validation_indices": validation_idx, "config": config.to_dict(),
               "normalisation": normalisation}
    best_loss, best_state, best_epoch = float("inf"), None, 0
    # Restart 0 is the seed itself, so a single run stays what it always was.
    weights_seed = seed if restart == 0 else int(
        np.random.SeedSequence([seed, restart]).generate_state(1)[0])
    generator = torch.Generator().manual_seed(weights_seed)
    with _deterministic(threads):
        torch.manual_seed(weights_seed)
        model = BuildModel(config, normalisation)
        optimiser = torch.optim.Adam(model.parameters(), lr=lr)
        loss_fn = torch.nn.L1Loss()
        for epoch in range(1, epochs + 1):
            model.train()
            order = train_idx[torch.randperm(len(train_idx), generator=generator).numpy()]
            total, count = 0.0, 0
            for s in range(0, len(order), batch):
                b = dataset.batch(order[s:s + batch])
                estimate = model(*ModelInputs(model, b))
                loss = loss_fn(estimate, b["target_position"])
                if selection_loss_weight and config.variant == "select":
                    logits = model.scores(*ModelInputs(model, b))
                    loss = loss + selection_loss_weight * torch.nn.functional.cross_entropy(
                        logits, b["target_index"])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += float(loss_fn(estimate.detach(), b["target_position"])) * len(estimate)
                count += len(estimate)
            history["train_loss"].append(total / count)
            val_loss = None
            if len(val_idx):
                val_loss = _Mae(model, arrays, val_idx)
                history["val_loss"].append(val_loss)
            stop = False
            validation_loss = None
            if patience:
                validation_loss = _Mae(model, arrays, validation_idx)
                history["validation_loss"].append(validation_loss)
                if validation_loss < best_loss:
                    best_loss, best_epoch = validation_loss, epoch
                    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                stop = epoch - best_epoch >= patience
            if progress:
                _progress(epoch, epochs, total / count, validation_loss, val_loss, start,
                          sys.stderr, final=stop)
            if stop:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    history["epochs_run"] = len(history["train_loss"])
    history["best_epoch"] = best_epoch if patience else history["epochs_run"]
    history["wall_s"] = time.perf_counter() - start
    history["restart"] = restart
    return model, history


def train_restarts(data, restarts: int, *, patience: int, progress: bool = True,
                   **kwargs) -> tuple[torch.nn.Module, dict]:
    """``train`` ``restarts`` times on the same split and validation part, each restart its
    own draw of the initial weights and batch order, and keeps the restart whose kept epoch
    has the lowest validation MAE (the held-out part chooses nothing here either).

    On small datasets one run's outcome depends much on its draw (on the clutter recipe's
    data, held-out MAE from 5 to 31 mm over eight draws on one split); choosing among draws
    by validation takes that chance out of the packaged checkpoint without looking at the
    held-out subjects.

    Returns:
        The kept model and its history, with ``restart`` (which one, from 0) and
        ``restart_validation_mae`` (m, each restart's at its kept epoch).
    """
    if restarts < 1:
        raise MirageError(f"restarts must be >= 1, got {restarts}.")
    if restarts > 1 and not patience:
        raise MirageError("Choosing among restarts needs a validation part: give --patience "
                          "N (early stopping), or train once (--restarts 1).")
    arrays = _arrays(data)
    best = None
    scores = []
    for restart in range(restarts):
        if progress and restarts > 1:
            sys.stderr.write(f"restart {restart + 1}/{restarts}\n")
        model, history = train(arrays, patience=patience, progress=progress, restart=restart,
                               **kwargs)
        scores.append(history["validation_loss"][history["best_epoch"] - 1]
                      if patience else float("nan"))
        if best is None or scores[-1] < best[2]:
            best = (model, history, scores[-1])
    model, history, _ = best
    history["restart_validation_mae"] = scores
    return model, history


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, config: MmipnConfig | dict,
                    normalisation: dict) -> Path:
    """Writes a weights-only-loadable checkpoint (config, normalisation, state dict)."""
    path = Path(path)
    config_dict = config.to_dict() if isinstance(config, MmipnConfig) else dict(config)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "config": config_dict,
        "normalisation": {k: torch.as_tensor(v, dtype=torch.float32).clone()
                          for k, v in normalisation.items()},
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike) -> tuple[torch.nn.Module, MmipnConfig, dict]:
    """Reads a checkpoint with ``weights_only=True``; returns (model in eval mode, config,
    normalisation)."""
    path = Path(path)
    if not path.exists():
        raise ModelConfigError(f"MMIPN checkpoint {path} does not exist (make one with "
                               "`mirage train --data DIR --out MODEL.pt`).")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for non-checkpoints
        raise ModelConfigError(f"{path} is not a loadable MMIPN checkpoint: {e}") from e
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ModelConfigError(f"{path} is not an MMIPN checkpoint (format field).")
    if payload.get("format_version") != CHECKPOINT_VERSION:
        raise ModelConfigError(f"{path}: checkpoint version {payload.get('format_version')} is "
                               f"not the supported {CHECKPOINT_VERSION}.")
    config = MmipnConfig.from_dict(payload["config"])
    model = BuildModel(config, payload["normalisation"])
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return model, config, payload["normalisation"]


# ---------------------------------------------------------------------------------------------
# CLI hooks.

def PlotTrainingCurves(history: dict, path: str | os.PathLike, title: str = "") -> Path:
    """Draws the training, validation and held-out MAE per epoch (mm) and the epoch kept
    into ``path`` (a PNG); returns it."""
    # Lazy: matplotlib loads only to draw a figure.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # After choosing the file-only Agg backend.

    path = Path(path)
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    figure, axes = plt.subplots(figsize=(7, 4), dpi=120)
    axes.plot(epochs, 1000 * np.asarray(history["train_loss"]), label="training (fitted)")
    if history.get("validation_loss"):
        axes.plot(epochs, 1000 * np.asarray(history["validation_loss"]),
                  label=f"validation ({len(history['validation_indices'])} samples, "
                        "chooses the epoch)")
    if history["val_loss"]:
        axes.plot(epochs, 1000 * np.asarray(history["val_loss"]), "--",
                  label=f"held out ({len(history['val_indices'])} samples, reported only)")
    # The kept epoch in the legend, not as text by its line, which the legend could cover.
    axes.axvline(history["best_epoch"], color="grey", linewidth=1,
                 label=f"kept: epoch {history['best_epoch']}")
    axes.set_xlabel("epoch")
    axes.set_ylabel("MAE (mm)")
    axes.set_yscale("log")
    axes.set_title(title or "MMIPN training")
    axes.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path


def run_train(args: argparse.Namespace) -> int:
    """Trains, saves the checkpoint, prints the held-out MAE; returns the exit status."""
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise MirageError(f"--plot writes a PNG: give a FILE.png, got {args.plot}.")
    arrays = _arrays(args.data)  # Loaded once: the training and the held-out selection below.
    model, history = train_restarts(
        arrays, args.restarts, drop=args.drop, epochs=args.epochs, batch=args.batch,
        lr=args.lr, seed=args.seed, split=args.split, val_fraction=args.val_fraction,
        progress=not args.quiet, variant=args.variant, patience=args.patience,
        validation_fraction=args.validation_fraction,
        selection_loss_weight=args.selection_loss_weight, object_cues=args.object_cues)
    save_checkpoint(args.out, model, model.config, history["normalisation"])
    best = history["best_epoch"]
    val = history["val_loss"][best - 1] * 1000 if history["val_loss"] else float("nan")
    if args.patience:
        chosen = (f"epoch {best} of {history['epochs_run']} run (validation MAE "
                  f"{1000 * history['validation_loss'][best - 1]:.1f} mm on "
                  f"{len(history['validation_indices'])} samples carved from the training "
                  f"{'subjects' if args.split == 'subject' else 'part'})")
    else:
        chosen = f"the last of {history['epochs_run']} epochs (no early stopping)"
    if args.restarts > 1:
        each = ", ".join(f"{1000 * v:.1f}" for v in history["restart_validation_mae"])
        chosen += (f", restart {history['restart'] + 1} of {args.restarts} (validation MAE "
                   f"of each: {each} mm)")
    held_out = ""
    if len(history["val_indices"]):
        held = history["val_indices"]
        share = selection_accuracy(predict(model, arrays, held),
                                   arrays["objects_positions"][held], arrays["target_index"][held])
        held_out = f", nearest the true cube in {100 * share:.1f} %"
    print(f"wrote {args.out}: {chosen}; held-out MAE {val:.1f} mm{held_out} "
          f"({len(history['val_indices'])} samples, split by {args.split}), trained in "
          f"{history['wall_s']:.1f} s")
    if args.plot is not None:
        print(f"wrote {PlotTrainingCurves(history, args.plot, title=str(args.data))}")
    return 0
