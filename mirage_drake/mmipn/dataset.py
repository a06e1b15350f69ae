"""The MMIPN grasp-intention dataset: its on-disk format, reader, writer and a synthetic maker.

On disk a dataset is a directory holding

- ``samples.npz``, or one ``*.npz`` per subject (all ``*.npz`` files are read, in name order,
  and concatenated), each with these arrays (N samples, n objects, T = 3 frames, oldest first):

  ====================  ================  ======================================================
  name                  shape, dtype      meaning
  ====================  ================  ======================================================
  ``image``             (N, H, W, 3) u8   the operator's view when the grasp button was pressed,
                                          RGB; the paper's size is H = W = 160
  ``robot_positions``   (N, T, 3) f32     the last T TCP positions (m, robot base frame)
  ``objects_positions`` (N, n, 3) f32     the candidate cube centres (m, robot base frame)
  ``gaze``              (N, T, 12) f32    the last T frames of binocular gaze in the *headset*
                                          frame: ``[left origin (m), left direction (unit),
                                          right origin (m), right direction (unit)]``
  ``target_position``   (N, 3) f32        the true target cube centre (m, robot base frame):
                                          the regression label
  ``target_index``      (N,) int64        the row of ``objects_positions`` that is the target
  ``subject``           (N,) int64        who produced the sample (for the by-subject split)
  ====================  ================  ======================================================

  Optional: ``objects_valid`` (N, n) bool, which rows of ``objects_positions`` are real cubes.
  ``mirage dataset --merge`` writes it when it joins layouts with different cube counts (the
  paper's four and a cluttered eight): each sample is padded to the largest n with copies of
  its first cube, marked invalid. A copy keeps every rule's answer (nearest, mean height) what it
  was; the models leave the padded rows out of their pooling and choice. Without the array
  every row is a cube, and n must be the same in every file.

- ``meta.json``: ``{"format": "mirage_drake.mmipn.dataset", "format_version": 1,
  "creator": <command line or function that wrote it>, "seed": <int or null>,
  "profiles": [<operator profile names>], "synthetic": <bool>,
  "headset_to_robot": {"matrix": 3x3, "offset": 3},
  "made_by": {"version": <package version>, "commit": <git commit or "unknown">,
  "modified": <bool>}}`` (``made_by``: the code that wrote it, ``provenance.CodeVersion``).

Frame convention: gaze stays in the headset frame (Unity: left-handed, y up), as the headset
gives it; ``headset_to_robot`` converts it, p_R = A p_H + offset and d_R = A d_H, with A a mirror
(det -1). The default A = [[1, 0, 0], [0, 0, 1], [0, 1, 0]] and offset 0 equal
``mirage_drake.core.frames.OPERATOR_FACING_ROBOT_Y`` (not imported, to keep this module free of
pydrake). ``load_dataset`` returns the arrays plus ``headset_to_robot_matrix`` (3, 3) and
``headset_to_robot_offset`` (3,) taken from the meta, so a loaded dataset is one dict of arrays.

``MakeSyntheticDataset`` makes arrays of this shape from a simple generative model (it is
SYNTHETIC: no human produced it; it is for tests and smoke runs, and numbers measured on it say
nothing about the paper's data).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from mirage_drake.core.errors import MirageError
from mirage_drake.core.provenance import CodeVersion

FORMAT = "mirage_drake.mmipn.dataset"
FORMAT_VERSION = 1
TIME_WINDOW = 3  # T, frames
GAZE_SIZE = 12  # per eye: origin 3 + direction 3
IMAGE_SIZE = 160  # the paper's H = W (pixels)
# Headset (Unity) to robot base: equal to mirage_drake.core.frames.OPERATOR_FACING_ROBOT_Y.
DEFAULT_HEADSET_TO_ROBOT_MATRIX = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

SAMPLE_ARRAYS = ("image", "robot_positions", "objects_positions", "gaze", "target_position",
                 "target_index", "subject")
# Arrays a dataset may hold beside SAMPLE_ARRAYS (see the module docstring).
OPTIONAL_ARRAYS = ("objects_valid",)
_DTYPES = {"image": np.uint8, "robot_positions": np.float32, "objects_positions": np.float32,
           "gaze": np.float32, "target_position": np.float32, "target_index": np.int64,
           "subject": np.int64, "objects_valid": np.bool_}
# Per-sample shapes; None: any size (H, W, n).
_SHAPES = {"image": (None, None, 3), "robot_positions": (TIME_WINDOW, 3),
           "objects_positions": (None, 3), "gaze": (TIME_WINDOW, GAZE_SIZE),
           "target_position": (3,), "target_index": (), "subject": (), "objects_valid": (None,)}


class DatasetError(MirageError, ValueError):
    """An MMIPN dataset directory or sample is missing, malformed or inconsistent."""


def _check_shape(name: str, shape: tuple, where: str) -> None:
    expected = _SHAPES[name]
    if len(shape) != len(expected) or any(
            e is not None and e != s for e, s in zip(expected, shape, strict=True)):
        pattern = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise DatasetError(f"{where}: '{name}' has shape {shape}, expected {pattern} per sample.")


def DefaultMeta(*, creator: str, seed: int | None = None, profiles: list[str] | None = None,
                synthetic: bool = False, headset_to_robot_matrix: np.ndarray | None = None,
                headset_to_robot_offset: np.ndarray | None = None) -> dict:
    """The ``meta.json`` content (see the module docstring)."""
    A = DEFAULT_HEADSET_TO_ROBOT_MATRIX if headset_to_robot_matrix is None \
        else np.asarray(headset_to_robot_matrix, dtype=float)
    offset = np.zeros(3) if headset_to_robot_offset is None \
        else np.asarray(headset_to_robot_offset, dtype=float)
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "creator": creator,
            "seed": seed, "profiles": list(profiles or []), "synthetic": bool(synthetic),
            "headset_to_robot": {"matrix": A.tolist(), "offset": offset.tolist()},
            "made_by": CodeVersion()}


def _atomic_write(path: Path, write) -> None:
    """Writes through a temporary file in the same directory, then renames it over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


class DatasetWriter:
    """Collects samples and writes ``samples.npz`` + ``meta.json`` into ``directory`` at close.

    Samples already in ``directory/samples.npz`` are kept: new ones are appended after them.
    Nothing is written before ``close()``, and both files are replaced atomically then, so a
    crash never leaves a half-written dataset. Usable as a context manager.
    """

    def __init__(self, directory: str | os.PathLike, *, meta: dict | None = None):
        self._directory = Path(directory)
        self._meta = meta if meta is not None else DefaultMeta(creator="DatasetWriter")
        self._samples: dict[str, list[np.ndarray]] = {name: [] for name in SAMPLE_ARRAYS}
        self._closed = False

    def add(self, sample: dict) -> None:
        """Appends one sample: a dict with every name of ``SAMPLE_ARRAYS`` (per-sample shapes)."""
        if self._closed:
            raise DatasetError("DatasetWriter.add after close().")
        missing = [name for name in SAMPLE_ARRAYS if name not in sample]
        if missing:
            raise DatasetError(f"Sample lacks {', '.join(missing)}.")
        converted = {}
        for name in SAMPLE_ARRAYS:
            value = np.asarray(sample[name]).astype(_DTYPES[name])
            _check_shape(name, value.shape, "DatasetWriter.add")
            converted[name] = value
        n = converted["objects_positions"].shape[0]
        if not 0 <= int(converted["target_index"]) < n:
            raise DatasetError(f"target_index {int(converted['target_index'])} is not in "
                               f"[0, {n}).")
        for name, value in converted.items():
            self._samples[name].append(value)

    def __len__(self) -> int:
        return len(self._samples["subject"])

    def close(self) -> None:
        """Writes the dataset (existing samples first, then the added ones)."""
        if self._closed:
            return
        self._closed = True
        self._directory.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for name in SAMPLE_ARRAYS:
            values = self._samples[name]
            arrays[name] = np.stack(values) if values else None
        existing_file = self._directory / "samples.npz"
        if existing_file.exists():
            existing = _read_npz(existing_file)
            arrays = {name: existing[name] if arrays[name] is None
                      else _concatenate(name, [existing[name], arrays[name]], existing_file)
                      for name in SAMPLE_ARRAYS}
        if arrays["subject"] is None:
            raise DatasetError("DatasetWriter.close with no samples: nothing to write.")
        WriteDataset(self._directory, arrays, self._meta)

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def _concatenate(name: str, parts: list[np.ndarray], where) -> np.ndarray:
    try:
        return np.concatenate(parts)
    except ValueError as e:
        shapes = [p.shape for p in parts]
        raise DatasetError(f"{where}: cannot join '{name}' arrays of shapes {shapes} (the object "
                           "count n and image size must agree across files).") from e


def WriteDataset(directory: str | os.PathLike, arrays: dict, meta: dict) -> Path:
    """Writes ``arrays`` (the ``SAMPLE_ARRAYS``) as ``directory/samples.npz`` plus ``meta.json``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = {name: np.asarray(arrays[name]).astype(_DTYPES[name])
            for name in SAMPLE_ARRAYS + OPTIONAL_ARRAYS if name in arrays}
    _validate(data, directory)
    _atomic_write(directory / "samples.npz",
                  lambda tmp: _save_npz(tmp, data))
    _atomic_write(directory / "meta.json",
                  lambda tmp: Path(tmp).write_text(json.dumps(meta, indent=2) + "\n"))
    return directory


def _save_npz(filename: str, data: dict) -> None:
    with open(filename, "wb") as f:
        np.savez_compressed(f, **data)


def _read_npz(filename: Path) -> dict:
    try:
        with np.load(filename, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
    except (OSError, ValueError) as e:
        raise DatasetError(f"{filename} is not a readable .npz file: {e}") from e
    missing = [name for name in SAMPLE_ARRAYS if name not in data]
    if missing:
        raise DatasetError(f"{filename} lacks the array(s) {', '.join(missing)}; an MMIPN "
                           f"dataset file holds {', '.join(SAMPLE_ARRAYS)}.")
    return data


def _validate(arrays: dict, where) -> None:
    n_samples = len(arrays["subject"])
    for name in SAMPLE_ARRAYS:
        value = arrays[name]
        if value.shape[:1] != (n_samples,):
            raise DatasetError(f"{where}: '{name}' has {value.shape[0] if value.ndim else 0} "
                               f"samples, 'subject' has {n_samples}.")
        _check_shape(name, value.shape[1:], str(where))
    n_objects = arrays["objects_positions"].shape[1]
    if n_objects < 1:
        raise DatasetError(f"{where}: no candidate objects (n = 0).")
    index = arrays["target_index"]
    if n_samples and (index.min() < 0 or index.max() >= n_objects):
        raise DatasetError(f"{where}: target_index outside [0, {n_objects}).")
    if "objects_valid" in arrays:
        valid = arrays["objects_valid"]
        if valid.shape != (n_samples, n_objects):
            raise DatasetError(f"{where}: 'objects_valid' has shape {valid.shape}, expected "
                               f"({n_samples}, {n_objects}), one flag per object.")
        if n_samples and not valid[np.arange(n_samples), index].all():
            raise DatasetError(f"{where}: a sample's target_index names a padded object "
                               "(objects_valid False there).")


def load_dataset(directory: str | os.PathLike) -> dict:
    """Reads a dataset directory into a dict of numpy arrays (see the module docstring).

    Returns:
        The ``SAMPLE_ARRAYS`` plus ``headset_to_robot_matrix`` (3, 3) and
        ``headset_to_robot_offset`` (3,) from the meta.

    Raises:
        DatasetError: The directory, ``meta.json`` or an array is missing or malformed.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise DatasetError(f"MMIPN dataset directory {directory} does not exist (make one with "
                           "DatasetWriter, or MakeSyntheticDataset + WriteDataset).")
    meta_file = directory / "meta.json"
    if not meta_file.exists():
        raise DatasetError(f"{directory} has no meta.json: not an MMIPN dataset directory.")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{meta_file} is not valid JSON: {e}") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatasetError(f"{meta_file}: 'format' must be '{FORMAT}'.")
    if meta.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{meta_file}: format_version {meta.get('format_version')!r} is not "
                           f"the supported {FORMAT_VERSION}.")
    files = sorted(directory.glob("*.npz"))
    if not files:
        raise DatasetError(f"{directory} has meta.json but no samples.npz (or per-subject .npz).")
    parts = [_read_npz(f) for f in files]
    arrays = {name: _concatenate(name, [p[name] for p in parts], directory).astype(_DTYPES[name])
              for name in SAMPLE_ARRAYS}
    if any("objects_valid" in p for p in parts):
        arrays["objects_valid"] = np.concatenate([
            p["objects_valid"] if "objects_valid" in p
            else np.ones(p["objects_positions"].shape[:2], bool) for p in parts]).astype(bool)
    _validate(arrays, directory)
    calibration = meta.get("headset_to_robot", {})
    A = np.asarray(calibration.get("matrix", DEFAULT_HEADSET_TO_ROBOT_MATRIX), dtype=float)
    offset = np.asarray(calibration.get("offset", np.zeros(3)), dtype=float)
    if A.shape != (3, 3) or offset.shape != (3,):
        raise DatasetError(f"{meta_file}: headset_to_robot must hold a 3x3 matrix and a 3 offset.")
    if not np.allclose(A @ A.T, np.eye(3), atol=1e-6) or np.linalg.det(A) > 0:
        raise DatasetError(f"{meta_file}: headset_to_robot matrix must be orthonormal with "
                           "det -1 (Unity is left-handed, the robot frame right-handed).")
    arrays["headset_to_robot_matrix"] = A
    arrays["headset_to_robot_offset"] = offset
    return arrays


def MergeDatasets(directories: list[str | os.PathLike], out: str | os.PathLike) -> dict:
    """Writes the samples of ``directories`` into one dataset ``out``, each source's subjects
    renumbered after the previous ones' (so a by-subject split still holds whole people out).

    Returns:
        ``{"samples": N, "subjects": S}`` of the merged dataset.

    Raises:
        DatasetError: fewer than two sources, ``out`` among them, a source unreadable, or
            sources that differ in headset-to-robot calibration or image size.

    Sources with different object counts (layouts) are padded to the largest one with
    ``objects_valid`` (see the module docstring).
    """
    sources = [Path(d) for d in directories]
    out = Path(out)
    if len(sources) < 2:
        raise DatasetError(f"--merge needs at least two dataset directories, got {len(sources)}.")
    if out.resolve() in [d.resolve() for d in sources]:
        raise DatasetError(f"--out {out} is one of the datasets merged: give a new directory.")
    parts, profiles, offset = [], [], 0
    first = None
    for directory in sources:
        arrays = load_dataset(directory)
        if first is None:
            first = arrays
        elif not (np.allclose(arrays["headset_to_robot_matrix"], first["headset_to_robot_matrix"])
                  and np.allclose(arrays["headset_to_robot_offset"],
                                  first["headset_to_robot_offset"])):
            raise DatasetError(f"{directory}: its headset-to-robot calibration differs from "
                               f"{sources[0]}'s: the gaze of the two is not in one frame.")
        subjects = arrays["subject"]
        renumbered = {s: offset + i for i, s in enumerate(np.unique(subjects))}
        arrays["subject"] = np.array([renumbered[s] for s in subjects], dtype=np.int64)
        offset += len(renumbered)
        parts.append(arrays)
        meta = json.loads((directory / "meta.json").read_text())
        profiles += list(meta.get("profiles", []))
    n_objects = max(p["objects_positions"].shape[1] for p in parts)
    if any("objects_valid" in p or p["objects_positions"].shape[1] != n_objects for p in parts):
        parts = [PadObjects(p, n_objects) for p in parts]
    merged = {name: _concatenate(name, [p[name] for p in parts], "mirage dataset --merge")
              for name in SAMPLE_ARRAYS + OPTIONAL_ARRAYS if name in parts[0]}
    meta = DefaultMeta(creator="mirage dataset --merge " + " ".join(map(str, sources)),
                       profiles=profiles, headset_to_robot_matrix=first["headset_to_robot_matrix"],
                       headset_to_robot_offset=first["headset_to_robot_offset"])
    WriteDataset(out, merged, meta)
    return {"samples": int(len(merged["subject"])), "subjects": offset}


def PadObjects(arrays: dict, n_objects: int) -> dict:
    """``arrays`` with each sample's objects padded to ``n_objects`` by copies of its first
    object, marked invalid in ``objects_valid`` (added if absent)."""
    objects = np.asarray(arrays["objects_positions"])
    valid = arrays.get("objects_valid", np.ones(objects.shape[:2], bool))
    missing = n_objects - objects.shape[1]
    if missing < 0:
        raise DatasetError(f"Cannot pad {objects.shape[1]} objects down to {n_objects}.")
    padding = np.repeat(objects[:, :1], missing, axis=1)
    return {**arrays, "objects_positions": np.concatenate([objects, padding], axis=1),
            "objects_valid": np.concatenate([valid, np.zeros((len(objects), missing), bool)],
                                            axis=1)}


def SubsetArrays(arrays: dict, indices: np.ndarray) -> dict:
    """The samples at ``indices``; the calibration entries are kept whole."""
    return {name: (value[indices] if name in SAMPLE_ARRAYS + OPTIONAL_ARRAYS else value)
            for name, value in arrays.items()}


def GazeRaysInRobotFrame(arrays: dict) -> tuple[np.ndarray, np.ndarray]:
    """The gaze rays in the robot base frame: origins, unit directions, both (N, T, 2, 3)."""
    A = np.asarray(arrays.get("headset_to_robot_matrix", DEFAULT_HEADSET_TO_ROBOT_MATRIX))
    offset = np.asarray(arrays.get("headset_to_robot_offset", np.zeros(3)))
    gaze = np.asarray(arrays["gaze"], dtype=float).reshape(*arrays["gaze"].shape[:2], 2, 6)
    origins = gaze[..., :3] @ A.T + offset
    directions = gaze[..., 3:] @ A.T
    directions /= np.maximum(np.linalg.norm(directions, axis=-1, keepdims=True), 1e-12)
    return origins, directions


class MmipnDataset(torch.utils.data.Dataset):
    """Torch view of the arrays: each item a dict of float tensors plus the labels.

    Items: ``image`` (3, H, W) float in [0, 1], ``robot_positions`` (T, 3),
    ``objects_positions`` (n, 3), ``gaze`` (T, 12), ``target_position`` (3,) (all float32, raw
    units; the model normalises its inputs with its stored normalisation), ``target_index`` int64,
    and for padded data ``objects_valid`` (n,) bool.
    ``normalisation`` is kept for reference (``dataset.normalisation``); it is the dict that
    ``ComputeNormalisation`` returns.
    """

    def __init__(self, arrays: dict, normalisation: dict | None = None):
        self.normalisation = normalisation
        self._image = torch.from_numpy(np.ascontiguousarray(arrays["image"]))
        self._tensors = {name: torch.from_numpy(np.asarray(arrays[name], dtype=np.float32))
                         for name in ("robot_positions", "objects_positions", "gaze",
                                      "target_position")}
        self._target_index = torch.from_numpy(np.asarray(arrays["target_index"], np.int64))
        # Only padded data carries the flags, so unpadded data takes the models' plain path.
        valid = arrays.get("objects_valid")
        self._objects_valid = None if valid is None or np.all(valid) else torch.from_numpy(
            np.asarray(valid, bool))

    def __len__(self) -> int:
        return len(self._target_index)

    def __getitem__(self, i):
        item = {name: t[i] for name, t in self._tensors.items()}
        item["image"] = self._image[i].permute(2, 0, 1).float() / 255.0
        item["target_index"] = self._target_index[i]
        if self._objects_valid is not None:
            item["objects_valid"] = self._objects_valid[i]
        return item

    def batch(self, indices) -> dict:
        """Several items at once (faster than a DataLoader for in-memory data)."""
        indices = torch.as_tensor(indices, dtype=torch.long)
        item = {name: t[indices] for name, t in self._tensors.items()}
        item["image"] = self._image[indices].permute(0, 3, 1, 2).float() / 255.0
        item["target_index"] = self._target_index[indices]
        if self._objects_valid is not None:
            item["objects_valid"] = self._objects_valid[indices]
        return item


def ComputeNormalisation(arrays: dict, *, position_std_floor: float = 0.01,
                         direction_std_floor: float = 0.01) -> dict:
    """Per-feature mean and standard deviation of the inputs and target (float32 tensors), and
    the arrays' headset-to-robot calibration (``headset_to_robot_matrix``, ``_offset``).

    The standard deviations are floored (m, and unitless for gaze directions) so that a constant
    feature, such as the cubes' common height, is not divided by ~0.
    """
    def stats(x: np.ndarray, floor: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        x = x.reshape(-1, x.shape[-1]).astype(np.float64)
        return (torch.tensor(x.mean(axis=0), dtype=torch.float32),
                torch.tensor(np.maximum(x.std(axis=0), floor), dtype=torch.float32))

    gaze_floor = np.array(([position_std_floor] * 3 + [direction_std_floor] * 3) * 2)
    out = {}
    objects = np.asarray(arrays["objects_positions"])
    if "objects_valid" in arrays:  # Padded rows are copies: they would weigh a cube twice.
        objects = objects[np.asarray(arrays["objects_valid"], bool)]
    for name, floor in (("robot_positions", np.full(3, position_std_floor)),
                        ("objects_positions", np.full(3, position_std_floor)),
                        ("gaze", gaze_floor),
                        ("target_position", np.full(3, position_std_floor))):
        mean, std = stats(objects if name == "objects_positions" else np.asarray(arrays[name]),
                          floor)
        out[f"{name}_mean"], out[f"{name}_std"] = mean, std
    # The gaze's calibration travels with the statistics, for models that measure the objects
    # against the gaze rays in the robot frame (MmipnConfig.object_cues).
    out["headset_to_robot_matrix"] = torch.tensor(np.asarray(arrays.get(
        "headset_to_robot_matrix", DEFAULT_HEADSET_TO_ROBOT_MATRIX)), dtype=torch.float32)
    out["headset_to_robot_offset"] = torch.tensor(np.asarray(arrays.get(
        "headset_to_robot_offset", np.zeros(3))), dtype=torch.float32)
    return out


# ---------------------------------------------------------------------------------------------
# Synthetic data.

_PALETTE = np.array([(220, 40, 40), (40, 180, 60), (40, 80, 220), (230, 210, 40),
                     (200, 60, 200), (40, 200, 210), (240, 140, 30), (120, 60, 170)], np.uint8)
_TABLE_X = (-0.4, 0.4)  # cube region (m, robot frame)
_TABLE_Y = (0.3, 0.65)
_CUBE_Z = 0.025  # cube centre height (m): 5 cm cubes on the table
_CUBE_HALF = 0.025  # (m)
_EYE_CENTRE = np.array([-0.75, -0.15, 0.85])  # the operator's eyes (m, robot frame)
_LOOK_AT = np.array([0.0, 0.47, _CUBE_Z])


def _camera(eye: np.ndarray):
    forward = _LOOK_AT - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, up, forward])  # rows: camera axes in the robot frame


def _project(points: np.ndarray, eye: np.ndarray, R_CR: np.ndarray, size: int):
    p_C = (np.atleast_2d(points) - eye) @ R_CR.T
    focal = 1.1 * size
    depth = np.maximum(p_C[:, 2], 1e-3)
    uv = np.stack([size / 2 + focal * p_C[:, 0] / depth, size / 2 - focal * p_C[:, 1] / depth], 1)
    return uv, focal / depth


def _render(objects: np.ndarray, robot: np.ndarray, eye: np.ndarray, size: int) -> np.ndarray:
    """A rendered-looking view: a table, coloured squares at the cubes, a dark gripper."""
    R_CR = _camera(eye)
    image = np.full((size, size, 3), 110, np.uint8)
    corners = np.array([[-0.55, 0.15, 0], [0.55, 0.15, 0], [0.55, 0.8, 0], [-0.55, 0.8, 0.0]])
    uv, _ = _project(corners, eye, R_CR, size)
    cv2.fillPoly(image, [np.round(uv).astype(np.int32)], (165, 160, 150), lineType=cv2.LINE_AA)
    uv, pixels_per_m = _project(objects, eye, R_CR, size)
    for i in np.argsort(-((objects - eye) ** 2).sum(axis=1)):  # far first
        half = max(1, int(round(_CUBE_HALF * pixels_per_m[i])))
        u, v = np.round(uv[i]).astype(int)
        cv2.rectangle(image, (u - half, v - half), (u + half, v + half),
                      tuple(int(c) for c in _PALETTE[i % len(_PALETTE)]), thickness=-1)
    tip, _ = _project(robot, eye, R_CR, size)
    top, _ = _project(robot + [0.0, 0.0, 0.3], eye, R_CR, size)
    tip_px = tuple(int(c) for c in np.round(tip[0]))
    cv2.line(image, tip_px, tuple(int(c) for c in np.round(top[0])), (60, 60, 70),
             max(1, size // 40), lineType=cv2.LINE_AA)
    cv2.circle(image, tip_px, max(1, size // 50), (30, 30, 30), -1, lineType=cv2.LINE_AA)
    return image


def _place_objects(rng: np.random.Generator, n: int, spacing: float = 0.1) -> np.ndarray:
    for _ in range(1000):
        xy = np.column_stack([rng.uniform(*_TABLE_X, n), rng.uniform(*_TABLE_Y, n)])
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(n)
        if d.min() >= spacing:
            return np.column_stack([xy, np.full(n, _CUBE_Z)])
    raise DatasetError(f"Could not place {n} cubes {spacing} m apart in the table region.")


def _perturb(direction: np.ndarray, rng: np.random.Generator, sigma_rad: float) -> np.ndarray:
    """``direction`` turned by ~``sigma_rad`` (rad) per tangential axis (small angles)."""
    noisy = direction + rng.normal(0.0, sigma_rad, 3)
    return noisy / np.linalg.norm(noisy)


def MakeSyntheticDataset(n: int, seed: int, n_objects: int = 4, *, image_size: int = IMAGE_SIZE,
                         n_subjects: int = 3, gaze_noise_deg: float = 1.5,
                         depth_error_std: float = 0.06) -> dict:
    """SYNTHETIC samples shaped like the real dataset (for tests and smoke runs only).

    The generative model: ``n_objects`` cubes on the table (x in [-0.4, 0.4] m, y in
    [0.3, 0.65] m, z = 0.025 m, 10 cm apart), one of them the target. The operator's eyes sit near
    (-0.75, -0.15, 0.85) m (a per-subject offset plus per-sample jitter; 64 mm apart), and both
    gaze rays point at the target with ``gaze_noise_deg`` of noise per frame. The operator
    brought the gripper 8-15 cm above the target but misjudged depth: the gripper is off by a
    depth error along the horizontal viewing direction (a per-subject bias plus
    ``depth_error_std`` m of noise) and 1 cm laterally, and was still settling over the last 3
    frames. The image is the eyes' view: a table, coloured squares at the cubes and the gripper.

    Returns:
        A dict of arrays as ``load_dataset`` returns (default calibration: gaze stored in the
        headset frame with p_H = A^T (p_R - offset), A the default mirror, offset 0).
    """
    if n < 1 or n_objects < 1 or n_subjects < 1:
        raise DatasetError("MakeSyntheticDataset needs n, n_objects and n_subjects >= 1.")
    rng = np.random.default_rng(seed)
    A = DEFAULT_HEADSET_TO_ROBOT_MATRIX
    subject_eye = rng.normal(0.0, 0.04, (n_subjects, 3))
    subject_depth_bias = rng.uniform(-0.04, 0.04, n_subjects)
    sigma = np.deg2rad(gaze_noise_deg)
    out = {name: [] for name in SAMPLE_ARRAYS}
    for i in range(n):
        subject = i * n_subjects // n
        objects = _place_objects(rng, n_objects)
        target_index = int(rng.integers(n_objects))
        target = objects[target_index]
        eye = _EYE_CENTRE + subject_eye[subject] + rng.normal(0.0, 0.02, 3)
        view = target - eye
        horizontal = np.array([view[0], view[1], 0.0]) / np.linalg.norm(view[:2])
        lateral = np.array([-horizontal[1], horizontal[0], 0.0])
        final = (target + [0.0, 0.0, rng.uniform(0.08, 0.15)]
                 + (subject_depth_bias[subject] + rng.normal(0.0, depth_error_std)) * horizontal
                 + rng.normal(0.0, 0.01) * lateral)
        velocity = rng.normal(0.0, 0.01, 3)  # m per frame, settling
        robot = np.stack([final - (TIME_WINDOW - 1 - t) * velocity for t in range(TIME_WINDOW)])
        gaze = []
        for _ in range(TIME_WINDOW):
            frame = []
            for side in (-1.0, 1.0):
                origin = eye + side * 0.032 * lateral
                direction = _perturb((target - origin) / np.linalg.norm(target - origin), rng,
                                     sigma)
                frame += [A.T @ origin, A.T @ direction]  # robot -> headset frame
            gaze.append(np.concatenate(frame))
        out["image"].append(_render(objects, final, eye, image_size))
        out["robot_positions"].append(robot)
        out["objects_positions"].append(objects)
        out["gaze"].append(np.stack(gaze))
        out["target_position"].append(target)
        out["target_index"].append(target_index)
        out["subject"].append(subject)
    arrays = {name: np.stack(v).astype(_DTYPES[name]) for name, v in out.items()}
    arrays["headset_to_robot_matrix"] = A.copy()
    arrays["headset_to_robot_offset"] = np.zeros(3)
    return arrays


def WriteSyntheticDataset(directory: str | os.PathLike, n: int, seed: int, n_objects: int = 4,
                          **kwargs) -> Path:
    """``MakeSyntheticDataset`` written to ``directory`` (meta marks it synthetic)."""
    arrays = MakeSyntheticDataset(n, seed, n_objects, **kwargs)
    meta = DefaultMeta(creator=f"mirage_drake.mmipn.dataset.WriteSyntheticDataset(n={n}, "
                               f"seed={seed}, n_objects={n_objects})",
                       seed=seed, profiles=["synthetic"], synthetic=True)
    return WriteDataset(directory, arrays, meta)


# ---------------------------------------------------------------------------------------------
# CLI hook.

def add_synthetic_dataset_parser(subparsers):
    """Adds ``mirage synth-dataset --out DIR [--n 375] [--objects 4] [--seed S]``."""
    parser = subparsers.add_parser(
        "synth-dataset", help="write a SYNTHETIC MMIPN dataset (for smoke runs, not the paper's)")
    parser.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    parser.add_argument("--n", type=int, default=375, help="samples (the paper: 3 x 125)")
    parser.add_argument("--objects", type=int, default=4, help="candidate cubes per sample")
    parser.add_argument("--seed", type=int, default=0)
    parser.set_defaults(run=run_synthetic_dataset)
    return parser


def run_synthetic_dataset(args) -> int:
    WriteSyntheticDataset(args.out, args.n, args.seed, args.objects)
    print(f"wrote {args.n} synthetic samples to {args.out}")
    return 0
