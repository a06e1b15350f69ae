"""MMIPN, the multimodal CNN that estimates the intended grasp position, and a selecting variant.

``MMIPN`` follows the paper (section "Multimodal-CNN-based Human Intention Recognition"): one CNN
branch g_* per modality (image u^i: 2D convolutions; robot positions u^p (T x 3), gaze u^e
(T x 12): 1D convolutions over time; objects u^o (n x 3): 1D convolutions with kernel 1 over the
object set, then max and mean pooling, so the object order does not matter), the features
concatenated, h = ReLU(W_f v + b_f), and a linear output o = W_o h + b_o: the grasp position
(m, robot base frame). ``modalities`` keeps a subset of the branches: the four pruned models of the
ablation drop one each. A dropped modality has no branch, so its input cannot affect the output.

``MMIPNSelect`` (beyond the paper) keeps the branches but, instead of regressing a position,
scores each candidate object from the fused features and that object's embedding (a small MLP on
their concatenation) and outputs the softmax-weighted mean of the objects' positions while
training, and the highest-scoring object's position in eval mode (``hard_selection``). It is
trained with the same L1 loss on the soft-weighted position (``train.train`` can add a
cross-entropy term on ``target_index``: ``selection_loss_weight``). It needs the objects.

``object_cues`` (beyond the paper, off in older checkpoints) gives each object's embedding, beside
its position, the cues the two rules use, measured in the robot frame: from the robot's motion,
the gripper's horizontal distance to the object at the last frame, its margin over the nearest
object's, the height above it, and how much nearer the last frame is than the first; from the
gaze, the object's mean distance to the gaze rays (both eyes, all frames; what ``nearest_gaze``
ranks by), its margin over the nearest object's, and the last frame's distance. The network then
does not have to learn a norm from raw coordinates and can learn when to trust which cue (a
gripper stopped on a cube, gaze that wanders to the gripper). The rays go to the robot frame
with the headset-to-robot calibration the model stores (from its training data, or the
deployment's: ``SetHeadsetToRobot``). A dropped modality gives no cues.

``objects_valid`` (B, n) bool, optional: which objects are real in data padded to one object
count (``mirage dataset --merge`` of layouts with four and eight cubes). Padded objects are left
out of the pooling, the cues' nearest-object margins and the choice, so a padded sample gives
what the same sample unpadded gives. Without it (None) every object is real, on the same code as
before it existed.

Inputs are normalised inside the model from stored buffers (mean/std from the training set) and
the output de-normalised, so callers pass raw units: images (B, 3, H, W) in [0, 1] (any H, W: the
image branch ends in global average pooling), positions in m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn

from mirage_drake.core.errors import MirageError
from mirage_drake.mmipn.dataset import DEFAULT_HEADSET_TO_ROBOT_MATRIX
from mirage_drake.mmipn.names import MODALITIES, VARIANTS

_NORMALISATION_NAMES = ("robot_positions", "objects_positions", "gaze", "target_position")
_NORMALISATION_SIZES = {"robot_positions": 3, "objects_positions": 3, "gaze": 12,
                        "target_position": 3}
# The headset-to-robot calibration the object cues take the gaze rays to the robot frame with.
CALIBRATION_NAMES = ("headset_to_robot_matrix", "headset_to_robot_offset")
# Object cues: each divided by its scale (m) and clipped at _CUE_CLIP, so the near objects the
# choice is between are resolved and far ones do not dominate.
_CUE_DISTANCE_SCALE = 0.05
_CUE_MARGIN_SCALE = 0.02
_CUE_APPROACH_SCALE = 0.01
_CUE_CLIP = 10.0


class ModelConfigError(MirageError, ValueError):
    """An MMIPN configuration or checkpoint is not valid."""


@dataclasses.dataclass(kw_only=True)
class MmipnConfig:
    """Architecture of an MMIPN model (all sizes are channel or unit counts)."""

    variant: str = "mmipn"  # "mmipn" (the paper's regression) or "select" (attention)
    modalities: tuple[str, ...] = MODALITIES  # branches kept, a non-empty subset of MODALITIES
    image_channels: tuple[int, ...] = (8, 16, 32)  # conv widths; first stride 4, then 2
    time_channels: int = 16  # robot-position branch width (1D conv over T, kernel 2)
    gaze_channels: int = 32  # gaze branch width (1D conv over T, kernel 2)
    object_channels: int = 32  # per-object embedding width (kernel-1 convs)
    hidden: int = 128  # the fully connected layer h
    time_window: int = 3  # T (frames)
    image_size: int = 160  # the H = W the model was trained on (inference resizes to it)
    hard_selection: bool = True  # select variant: argmax object in eval mode
    object_cues: bool = False  # each object's distances to the gripper and the gaze rays

    def __post_init__(self):
        self.modalities = tuple(m for m in MODALITIES if m in set(self.modalities))
        if not self.modalities:
            raise ModelConfigError(f"modalities must be a non-empty subset of {MODALITIES}.")
        if self.variant not in VARIANTS:
            raise ModelConfigError(f"variant must be one of {VARIANTS}, got {self.variant!r}.")
        if self.variant == "select" and "objects" not in self.modalities:
            raise ModelConfigError("The select variant chooses among the objects: it needs the "
                                   "'objects' modality.")
        if self.object_cues and "objects" not in self.modalities:
            raise ModelConfigError("object_cues are features of each object: they need the "
                                   "'objects' modality.")
        self.image_channels = tuple(int(c) for c in self.image_channels)

    def to_dict(self) -> dict:
        """Plain types only (strings, ints, lists, bools), for a weights-only checkpoint."""
        d = dataclasses.asdict(self)
        d["modalities"] = list(self.modalities)
        d["image_channels"] = list(self.image_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MmipnConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise ModelConfigError(f"Unknown MMIPN config field(s): {sorted(unknown)}.")
        d = dict(d)
        for name in ("modalities", "image_channels"):
            if name in d:
                d[name] = tuple(d[name])
        return cls(**d)


def ModalitiesWithout(drop: str | None) -> tuple[str, ...]:
    """All modalities but ``drop`` (None: all)."""
    if drop is None:
        return MODALITIES
    if drop not in MODALITIES:
        raise ModelConfigError(f"Cannot drop {drop!r}: the modalities are {MODALITIES}.")
    return tuple(m for m in MODALITIES if m != drop)


def IdentityNormalisation() -> dict:
    """Mean 0, std 1 for every input (use ``dataset.ComputeNormalisation`` for real data)."""
    out = {}
    for name in _NORMALISATION_NAMES:
        out[f"{name}_mean"] = torch.zeros(_NORMALISATION_SIZES[name])
        out[f"{name}_std"] = torch.ones(_NORMALISATION_SIZES[name])
    out["headset_to_robot_matrix"] = torch.tensor(DEFAULT_HEADSET_TO_ROBOT_MATRIX,
                                                  dtype=torch.float32)
    out["headset_to_robot_offset"] = torch.zeros(3)
    return out


def CueCount(modalities) -> int:
    """How many cues each object gets (see the module docstring)."""
    return 4 * ("robot" in modalities) + 3 * ("gaze" in modalities)


def GazeRayDistances(objects: torch.Tensor, gaze: torch.Tensor, headset_to_robot_matrix,
                     headset_to_robot_offset) -> torch.Tensor:
    """Distance (m) of each object (B, n, 3; robot frame) to each gaze ray (B, T, 12; headset
    frame, taken to the robot frame with the calibration): (B, n, T, 2). A point behind a ray's
    origin is measured to the origin. The ``nearest_gaze`` rule ranks by the same distances."""
    B, T = gaze.shape[:2]
    rays = gaze.reshape(B, T * 2, 6)
    origins = rays[..., :3] @ headset_to_robot_matrix.T + headset_to_robot_offset
    directions = rays[..., 3:] @ headset_to_robot_matrix.T
    directions = directions / torch.clamp(torch.linalg.norm(directions, dim=-1, keepdim=True),
                                          min=1e-12)
    offset = objects[:, :, None] - origins[:, None]
    along = torch.clamp((offset * directions[:, None]).sum(dim=-1, keepdim=True), min=0.0)
    distances = torch.linalg.norm(offset - along * directions[:, None], dim=-1)
    return distances.reshape(B, -1, T, 2)


def _NearestAmong(distances: torch.Tensor, objects_valid: torch.Tensor | None) -> torch.Tensor:
    """The smallest of ``distances`` (B, n) over the real objects, (B, 1)."""
    if objects_valid is not None:
        distances = distances.masked_fill(~objects_valid, float("inf"))
    return distances.amin(dim=1, keepdim=True)


def ObjectCues(modalities, robot_positions, objects_positions, gaze, headset_to_robot_matrix,
               headset_to_robot_offset, objects_valid=None) -> torch.Tensor:
    """The per-object cues (B, CueCount(modalities), n), scaled and clipped; the margins are
    over the nearest real object (``objects_valid``, None: all are)."""
    cues = []
    objects = objects_positions
    if "robot" in modalities:
        horizontal = torch.linalg.norm(robot_positions[:, None, :, :2] - objects[:, :, None, :2],
                                       dim=-1)  # (B, n, T)
        last = horizontal[:, :, -1]
        cues += [last / _CUE_DISTANCE_SCALE,
                 (last - _NearestAmong(last, objects_valid)) / _CUE_MARGIN_SCALE,
                 (robot_positions[:, None, -1, 2] - objects[:, :, 2]) / _CUE_DISTANCE_SCALE,
                 (horizontal[:, :, 0] - last) / _CUE_APPROACH_SCALE]
    if "gaze" in modalities:
        distances = GazeRayDistances(objects, gaze, headset_to_robot_matrix,
                                     headset_to_robot_offset)
        mean = distances.mean(dim=(2, 3))
        cues += [mean / _CUE_MARGIN_SCALE,
                 (mean - _NearestAmong(mean, objects_valid)) / _CUE_MARGIN_SCALE,
                 distances[:, :, -1].mean(dim=2) / _CUE_MARGIN_SCALE]
    return torch.clamp(torch.stack(cues, dim=1), -_CUE_CLIP, _CUE_CLIP)


class _Branches(nn.Module):
    """The per-modality CNNs g_* and the fusion layer h = ReLU(W_f v + b_f)."""

    def __init__(self, config: MmipnConfig, normalisation: dict | None):
        super().__init__()
        self.config = config
        normalisation = IdentityNormalisation() if normalisation is None else normalisation
        for key in [f"{n}_{s}" for n in _NORMALISATION_NAMES for s in ("mean", "std")]:
            if key not in normalisation:
                raise ModelConfigError(f"The normalisation lacks '{key}'.")
            self.register_buffer(key, torch.as_tensor(normalisation[key],
                                                      dtype=torch.float32).clone())
        self._cues = CueCount(config.modalities) if config.object_cues else 0
        if self._cues:
            for key in CALIBRATION_NAMES:
                if key not in normalisation:
                    raise ModelConfigError(
                        f"A model with object_cues needs '{key}' beside its normalisation "
                        "(dataset.ComputeNormalisation takes it from the dataset's meta).")
                self.register_buffer(key, torch.as_tensor(normalisation[key],
                                                          dtype=torch.float32).clone())
        T = config.time_window
        width = 0
        if "image" in config.modalities:
            layers, c_in = [], 3
            for k, c in enumerate(config.image_channels):
                layers += [nn.Conv2d(c_in, c, 4 if k == 0 else 3, stride=4 if k == 0 else 2,
                                     padding=0 if k == 0 else 1), nn.ReLU()]
                c_in = c
            layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten()]
            self.image_branch = nn.Sequential(*layers)
            width += c_in
        if "robot" in config.modalities:
            self.robot_branch = nn.Sequential(
                nn.Conv1d(3, config.time_channels, kernel_size=2), nn.ReLU(), nn.Flatten())
            width += config.time_channels * (T - 1)
        if "gaze" in config.modalities:
            self.gaze_branch = nn.Sequential(
                nn.Conv1d(12, config.gaze_channels, kernel_size=2), nn.ReLU(), nn.Flatten())
            width += config.gaze_channels * (T - 1)
        if "objects" in config.modalities:
            c = config.object_channels
            self.object_embedding = nn.Sequential(
                nn.Conv1d(3 + self._cues, c, kernel_size=1), nn.ReLU(),
                nn.Conv1d(c, c, kernel_size=1), nn.ReLU())
            width += 2 * c  # max and mean pooled
        self.fusion = nn.Sequential(nn.Linear(width, config.hidden), nn.ReLU())

    def normalised(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{name}_mean")) / getattr(self, f"{name}_std")

    def forward(self, image, robot_positions, objects_positions, gaze, objects_valid=None):
        """Returns h (B, hidden) and the per-object embeddings (B, c, n) or None."""
        features, embedding = [], None
        modalities = self.config.modalities
        if "image" in modalities:
            features.append(self.image_branch(image - 0.5))
        if "robot" in modalities:
            x = self.normalised("robot_positions", robot_positions)
            features.append(self.robot_branch(x.transpose(1, 2)))
        if "gaze" in modalities:
            x = self.normalised("gaze", gaze)
            features.append(self.gaze_branch(x.transpose(1, 2)))
        if "objects" in modalities:
            x = self.normalised("objects_positions", objects_positions).transpose(1, 2)
            if self._cues:
                x = torch.cat([x, ObjectCues(modalities, robot_positions, objects_positions, gaze,
                                             self.headset_to_robot_matrix,
                                             self.headset_to_robot_offset, objects_valid)],
                              dim=1)
            embedding = self.object_embedding(x)
            if objects_valid is None:
                features += [embedding.amax(dim=2), embedding.mean(dim=2)]
            else:  # Pool over the real objects only.
                valid = objects_valid[:, None, :]
                features += [embedding.masked_fill(~valid, float("-inf")).amax(dim=2),
                             (embedding * valid).sum(dim=2) / valid.sum(dim=2)]
        return self.fusion(torch.cat(features, dim=1)), embedding


class MMIPN(nn.Module):
    """The paper's MMIPN: branches, concatenation, FC + ReLU, linear output (m, robot frame).

    ``forward(image, robot_positions, objects_positions, gaze, objects_valid=None)`` takes
    (B, 3, H, W) in [0, 1], (B, T, 3), (B, n, 3), (B, T, 12) and optionally (B, n) bool; inputs
    of dropped modalities may be None.
    """

    def __init__(self, modalities=MODALITIES, normalisation: dict | None = None, *,
                 config: MmipnConfig | None = None):
        super().__init__()
        self.config = config if config is not None else MmipnConfig(modalities=modalities)
        if self.config.variant != "mmipn":
            raise ModelConfigError("MMIPN takes variant 'mmipn'; use MMIPNSelect for 'select'.")
        self.branches = _Branches(self.config, normalisation)
        self.output = nn.Linear(self.config.hidden, 3)

    @property
    def modalities(self) -> tuple[str, ...]:
        return self.config.modalities

    def forward(self, image, robot_positions, objects_positions, gaze,
                objects_valid=None) -> torch.Tensor:
        h, _ = self.branches(image, robot_positions, objects_positions, gaze, objects_valid)
        b = self.branches
        return self.output(h) * b.target_position_std + b.target_position_mean


class MMIPNSelect(nn.Module):
    """Beyond the paper: attention over the candidate objects (see the module docstring).

    ``forward`` returns the position (B, 3); ``scores(...)`` the logits (B, n).
    """

    def __init__(self, modalities=MODALITIES, normalisation: dict | None = None, *,
                 config: MmipnConfig | None = None):
        super().__init__()
        self.config = config if config is not None else MmipnConfig(
            modalities=modalities, variant="select")
        if self.config.variant != "select":
            raise ModelConfigError("MMIPNSelect takes variant 'select'.")
        self.branches = _Branches(self.config, normalisation)
        c, hidden = self.config.object_channels, self.config.hidden
        self.score = nn.Sequential(nn.Conv1d(hidden + c, 64, kernel_size=1), nn.ReLU(),
                                   nn.Conv1d(64, 1, kernel_size=1))

    @property
    def modalities(self) -> tuple[str, ...]:
        return self.config.modalities

    def scores(self, image, robot_positions, objects_positions, gaze,
               objects_valid=None) -> torch.Tensor:
        """Each object's logit (B, n); a padded object's is -inf (never chosen, weight 0)."""
        h, embedding = self.branches(image, robot_positions, objects_positions, gaze,
                                     objects_valid)
        n = embedding.shape[2]
        joint = torch.cat([h[:, :, None].expand(-1, -1, n), embedding], dim=1)
        logits = self.score(joint)[:, 0, :]
        return logits if objects_valid is None else logits.masked_fill(~objects_valid,
                                                                      float("-inf"))

    def forward(self, image, robot_positions, objects_positions, gaze,
                objects_valid=None) -> torch.Tensor:
        logits = self.scores(image, robot_positions, objects_positions, gaze, objects_valid)
        if not self.training and self.config.hard_selection:
            index = logits.argmax(dim=1)
            return objects_positions[torch.arange(len(index)), index]
        weights = torch.softmax(logits, dim=1)
        return (weights[:, :, None] * objects_positions).sum(dim=1)


def SetHeadsetToRobot(model: nn.Module, matrix, offset=(0.0, 0.0, 0.0)) -> bool:
    """Gives a model with object cues the deployment's headset-to-robot calibration (the gaze
    rays' frame); returns whether the model uses one (False: nothing to set)."""
    branches = model.branches
    if not branches._cues or "gaze" not in model.config.modalities:
        return False
    matrix = torch.as_tensor(np.asarray(matrix, dtype=np.float32).reshape(3, 3))
    offset = torch.as_tensor(np.asarray(offset, dtype=np.float32).reshape(3))
    if not (torch.isfinite(matrix).all() and torch.isfinite(offset).all()):
        raise ModelConfigError("The headset-to-robot calibration must be finite.")
    branches.headset_to_robot_matrix.copy_(matrix)
    branches.headset_to_robot_offset.copy_(offset)
    return True


def BuildModel(config: MmipnConfig, normalisation: dict | None = None) -> nn.Module:
    """The model class ``config.variant`` names."""
    cls = MMIPNSelect if config.variant == "select" else MMIPN
    return cls(normalisation=normalisation, config=config)


def ModelInputs(model: nn.Module, batch: dict) -> tuple:
    """The forward arguments from a batch dict, None for modalities the model dropped (and for
    ``objects_valid`` where the batch has no padding)."""
    modalities = model.config.modalities
    objects = batch["objects_positions"] if (
        "objects" in modalities or model.config.variant == "select") else None
    return (batch["image"] if "image" in modalities else None,
            batch["robot_positions"] if "robot" in modalities else None,
            objects,
            batch["gaze"] if "gaze" in modalities else None,
            batch.get("objects_valid") if objects is not None else None)
