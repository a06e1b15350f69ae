"""OpenCvCamera: ``camera.rgb_image`` from a real camera (or a video file) through OpenCV.

A background thread reads frames as fast as the capture gives them; the periodic update copies
the latest one, resized to the scenario's camera size and converted to RGB, into the Context,
so a slow or stalled camera never blocks the control loop. A video file loops (dry runs).
"""

from __future__ import annotations

import threading

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

from mirage_drake.core.errors import HardwareError
from mirage_drake.core.realtime import DropRealtimePriority

__all__ = ["OpenCvCamera"]


class OpenCvCamera(LeafSystem):
    """Ports: output ``rgb_image`` (ImageRgb8U, width x height), black until a frame comes."""

    def __init__(self, source: str, *, width: int, height: int, period: float = 1 / 30):
        """``source``: a device index ("0"), a video file or a stream URL (cv2.VideoCapture)."""
        super().__init__()
        self._width, self._height = int(width), int(height)
        self._capture = cv2.VideoCapture(int(source) if source.isdigit() else source)
        if not self._capture.isOpened():
            raise HardwareError(f"OpenCV could not open the camera {source!r}: check the device "
                                "index or path (ls /dev/video*), or leave hardware.camera empty.")
        self._source = source
        self._lock = threading.Lock()
        self._latest: np.ndarray | None = None
        self._frames = 0
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._Read, daemon=True, name="opencv-camera")
        self._thread.start()
        self._image = self.DeclareAbstractState(AbstractValue.Make(self._Blank()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "rgb_image", lambda: AbstractValue.Make(self._Blank()),
            lambda c, o: o.set_value(c.get_abstract_state(self._image).get_value()),
            prerequisites_of_calc={self.abstract_state_ticket(self._image)})

    @property
    def frames_read(self) -> int:
        return self._frames

    def Close(self) -> None:
        self._closing.set()
        self._thread.join(timeout=2.0)
        self._capture.release()

    def _Blank(self) -> ImageRgb8U:
        return ImageRgb8U(self._width, self._height)

    def _Read(self) -> None:
        DropRealtimePriority()  # Started from a real-time loop: not its rival.
        while not self._closing.is_set():
            ok, frame = self._capture.read()
            if not ok:  # End of a file: start again; a dead device: try again shortly.
                self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                self._closing.wait(0.05)
                continue
            rgb = cv2.cvtColor(cv2.resize(frame, (self._width, self._height),
                                          interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
            with self._lock:
                self._latest = rgb
                self._frames += 1

    def _Update(self, context, state) -> None:
        with self._lock:
            latest = self._latest
        if latest is None:
            return
        image = self._Blank()
        image.mutable_data[:, :, :] = latest
        state.get_mutable_abstract_state(self._image).set_value(image)
