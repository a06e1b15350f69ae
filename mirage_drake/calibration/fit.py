"""The calibrations a real cell needs (``mirage calibrate``), each a scenario fragment.

- ``CalibrateCamera``: the camera's intrinsics (``hardware.perception.camera_matrix``,
  ``distortion``, ``calibrated_size``) from views of a ChArUco board (OpenCV's ``cv2.aruco``
  and ``cv2.calibrateCamera``).
- ``CameraPoseFromBoard``: X_RC, the camera in the robot base frame
  (``hardware.perception.camera_pose``), from a board lying at a known pose X_RB.
- ``CameraPoseFromHandEye``: X_RC from a board on the flange seen at several TCP poses X_RT
  (eye-to-hand: ``cv2.calibrateRobotWorldHandEye``, then refined on the corners' reprojection).
- ``FitHeadsetToRobot`` (in ``calibration/headset.py``): the mirror
  ``teleop.mapping.headset_to_robot`` from controller positions in the headset frame {H}
  (Unity, left-handed) touched to known points in {R}.

The board frame B is OpenCV's: its origin at the outer corner of the board's top-left square
as ``WriteCharucoBoardImage`` draws it (not the white margin), x along the top edge to the right
(``squares_x`` squares), y down the left edge (``squares_y``), z into the board, away from the
printed face. A board lying face up on the table with its x along robot +x has
X_RB = [x, y, z, 0, 1, 0, 0] (a half turn about x). The camera frame is OpenCV's, which is
Drake's: +z along the view, +x right, +y down in the image.

Every function takes plain arrays and returns a result with its error figures; the CLI
(``mirage_drake/cli/calibrate.py``) reads files and prints. Errors a user should act on are
``CalibrationError``s saying what to do.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from PIL import Image  # Pillow writes the PNG's pixels per inch; OpenCV does not.
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from mirage_drake.core.errors import CalibrationError, ScenarioError
from mirage_drake.scenario import LoadScenario

if TYPE_CHECKING:
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

__all__ = [
    "CharucoBoardConfig", "MakeCharucoBoard", "CharucoBoardImage", "WriteCharucoBoardImage",
    "CharucoView", "DetectCharucoBoard", "ImagesFromFolder", "ImagesFromVideo",
    "ImagesFromDevice", "CameraIntrinsics", "CalibrateCamera", "CameraPose",
    "CameraPoseFromBoard", "HandEyeCalibration", "CameraPoseFromHandEye", "ReadTcpPoses",
    "IntrinsicsFragment", "CameraPoseFragment", "HeadsetFragment", "PoseVector",
    "PoseFromVector", "WriteScenarioFragment", "FRAGMENT_HEADER",
]

# OpenCV is imported by the functions that use it: `mirage --help` builds the calibrate
# parser from this module's defaults without loading it (tests/test_cli.py).

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# The first line of every fragment this module writes: such a file is merged into, not refused.
FRAGMENT_HEADER = "# mirage calibrate: a scenario fragment"


# --- The board ---------------------------------------------------------------------------------

@dataclass(kw_only=True)
class CharucoBoardConfig:
    """A ChArUco board's geometry (the default prints on A4 at 100%: 245 x 175 mm)."""

    squares_x: int = 7  # Squares along the board's width (x), >= 3.
    squares_y: int = 5  # Squares along its height (y), >= 3; odd avoids OpenCV's legacy issue.
    square_length: float = 0.035  # m, a chessboard square's side as printed (measure it).
    marker_length: float = 0.026  # m, a marker's black square, < square_length.
    # OpenCV's ArUco dictionary; not the cubes' DICT_4X4_50, so the two are never confused.
    dictionary: str = "DICT_5X5_100"


def MakeCharucoBoard(config: CharucoBoardConfig) -> cv2.aruco.CharucoBoard:
    """The OpenCV board of ``config``; raises CalibrationError on an impossible geometry."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    if not hasattr(cv2.aruco, config.dictionary) or not config.dictionary.startswith("DICT_"):
        raise CalibrationError(f"Unknown ArUco dictionary {config.dictionary!r}: use one of "
                               "OpenCV's, e.g. DICT_5X5_100 (the default board's).")
    if min(config.squares_x, config.squares_y) < 3:
        raise CalibrationError(f"A board of {config.squares_x} x {config.squares_y} squares "
                               "has too few inner corners: use at least 3 x 3 (default 7 x 5).")
    if not 0 < config.marker_length < config.square_length:
        raise CalibrationError(
            f"The marker length ({config.marker_length} m) must be positive and smaller than "
            f"the square length ({config.square_length} m): measure both on the print.")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
    markers = config.squares_x * config.squares_y // 2
    if markers > dictionary.bytesList.shape[0]:
        raise CalibrationError(
            f"A {config.squares_x} x {config.squares_y} board has {markers} markers, more than "
            f"{config.dictionary} holds ({dictionary.bytesList.shape[0]}): pick a larger "
            "dictionary or fewer squares.")
    return cv2.aruco.CharucoBoard((config.squares_x, config.squares_y), config.square_length,
                                  config.marker_length, dictionary)


def CharucoBoardImage(config: CharucoBoardConfig, pixels_per_square: int,
                      margin_pixels: int = 0) -> np.ndarray:
    """The board as a grey image, ``pixels_per_square`` exactly, with a white margin."""
    board = MakeCharucoBoard(config)
    size = (config.squares_x * pixels_per_square + 2 * margin_pixels,
            config.squares_y * pixels_per_square + 2 * margin_pixels)
    return board.generateImage(size, marginSize=margin_pixels, borderBits=1)


def WriteCharucoBoardImage(config: CharucoBoardConfig, path: str | Path,
                           dpi: int = 300) -> tuple[float, float]:
    """Writes the board as a PNG to print at 100% (``dpi`` stored in the file), a white margin
    of half a square around it; returns the printed (width, height) in mm, margin included."""
    pixels_per_square = max(1, round(config.square_length / 0.0254 * dpi))
    margin = pixels_per_square // 2
    image = CharucoBoardImage(config, pixels_per_square, margin)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, dpi=(dpi, dpi))
    height, width = image.shape
    return width / dpi * 25.4, height / dpi * 25.4


@dataclass
class CharucoView:
    """The board's inner corners found in one image."""

    ids: np.ndarray  # (N,) the corners' ids.
    object_points: np.ndarray  # (N, 3) m, in the board frame B.
    image_points: np.ndarray  # (N, 2) pixels.
    image_size: tuple[int, int]  # (width, height) of the image.


def _Gray(image: np.ndarray) -> np.ndarray:
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    if image.ndim == 3:  # RGB or BGR: the grey level barely differs, and the board is grey.
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(image, dtype=np.uint8)


def DetectCharucoBoard(board: cv2.aruco.CharucoBoard, image: np.ndarray,
                       min_corners: int = 6) -> CharucoView | None:
    """The board's inner corners in ``image`` (grey, RGB or BGR), or None where fewer than
    ``min_corners`` are found or they lie on one line (no pose, no calibration)."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    gray = _Gray(image)
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.CharucoDetector(board, cv2.aruco.CharucoParameters(), parameters)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        return None
    if board.checkCharucoCornersCollinear(ids):
        return None
    object_points, image_points = board.matchImagePoints(corners, ids)
    return CharucoView(ids=ids.reshape(-1), object_points=object_points.reshape(-1, 3),
                       image_points=image_points.reshape(-1, 2).astype(np.float64),
                       image_size=(gray.shape[1], gray.shape[0]))


# --- Where images come from --------------------------------------------------------------------

def ImagesFromFolder(folder: str | Path) -> Iterator[tuple[str, np.ndarray]]:
    """(name, BGR image) of every image file in ``folder``, by name."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    folder = Path(folder)
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise CalibrationError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}).")
    for path in paths:
        image = cv2.imread(str(path))
        if image is None:
            raise CalibrationError(f"OpenCV cannot read the image {path}.")
        yield path.name, image


def ImagesFromVideo(path: str | Path, every: int = 1) -> Iterator[tuple[str, np.ndarray]]:
    """(name, BGR frame) of every ``every``-th frame of a video file."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise CalibrationError(f"OpenCV cannot open the video {path}.")
    try:
        index = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            if index % max(1, every) == 0:
                yield f"frame {index}", frame
            index += 1
    finally:
        capture.release()


def ImagesFromDevice(device: int, frames: int, interval: float,
                     progress=None) -> Iterator[tuple[str, np.ndarray]]:
    """``frames`` frames of capture device ``device``, ``interval`` s apart (move the board
    between them); ``progress(line)`` is told of each."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    capture = cv2.VideoCapture(int(device))
    if not capture.isOpened():
        raise CalibrationError(f"OpenCV cannot open the capture device {device}.")
    try:
        for index in range(frames):
            deadline = time.monotonic() + interval
            while True:  # Keep the driver's buffer drained: the frame is the latest one.
                ok, frame = capture.read()
                if not ok:
                    raise CalibrationError(f"Capture device {device} gave no frame.")
                if time.monotonic() >= deadline:
                    break
            if progress is not None:
                progress(f"frame {index + 1}/{frames}")
            yield f"frame {index + 1}", frame
    finally:
        capture.release()


# --- Intrinsics --------------------------------------------------------------------------------

DISTORTION_TERMS = (0, 2, 4, 5)  # None; k1, k2; k1, k2, p1, p2; and k3.


@dataclass
class CameraIntrinsics:
    """A camera calibration: the pinhole matrix and distortion at ``image_size``."""

    camera_matrix: np.ndarray  # 3x3, pixels.
    distortion: np.ndarray  # OpenCV's k1, k2, p1, p2[, k3]; empty: none estimated.
    image_size: tuple[int, int]  # (width, height), pixels.
    rms: float  # px, the RMS reprojection error over every corner of every view.
    view_errors: list[float]  # px, the RMS reprojection error of each view used.
    views_used: list[str]  # The names of the views the board was found in.
    views_without_board: list[str]  # Those it was not.


def CalibrateCamera(images: Iterable[tuple[str, np.ndarray]], board: CharucoBoardConfig, *,
                    distortion_terms: int = 2, min_views: int = 4, max_views: int = 40,
                    progress=None) -> CameraIntrinsics:
    """The intrinsics from views of the board (``cv2.calibrateCamera`` on the ChArUco corners).

    Args:
        images: (name, image) pairs, all of one size; views without the board are skipped.
        distortion_terms: 0 (none), 2 (k1, k2: most lenses; tangential terms trade off
            against the principal point unless there are many views), 4 (and p1, p2) or 5
            (and k3: wide lenses, many views).
        min_views: The fewest views with the board that are accepted (>= 3).
        max_views: At most this many views are used, evenly spaced among those found (a video
            gives hundreds; the calibration's cost grows with them).

    Raises:
        CalibrationError: Images of different sizes, or the board in fewer than ``min_views``.
    """
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    if distortion_terms not in DISTORTION_TERMS:
        raise CalibrationError(f"distortion_terms must be one of {DISTORTION_TERMS}.")
    cv_board = MakeCharucoBoard(board)
    found: list[tuple[str, CharucoView]] = []
    missing: list[str] = []
    size = None
    for name, image in images:
        view = DetectCharucoBoard(cv_board, image)
        this_size = (np.asarray(image).shape[1], np.asarray(image).shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise CalibrationError(f"{name} is {this_size[0]} x {this_size[1]} pixels, the "
                                   f"first image {size[0]} x {size[1]}: calibrate one "
                                   "resolution at a time.")
        if view is None:
            missing.append(name)
        else:
            found.append((name, view))
        if progress is not None:
            progress(f"{name}: " + (f"{len(view.ids)} corners" if view else "no board"))
    if len(found) < max(3, min_views):
        raise CalibrationError(_TooFewViews(len(found), len(found) + len(missing), board,
                                            max(3, min_views)))
    if len(found) > max_views:
        keep = np.round(np.linspace(0, len(found) - 1, max_views)).astype(int)
        found = [found[i] for i in keep]
    flags = {0: cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3
             | cv2.CALIB_ZERO_TANGENT_DIST,
             2: cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
             4: cv2.CALIB_FIX_K3, 5: 0}[distortion_terms]
    object_points = [v.object_points.astype(np.float32) for _, v in found]
    image_points = [v.image_points.astype(np.float32) for _, v in found]
    rms, K, distortion, rvecs, tvecs = cv2.calibrateCamera(
        object_points, image_points, size, None, None, flags=flags)
    distortion = distortion.reshape(-1)[:max(distortion_terms, 4) if distortion_terms else 0]
    if distortion_terms == 2:
        distortion = np.concatenate([distortion[:2], [0.0, 0.0]])  # The scenario takes 4 or 5.
    errors = []
    for (_, view), rvec, tvec in zip(found, rvecs, tvecs, strict=True):
        errors.append(_ReprojectionRms(view, K, _DistortionArray(distortion), rvec, tvec))
    return CameraIntrinsics(camera_matrix=K, distortion=np.asarray(distortion, dtype=float),
                            image_size=size, rms=float(rms), view_errors=errors,
                            views_used=[name for name, _ in found], views_without_board=missing)


def _TooFewViews(found: int, total: int, board: CharucoBoardConfig, needed: int) -> str:
    what = (f"the board ({board.squares_x} x {board.squares_y} squares, {board.dictionary}) "
            f"was found in {found} of {total} image(s)")
    if found == 0:
        return (f"No ChArUco board found: {what}. Check that --squares-x, --squares-y and "
                "--dictionary match the printed board (mirage calibrate board writes one), that "
                "the whole board is in view and sharp, and its markers at least 15 px wide.")
    return (f"Too few views: {what}, at least {needed} are needed. Take more images with the "
            "whole board in view, tilted by 20-40 degrees in different directions and at "
            "different distances, covering the image's corners too.")


def _ReprojectionRms(view: CharucoView, K, distortion, rvec, tvec) -> float:
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    projected, _ = cv2.projectPoints(view.object_points, rvec, tvec, K,
                                     np.asarray(distortion, dtype=float))
    residual = projected.reshape(-1, 2) - view.image_points
    return float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))


# --- Poses -------------------------------------------------------------------------------------

def PoseVector(X: RigidTransform) -> list[float]:
    """[x, y, z, qw, qx, qy, qz] of ``X`` (the scenario's pose format), qw >= 0."""
    q = X.rotation().ToQuaternion().wxyz()
    if q[0] < 0:
        q = -q
    return [float(v) for v in X.translation()] + [float(v) for v in q]


def PoseFromVector(pose: Sequence[float]) -> RigidTransform:
    """The pose of [x, y, z, qw, qx, qy, qz]; the quaternion is normalised."""
    if len(pose) != 7:
        raise CalibrationError(f"A pose needs 7 numbers [x, y, z, qw, qx, qy, qz], got "
                               f"{len(pose)}.")
    q = np.asarray(pose[3:], dtype=float)
    if np.linalg.norm(q) < 1e-9:
        raise CalibrationError(f"The pose {list(pose)} has a zero quaternion.")
    return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(pose[:3], dtype=float))


def _PoseFromRvecTvec(rvec, tvec) -> RigidTransform:
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))
    return RigidTransform(RotationMatrix(R), np.asarray(tvec, dtype=float).reshape(3))


def _RvecTvec(X: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    rvec, _ = cv2.Rodrigues(X.rotation().matrix())
    return rvec.reshape(3), X.translation().copy()


def _PoseDistance(X_a: RigidTransform, X_b: RigidTransform) -> tuple[float, float]:
    """(m, deg) between two poses."""
    X = X_a.inverse().multiply(X_b)
    angle = X.rotation().ToAngleAxis().angle()
    return float(np.linalg.norm(X_a.translation() - X_b.translation())), math.degrees(angle)


def _DistortionArray(distortion: Sequence[float] | None) -> np.ndarray:
    return np.zeros(4) if distortion is None or len(distortion) == 0 else np.asarray(
        distortion, dtype=float)


def _BoardPoseInCamera(view: CharucoView, K, distortion) -> RigidTransform:
    """X_CB of one view by PnP."""
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.

    ok, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, K, distortion,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("OpenCV's solvePnP found no board pose in a view.")
    return _PoseFromRvecTvec(rvec, tvec)


@dataclass
class CameraPose:
    """X_RC from a board at a known pose."""

    X_RC: RigidTransform
    rms: float  # px, the reprojection error of every corner at X_RC.
    views_used: list[str]
    views_without_board: list[str]
    # The largest distance (m, deg) from X_RC of one view's own estimate: the views' spread
    # (0 with one view; large: the board or the camera moved between them).
    spread_m: float
    spread_deg: float


def CameraPoseFromBoard(images: Iterable[tuple[str, np.ndarray]], board: CharucoBoardConfig,
                        X_RB: RigidTransform, camera_matrix: np.ndarray,
                        distortion: Sequence[float] | None = None) -> CameraPose:
    """X_RC = X_RB X_CB^-1 from images of a board lying still at X_RB (all the views' corners
    in one PnP; a few images average the corners' noise).

    Raises:
        CalibrationError: The board is in none of the images.
    """
    cv_board = MakeCharucoBoard(board)
    K = np.asarray(camera_matrix, dtype=float)
    distortion = _DistortionArray(distortion)
    found, missing = [], []
    for name, image in images:
        view = DetectCharucoBoard(cv_board, image)
        (found if view is not None else missing).append((name, view))
    if not found:
        raise CalibrationError(_TooFewViews(0, len(missing), board, 1))
    everything = CharucoView(
        ids=np.concatenate([v.ids for _, v in found]),
        object_points=np.concatenate([v.object_points for _, v in found]),
        image_points=np.concatenate([v.image_points for _, v in found]),
        image_size=found[0][1].image_size)
    X_CB = _BoardPoseInCamera(everything, K, distortion)
    X_RC = X_RB.multiply(X_CB.inverse())
    rvec, tvec = _RvecTvec(X_CB)
    spreads = [_PoseDistance(X_RC, X_RB.multiply(_BoardPoseInCamera(v, K, distortion).inverse()))
               for _, v in found]
    return CameraPose(X_RC=X_RC, rms=_ReprojectionRms(everything, K, distortion, rvec, tvec),
                      views_used=[n for n, _ in found],
                      views_without_board=[n for n, _ in missing],
                      spread_m=max(s[0] for s in spreads), spread_deg=max(s[1] for s in spreads))


@dataclass
class HandEyeCalibration:
    """X_RC (and X_TB, the board on the flange) from views at known TCP poses."""

    X_RC: RigidTransform
    X_TB: RigidTransform  # The board in the TCP frame the poses were given in.
    rms: float  # px, the reprojection error of every corner, both poses refined.
    # Per view: how far the board's pose X_CB from PnP is from X_CR X_RT X_TB (m, deg).
    view_errors_m: list[float]
    view_errors_deg: list[float]
    views_used: list[str]
    views_without_board: list[str]


def CameraPoseFromHandEye(images: Iterable[tuple[str, np.ndarray]],
                          tcp_poses: Sequence[RigidTransform], board: CharucoBoardConfig,
                          camera_matrix: np.ndarray, distortion: Sequence[float] | None = None,
                          *, min_views: int = 5) -> HandEyeCalibration:
    """Eye-to-hand calibration: the board fixed to the flange, the camera still, one image per
    TCP pose X_RT (robot base frame). Each view gives X_CB = X_CR X_RT X_TB: OpenCV's
    robot-world/hand-eye solver (Shah's method) gives X_CR and X_TB, which are then refined
    together on every corner's reprojection (scipy's least squares).

    Raises:
        CalibrationError: Images and poses differ in number, the board is in fewer than
            ``min_views`` views, or the TCP turned too little between them.
    """
    import cv2  # Lazy: `mirage --help` reads this module's defaults, not OpenCV.
    from scipy.optimize import least_squares  # Lazy: SciPy only for this fit.

    images = list(images)
    if len(images) != len(tcp_poses):
        raise CalibrationError(f"{len(images)} images but {len(tcp_poses)} TCP poses: give "
                               "one TCP pose per image, in the same order.")
    cv_board = MakeCharucoBoard(board)
    K = np.asarray(camera_matrix, dtype=float)
    distortion = _DistortionArray(distortion)
    views, poses, missing = [], [], []
    for (name, image), X_RT in zip(images, tcp_poses, strict=True):
        view = DetectCharucoBoard(cv_board, image)
        if view is None:
            missing.append(name)
        else:
            views.append((name, view))
            poses.append(X_RT)
    needed = max(3, min_views)
    if len(views) < needed:
        raise CalibrationError(_TooFewViews(len(views), len(images), board, needed))
    _CheckRotationsVary(poses)
    X_CB = [_BoardPoseInCamera(v, K, distortion) for _, v in views]
    # calibrateRobotWorldHandEye solves cTw wTb = cTg gTb. Eye-to-hand, the board plays its
    # "camera" and our camera its "world": B_T_C C_T_R = B_T_T T_T_R, so cTw = X_CB^-1,
    # gTb = X_RT^-1, and it returns wTb = X_CR and cTg = X_BT.
    X_BC = [X.inverse() for X in X_CB]
    X_TR = [X.inverse() for X in poses]
    R_CR, t_CR, R_BT, t_BT = cv2.calibrateRobotWorldHandEye(
        [X.rotation().matrix() for X in X_BC], [X.translation().reshape(3, 1) for X in X_BC],
        [X.rotation().matrix() for X in X_TR], [X.translation().reshape(3, 1) for X in X_TR],
        method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    X_CR0 = RigidTransform(RotationMatrix(_Orthonormal(R_CR)), t_CR.reshape(3))
    X_TB0 = RigidTransform(RotationMatrix(_Orthonormal(R_BT)), t_BT.reshape(3)).inverse()

    def unpack(x):
        return _PoseFromRvecTvec(x[0:3], x[3:6]), _PoseFromRvecTvec(x[6:9], x[9:12])

    def residuals(x):
        X_CR, X_TB = unpack(x)
        out = []
        for (_, view), X_RT in zip(views, poses, strict=True):
            rvec, tvec = _RvecTvec(X_CR.multiply(X_RT).multiply(X_TB))
            projected, _ = cv2.projectPoints(view.object_points, rvec, tvec, K, distortion)
            out.append((projected.reshape(-1, 2) - view.image_points).reshape(-1))
        return np.concatenate(out)

    x0 = np.concatenate([*_RvecTvec(X_CR0), *_RvecTvec(X_TB0)])
    solution = least_squares(residuals, x0, method="lm")
    X_CR, X_TB = unpack(solution.x)
    residual = residuals(solution.x).reshape(-1, 2)
    errors = [_PoseDistance(X, X_CR.multiply(X_RT).multiply(X_TB))
              for X, X_RT in zip(X_CB, poses, strict=True)]
    return HandEyeCalibration(
        X_RC=X_CR.inverse(), X_TB=X_TB,
        rms=float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1)))),
        view_errors_m=[e[0] for e in errors], view_errors_deg=[e[1] for e in errors],
        views_used=[n for n, _ in views], views_without_board=missing)


def _Orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.asarray(R, dtype=float))
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


# The TCP must turn at least this much (deg) between views, about two different axes: the
# hand-eye problem has no unique solution for pure translations or turns about one axis.
MIN_HAND_EYE_TURN_DEG = 10.0


def _CheckRotationsVary(poses: Sequence[RigidTransform]) -> None:
    axes = []
    for X in poses[1:]:
        turn = poses[0].rotation().inverse().multiply(X.rotation()).ToAngleAxis()
        if math.degrees(turn.angle()) >= MIN_HAND_EYE_TURN_DEG:
            axes.append(poses[0].rotation().multiply(turn.axis()))
    spread = 0.0
    if len(axes) >= 2:
        spread = max(math.degrees(math.asin(min(1.0, np.linalg.norm(np.cross(a, b))))) for a in
                     axes for b in axes)
    if spread < MIN_HAND_EYE_TURN_DEG:
        raise CalibrationError(
            "The TCP poses do not turn enough for a hand-eye calibration: between views the "
            f"flange must turn by at least {MIN_HAND_EYE_TURN_DEG:.0f} degrees about at least "
            "two different axes. Tilt the board by 20-40 degrees in different directions "
            "(about the tool's x and y, not only its z) while keeping it in view.")


def ReadTcpPoses(path: str | Path) -> tuple[list[Path], list[RigidTransform]]:
    """The (image, TCP pose) pairs of a CSV file: a header row, then one row per image.

    Columns: ``image`` (a path, relative to the CSV's folder) and either ``x, y, z, rx, ry,
    rz`` (UR's pose: m and a rotation vector in rad, as RTDE's actual_TCP_pose and the
    pendant give it) or ``x, y, z, qw, qx, qy, qz``; all in the robot base frame.
    """
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise CalibrationError(f"{path} has no rows: a header row (image,x,y,z,rx,ry,rz) and "
                               "one row per image are needed.")
    columns = set(rows[0])
    rotation = (["rx", "ry", "rz"] if {"rx", "ry", "rz"} <= columns else
                ["qw", "qx", "qy", "qz"] if {"qw", "qx", "qy", "qz"} <= columns else None)
    if "image" not in columns or not {"x", "y", "z"} <= columns or rotation is None:
        raise CalibrationError(f"{path}: the header must name image,x,y,z and rx,ry,rz (UR's "
                               f"rotation vector) or qw,qx,qy,qz; it has {sorted(columns)}.")
    images, poses = [], []
    for number, row in enumerate(rows, start=2):
        try:
            p = [float(row[k]) for k in ("x", "y", "z")]
            r = [float(row[k]) for k in rotation]
        except (TypeError, ValueError) as e:
            raise CalibrationError(f"{path} line {number}: not a number ({e}).") from e
        if len(rotation) == 3:
            poses.append(_PoseFromRvecTvec(r, p))
        else:
            poses.append(PoseFromVector(p + r))
        images.append(path.parent / row["image"])
    return images, poses


# --- Scenario fragments ------------------------------------------------------------------------

def IntrinsicsFragment(intrinsics: CameraIntrinsics) -> dict:
    """The scenario keys of a camera calibration."""
    K = intrinsics.camera_matrix
    return {"hardware": {"perception": {
        "camera_matrix": [round(float(v), 3) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])],
        "calibrated_size": [int(v) for v in intrinsics.image_size],
        "distortion": [float(f"{v:.6g}") for v in intrinsics.distortion]}}}


def CameraPoseFragment(X_RC: RigidTransform) -> dict:
    """The scenario keys of the camera's pose."""
    pose = PoseVector(X_RC)
    return {"hardware": {"perception": {
        "camera_pose": [round(v, 5) for v in pose[:3]] + [round(v, 6) for v in pose[3:]]}}}


def HeadsetFragment(A: np.ndarray, offset: np.ndarray | None = None) -> dict:
    """The scenario keys of the headset-to-robot calibration: the mirror and, when given, the
    headset origin in the robot frame (m)."""
    mapping = {"headset_to_robot": [round(float(v), 6) + 0.0 for v in np.asarray(A).reshape(-1)]}
    if offset is not None:
        mapping["headset_to_robot_offset"] = [round(float(v), 6) + 0.0
                                              for v in np.asarray(offset).reshape(-1)]
    return {"teleop": {"mapping": mapping}}


def _Merge(base: dict, update: dict) -> dict:
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _Merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def WriteScenarioFragment(path: str | Path, fragment: dict,
                          comments: Sequence[str] = ()) -> dict:
    """Writes ``fragment`` as a scenario YAML file (``--scenario`` takes it; or paste its keys
    into a scenario), ``comments`` as its first lines. A fragment written here before is
    merged into (the new keys win): the three calibrations can share one file. Any other
    existing file is refused. Returns what was written.

    Raises:
        CalibrationError: ``path`` is another file, or the result is not a valid scenario.
    """
    path = Path(path)
    previous, old_comments = {}, []
    if path.exists():
        text = path.read_text()
        if not text.startswith(FRAGMENT_HEADER):
            raise CalibrationError(
                f"{path} exists and was not written by mirage calibrate: pick another --out "
                "(then paste its keys into that scenario, or pass it with --scenario).")
        previous = yaml.safe_load(text) or {}
        old_comments = [line for line in text.splitlines()[1:] if line.startswith("#")]
    fragment = _Merge(previous, fragment)
    lines = [FRAGMENT_HEADER + " (merged, newest last; load with --scenario or paste)"]
    lines += old_comments + [f"# {c}" for c in comments]
    text = "\n".join(lines) + "\n" + yaml.safe_dump(fragment, sort_keys=False,
                                                     default_flow_style=None, width=100)
    try:
        LoadScenario(data=text)
    except ScenarioError as e:  # A bug here, not the user's: say so rather than write it.
        raise CalibrationError(f"The fragment is not a valid scenario ({e}).") from e
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return fragment
