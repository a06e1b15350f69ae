"""The JSON Schemas of a session log's channels (MCAP schemas of encoding ``jsonschema``).
Foxglove's own types (``foxglove.Vector3``, ``foxglove.Quaternion``, ``foxglove.Pose``,
``foxglove.CompressedImage``) use the field layout Foxglove documents, so its panels show them;
the project's own messages (``mirage.OperatorInput``, ``mirage.ObjectPositions``,
``mirage.Vector`` and the named vectors of ``vector_schema``) carry their units in their
descriptions. ``RecordingWriter.write`` (``recording/mcap.py``) takes one as a topic's schema;
the encoders whose dicts follow them are in ``recording/encoding.py``.
"""

from __future__ import annotations


def _number(description: str) -> dict:
    return {"type": "number", "description": description}


def _numbers(description: str, size: int | None = None) -> dict:
    schema: dict = {"type": "array", "items": {"type": "number"}, "description": description}
    if size is not None:
        schema["minItems"] = schema["maxItems"] = size
    return schema


VECTOR3_SCHEMA = {
    "title": "foxglove.Vector3",
    "description": "A vector in 3D space that represents a direction only",
    "type": "object",
    "properties": {
        "x": _number("x coordinate length"),
        "y": _number("y coordinate length"),
        "z": _number("z coordinate length"),
    },
}

QUATERNION_SCHEMA = {
    "title": "foxglove.Quaternion",
    "description": "A [quaternion](https://eater.net/quaternions) representing a rotation in 3D "
    "space",
    "type": "object",
    "properties": {
        "x": _number("x value"),
        "y": _number("y value"),
        "z": _number("z value"),
        "w": _number("w value"),
    },
}

POSE_SCHEMA = {
    "title": "foxglove.Pose",
    "description": "A position and orientation for an object or reference frame in 3D space",
    "$comment": "Field layout of https://github.com/foxglove/schemas (JSON Schema)",
    "type": "object",
    "properties": {
        "position": {**VECTOR3_SCHEMA, "description": "Point denoting position in 3D space"},
        "orientation": {
            **QUATERNION_SCHEMA,
            "description": "Quaternion denoting orientation in 3D space",
        },
    },
}

COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "$comment": "Field layout of https://github.com/foxglove/schemas (JSON Schema)",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of image",
        },
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for the image. The origin of the frame is the "
            "optical center of the camera. +x points to the right in the image, +y points "
            "down, and +z points into the plane of the image.",
        },
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed image data",
        },
        "format": {
            "type": "string",
            "description": "Image format\n\nSupported values: image media types "
            "supported by Chrome, such as `webp`, `jpeg`, `png`",
        },
    },
}

OPERATOR_INPUT_SCHEMA = {
    "title": "mirage.OperatorInput",
    "description": "One frame of operator input (mirage_drake.core.operator_input.OperatorInput). "
    "Headset frame {H} as Unity gives it: left-handed, y up, metres; quaternions in "
    "(w, x, y, z) order. Non-finite numbers are null.",
    "type": "object",
    "properties": {
        "time": _number("Time stamp of the frame (s)"),
        "controller_position": _numbers("Right controller position (m)", 3),
        "controller_orientation": _numbers("Right controller orientation (w, x, y, z)", 4),
        "grip": {"type": "boolean", "description": "Grip held = clutch engaged"},
        "button_a": {"type": "boolean", "description": "A button pressed = grasp request"},
        "head_position": _numbers("Headset position (m)", 3),
        "head_orientation": _numbers("Headset orientation (w, x, y, z)", 4),
        "gaze_left_origin": _numbers("Left eye position (m)", 3),
        "gaze_left_direction": _numbers("Left gaze direction (unit vector)", 3),
        "gaze_right_origin": _numbers("Right eye position (m)", 3),
        "gaze_right_direction": _numbers("Right gaze direction (unit vector)", 3),
        "tracking_valid": {
            "type": "boolean",
            "description": "False when the headset lost tracking",
        },
    },
}

OBJECT_POSITIONS_SCHEMA = {
    "title": "mirage.ObjectPositions",
    "description": "Object (cube) positions in the robot base frame {R} (m), one [x, y, z] row "
    "per object",
    "type": "object",
    "properties": {
        "positions": {"type": "array", "items": _numbers("[x, y, z] (m)", 3)},
    },
}


def vector_schema(title: str = "mirage.Vector", description: str = "A vector") -> dict:
    """The schema of ``{"data": [...]}``, the message of a vector channel.

    Args:
        title: The schema's name (e.g. ``mirage.JointPositions``).
        description: What the numbers are, with their unit (e.g. "UR5e joint angles (rad)").
    """
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {"data": _numbers(description)},
    }


VECTOR_SCHEMA = vector_schema()
