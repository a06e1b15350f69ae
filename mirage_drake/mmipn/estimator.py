"""Inference: one MMIPN estimate per grasp request, numpy in and numpy out, on the CPU."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch

from mirage_drake.mmipn.dataset import DatasetError
from mirage_drake.mmipn.model import ModelInputs, SetHeadsetToRobot
from mirage_drake.mmipn.train import load_checkpoint

if TYPE_CHECKING:
    from mirage_drake.core.frames import HeadsetToRobot


class MmipnEstimator:
    """Loads a checkpoint once; ``estimate`` returns the intended grasp position (m, robot frame).

    Inputs are those of a ``GraspRequest``: ``image`` (H, W, 3) uint8 RGB (resized to the
    model's trained size if it differs), ``robot_positions`` (T, 3) m, ``objects_positions``
    (n, 3) m, ``gaze`` (T, 12) headset frame. Runs in eval mode under ``torch.no_grad``; it
    sets no torch thread count itself, so it is safe under ``torch.set_num_threads(1)``.
    """

    def __init__(self, checkpoint_path: str | os.PathLike,
                 headset_to_robot: HeadsetToRobot | None = None):
        """``headset_to_robot``: the deployment's calibration (its mirror ``A`` and
        ``offset``), for a model that measures the objects against the gaze rays in the robot
        frame (``object_cues``); None keeps the one of its training data. Other models ignore
        it."""
        self.model, self.config, self.normalisation = load_checkpoint(checkpoint_path)
        self.model.eval()
        if headset_to_robot is not None:
            SetHeadsetToRobot(self.model, headset_to_robot.A, headset_to_robot.offset)

    def _image(self, image: np.ndarray) -> torch.Tensor:
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3:
            raise DatasetError(f"The image must be (H, W, 3), got {image.shape}.")
        size = self.config.image_size
        if image.shape[:2] != (size, size):
            image = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
        return torch.from_numpy(np.ascontiguousarray(image, dtype=np.uint8)).permute(
            2, 0, 1)[None].float() / 255.0

    def estimate(self, image: np.ndarray | None, robot_positions: np.ndarray,
                 objects_positions: np.ndarray, gaze: np.ndarray) -> np.ndarray:
        """The grasp position (3,) (m, robot base frame). ``image`` may be None if the model
        dropped it."""
        T = self.config.time_window
        robot = np.asarray(robot_positions, dtype=np.float32)
        gaze = np.asarray(gaze, dtype=np.float32)
        objects = np.asarray(objects_positions, dtype=np.float32)
        if robot.shape != (T, 3) or gaze.shape != (T, 12) or objects.ndim != 2 \
                or objects.shape[1] != 3 or len(objects) < 1:
            raise DatasetError(f"Expected robot_positions ({T}, 3), gaze ({T}, 12) and "
                               f"objects_positions (n, 3); got {robot.shape}, {gaze.shape}, "
                               f"{objects.shape}.")
        if image is None and "image" in self.config.modalities:
            raise DatasetError("This MMIPN model uses the image; pass the operator's view.")
        batch = {"image": self._image(image) if image is not None else None,
                 "robot_positions": torch.from_numpy(robot)[None],
                 "objects_positions": torch.from_numpy(objects)[None],
                 "gaze": torch.from_numpy(gaze)[None]}
        with torch.no_grad():
            out = self.model(*ModelInputs(self.model, batch))
        return out[0].numpy().astype(float)

    def warmup(self) -> None:
        """One estimate on dummy inputs, so the first real one does not pay for lazy setup."""
        size, T = self.config.image_size, self.config.time_window
        gaze = np.zeros((T, 12), np.float32)
        gaze[:, 5] = gaze[:, 11] = 1.0
        self.estimate(np.zeros((size, size, 3), np.uint8), np.zeros((T, 3)), np.zeros((2, 3)),
                      gaze)
