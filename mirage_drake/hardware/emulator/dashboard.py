"""The emulated dashboard server's replies (port 29999), with the state changes they make."""

from __future__ import annotations

from mirage_drake.hardware.emulator.constants import (
    ROBOT_MODE_IDLE,
    ROBOT_MODE_NAMES,
    ROBOT_MODE_POWER_OFF,
    ROBOT_MODE_RUNNING,
    RUNTIME_PAUSED,
    RUNTIME_PLAYING,
    SAFETY_MODE_NAMES,
    SAFETY_MODE_NORMAL,
)

_UNLOCK_TOO_EARLY = ("Cannot unlock protective stop until 5s after occurrence. "
                     "Always inspect cause of protective stop before unlocking")


def _dashboard_reply(emulator, line: str) -> tuple[str, bool]:
    """The dashboard server's answer to one command line, and whether to hang up after it."""
    command = line.strip()
    lower = command.lower()
    e = emulator
    with e._lock:
        e._dashboard_log.append(command)
        program = e._loaded_program
        if lower == "robotmode":
            return f"Robotmode: {ROBOT_MODE_NAMES.get(e._robot_mode, 'NO_CONTROLLER')}", False
        if lower == "safetystatus":
            return f"Safetystatus: {SAFETY_MODE_NAMES.get(e._safety_mode, 'NORMAL')}", False
        if lower == "safetymode":
            return f"Safetymode: {SAFETY_MODE_NAMES.get(e._safety_mode, 'NORMAL')}", False
        if lower == "programstate":
            state = {RUNTIME_PLAYING: "PLAYING", RUNTIME_PAUSED: "PAUSED"}.get(
                e._runtime_state, "STOPPED")
            return f"{state} {program or '<unnamed>'}", False
        if lower == "running":
            return f"Program running: {str(e._runtime_state == RUNTIME_PLAYING).lower()}", False
        if lower == "polyscopeversion":
            major, minor, bugfix, build = e.controller_version
            return f"URSoftware {major}.{minor}.{bugfix}.{build} (Mar 22 2022)", False
        if lower == "version":
            return "Version: {}.{}.{}.{}".format(*e.controller_version), False
        if lower == "get serial number":
            return e.serial_number, False
        if lower == "get robot model":
            return "UR5", False
        if lower == "is in remote control":
            return "true", False
        if lower == "power on":
            if e._robot_mode < ROBOT_MODE_IDLE and not e._emergency_stopped:
                e._robot_mode = ROBOT_MODE_IDLE
            return "Powering on", False
        if lower == "power off":
            e._arm.halt()
            e._stop_program_locked("program stopped by power off")
            e._robot_mode = ROBOT_MODE_POWER_OFF
            return "Powering off", False
        if lower == "brake release":
            if e._robot_mode >= ROBOT_MODE_IDLE:
                e._robot_mode = ROBOT_MODE_RUNNING
            return "Brake releasing", False
        if lower == "unlock protective stop":
            if not e._unlock_protective_stop_locked():
                return _UNLOCK_TOO_EARLY, False
            return "Protective stop releasing", False
        if lower == "close safety popup":
            return "closing safety popup", False
        if lower.startswith("popup "):
            return "showing popup", False
        if lower == "close popup":
            return "closing popup", False
        if lower == "restart safety":
            if not e._emergency_stopped:
                e._safety_mode = SAFETY_MODE_NORMAL
                e._robot_mode = ROBOT_MODE_POWER_OFF
            return "Restarting safety", False
        if lower == "play":
            if program is None or e._robot_mode != ROBOT_MODE_RUNNING:
                return "Failed to execute: play", False
            e._runtime_state = RUNTIME_PLAYING  # A loaded .urp "plays"; nothing is modelled.
            e._control_script = False
            return "Starting program", False
        if lower == "stop":
            e._stop_program_locked("program stopped by the dashboard")
            return "Stopped", False
        if lower == "pause":
            if e._runtime_state != RUNTIME_PLAYING:
                return "Failed to execute: pause", False
            e._runtime_state = RUNTIME_PAUSED
            return "Pausing program", False
        if lower.startswith("load "):
            e._stop_program_locked(None)
            e._loaded_program = command[5:].strip()
            return f"Loading program: {e._loaded_program}", False
        if lower == "get loaded program":
            return (f"Loaded program: {program}" if program else "No program loaded"), False
        if lower == "isprogramsaved":
            return f"true {program or '<unnamed>'}", False
        if lower == "quit":
            return "Disconnected", True
        return f"could not understand: '{command}'", False
