"""The controller's codes (robot, safety and runtime modes, as RTDE and the dashboard report
them) and the emulator's timing."""

ROBOT_MODE_NAMES = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
SAFETY_MODE_NAMES = {
    1: "NORMAL",
    2: "REDUCED",
    3: "PROTECTIVE_STOP",
    4: "RECOVERY",
    5: "SAFEGUARD_STOP",
    6: "SYSTEM_EMERGENCY_STOP",
    7: "ROBOT_EMERGENCY_STOP",
    8: "VIOLATION",
    9: "FAULT",
}
# safety_status_bits: bit n is set while safety_mode is the mode listed for n.
_SAFETY_BIT_OF_MODE = {1: 0, 2: 1, 3: 2, 4: 3, 5: 4, 6: 5, 7: 6, 8: 8, 9: 9}
_EMERGENCY_STOPPED_BIT = 7

ROBOT_MODE_POWER_OFF = 3
ROBOT_MODE_IDLE = 5
ROBOT_MODE_RUNNING = 7
SAFETY_MODE_NORMAL = 1
SAFETY_MODE_PROTECTIVE_STOP = 3
SAFETY_MODE_ROBOT_EMERGENCY_STOP = 7
RUNTIME_STOPPED = 1
RUNTIME_PLAYING = 2
RUNTIME_PAUSED = 4
JOINT_MODE_RUNNING = 253

_CYCLE_S = 0.002  # The controller's 500 Hz cycle: control script and arm model step.
_MAX_RATE_HZ = 500.0
_POLL_S = 0.1  # How often idle threads look at the stop flag.
_MAX_PACKET_PAYLOAD = 4096  # Larger packets are a protocol error: the connection is dropped.
