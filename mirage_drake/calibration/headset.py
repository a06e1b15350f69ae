"""The headset-to-robot calibration (``mirage calibrate headset``): ``FitHeadsetToRobot`` fits
the mirror ``teleop.mapping.headset_to_robot`` (p_R = A p_H + t, det(A) = -1) to controller
positions in the headset frame {H} (Unity, left-handed) touched to known points in the robot
base frame {R}, reports the nearest axis-aligned mirror and how well a proper rotation would fit
instead (a handedness or pairing check), and ``ReadHeadsetPairs`` reads the point pairs from CSV
or YAML; ``HeadsetFragment`` (``calibration/fit.py``) turns the result into a scenario fragment.
Errors a user should act on are ``CalibrationError``s saying what to do.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from itertools import permutations, product
from pathlib import Path

import numpy as np
import yaml

from mirage_drake.core.errors import CalibrationError

__all__ = ["HeadsetFit", "FitHeadsetToRobot", "ReadHeadsetPairs"]

# m: the touched points must spread at least this far (RMS about their centre) in two
# directions, or the fit has no unique mirror.
MIN_POINT_SPREAD = 0.03


@dataclass
class HeadsetFit:
    """p_R = A p_H + t, A a mirror (det -1), fitted to touched points."""

    A: np.ndarray  # 3x3, teleop.mapping.headset_to_robot.
    translation: np.ndarray  # m, t: the headset origin in {R} (not used by the mapping).
    residuals: np.ndarray  # m, |A p_H + t - p_R| per point.
    rms: float  # m.
    # The nearest axis-aligned mirror (a signed permutation) and the angle (deg) to it.
    axis_aligned: np.ndarray
    axis_aligned_deg: float
    # The best proper rotation's RMS (m): much smaller than ``rms`` means the headset points
    # are not left-handed (not Unity's frame) or the pairs are mixed up. NaN for coplanar
    # points, where a mirror and a rotation fit equally.
    rotation_rms: float
    coplanar: bool


def _Kabsch(p_H: np.ndarray, p_R: np.ndarray, det: float) -> tuple[np.ndarray, np.ndarray]:
    """The orthogonal A with det(A) = ``det`` and t minimising sum |A p_H + t - p_R|^2."""
    c_H, c_R = p_H.mean(axis=0), p_R.mean(axis=0)
    H = (p_H - c_H).T @ (p_R - c_R)
    U, _, Vt = np.linalg.svd(H)
    d = det * np.sign(np.linalg.det(Vt.T @ U.T))
    A = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return A, c_R - A @ c_H


def FitHeadsetToRobot(p_H: np.ndarray, p_R: np.ndarray) -> HeadsetFit:
    """The mirror A (det -1) and offset t that map the headset points onto the robot's.

    Args:
        p_H: (N, 3) m, the controller's positions in {H} (Unity: left-handed, y up), one per
            touched point, the controller held in one orientation throughout (its tip's
            offset from the tracked point is then a constant, taken up by t).
        p_R: (N, 3) m, the points touched, in the robot base frame.

    Raises:
        CalibrationError: Fewer than 3 pairs, or the points on (nearly) one line.
    """
    p_H, p_R = np.asarray(p_H, dtype=float), np.asarray(p_R, dtype=float)
    if p_H.ndim != 2 or p_H.shape[1:] != (3,) or p_H.shape != p_R.shape:
        raise CalibrationError(f"The headset and robot points must be N x 3 each, got "
                               f"{p_H.shape} and {p_R.shape}.")
    if len(p_H) < 3:
        raise CalibrationError(
            f"{len(p_H)} point pair(s) cannot give the mapping: touch at least 3 points that "
            "are not on one line (4 or more, not all at one height, also check handedness).")
    spreads = [np.linalg.svd(p - p.mean(axis=0), compute_uv=False) / math.sqrt(len(p))
               for p in (p_H, p_R)]
    if min(s[1] for s in spreads) < MIN_POINT_SPREAD:
        raise CalibrationError(
            f"The points lie (nearly) on one line (spread {1000 * min(s[1] for s in spreads):.0f}"
            f" mm across it, at least {1000 * MIN_POINT_SPREAD:.0f} mm needed): the mapping "
            "is not determined. Touch points spread over the table in two directions, at "
            "least 10 cm apart (and one higher, to check the handedness).")
    coplanar = min(s[2] for s in spreads) < MIN_POINT_SPREAD
    A, t = _Kabsch(p_H, p_R, -1.0)
    residuals = np.linalg.norm(p_H @ A.T + t - p_R, axis=1)
    if coplanar:
        rotation_rms = float("nan")
    else:
        A_rot, t_rot = _Kabsch(p_H, p_R, 1.0)
        rotation_rms = float(np.sqrt(np.mean(np.sum((p_H @ A_rot.T + t_rot - p_R) ** 2, 1))))
    axis_aligned = _NearestSignedPermutation(A)
    cos = (np.trace(axis_aligned.T @ A) - 1) / 2  # Both mirrors: A_aa^T A is a rotation.
    return HeadsetFit(A=A, translation=t, residuals=residuals,
                      rms=float(np.sqrt(np.mean(residuals ** 2))), axis_aligned=axis_aligned,
                      axis_aligned_deg=math.degrees(math.acos(np.clip(cos, -1.0, 1.0))),
                      rotation_rms=rotation_rms, coplanar=coplanar)


def _NearestSignedPermutation(A: np.ndarray) -> np.ndarray:
    """The signed permutation matrix with det(A)'s sign nearest to A (Frobenius)."""
    best, best_score = None, -np.inf
    for perm in permutations(range(3)):
        for signs in product((-1.0, 1.0), repeat=3):
            P = np.zeros((3, 3))
            for row, (col, sign) in enumerate(zip(perm, signs, strict=True)):
                P[row, col] = sign
            if np.sign(np.linalg.det(P)) != np.sign(np.linalg.det(A)):
                continue
            score = float(np.sum(P * A))
            if score > best_score:
                best, best_score = P, score
    return best


def ReadHeadsetPairs(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(p_H, p_R) from a CSV with the header ``hx,hy,hz,rx,ry,rz`` (m: the controller in {H},
    the touched point in {R}) or a YAML list of ``{headset: [x, y, z], robot: [x, y, z]}``."""
    path = Path(path)
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            document = yaml.safe_load(path.read_text())
            pairs = document.get("pairs", document) if isinstance(document, dict) else document
            p_H = [pair["headset"] for pair in pairs]
            p_R = [pair["robot"] for pair in pairs]
        else:
            with path.open(newline="") as f:
                rows = list(csv.DictReader(f))
            p_H = [[float(r[k]) for k in ("hx", "hy", "hz")] for r in rows]
            p_R = [[float(r[k]) for k in ("rx", "ry", "rz")] for r in rows]
        return np.asarray(p_H, dtype=float).reshape(-1, 3), np.asarray(
            p_R, dtype=float).reshape(-1, 3)
    except (KeyError, TypeError, ValueError, AttributeError, yaml.YAMLError) as e:
        raise CalibrationError(
            f"{path}: expected a CSV with the header hx,hy,hz,rx,ry,rz (metres: the controller "
            "in the headset frame, the touched point in the robot base frame), or YAML "
            f"'pairs: [{{headset: [x, y, z], robot: [x, y, z]}}, ...]' ({e!r}).") from e
