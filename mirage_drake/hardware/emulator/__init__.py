"""A UR e-Series controller emulator that the unmodified ur-rtde client can talk to (``mirage
emulate-ur``); ``emulator``'s docstring says what it serves and how it models the robot.

- ``emulator``: ``UrEmulator``, its state, faults and lifecycle; ``BusyPorts``,
  ``STANDARD_PORTS``.
- ``servers``: its sockets: listeners, connection threads, each port's serving loop.
- ``rtde``: one RTDE client session: recipes, inputs, data packages at the requested rate.
- ``dashboard``: the dashboard server's replies.
- ``script``: ur-rtde's control script modelled by its registers, and the 2 ms control loop.
- ``arm``: the arm model (servoJ, speedJ, braking) and the flange pose.
- ``gripper``: the Robotiq 2F-85 model, its URCap socket's replies, its Modbus RTU slave.
- ``constants``: the robot, safety and runtime modes, and the emulator's timing.
- ``process``: ``UrEmulatorProcess``, a ``UrEmulator`` in a child process.
"""

from mirage_drake.hardware.emulator.arm import JOINT_ACCELERATION_LIMIT
from mirage_drake.hardware.emulator.constants import ROBOT_MODE_NAMES, SAFETY_MODE_NAMES
from mirage_drake.hardware.emulator.emulator import STANDARD_PORTS, BusyPorts, UrEmulator
from mirage_drake.hardware.emulator.process import UrEmulatorProcess

__all__ = [
    "BusyPorts",
    "STANDARD_PORTS",
    "JOINT_ACCELERATION_LIMIT",
    "ROBOT_MODE_NAMES",
    "SAFETY_MODE_NAMES",
    "UrEmulator",
    "UrEmulatorProcess",
]
