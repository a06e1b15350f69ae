"""ArucoObjectPositions: the cubes' centres found by the camera, from ArUco markers on them.

Each cube carries one ArUco marker (OpenCV's ``cv2.aruco``), normally on its top face. In a
periodic update (``period``, not every control tick: detecting markers in an image costs
milliseconds) the System reads the camera image, detects the markers with OpenCV's
``ArucoDetector``, estimates each marker's pose with ``solvePnP`` (``SOLVEPNP_IPPE_SQUARE``,
made for a square of known size) and takes the cube's centre half a cube below the marker,
along the marker's normal. A marker a few tens of pixels wide gives its centre in the image to
a fraction of a pixel but its depth only to about a percent, so by default (``estimate:
table``) the centre comes from where the ray through the marker's centre meets the top-face
plane of a cube resting on the table; ``estimate: pose`` uses the full pose (a lifted cube).
The result is stored in the discrete state; every output is a pure function of that state and
the time.

An object not seen in a detection keeps its last position for ``hold_s`` seconds (a cube hidden
by the gripper for a moment does not vanish), after which it is reported missing: a NaN row.
Downstream, the virtual admittance drops non-finite rows (a lost cube pulls nothing), the MMIPN
planner falls back to the grasp straight below the gripper when its estimate is non-finite and
snaps only to finite rows, the simulated operator is not used on hardware, and the recorder
writes NaN as JSON null.

Frames: OpenCV's camera frame and Drake's are the same (+z along the view, +x right in the image,
+y down); ``X_RC`` is that frame's pose in the robot base frame {R}.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgb8U

from mirage_drake.core.realtime import DropRealtimePriority

__all__ = ["ArucoObjectPositions", "MarkerDetection", "DetectMarkers", "CubeCentresFromMarkers",
           "ScaledCameraMatrix", "CameraMatrixFromFieldOfView", "ArucoDictionary",
           "ESTIMATES", "CORNER_REFINEMENTS"]


def ArucoDictionary(name: str):
    """OpenCV's predefined dictionary ``name`` (e.g. "DICT_4X4_50")."""
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ValueError(f"{name!r} is not one of OpenCV's ArUco dictionaries (cv2.aruco.DICT_*).")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def CameraMatrixFromFieldOfView(width: int, height: int, fov_y_rad: float) -> np.ndarray:
    """The pinhole camera matrix of Drake's ``CameraInfo(width, height, fov_y)``: square
    pixels, the principal point at the image's centre, (w/2 - 0.5, h/2 - 0.5) in OpenCV's
    pixel coordinates (a pixel's centre at integers)."""
    f = height / 2.0 / math.tan(fov_y_rad / 2.0)
    return np.array([[f, 0.0, width / 2.0 - 0.5], [0.0, f, height / 2.0 - 0.5], [0, 0, 1.0]])


def ScaledCameraMatrix(K: np.ndarray, calibrated_size: tuple[int, int],
                       image_size: tuple[int, int]) -> np.ndarray:
    """``K`` measured at ``calibrated_size`` (width, height), for an image resized to
    ``image_size``: focal lengths and principal point scale with each axis."""
    sx = image_size[0] / calibrated_size[0]
    sy = image_size[1] / calibrated_size[1]
    K = np.array(K, dtype=float)
    K[0, 0] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K


ESTIMATES = ("table", "pose")
# OpenCV's corner refinements offered. The corners set the pose of a marker a few tens of pixels
# wide. On Drake's rendered 30-45 px markers (benchmarks/bench_aruco.py) the quad that subpix
# finds is 3-7% smaller than the true square (a pose's depth 2-5% too far; the table estimate,
# which needs only the centre, is hardly affected) at 8 ms per 960 x 960 image; apriltag's edge
# fit is within 0.3% but takes 4 times as long and lost one marker in ten there.
CORNER_REFINEMENTS = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
                      "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
                      "none": cv2.aruco.CORNER_REFINE_NONE}


class MarkerDetection:
    """One detected marker: its id, its 4 image corners (4, 2, pixels), the ray through its
    centre (a unit vector in the camera frame C) and its candidate poses in C (one or two
    (R_CM, p_CM), best reprojection first: a small square's pose is ambiguous)."""

    __slots__ = ("marker_id", "corners", "ray_C", "poses")

    def __init__(self, marker_id: int, corners: np.ndarray, ray_C: np.ndarray, poses: list):
        self.marker_id, self.corners, self.ray_C, self.poses = marker_id, corners, ray_C, poses


def _CentrePixel(corners: np.ndarray) -> np.ndarray:
    """Where the square's diagonals cross in the image: the projection of its centre (the
    mean of the corners is not, under perspective)."""
    p0, p1, p2, p3 = (np.append(c, 1.0) for c in corners)
    centre = np.cross(np.cross(p0, p2), np.cross(p1, p3))
    return centre[:2] / centre[2] if abs(centre[2]) > 1e-12 else corners.mean(axis=0)


def DetectMarkers(detector, gray: np.ndarray, K: np.ndarray, distortion: np.ndarray,
                  marker_size: float, wanted_ids: set[int]) -> list[MarkerDetection]:
    """The markers of ``wanted_ids`` in a grey image, each with its centre's ray and its
    candidate poses in the camera frame.

    The marker frame M: origin at the marker's centre, z out of the face, the corners in
    OpenCV's order (top left, top right, bottom right, bottom left as printed).
    """
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    h = marker_size / 2.0
    square = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
    found = []
    for marker_corners, marker_id in zip(corners, ids.ravel().tolist(), strict=True):
        if marker_id not in wanted_ids:
            continue
        image_points = marker_corners.reshape(4, 2).astype(np.float64)
        undistorted = cv2.undistortPoints(image_points.reshape(-1, 1, 2), K, distortion)
        # The crossing of the diagonals is projective: it holds in undistorted coordinates.
        x, y = _CentrePixel(undistorted.reshape(4, 2))
        ray_C = np.array([x, y, 1.0]) / math.sqrt(x * x + y * y + 1.0)
        count, rvecs, tvecs, _ = cv2.solvePnPGeneric(square, image_points, K, distortion,
                                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
        poses = [(cv2.Rodrigues(r)[0], t.ravel()) for r, t in zip(rvecs, tvecs, strict=True)
                 if np.all(np.isfinite(t))]
        found.append(MarkerDetection(marker_id, image_points, ray_C, poses))
    return found


def CubeCentresFromMarkers(detections: Sequence[MarkerDetection], marker_ids: Sequence[int],
                           cube_size: float, X_RC: RigidTransform,
                           estimate: str = "table") -> np.ndarray:
    """(n, 3) cube centres (m, frame R), one row per entry of ``marker_ids``; NaN where that
    cube's marker was not detected (or gave no estimate). Markers sit on the top faces.

    estimate:
        ``table``: the ray through the marker's centre meets the plane of a resting cube's
            top face (z = cube_size, the table top being z = 0 of R); the centre is half a
            cube below. Needs only the marker's centre in the image, so small markers (a few
            tens of pixels) give millimetres; wrong for a cube that is lifted or tilted.
        ``pose``: the marker's full pose (PnP); of the two poses a small square allows, the
            one whose normal points most upward in R; the centre is half a cube along its
            inward normal. Works at any height, but depth along the view is only as good as
            the marker's apparent size.
    Several detections of one id are averaged.
    """
    R_RC = X_RC.rotation().matrix()
    p_RC = X_RC.translation()
    centres = np.full((len(marker_ids), 3), np.nan)
    for row, marker_id in enumerate(marker_ids):
        points = []
        for d in detections:
            if d.marker_id != marker_id:
                continue
            if estimate == "table":
                ray_R = R_RC @ d.ray_C
                if ray_R[2] > -1e-6:  # Looking level or up: the ray never meets the plane.
                    continue
                hit = p_RC + ray_R * ((cube_size - p_RC[2]) / ray_R[2])
                points.append(hit - [0.0, 0.0, 0.5 * cube_size])
            elif d.poses:
                R_CM, p_CM = max(d.poses, key=lambda pose: (R_RC @ pose[0][:, 2])[2])
                points.append(R_RC @ (p_CM - 0.5 * cube_size * R_CM[:, 2]) + p_RC)
        if points:
            centres[row] = np.mean(points, axis=0)
    return centres


class _DetectionWorker:
    """A thread that runs ``detect(image)`` on the latest image handed to it, one at a time, so
    the control loop's thread never waits for OpenCV (which releases the GIL while it works)."""

    def __init__(self, detect):
        self._detect = detect
        self._condition = threading.Condition()
        self._job: tuple[float, np.ndarray] | None = None
        self._result: tuple[float, np.ndarray] | None = None
        self._busy = self._closing = False
        self._thread = threading.Thread(target=self._Run, daemon=True, name="aruco-detection")
        self._thread.start()

    def Exchange(self, time_s: float, image):
        """The finished detection ``(time of its image, centres)`` or None; hands a copy of
        ``image()`` (taken at ``time_s``) to the thread if it is idle."""
        with self._condition:
            result, self._result = self._result, None
            if not self._busy and not self._closing:
                self._job, self._busy = (time_s, np.array(image())), True
                self._condition.notify()
        return result

    def Close(self) -> None:
        with self._condition:
            self._closing = True
            self._condition.notify()
        self._thread.join(timeout=2.0)

    def _Run(self) -> None:
        DropRealtimePriority()  # Started from a real-time loop: not its rival.
        while True:
            with self._condition:
                while self._job is None and not self._closing:
                    self._condition.wait()
                if self._closing:
                    return
                (time_s, image), self._job = self._job, None
            try:
                centres = self._detect(image)
            except Exception:  # A bad frame must not end the thread: it is skipped.
                centres = None
            with self._condition:
                if centres is not None:
                    self._result = (time_s, centres)
                self._busy = False


class ArucoObjectPositions(LeafSystem):
    """Cube centres in the robot base frame from ArUco markers in a camera image.

    Ports:
        input ``rgb_image`` (ImageRgb8U): the camera (the station's ``camera.rgb_image``), any
            size: the camera matrix is scaled from ``calibrated_size`` to the image's size.
        output ``positions`` ((n, 3) numpy array, m, frame R): each cube's centre, in the order
            of ``marker_ids``: the last one seen while it is at most ``hold_s`` old, else NaN
            (missing, or never seen).
        output ``seen`` (n): 1 where the cube's marker was found in the latest detection.
        output ``age`` (n, s): the time since the cube was last seen (inf: never).

    State: discrete [p (3n), last seen time (n; NaN: never), seen (n)], updated every ``period``
    from the image. The outputs depend on the state and the time only.

    With ``worker_thread`` (the hardware station's choice) the update does not detect itself:
    it hands the image to a thread and stores the last detection that thread finished (at most
    one detection late; a cube's age counts from the time of the image it was seen in), so the
    500 Hz loop never waits for OpenCV. The state then depends on wall-clock timing: the
    simulation and the tests detect in the update itself (the default). One thread per System:
    use it with one Context.
    """

    def __init__(self, *, marker_ids: Sequence[int], marker_size: float, cube_size: float,
                 camera_matrix: np.ndarray, calibrated_size: tuple[int, int],
                 X_RC: RigidTransform, distortion: Sequence[float] = (),
                 dictionary: str = "DICT_4X4_50", period: float = 0.1, hold_s: float = 1.0,
                 estimate: str = "table", corner_refinement: str = "subpix",
                 worker_thread: bool = False):
        """
        Args:
            marker_ids: The marker id on each cube, one per cube (rows of ``positions``).
            marker_size: m, the edge of the marker's black square (as printed), > 0.
            cube_size: m, the cube's edge: the centre lies half of it below the marker.
            camera_matrix: 3x3 pinhole intrinsics (pixels) of images ``calibrated_size`` big.
            calibrated_size: (width, height) in pixels at which ``camera_matrix`` holds.
            X_RC: The camera frame in the robot base frame (OpenCV's = Drake's camera frame).
            distortion: OpenCV's distortion coefficients (k1, k2, p1, p2[, k3 ...]); empty: none.
            dictionary: The markers' OpenCV dictionary name.
            period: s between detections, > 0.
            hold_s: s an unseen cube keeps its last position before it is reported missing.
            estimate: ``table`` or ``pose``, how a marker gives a centre (see
                ``CubeCentresFromMarkers``).
            corner_refinement: ``subpix``, ``apriltag`` or ``none`` (``CORNER_REFINEMENTS``).
            worker_thread: Detect in a thread of its own (above); ``Close()`` ends it.
        """
        super().__init__()
        if len(set(marker_ids)) != len(marker_ids):
            raise ValueError(f"marker_ids must be distinct, got {list(marker_ids)}.")
        if marker_size <= 0 or cube_size <= 0 or period <= 0 or hold_s < 0:
            raise ValueError("marker_size, cube_size and period must be > 0, hold_s >= 0.")
        if estimate not in ESTIMATES:
            raise ValueError(f"estimate must be one of {ESTIMATES}, not {estimate!r}.")
        if corner_refinement not in CORNER_REFINEMENTS:
            raise ValueError(f"corner_refinement must be one of {tuple(CORNER_REFINEMENTS)}, "
                             f"not {corner_refinement!r}.")
        self._estimate = estimate
        self._marker_ids = [int(i) for i in marker_ids]
        self._wanted = set(self._marker_ids)
        self._n = n = len(self._marker_ids)
        self._marker_size, self._cube_size = float(marker_size), float(cube_size)
        self._K = np.array(camera_matrix, dtype=float).reshape(3, 3)
        self._calibrated_size = (int(calibrated_size[0]), int(calibrated_size[1]))
        self._distortion = np.array(distortion, dtype=float).ravel()
        self._X_RC = X_RC
        self._hold_s = float(hold_s)
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = CORNER_REFINEMENTS[corner_refinement]
        self._detector = cv2.aruco.ArucoDetector(ArucoDictionary(dictionary), parameters)
        self._image_port = self.DeclareAbstractInputPort(
            "rgb_image", AbstractValue.Make(ImageRgb8U(*self._calibrated_size)))
        initial = np.concatenate([np.zeros(3 * n), np.full(n, np.nan), np.zeros(n)])
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Detect)
        prerequisites = {self.xd_ticket(), self.time_ticket()}
        self._positions_port = self.DeclareAbstractOutputPort(
            "positions", lambda: AbstractValue.Make(np.full((n, 3), np.nan)),
            self._CalcPositions, prerequisites_of_calc=prerequisites)
        self._seen_port = self.DeclareVectorOutputPort(
            "seen", n, self._CalcSeen, prerequisites_of_calc={self.xd_ticket()})
        self._age_port = self.DeclareVectorOutputPort("age", n, self._CalcAge,
                                                      prerequisites_of_calc=prerequisites)
        self.detection_seconds: list[float] = []  # Not state: a profile, for the benchmark.
        self._worker = _DetectionWorker(self._TimedCentres) if worker_thread else None

    def Close(self) -> None:
        """Ends the detection thread (``worker_thread``); nothing otherwise."""
        if self._worker is not None:
            self._worker.Close()

    def get_rgb_image_input_port(self):
        return self._image_port

    def get_positions_output_port(self):
        return self._positions_port

    def get_seen_output_port(self):
        return self._seen_port

    def get_age_output_port(self):
        return self._age_port

    def DetectInImage(self, rgb: np.ndarray) -> tuple[np.ndarray, list[MarkerDetection]]:
        """(n, 3) centres (NaN: not seen) and the detections, from one (H, W, 3) RGB image."""
        height, width = rgb.shape[:2]
        K = self._K
        if (width, height) != self._calibrated_size:
            K = ScaledCameraMatrix(K, self._calibrated_size, (width, height))
        gray = cv2.cvtColor(np.ascontiguousarray(rgb[:, :, :3]), cv2.COLOR_RGB2GRAY)
        detections = DetectMarkers(self._detector, gray, K, self._distortion,
                                   self._marker_size, self._wanted)
        return CubeCentresFromMarkers(detections, self._marker_ids, self._cube_size,
                                      self._X_RC, self._estimate), detections

    def _TimedCentres(self, rgb: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        centres, _ = self.DetectInImage(rgb)
        self.detection_seconds.append(time.perf_counter() - start)
        return centres

    def _Detect(self, context, discrete_state) -> None:
        if not self._image_port.HasValue(context):
            return
        if self._worker is None:
            image_time = context.get_time()
            centres = self._TimedCentres(self._image_port.Eval(context).data)
        else:
            done = self._worker.Exchange(context.get_time(),
                                         lambda: self._image_port.Eval(context).data)
            if done is None:
                return  # None finished since the last update: the state stays.
            image_time, centres = done
        n = self._n
        x = context.get_discrete_state(self._state).get_value().copy()
        seen = np.all(np.isfinite(centres), axis=1)
        positions = x[:3 * n].reshape(n, 3)
        positions[seen] = centres[seen]
        x[:3 * n] = positions.ravel()
        x[3 * n:4 * n][seen] = image_time
        x[4 * n:] = seen.astype(float)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _Ages(self, context) -> np.ndarray:
        last_seen = context.get_discrete_state(self._state).get_value()[3 * self._n:4 * self._n]
        with np.errstate(invalid="ignore"):
            return np.where(np.isnan(last_seen), np.inf, context.get_time() - last_seen)

    def _CalcPositions(self, context, output) -> None:
        x = context.get_discrete_state(self._state).get_value()
        positions = x[:3 * self._n].reshape(self._n, 3).copy()
        positions[~(self._Ages(context) <= self._hold_s)] = np.nan
        output.set_value(positions)

    def _CalcSeen(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[4 * self._n:])

    def _CalcAge(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._Ages(context))
