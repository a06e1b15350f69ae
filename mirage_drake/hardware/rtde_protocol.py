"""The UR RTDE wire protocol: packet framing, command codes and the field type tables.

Facts from Universal Robots' RTDE guide and its reference client (``rtde/rtde.py``,
``rtde/serialize.py``); see ``shared/UR_PROTOCOLS.md``. Everything is big-endian. A packet is
``uint16 size`` (the whole packet, this 3-byte header included), ``uint8 type``, then the payload.

The field table maps each RTDE variable name to the type the controller assigns it; the ur-rtde
client decodes data packages with its own fixed table, so these types (hence sizes) must match
the official ones exactly.
"""

from __future__ import annotations

import re
import struct

__all__ = [
    "HEADER",
    "INPUT_FIELDS",
    "OUTPUT_FIELDS",
    "TYPE_FORMATS",
    "Command",
    "input_type",
    "output_type",
    "pack_packet",
    "recipe_format",
]

HEADER = struct.Struct(">HB")


class Command:
    """RTDE packet type codes (the ASCII letters of the protocol)."""

    REQUEST_PROTOCOL_VERSION = 86  # 'V'
    GET_URCONTROL_VERSION = 118  # 'v'
    TEXT_MESSAGE = 77  # 'M'
    DATA_PACKAGE = 85  # 'U'
    CONTROL_PACKAGE_SETUP_OUTPUTS = 79  # 'O'
    CONTROL_PACKAGE_SETUP_INPUTS = 73  # 'I'
    CONTROL_PACKAGE_START = 83  # 'S'
    CONTROL_PACKAGE_PAUSE = 80  # 'P'


# struct format (without byte order) of each RTDE type.
TYPE_FORMATS: dict[str, str] = {
    "BOOL": "?",
    "UINT8": "B",
    "UINT32": "I",
    "UINT64": "Q",
    "INT32": "i",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}

# Controller -> client fields (UR RTDE guide, "Robot controller outputs").
OUTPUT_FIELDS: dict[str, str] = {
    "timestamp": "DOUBLE",
    "target_q": "VECTOR6D",
    "target_qd": "VECTOR6D",
    "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D",
    "target_moment": "VECTOR6D",
    "actual_q": "VECTOR6D",
    "actual_qd": "VECTOR6D",
    "actual_current": "VECTOR6D",
    "actual_current_window": "VECTOR6D",
    "joint_control_output": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D",
    "actual_TCP_speed": "VECTOR6D",
    "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D",
    "target_TCP_speed": "VECTOR6D",
    "actual_digital_input_bits": "UINT64",
    "joint_temperatures": "VECTOR6D",
    "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32",
    "safety_mode": "INT32",
    "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D",
    "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE",
    "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE",
    "actual_joint_voltage": "VECTOR6D",
    "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32",
    "elbow_position": "VECTOR3D",
    "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE",
    "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE",
    "io_current": "DOUBLE",
    "euromap67_input_bits": "UINT32",
    "euromap67_output_bits": "UINT32",
    "euromap67_24V_voltage": "DOUBLE",
    "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32",
    "tool_analog_input_types": "UINT32",
    "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE",
    "tool_output_voltage": "INT32",
    "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE",
    "tcp_force_scalar": "DOUBLE",
    "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    "tool_output_mode": "UINT8",
    "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8",
    "payload": "DOUBLE",
    "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D",
    "script_control_line": "UINT32",
    "ft_raw_wrench": "VECTOR6D",
    "joint_position_deviation_ratio": "DOUBLE",
    "collision_detection_ratio": "DOUBLE",
    "time_scale_source": "UINT32",
    "actual_current_as_torque": "VECTOR6D",
}

# Client -> controller fields (UR RTDE guide, "Robot controller inputs").
INPUT_FIELDS: dict[str, str] = {
    "speed_slider_mask": "UINT32",
    "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8",
    "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8",
    "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8",
    "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE",
    "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": "VECTOR6D",
}

# Register families: (regex, type, highest index). Bit registers 64-127 are single BOOLs;
# int and double registers are numbered 0-47 (24-47 are the "upper range" for external clients).
_REGISTER_PATTERNS = [
    (re.compile(r"(output|input)_bit_register_(\d+)"), "BOOL", 64, 127),
    (re.compile(r"(output|input)_int_register_(\d+)"), "INT32", 0, 47),
    (re.compile(r"(output|input)_double_register_(\d+)"), "DOUBLE", 0, 47),
]


def _register_type(name: str, direction: str) -> str | None:
    for pattern, type_name, low, high in _REGISTER_PATTERNS:
        match = pattern.fullmatch(name)
        if match and match.group(1) == direction and low <= int(match.group(2)) <= high:
            return type_name
    return None


def output_type(name: str) -> str | None:
    """Returns the RTDE type of an output (readable) field, or None when it does not exist.

    Input registers and input fields can also be read back as outputs.
    """
    if name in OUTPUT_FIELDS:
        return OUTPUT_FIELDS[name]
    if name in INPUT_FIELDS:
        return INPUT_FIELDS[name]
    return _register_type(name, "output") or _register_type(name, "input")


def input_type(name: str) -> str | None:
    """Returns the RTDE type of an input (writable) field, or None when it does not exist."""
    if name in INPUT_FIELDS:
        return INPUT_FIELDS[name]
    return _register_type(name, "input")


def recipe_format(types: list[str]) -> struct.Struct:
    """The struct of a data package payload: uint8 recipe id, then the fields in order."""
    return struct.Struct(">B" + "".join(TYPE_FORMATS[t] for t in types))


def pack_packet(command: int, payload: bytes = b"") -> bytes:
    """Frames a payload as one RTDE packet."""
    return HEADER.pack(HEADER.size + len(payload), command) + payload
