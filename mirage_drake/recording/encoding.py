"""The messages of a session log as JSON-ready dicts, and back. ``encode_*`` turns an
OperatorInput, a RigidTransform (``foxglove.Pose``), a vector, object positions or an RGB image
(``foxglove.CompressedImage``, PNG) into the dict that ``RecordingWriter.write``
(``recording/mcap.py``) takes, in the layout of its schema in ``recording/schemas.py``;
``decode_*`` turns a message of ``Recording.messages`` back into the value. JSON has no NaN or
infinity: the writer writes non-finite numbers as ``null`` and the decoders here turn them back
into NaN. OpenCV is imported only inside the image encoder and decoder.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform

from mirage_drake.core.errors import RecordingError
from mirage_drake.core.operator_input import OperatorInput


def _floats(values) -> list:
    """A flat or nested list of Python floats (NaN stays NaN: the writer turns it into null)."""
    return np.asarray(values, dtype=float).tolist()


def _array(values) -> np.ndarray:
    """The inverse of ``_floats``: a float array, null -> NaN."""
    return np.array(values, dtype=float)


def _Nanoseconds(time_s: float) -> int:
    if not math.isfinite(time_s) or time_s < 0:
        raise RecordingError(
            f"A message time must be a finite, non-negative simulation time "
            f"in seconds; got {time_s}."
        )
    return int(round(time_s * 1e9))


_OPERATOR_FIELDS = tuple(
    (f.name, type(getattr(OperatorInput(), f.name))) for f in fields(OperatorInput)
)


def encode_operator_input(message: OperatorInput) -> dict:
    """An OperatorInput as a JSON-ready dict: the dataclass's field names, lists and bools."""
    encoded = {}
    for name, kind in _OPERATOR_FIELDS:
        value = getattr(message, name)
        if kind is bool:
            encoded[name] = bool(value)
        elif kind is float:
            encoded[name] = float(value)
        else:
            encoded[name] = _floats(value)
    return encoded


def decode_operator_input(message: Mapping[str, Any]) -> OperatorInput:
    """The OperatorInput of ``encode_operator_input``'s dict (missing fields get defaults)."""
    values = {}
    for name, kind in _OPERATOR_FIELDS:
        if name not in message:
            continue
        value = message[name]
        if kind is bool:
            values[name] = bool(value)
        elif kind is float:
            values[name] = math.nan if value is None else float(value)
        else:
            values[name] = _array(value)
    return OperatorInput(**values)


def encode_pose(X: RigidTransform) -> dict:
    """A RigidTransform as a ``foxglove.Pose`` dict (position in m, unit quaternion)."""
    p = X.translation()
    q = X.rotation().ToQuaternion()
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(q.x()), "y": float(q.y()), "z": float(q.z()), "w": float(q.w())},
    }


def decode_pose(message: Mapping[str, Any]) -> RigidTransform:
    """The RigidTransform of a ``foxglove.Pose`` dict (the quaternion is normalized)."""
    p, q = message["position"], message["orientation"]
    quaternion = np.array([q["w"], q["x"], q["y"], q["z"]], dtype=float)
    quaternion /= np.linalg.norm(quaternion)
    return RigidTransform(Quaternion(quaternion), [p["x"], p["y"], p["z"]])


def encode_vector(values) -> dict:
    """A vector channel's message: ``{"data": [...]}``."""
    return {"data": _floats(np.ravel(values))}


def decode_vector(message: Mapping[str, Any]) -> np.ndarray:
    """The float array of ``encode_vector``'s dict."""
    return _array(message["data"])


def encode_object_positions(positions) -> dict:
    """An (n, 3) array of object positions (m) as ``{"positions": [[x, y, z], ...]}``."""
    return {"positions": _floats(np.reshape(positions, (-1, 3)))}


def decode_object_positions(message: Mapping[str, Any]) -> np.ndarray:
    """The (n, 3) array of ``encode_object_positions``'s dict (n may be 0)."""
    return np.reshape(_array(message["positions"]), (-1, 3))


def encode_compressed_image(image, time_s: float, frame_id: str = "camera") -> dict:
    """An RGB image as a ``foxglove.CompressedImage`` dict (PNG, lossless).

    Args:
        image: (H, W, 3) uint8 RGB, or (H, W, 4) RGBA (alpha is dropped), or a Drake image
            (its ``data``).
        time_s: The image's time stamp (s, simulation time).
        frame_id: The camera frame's name.
    """
    import cv2  # Lazy: only the image encoders need OpenCV (`mirage --help` reads this module).

    pixels = np.asarray(
        image.data if hasattr(image, "data") and not isinstance(image, np.ndarray) else image
    )
    if pixels.ndim != 3 or pixels.shape[2] not in (3, 4) or pixels.dtype != np.uint8:
        raise RecordingError(
            f"An image to record must be (H, W, 3) or (H, W, 4) uint8; got "
            f"shape {pixels.shape}, dtype {pixels.dtype}."
        )
    ok, png = cv2.imencode(
        ".png", cv2.cvtColor(np.ascontiguousarray(pixels[:, :, :3]), cv2.COLOR_RGB2BGR)
    )
    if not ok:
        raise RecordingError("OpenCV could not encode the image as PNG.")
    nanoseconds = _Nanoseconds(time_s)
    return {
        "timestamp": {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000},
        "frame_id": frame_id,
        "format": "png",
        "data": base64.b64encode(png.tobytes()).decode("ascii"),
    }


def decode_compressed_image(message: Mapping[str, Any]) -> np.ndarray:
    """The (H, W, 3) uint8 RGB array of a ``foxglove.CompressedImage`` dict (PNG or JPEG)."""
    import cv2  # Lazy: as above, only for images.

    data = np.frombuffer(base64.b64decode(message["data"]), dtype=np.uint8)
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(
            f"The recorded image ({message.get('format')!r}) could not be decoded."
        )
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
