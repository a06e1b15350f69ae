"""The headset protocol: msgpack maps over a WebSocket (docs/headset_protocol.md).

Every message is one binary WebSocket frame holding one msgpack map with ``v`` (the protocol
version, an int, = ``PROTOCOL_VERSION``) and ``type``. Client to server: ``hello``, ``input``.
Server to client: ``welcome``, ``refused``, ``state``, ``revoked``. Units are SI (m, s, rad);
poses and gaze are in the headset frame {H} as Unity gives it (left-handed, y up), quaternions
(w, x, y, z).

``decode_message`` checks everything a message may carry (types, sizes, finiteness, ranges) and
raises ``ProtocolError`` for anything else; ``safe_decode`` never raises. A decoded ``input``
message therefore always gives a finite ``OperatorInput`` (``input_to_operator_input``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import msgpack
import numpy as np

from mirage_drake.core.errors import NetworkError
from mirage_drake.core.operator_input import OperatorInput

PROTOCOL_VERSION = 1  # The major version; a peer with another one is refused.
DEFAULT_MAX_MESSAGE_BYTES = 4096  # Largest message the server accepts (an input is ~400 B).
MAX_SEQ = 2**64 - 1  # seq is a uint64.
MAX_ABS_COORDINATE_M = 1000.0  # Positions beyond 1 km are not a person's hand.
MIN_UNIT_NORM = 1e-3  # Quaternions and directions shorter than this have no direction.
MAX_UNIT_NORM = 1e3
MAX_STRING_CHARS = 256  # Token, client name, reason, prompt.

CLIENT_TYPES = ("hello", "input")
SERVER_TYPES = ("welcome", "refused", "state", "revoked")
ROLES = ("control",)

VECTOR_FIELDS = {  # input field -> length; all finite numbers.
    "controller_position": 3,
    "controller_orientation": 4,
    "head_position": 3,
    "head_orientation": 4,
    "gaze_left_origin": 3,
    "gaze_left_direction": 3,
    "gaze_right_origin": 3,
    "gaze_right_direction": 3,
}
POSITION_FIELDS = ("controller_position", "head_position", "gaze_left_origin",
                   "gaze_right_origin")
UNIT_FIELDS = ("controller_orientation", "head_orientation", "gaze_left_direction",
               "gaze_right_direction")
BOOL_FIELDS = ("grip", "button_a", "tracking_valid")


class ProtocolError(NetworkError, ValueError):
    """A message that is not a valid protocol message; ``reason`` says what was wrong.

    ``kind`` classifies it for the drop counters: "malformed", "oversized", "version",
    "invalid" (well formed but a value out of range or not finite).
    """

    def __init__(self, reason: str, kind: str = "malformed"):
        super().__init__(reason)
        self.reason = reason
        self.kind = kind


# --- Encoding -----------------------------------------------------------------------------


def encode_message(message: Mapping[str, Any]) -> bytes:
    """One message as msgpack bytes; ``v`` is added when missing."""
    return msgpack.packb({"v": PROTOCOL_VERSION, **message}, use_bin_type=True)


def hello_message(token: str, client: str = "mirage_drake", role: str = "control") -> dict:
    """Client -> server, first message: the shared token, a client name, the role."""
    return {"v": PROTOCOL_VERSION, "type": "hello", "token": token, "client": client,
            "role": role}


def welcome_message(**limits: Any) -> dict:
    """Server -> client: the hello was accepted; carries the server's limits."""
    return {"v": PROTOCOL_VERSION, "type": "welcome", **limits}


def refused_message(reason: str) -> dict:
    """Server -> client: the hello was refused (the server then closes the connection)."""
    return {"v": PROTOCOL_VERSION, "type": "refused", "reason": str(reason)}


def revoked_message(reason: str, control_lease_s: float | None = None) -> dict:
    """Server -> client: the client lost control (e.g. its lease expired); the server then
    closes the connection. ``control_lease_s`` is the lease (s) when that was the cause."""
    message = {"v": PROTOCOL_VERSION, "type": "revoked", "reason": str(reason)}
    if control_lease_s is not None:
        message["control_lease_s"] = float(control_lease_s)
    return message


def input_message(seq: int, frame: OperatorInput, t: float | None = None) -> dict:
    """Client -> server: one headset frame, ``t`` on the client's clock (s)."""
    message = {"v": PROTOCOL_VERSION, "type": "input", "seq": int(seq),
               "t": float(frame.time if t is None else t)}
    for name in VECTOR_FIELDS:
        message[name] = [float(x) for x in np.asarray(getattr(frame, name), dtype=float)]
    for name in BOOL_FIELDS:
        message[name] = bool(getattr(frame, name))
    return message


def state_message(t: float, joint_positions: Sequence[float] | None = None,
                  gripper_opening: float | None = None, supervised: float | None = None,
                  prompt: str = "", last_seq: int | None = None) -> dict:
    """Server -> client: what the headset draws, and ``last_seq``, the seq of the newest valid
    input from this client (its acknowledgement). Fields whose value is None are left out."""
    message: dict = {"v": PROTOCOL_VERSION, "type": "state", "t": float(t), "prompt": prompt}
    if last_seq is not None:
        message["last_seq"] = int(last_seq)
    if joint_positions is not None:
        message["joint_positions"] = [float(x) for x in joint_positions]
    if gripper_opening is not None:
        message["gripper_opening"] = float(gripper_opening)
    if supervised is not None:
        message["supervised"] = int(round(float(supervised)))
    return message


# --- Decoding -----------------------------------------------------------------------------


def decode_message(data: bytes, max_bytes: int | None = DEFAULT_MAX_MESSAGE_BYTES,
                   allowed_types: Sequence[str] = CLIENT_TYPES + SERVER_TYPES) -> dict:
    """A received message, checked; raises ProtocolError for anything not valid.

    The returned dict holds plain Python values: ``input`` vectors as lists of floats, ``seq``
    as an int. Unknown keys are dropped (room for minor additions).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(f"expected a binary frame, got {type(data).__name__}")
    if max_bytes is not None and len(data) > max_bytes:
        raise ProtocolError(f"message of {len(data)} B exceeds {max_bytes} B", "oversized")
    try:
        message = msgpack.unpackb(
            bytes(data), raw=False, strict_map_key=False, use_list=True,
            max_str_len=len(data), max_bin_len=len(data),
            max_array_len=len(data), max_map_len=len(data), max_ext_len=len(data))
    except Exception as e:  # msgpack raises many types (ExtraData, ValueError, ...).
        raise ProtocolError(f"not msgpack: {type(e).__name__}") from None
    if not isinstance(message, dict):
        raise ProtocolError(f"expected a map, got {type(message).__name__}")
    version = message.get("v")
    if not _is_int(version):
        raise ProtocolError("missing or non-integer protocol version 'v'", "version")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"protocol version {version} is not supported; this side speaks {PROTOCOL_VERSION}",
            "version")
    kind = message.get("type")
    if kind not in allowed_types:
        raise ProtocolError(f"unknown or unexpected message type {_short(kind)}")
    return _DECODERS[kind](message)


def safe_decode(data: Any, max_bytes: int | None = DEFAULT_MAX_MESSAGE_BYTES,
                allowed_types: Sequence[str] = CLIENT_TYPES + SERVER_TYPES
                ) -> tuple[dict | None, ProtocolError | None]:
    """``(message, None)`` or ``(None, error)``; never raises."""
    try:
        return decode_message(data, max_bytes, allowed_types), None
    except ProtocolError as e:
        return None, e
    except Exception as e:  # A decoder bug must not take the server down.
        return None, ProtocolError(f"undecodable message: {type(e).__name__}")


def input_to_operator_input(message: Mapping[str, Any], time: float | None = None
                            ) -> OperatorInput:
    """The OperatorInput of a decoded ``input`` message, stamped ``time`` (default: its t)."""
    values = {name: np.array(message[name], dtype=float) for name in VECTOR_FIELDS}
    values.update({name: bool(message[name]) for name in BOOL_FIELDS})
    return OperatorInput(time=float(message["t"] if time is None else time), **values)


def _decode_hello(message: dict) -> dict:
    role = message.get("role", "control")
    if role not in ROLES:
        raise ProtocolError(f"unknown role {_short(role)}; roles: {', '.join(ROLES)}")
    return {"v": PROTOCOL_VERSION, "type": "hello", "token": _string(message, "token"),
            "client": _string(message, "client", default="unnamed"), "role": role}


def _decode_welcome(message: dict) -> dict:
    decoded = {"v": PROTOCOL_VERSION, "type": "welcome"}
    for key in ("max_rate_hz", "max_message_bytes", "stale_after_s", "state_rate_hz",
                "control_lease_s", "keepalive_interval_s", "keepalive_timeout_s"):
        if key in message:
            decoded[key] = _finite(message, key)
    return decoded


def _decode_refused(message: dict) -> dict:
    return {"v": PROTOCOL_VERSION, "type": "refused",
            "reason": _string(message, "reason", default="no reason given")}


def _decode_revoked(message: dict) -> dict:
    decoded = {"v": PROTOCOL_VERSION, "type": "revoked",
               "reason": _string(message, "reason", default="no reason given")}
    if "control_lease_s" in message:
        decoded["control_lease_s"] = _finite(message, "control_lease_s")
    return decoded


def _decode_input(message: dict) -> dict:
    seq = message.get("seq")
    if not _is_int(seq) or not 0 <= seq <= MAX_SEQ:
        raise ProtocolError(f"seq must be a uint64, got {_short(seq)}")
    decoded: dict = {"v": PROTOCOL_VERSION, "type": "input", "seq": int(seq),
                     "t": _finite(message, "t")}
    for name, size in VECTOR_FIELDS.items():
        decoded[name] = _vector(message, name, size)
    for name in BOOL_FIELDS:
        value = message.get(name)
        if not isinstance(value, bool):
            raise ProtocolError(f"{name} must be a bool, got {_short(value)}")
        decoded[name] = value
    for name in POSITION_FIELDS:
        if max(abs(x) for x in decoded[name]) > MAX_ABS_COORDINATE_M:
            raise ProtocolError(f"{name} is beyond {MAX_ABS_COORDINATE_M} m", "invalid")
    for name in UNIT_FIELDS:
        norm = math.sqrt(sum(x * x for x in decoded[name]))
        if not MIN_UNIT_NORM <= norm <= MAX_UNIT_NORM:
            raise ProtocolError(f"{name} has norm {norm:.3g}, not a unit vector", "invalid")
    return decoded


def _decode_state(message: dict) -> dict:
    decoded: dict = {"v": PROTOCOL_VERSION, "type": "state", "t": _finite(message, "t"),
                     "prompt": _string(message, "prompt", default="")}
    if "joint_positions" in message:
        decoded["joint_positions"] = _vector(message, "joint_positions", 6)
    if "gripper_opening" in message:
        decoded["gripper_opening"] = _finite(message, "gripper_opening")
    if "supervised" in message:
        if not _is_int(message["supervised"]):
            raise ProtocolError("supervised must be an int")
        decoded["supervised"] = int(message["supervised"])
    if "last_seq" in message:
        if not _is_int(message["last_seq"]) or not 0 <= message["last_seq"] <= MAX_SEQ:
            raise ProtocolError("last_seq must be a uint64")
        decoded["last_seq"] = int(message["last_seq"])
    return decoded


_DECODERS = {"hello": _decode_hello, "welcome": _decode_welcome, "refused": _decode_refused,
             "revoked": _decode_revoked, "input": _decode_input, "state": _decode_state}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite(message: dict, key: str) -> float:
    value = message.get(key)
    if not _is_number(value):
        raise ProtocolError(f"{key} must be a number, got {_short(value)}")
    try:
        result = float(value)
    except OverflowError:  # A huge msgpack int.
        raise ProtocolError(f"{key} is out of range", "invalid") from None
    if not math.isfinite(result):
        raise ProtocolError(f"{key} is not finite", "invalid")
    return result


def _vector(message: dict, key: str, size: int) -> list[float]:
    value = message.get(key)
    if not isinstance(value, list) or len(value) != size:
        raise ProtocolError(f"{key} must be a list of {size} numbers")
    items = {i: x for i, x in enumerate(value)}
    return [_finite(items, i) for i in range(size)]


def _string(message: dict, key: str, default: str | None = None) -> str:
    value = message.get(key, default)
    if not isinstance(value, str):
        raise ProtocolError(f"{key} must be a string")
    if len(value) > MAX_STRING_CHARS:
        raise ProtocolError(f"{key} is longer than {MAX_STRING_CHARS} characters")
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
