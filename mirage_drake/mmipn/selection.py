"""Which cube an estimate names: the nearest one, and how often that is the target.

Training reports it on the held-out samples and evaluation on every rule; both use these.
"""

from __future__ import annotations

import numpy as np


def selection_correct(estimate: np.ndarray, objects_positions: np.ndarray,
                      target_index: np.ndarray) -> np.ndarray:
    """Per sample, whether its estimate is nearest the target among the objects (N,) bool."""
    d = np.linalg.norm(np.asarray(objects_positions) - np.asarray(estimate)[:, None], axis=-1)
    return d.argmin(axis=1) == np.asarray(target_index)


def selection_accuracy(estimate: np.ndarray, objects_positions: np.ndarray,
                       target_index: np.ndarray) -> float:
    """Share of samples whose estimate is nearest the target among the objects (0..1)."""
    return float(np.mean(selection_correct(estimate, objects_positions, target_index)))
