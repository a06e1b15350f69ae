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

Inputs are normalised inside the model from stored buffers (mean/std from the training set) and
the output de-normalised, so callers pass raw units: images (B, 3, H, W) in [0, 1] (any H, W: the
image branch ends in global average pooling), positions in m.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from mirage_drake.errors import MirageError
from mirage_drake.mmipn.names import MODALITIES, VARIANTS

_NORMALISATION_NAMES = ("robot_positions", "objects_positions", "gaze", "target_position")
_NORMALISATION_SIZES = {"robot_positions": 3, "objects_positions": 3, "gaze": 12,
                        "target_position": 3}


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

    def __post_init__(self):
        self.modalities = tuple(m for m in MODALITIES if m in set(self.modalities))
        if not self.modalities:
            raise ModelConfigError(f"modalities must be a non-empty subset of {MODALITIES}.")
        if self.variant not in VARIANTS:
            raise ModelConfigError(f"variant must be one of {VARIANTS}, got {self.variant!r}.")
        if self.variant == "select" and "objects" not in self.modalities:
            raise ModelConfigError("The select variant chooses among the objects: it needs the "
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
    return out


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
                nn.Conv1d(3, c, kernel_size=1), nn.ReLU(), nn.Conv1d(c, c, kernel_size=1),
                nn.ReLU())
            width += 2 * c  # max and mean pooled
        self.fusion = nn.Sequential(nn.Linear(width, config.hidden), nn.ReLU())

    def normalised(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{name}_mean")) / getattr(self, f"{name}_std")

    def forward(self, image, robot_positions, objects_positions, gaze):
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
            x = self.normalised("objects_positions", objects_positions)
            embedding = self.object_embedding(x.transpose(1, 2))
            features += [embedding.amax(dim=2), embedding.mean(dim=2)]
        return self.fusion(torch.cat(features, dim=1)), embedding


class MMIPN(nn.Module):
    """The paper's MMIPN: branches, concatenation, FC + ReLU, linear output (m, robot frame).

    ``forward(image, robot_positions, objects_positions, gaze)`` takes (B, 3, H, W) in [0, 1],
    (B, T, 3), (B, n, 3), (B, T, 12); inputs of dropped modalities may be None.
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

    def forward(self, image, robot_positions, objects_positions, gaze) -> torch.Tensor:
        h, _ = self.branches(image, robot_positions, objects_positions, gaze)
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

    def scores(self, image, robot_positions, objects_positions, gaze) -> torch.Tensor:
        h, embedding = self.branches(image, robot_positions, objects_positions, gaze)
        n = embedding.shape[2]
        joint = torch.cat([h[:, :, None].expand(-1, -1, n), embedding], dim=1)
        return self.score(joint)[:, 0, :]

    def forward(self, image, robot_positions, objects_positions, gaze) -> torch.Tensor:
        logits = self.scores(image, robot_positions, objects_positions, gaze)
        if not self.training and self.config.hard_selection:
            index = logits.argmax(dim=1)
            return objects_positions[torch.arange(len(index)), index]
        weights = torch.softmax(logits, dim=1)
        return (weights[:, :, None] * objects_positions).sum(dim=1)


def BuildModel(config: MmipnConfig, normalisation: dict | None = None) -> nn.Module:
    """The model class ``config.variant`` names."""
    cls = MMIPNSelect if config.variant == "select" else MMIPN
    return cls(normalisation=normalisation, config=config)


def ModelInputs(model: nn.Module, batch: dict) -> tuple:
    """The forward arguments from a batch dict, None for modalities the model dropped."""
    modalities = model.config.modalities
    objects = batch["objects_positions"] if (
        "objects" in modalities or model.config.variant == "select") else None
    return (batch["image"] if "image" in modalities else None,
            batch["robot_positions"] if "robot" in modalities else None,
            objects,
            batch["gaze"] if "gaze" in modalities else None)
