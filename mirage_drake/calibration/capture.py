"""``mirage calibrate capture``: the views of a hand-eye calibration, each a camera frame and the
robot's TCP pose read over RTDE at the same moment, written as the folder that
``mirage calibrate camera-pose --hand-eye DIR/poses.csv`` reads.

Between captures the operator moves the arm (freedrive or jog) with the board on the flange.
A capture waits until the TCP has held still for ``settle_s`` (an arm still swinging, or a
camera frame exposed while it moved, would pair an image with another pose), takes a fresh
frame, reads the pose again and keeps the view only if the arm did not move meanwhile and the
board is found in the frame. ``DIR/poses.csv`` is rewritten after every capture, so an
interrupted session leaves a valid file.

The pose is ur-rtde's ``getActualTCPPose()``: the controller's active TCP, in its base frame.
Any TCP offset gives the same camera pose, as long as it stays the same for every capture:
``CameraPoseFromHandEye`` fits the board's pose X_TB in that TCP's frame together with X_RC,
and X_RT X_TB does not depend on where T is on the flange. With the pendant's TCP at 0 the
printed X_TB is the board on the flange. The joint positions are written too, and the flange
pose they give (``ur5e_forward_kinematics``) names the TCP offset in use; a capture whose TCP
offset differs from the first one's is refused.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from mirage_drake.calibration import fit as calibration
from mirage_drake.core.errors import CalibrationError, HardwareError
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.hardware.ur_connection import ConnectUrRtdeReceive, InterruptAfter

__all__ = ["CaptureHandEyeViews", "CaptureResult", "LiveCamera", "RobotTcpReader", "TcpSample",
           "POSES_FILE", "POSES_COLUMNS"]

POSES_FILE = "poses.csv"
# What ``calibration.ReadTcpPoses`` reads (image, UR's pose), then the joints for the record.
POSES_COLUMNS = ["image", "x", "y", "z", "rx", "ry", "rz", "q0", "q1", "q2", "q3", "q4", "q5"]
# A new view turned less than this (deg) from a kept one adds little to a hand-eye fit.
CLOSE_VIEW_DEG = 5.0
# The TCP offset (FK(q)^-1 X_RT) may differ from the first capture's by this much (m, deg):
# the controller's calibrated kinematics differ from the nominal ones by about a millimetre.
TCP_OFFSET_TOLERANCE_M = 0.003
TCP_OFFSET_TOLERANCE_DEG = 0.5


@dataclass
class TcpSample:
    """One reading of the robot."""

    tcp: np.ndarray  # [x, y, z, rx, ry, rz] (m, rotation vector in rad), the base frame.
    q: np.ndarray  # rad, the actual joint positions.

    @property
    def X_RT(self) -> RigidTransform:
        return _PoseFromUr(self.tcp)


def _PoseFromUr(tcp) -> RigidTransform:
    rotation_vector = np.asarray(tcp[3:6], dtype=float)
    angle = float(np.linalg.norm(rotation_vector))
    R = (RotationMatrix() if angle < 1e-12 else
         RotationMatrix(AngleAxis(angle, rotation_vector / angle)))
    return RigidTransform(R, np.asarray(tcp[:3], dtype=float))


def _Distance(X_a: RigidTransform, X_b: RigidTransform) -> tuple[float, float]:
    """(m, deg) between two poses."""
    angle = X_a.rotation().inverse().multiply(X_b.rotation()).ToAngleAxis().angle()
    return float(np.linalg.norm(X_a.translation() - X_b.translation())), math.degrees(angle)


class RobotTcpReader:
    """The robot's TCP pose and joints through ur-rtde's receive interface (``hardware.
    ur_connection.ConnectUrRtdeReceive``: each connection step ends within ``timeout`` s)."""

    def __init__(self, host: str, timeout: float, frequency: float = 125.0):
        self.host, self._timeout = host, timeout
        self._receive = ConnectUrRtdeReceive(host, frequency, timeout)

    def Read(self) -> TcpSample:
        if not self._receive.isConnected():
            raise HardwareError(f"The RTDE connection to {self.host} was lost: check the robot "
                                "and the network, then capture again (poses.csv holds the "
                                "views so far).")
        return TcpSample(tcp=np.asarray(self._receive.getActualTCPPose(), dtype=float),
                         q=np.asarray(self._receive.getActualQ(), dtype=float))

    def Close(self) -> None:
        with InterruptAfter(self._timeout):
            try:
                self._receive.disconnect()
            except RuntimeError:
                pass


class LiveCamera:
    """Fresh frames of a capture device (an index) or a stream URL: before each frame the
    driver's buffer is drained for ``drain_s`` (it holds frames from while the arm moved)."""

    def __init__(self, source: int | str, drain_s: float = 0.3):
        self._source, self._drain_s, self._index = source, drain_s, 0
        self._capture = cv2.VideoCapture(int(source) if str(source).isdigit() else str(source))
        if not self._capture.isOpened():
            raise CalibrationError(f"OpenCV cannot open the camera {source!r}: check the device "
                                   "index (ls /dev/video*) or the stream's URL.")
        self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # Where the backend allows it.

    def __iter__(self) -> LiveCamera:
        return self

    def __next__(self) -> tuple[str, np.ndarray]:
        deadline = time.monotonic() + self._drain_s
        while True:
            if not self._capture.grab():
                raise CalibrationError(f"The camera {self._source!r} gave no frame.")
            if time.monotonic() >= deadline:
                break
        ok, frame = self._capture.retrieve()
        if not ok:
            raise CalibrationError(f"The camera {self._source!r} gave no frame.")
        self._index += 1
        return f"frame {self._index}", frame

    def close(self) -> None:
        self._capture.release()


@dataclass
class CaptureResult:
    """What a capture session wrote."""

    poses_file: Path
    images: list[Path] = field(default_factory=list)  # The views kept, in order.
    samples: list[TcpSample] = field(default_factory=list)  # Their robot readings.
    skipped: list[str] = field(default_factory=list)  # One line per attempt not kept.
    X_FT: RigidTransform | None = None  # The TCP offset in use (the first view's).
    rotations_suffice: bool = False  # Whether the views turn enough for a hand-eye fit.


def _WaitStill(read: Callable[[], TcpSample], settle_s: float, timeout_s: float,
               tolerance_m: float, tolerance_deg: float) -> TcpSample | None:
    """The reading once the TCP has stayed within the tolerances of one pose for ``settle_s``;
    None if that did not happen within ``timeout_s``."""
    start = time.monotonic()
    anchor, since = read(), time.monotonic()
    while True:
        time.sleep(min(0.02, settle_s / 4))
        sample = read()
        metres, degrees = _Distance(anchor.X_RT, sample.X_RT)
        if metres > tolerance_m or degrees > tolerance_deg:
            anchor, since = sample, time.monotonic()
        elif time.monotonic() - since >= settle_s:
            return sample
        if time.monotonic() - start > timeout_s:
            return None


def _WritePoses(path: Path, images: list[Path], samples: list[TcpSample]) -> None:
    temporary = path.with_suffix(".csv.partial")
    with temporary.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(POSES_COLUMNS)
        for image, sample in zip(images, samples, strict=True):
            writer.writerow([image.name, *(f"{v:.7f}" for v in sample.tcp),
                             *(f"{v:.7f}" for v in sample.q)])
    temporary.replace(path)


def CaptureHandEyeViews(frames: Iterator[tuple[str, np.ndarray]], robot: RobotTcpReader,
                        out_dir: str | Path, board: calibration.CharucoBoardConfig, *,
                        count: int, wait: Callable[[int], bool],
                        progress: Callable[[str], None] = print, settle_s: float = 0.2,
                        still_timeout_s: float = 5.0, still_tolerance_m: float = 0.0005,
                        still_tolerance_deg: float = 0.05) -> CaptureResult:
    """Captures up to ``count`` views (board found, arm still) into ``out_dir``: images
    ``capture_NN.png`` and ``poses.csv`` (``POSES_COLUMNS``).

    Args:
        frames: (name, BGR image) of the camera: ``LiveCamera``, or a video's or a folder's
            frames (each capture takes the next one: dry runs and tests).
        robot: Anything with ``Read() -> TcpSample`` (``RobotTcpReader``).
        wait: ``wait(n)`` returns when capture ``n`` (1-based, counting views kept) should be
            taken, or False to end the session (the operator moves the arm meanwhile).
        settle_s: s, how long the TCP must hold still (within ``still_tolerance_m`` and
            ``still_tolerance_deg``) before a frame is taken; ``still_timeout_s`` is how long
            a capture waits for that.

    Raises:
        CalibrationError: ``out_dir`` holds a poses.csv already, or the TCP offset changed.
        HardwareError: the RTDE connection was lost.
    """
    out_dir = Path(out_dir)
    poses_file = out_dir / POSES_FILE
    if poses_file.exists():
        raise CalibrationError(f"{poses_file} exists: capture into another --out folder (or "
                               "delete it), so that two sessions' views are not mixed.")
    out_dir.mkdir(parents=True, exist_ok=True)
    cv_board = calibration.MakeCharucoBoard(board)
    result = CaptureResult(poses_file=poses_file)
    while len(result.images) < count:
        number = len(result.images) + 1
        if not wait(number):
            break
        before = _WaitStill(robot.Read, settle_s, still_timeout_s, still_tolerance_m,
                            still_tolerance_deg)
        if before is None:
            result.skipped.append(f"capture {number}: the arm did not hold still")
            progress(f"capture {number}: the TCP did not hold still for {settle_s:g} s within "
                     f"{still_timeout_s:g} s: not captured (let go of the arm and wait)")
            continue
        try:
            name, image = next(frames)
        except StopIteration:
            progress("the frames ran out")
            break
        after = robot.Read()
        metres, degrees = _Distance(before.X_RT, after.X_RT)
        if metres > still_tolerance_m or degrees > still_tolerance_deg:
            result.skipped.append(f"{name}: the arm moved")
            progress(f"capture {number} ({name}): the arm moved {1000 * metres:.1f} mm / "
                     f"{degrees:.2f} deg while the frame was taken: not captured")
            continue
        view = calibration.DetectCharucoBoard(cv_board, image)
        if view is None:
            result.skipped.append(f"{name}: no board")
            progress(f"capture {number} ({name}): no board found in the frame: not captured "
                     "(the whole board in view, sharp, not in glare; the board flags as printed)")
            continue
        X_RT = before.X_RT
        X_FT = RigidTransform(ur5e_forward_kinematics(before.q)).inverse().multiply(X_RT)
        if result.X_FT is None:
            result.X_FT = X_FT
            offset_m, offset_deg = _Distance(RigidTransform(), X_FT)
            if offset_m > TCP_OFFSET_TOLERANCE_M or offset_deg > TCP_OFFSET_TOLERANCE_DEG:
                progress(f"note: the controller's TCP is {1000 * offset_m:.1f} mm / "
                         f"{offset_deg:.1f} deg from the flange: fine for the camera pose if "
                         "it stays set for every capture (the board pose printed by "
                         "camera-pose is then in that TCP's frame; TCP 0 gives it on the "
                         "flange)")
        else:
            moved_m, moved_deg = _Distance(result.X_FT, X_FT)
            if moved_m > TCP_OFFSET_TOLERANCE_M or moved_deg > TCP_OFFSET_TOLERANCE_DEG:
                raise CalibrationError(
                    f"The controller's TCP offset changed by {1000 * moved_m:.1f} mm / "
                    f"{moved_deg:.1f} deg since the first capture: the views no longer share "
                    "one TCP frame. Set the TCP back on the pendant (or start again into "
                    "another --out folder).")
        closest = min(((*_Distance(X_RT, kept.X_RT), i + 1) for i, kept in
                       enumerate(result.samples)), key=lambda d: d[1], default=None)
        path = out_dir / f"capture_{number:02d}.png"
        if not cv2.imwrite(str(path), image):
            raise CalibrationError(f"OpenCV could not write {path}.")
        result.images.append(path)
        result.samples.append(before)
        _WritePoses(poses_file, result.images, result.samples)
        pose = ", ".join(f"{v:.4f}" for v in before.tcp)
        progress(f"capture {number}/{count} ({name}): {len(view.ids)} corners, TCP [{pose}]")
        if closest is not None and closest[1] < CLOSE_VIEW_DEG:
            progress(f"warning: capture {number} is turned only {closest[1]:.1f} deg from "
                     f"capture {closest[2]} ({1000 * closest[0]:.0f} mm away): hand-eye needs "
                     "the board tilted differently in each view (20-40 degrees about the "
                     "tool's x and y, not only its z)")
    if len(result.samples) >= 3:
        try:  # The check camera-pose --hand-eye makes, told now rather than refused later.
            calibration._CheckRotationsVary([s.X_RT for s in result.samples])
            result.rotations_suffice = True
        except CalibrationError:
            pass
    return result
