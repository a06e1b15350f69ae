"""ur-rtde's control script, modelled by its registers (``emulator``'s docstring): the programs
that arrive on the script ports, the script's cycle and the controller's 2 ms loop, as
``_ControlScript``, a mixin of ``UrEmulator`` (it works on the emulator's state, under its lock).
"""

from __future__ import annotations

import re
import select
import socket
import time

from mirage_drake.hardware.emulator.arm import _PROGRAM_STOP_DECELERATION, _flange_pose
from mirage_drake.hardware.emulator.constants import (
    _CYCLE_S,
    _POLL_S,
    ROBOT_MODE_RUNNING,
    RUNTIME_PAUSED,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_MODE_NORMAL,
)

# Control-script command ids (ur-rtde's rtde_control.script).
CMD_SPEEDJ = 9
CMD_SERVOJ = 11
CMD_SPEED_STOP = 15
CMD_SERVO_STOP = 16
CMD_PROTECTIVE_STOP = 31
CMD_STOPL = 33
CMD_STOPJ = 34
CMD_SET_WATCHDOG = 35
CMD_STOP_SCRIPT = 255
# Ids the script treats as realtime: applied every cycle and answered "ready", not "done".
_REALTIME_COMMANDS = {6, 9, 10, 11, 24, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
_SCRIPT_READY = 1
_SCRIPT_DONE = 2
_PROGRAM = re.compile(r"^def\s+(\w+)\s*\(\s*\)\s*:.*?^end\b", re.MULTILINE | re.DOTALL)


class _ControlScript:
    """UrEmulator's control script: starting and stopping programs, one cycle of ur-rtde's
    script, the control loop, and the script ports."""

    def _start_program_locked(self, name: str) -> None:
        if (self._robot_mode != ROBOT_MODE_RUNNING or self._safety_mode != SAFETY_MODE_NORMAL
                or self._emergency_stopped):
            self._event(f"program {name} not started: robot not running or not in normal "
                        f"safety mode")
            return
        self._runtime_state = RUNTIME_PLAYING
        self._loaded_program = name
        self._control_script = name == "rtde_control"
        self._executing = False
        self._watchdog_period = None
        if self._control_script:
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        self._event(f"program {name} started")

    def _stop_program_locked(self, reason: str | None) -> None:
        was_playing = self._runtime_state in (RUNTIME_PLAYING, RUNTIME_PAUSED)
        self._runtime_state = RUNTIME_STOPPED
        self._control_script = False
        self._watchdog_period = None
        self._outputs["output_int_register_0"] = 0
        if self._arm.mode in ("servo", "speed"):
            self._arm.brake(_PROGRAM_STOP_DECELERATION)
        if was_playing and reason:
            self._event(reason)

    def _run_script_cycle_locked(self, now: float) -> None:
        """One cycle of ur-rtde's control script, by its register behaviour."""
        if self._watchdog_period is not None and (
                now - self._last_int0_write > self._watchdog_period):
            self._watchdog_expired += 1
            self._event("watchdog expired")
            self._event(f"input_int_register_0 unwritten for "
                        f"{(now - self._last_int0_write) * 1e3:.0f} ms")
            self._stop_program_locked("program stopped by the RTDE watchdog")
            return
        inputs = self._inputs
        cmd = int(inputs.get("input_int_register_0", 0))

        def double(i: int) -> float:
            return float(inputs.get(f"input_double_register_{i}", 0.0))

        if cmd in _REALTIME_COMMANDS:
            if cmd == CMD_SERVOJ:
                self._arm.servo([double(i) for i in range(6)], double(9), double(10))
            elif cmd == CMD_SPEEDJ:
                self._arm.speed([double(i) for i in range(6)], double(6))
            elif f"unsupported realtime command {cmd}" not in self._events:
                self._event(f"unsupported realtime command {cmd}")
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        elif cmd == 0:
            self._executing = False
            self._outputs["output_int_register_0"] = _SCRIPT_READY
        elif not self._executing:
            self._executing = True
            if cmd == CMD_STOP_SCRIPT:
                self._stop_program_locked("program stopped by stopScript")
                return
            if cmd == CMD_PROTECTIVE_STOP:
                self._protective_stop_locked()
                return
            if cmd in (CMD_SERVO_STOP, CMD_SPEED_STOP, CMD_STOPJ, CMD_STOPL):
                self._arm.brake(double(0))
            elif cmd == CMD_SET_WATCHDOG:
                frequency = double(0)
                self._watchdog_period = 1.0 / frequency if frequency > 0 else None
                self._last_int0_write = now
                self._event(f"watchdog set to {frequency:g} Hz")
            else:
                self._event(f"unsupported command {cmd} (answered done without effect)")
            self._outputs["output_int_register_0"] = _SCRIPT_DONE

    def _control_loop(self, label: str) -> None:
        """The controller's 2 ms cycle: the control script, then the arm and gripper models."""
        last = time.monotonic()
        next_cycle = last + _CYCLE_S
        while not self._stop_event.is_set():
            delay = next_cycle - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = time.monotonic()
            dt = min(now - last, 10 * _CYCLE_S)
            last = now
            next_cycle += _CYCLE_S
            if next_cycle < now:
                next_cycle = now + _CYCLE_S
            with self._lock:
                self._cycle_time = now - self._t0
                if self._control_script and self._runtime_state == RUNTIME_PLAYING:
                    self._run_script_cycle_locked(now)
                if self._safety_mode != SAFETY_MODE_NORMAL or self._robot_mode != 7:
                    self._arm.halt()
                if self._arm.step(dt):  # ~50 us: inside the lock, so q and pose always match.
                    self._tcp_pose = _flange_pose(self._arm.q)
                self._gripper.step(dt, now)

    def _serve_script(self, conn: socket.socket) -> None:
        with self._lock:
            chunks: list[str] = []
            self._scripts.append(chunks)
        pending = ""
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(65536)
            if not data:
                return
            text = data.decode("utf-8", "replace")
            pending = (pending + text)[-1_000_000:]
            with self._lock:
                chunks.append(text)
                end = 0
                for match in _PROGRAM.finditer(pending):
                    # A new program replaces the running one, as on the controller.
                    self._stop_program_locked(None)
                    self._start_program_locked(match.group(1))
                    end = match.end()
                pending = pending[end:]
