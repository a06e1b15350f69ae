"""UrRtdeDriver: streams joint targets to a UR controller with servoJ and reads its state.

The hardware station's arm. Every period (2 ms, the e-Series RTDE rate) an unrestricted update
reads the robot through ``RTDEReceiveInterface`` and, when it is safe, sends one servoJ target
through ``RTDEControlInterface``. Side effects live in that update; the outputs are pure
functions of the state it stores.

Safety at this boundary, whatever the diagram upstream does:
- Nothing is commanded before the first measured state, and the first target is that state.
- A target is sent only if it is finite; it is clipped to the joint limits and moves at most
  ``max_speed * period`` from the previous target (the step scaled as a whole), so the robot
  never gets a jump. A non-finite command is rejected (counted) and the last target held.
- ``hold`` = 1 (a stale operator stream) sends servoStop and keeps holding the measured state;
  when it clears, streaming resumes from the measured state.
- After a command that waits for the control script's "done" (setWatchdog, servoStop), nothing
  is sent for ``SCRIPT_SETTLE_S``: ur-rtde's next realtime command (servoJ, kickWatchdog)
  busy-waits until the script reports itself ready again, a wait that spins a core and, on a
  loaded machine, was seen to last until the watchdog stopped the program (the command the
  script answered "done" has fed the watchdog meanwhile).
- A protective or emergency stop (safety status bits), a program that stopped (the watchdog,
  a servoJ refused), a lost connection, or a measured state that stops changing: servoStop if
  possible, then ``fault``. Nothing is sent until ``Rearm()``; re-armed, the driver starts
  over from the measured state, never toward the target it had before the fault.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.errors import HardwareError
from mirage_drake.core.immutable import Immutable
from mirage_drake.hardware.rtde_process import RtdeProcessError
from mirage_drake.systems.position_servo import LimitStep

__all__ = ["UrDriverStatus", "UrRtdeDriver", "PROTECTIVE_STOP_BIT", "EMERGENCY_STOP_BITS",
           "SCRIPT_SETTLE_S"]

PROTECTIVE_STOP_BIT = 2  # safety_status_bits (UR RTDE guide).
EMERGENCY_STOP_BITS = (7, 8, 9)  # Emergency stopped, robot e-stop, system e-stop.
WAITING, STREAMING, HOLDING, FAULT = "waiting", "streaming", "holding", "fault"
# s: how long the control script takes to be ready again after a command it answered "done"
# (its 2 ms cycle sees ur-rtde's clear, then the next RTDE packet reports it: about 4 ms). Sent
# earlier, ur-rtde's servoJ spun in its wait: against the emulator on a loaded 2-core machine
# 2.9 ms at the median and up to 23 ms after 2 ms, 0.04 ms and up to 16 ms after 10 ms.
SCRIPT_SETTLE_S = 0.010


@dataclass(frozen=True)
class UrDriverStatus(Immutable):
    """What the driver knows and did; the ``ur5e.status`` output."""

    mode: str = WAITING  # waiting | streaming | holding | fault
    message: str = "waiting for the first measured state"
    q_measured: np.ndarray | None = None
    qd_measured: np.ndarray | None = None
    target: np.ndarray | None = None  # The last target sent (None: none yet).
    robot_timestamp: float = -1.0  # The controller's clock at the last measured state (s).
    fresh_at: float = -1.0  # Wall clock (monotonic) when the robot's clock last advanced.
    commands_sent: int = 0
    commands_rejected: int = 0
    faults: tuple[str, ...] = ()  # Every fault since start, in order.
    # Wall clock (monotonic) before which nothing is sent: the control script is settling after
    # a command it answered "done" (SCRIPT_SETTLE_S).
    quiet_until: float = -1.0

    @property
    def armed(self) -> bool:
        return self.mode in (STREAMING, HOLDING)


def _bit(bits: int, index: int) -> bool:
    return bool((int(bits) >> index) & 1)


def _StopCauseOf(bits: int) -> str | None:
    if any(_bit(bits, b) for b in EMERGENCY_STOP_BITS):
        return "emergency stop"
    if _bit(bits, PROTECTIVE_STOP_BIT):
        return "protective stop"
    return None


class UrRtdeDriver(LeafSystem):
    """The UR5e over RTDE (ur-rtde), with the ports of the simulated arm.

    Ports:
        input ``position`` (6, rad): the joint target (the station's ``ur5e.position``).
        input ``hold`` (1, optional): 1 stops the arm (servoStop) and holds it.
        output ``position_measured`` (6, rad), ``velocity_estimated`` (6, rad/s): the robot's.
        output ``commands_rejected`` (1): non-finite commands ignored.
        output ``halted`` (1): 1 unless streaming (waiting, holding or fault). The teleop
            diagram re-anchors its target on the measured pose meanwhile, so streaming never
            resumes toward a target set while the arm stood still.
        output ``status`` (UrDriverStatus).
    """

    def __init__(self, control, receive, *, period: float, lower: np.ndarray,
                 upper: np.ndarray, max_speed: np.ndarray, servo_lookahead_time: float,
                 servo_gain: float, max_state_age: float, watchdog_min_frequency: float,
                 clock=time.monotonic):
        """
        Args:
            control, receive: Connected ``rtde_control.RTDEControlInterface`` and
                ``rtde_receive.RTDEReceiveInterface``, or their proxies in ur-rtde's child
                process (``rtde_process.ChildControl``, ``ChildReceive``: their batched
                ``servo_j_checked`` and ``read_state`` make a tick two round trips), or
                objects with the same methods.
            period: The servo period (s): servoJ's ``time`` argument.
            lower, upper, max_speed: Joint limits (rad, rad/s) a target must respect.
            servo_lookahead_time: servoJ's lookahead (0.03-0.2 s): longer is smoother but lags.
            servo_gain: servoJ's proportional gain (100-2000): higher tracks closer but may
                oscillate.
            max_state_age: Wall seconds the robot's clock may stand still before the link
                counts as lost.
            watchdog_min_frequency: The control program stops if this system writes to the
                robot less often (Hz). Set when streaming starts (building the diagram between
                connecting and the first tick must not trip it).
            clock: The wall clock (seconds), replaceable for tests of staleness.
        """
        super().__init__()
        self._control, self._receive = control, receive
        self._period = float(period)
        self._lower, self._upper = np.asarray(lower, float), np.asarray(upper, float)
        self._max_step = np.asarray(max_speed, float) * self._period
        self._lookahead, self._gain = float(servo_lookahead_time), float(servo_gain)
        self._max_state_age = float(max_state_age)
        self._linked = True  # False once a lost link was closed here (Rearm reconnects).
        self._watchdog_min_frequency = float(watchdog_min_frequency)
        # Never quiet for more than half the watchdog's period (the program would stop).
        self._settle = min(SCRIPT_SETTLE_S, 0.5 / self._watchdog_min_frequency)
        self._clock = clock
        self.DeclareVectorInputPort("position", 6)
        self.DeclareVectorInputPort("hold", 1)
        # The state starts with a real measurement: the systems downstream anchor on it at
        # initialization, before this system's own first tick.
        try:
            first = replace(UrDriverStatus(), **self._Read(UrDriverStatus()))
        except _Fault as fault:
            raise HardwareError(
                f"Could not read the UR5e's state: {fault}. Check that the robot is powered, "
                "out of any stop, and in remote control.") from fault
        self._status = self.DeclareAbstractState(AbstractValue.Make(first))
        # At initialization only read: streaming (and the watchdog) starts at the first
        # periodic tick, after the initialization publishes (Meshcat's first one is slow).
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Refresh)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Tick)
        state = {self.abstract_state_ticket(self._status)}
        self.DeclareVectorOutputPort("position_measured", 6, self._CalcQ,
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("velocity_estimated", 6, self._CalcQd,
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort(
            "commands_rejected", 1,
            lambda c, o: o.SetAtIndex(0, self.GetStatus(c).commands_rejected),
            prerequisites_of_calc=state)
        self.DeclareVectorOutputPort(
            "halted", 1,
            lambda c, o: o.SetAtIndex(0, float(self.GetStatus(c).mode != STREAMING)),
            prerequisites_of_calc=state)
        self.DeclareAbstractOutputPort(
            "status", lambda: AbstractValue.Make(UrDriverStatus()),
            lambda c, o: o.set_value(self.GetStatus(c)), prerequisites_of_calc=state)

    def GetStatus(self, context) -> UrDriverStatus:
        return context.get_abstract_state(self._status).get_value()

    def Rearm(self, context) -> None:
        """Takes the arm out of ``fault`` once its cause is cleared (on the pendant, or
        the robot reachable again): reconnects, restarts the control program, and starts
        over from the measured state.

        Raises:
            HardwareError: the robot is still stopped or unreachable (the message says which).
        """
        status = self.GetStatus(context)
        try:
            # _Call: a dead ur-rtde child process counts as a link down (reconnect starts a
            # fresh one).
            if not self._linked or not _Call(self._receive.isConnected):
                self._receive.reconnect()
            # The receive side lags the controller by a few packets: give a stop just cleared
            # a moment to show.
            deadline = self._clock() + 0.5
            while (cause := self._StopCause()) is not None and self._clock() < deadline:
                time.sleep(0.01)
            if cause is not None:
                raise HardwareError(f"The robot is still in a {cause}: clear it on the teach "
                                    "pendant, then re-arm.")
            if not self._linked or not _Call(self._control.isConnected):
                self._control.reconnect()
            self._linked = True
            if not self._control.isProgramRunning():
                self._control.reuploadScript()
                # Commands fail until the robot reports the program running (a few packets).
                deadline = self._clock() + 2.0
                while not self._control.isProgramRunning() and self._clock() < deadline:
                    time.sleep(0.01)
                if not self._control.isProgramRunning():
                    raise HardwareError("The UR5e's control program did not start: check the "
                                        "pendant (remote control, no popup), then re-arm.")
        except RtdeProcessError as e:  # The next re-arm starts a fresh ur-rtde process.
            raise HardwareError(f"Could not re-arm the UR5e: {e}. Check that it is powered, "
                                "in remote control and reachable, then re-arm.") from e
        except HardwareError:
            raise
        except Exception as e:  # noqa: BLE001 - ur-rtde raises RuntimeError and more.
            raise HardwareError(f"Could not re-arm the UR5e: {e}. Check that it is powered, "
                                "in remote control and reachable, then re-arm.") from e
        rearmed = UrDriverStatus(
            faults=status.faults, commands_sent=status.commands_sent,
            commands_rejected=status.commands_rejected,
            message="re-armed: waiting for the first periodic tick")
        # A fresh measurement now, as at construction: the diagram re-anchors on
        # position_measured before this system's next tick, so it must never be unset (NaN).
        try:
            rearmed = replace(rearmed, **self._Read(rearmed))
        except _Fault as fault:
            raise HardwareError(f"Could not read the UR5e's state after re-arming: {fault}. "
                                "Check the pendant, then re-arm.") from fault
        context.get_mutable_abstract_state(self._status).set_value(rearmed)

    def Stop(self) -> None:
        """Stops the arm and the control program and closes the links (end of a session).
        Never raises; returns at once if ur-rtde's child process died."""
        if self._linked:
            self._linked = False
            for method in (self._control.servoStop, self._control.stopScript,
                           self._control.disconnect, self._receive.disconnect):
                _Call(method)
        process = getattr(self._control, "process", None)  # ur-rtde's child (rtde_process).
        if process is not None:
            process.Close()

    # ---------------------------------------------------------------- the tick

    def _Refresh(self, context, state) -> None:
        status = context.get_abstract_state(self._status).get_value()
        try:
            status = replace(status, **self._Read(status))
        except _Fault as fault:
            status = self._Fault(status, str(fault))
        state.get_mutable_abstract_state(self._status).set_value(status)

    def _Tick(self, context, state) -> None:
        status = context.get_abstract_state(self._status).get_value()
        status = self._Step(context, status)
        state.get_mutable_abstract_state(self._status).set_value(status)

    def _Step(self, context, status: UrDriverStatus) -> UrDriverStatus:
        if status.mode == FAULT:  # Nothing is sent (a kick on a dropped link would block).
            return status
        try:
            measured = self._Read(status)
        except _Fault as fault:
            return self._Fault(status, str(fault))
        status = replace(status, **measured)
        q = status.q_measured
        if status.mode == WAITING:
            _Call(self._control.setWatchdog, self._watchdog_min_frequency)
            # The first target (after the script settles) steps from the measured state: no
            # jump at activation.
            return self._Settling(replace(status, mode=STREAMING, message="streaming"))
        quiet = self._clock() < status.quiet_until
        hold = self.GetInputPort("hold")
        if hold.HasValue(context) and hold.Eval(context)[0] > 0.5:
            if status.mode != HOLDING:
                _Call(self._control.servoStop)
                status = self._Settling(
                    replace(status, mode=HOLDING, message="holding: operator stream stale"))
            elif not quiet:
                self._control_kick()
            return replace(status, target=q)  # Resumes from where the arm stopped.
        if status.mode == HOLDING:
            status = replace(status, mode=STREAMING, message="streaming")
        command = self.GetInputPort("position").Eval(context)
        if not np.all(np.isfinite(command)):
            if not quiet:
                self._control_kick()
            return replace(status, commands_rejected=status.commands_rejected + 1)
        if quiet:
            return status
        previous = status.target if status.target is not None else q
        goal = np.clip(command, self._lower, self._upper)
        return self._Send(status, LimitStep(previous, goal, self._max_step))

    def _Read(self, status: UrDriverStatus) -> dict:
        try:
            connected, q, qd, bits, stamp = _ReadState(self._receive)
            if not connected:
                raise _Fault("lost the connection to the robot (RTDE receive)")
            q, qd = np.array(q, dtype=float), np.array(qd, dtype=float)
            bits, stamp = int(bits), float(stamp)
        except _Fault:
            self._Disconnect()
            raise
        except RtdeProcessError as e:  # ur-rtde's child process died: the message says how.
            self._Disconnect()
            raise _Fault(f"lost the connection to the robot: {e}") from e
        except Exception as e:  # noqa: BLE001 - ur-rtde raises RuntimeError on a dead link.
            self._Disconnect()
            raise _Fault(f"reading the robot failed: {e}") from e
        if (cause := _StopCauseOf(bits)) is not None:
            raise _Fault(cause)
        if q.shape != (6,) or not np.all(np.isfinite(q)) or not np.all(np.isfinite(qd)):
            raise _Fault(f"the robot sent an invalid joint state {q.tolist()}")
        now = self._clock()
        fresh_at = now if stamp != status.robot_timestamp or status.fresh_at < 0 else \
            status.fresh_at
        if now - fresh_at > self._max_state_age:
            self._Disconnect()
            raise _Fault(f"the robot's state has not changed for {now - fresh_at:.3f} s "
                         "(stale RTDE stream)")
        return {"q_measured": q, "qd_measured": qd, "robot_timestamp": stamp,
                "fresh_at": fresh_at}

    def _Disconnect(self) -> None:
        """After a lost link: ur-rtde's control interface would reconnect on its own and
        loop (seen to crash the process against the emulator); Rearm reconnects instead."""
        if not self._linked:
            return
        self._linked = False  # ur-rtde calls on a disconnected interface can block for good.
        # ur-rtde's disconnect on an interface whose link is already down crashed the process
        # (a segfault in its socket code): only a link still up is closed.
        for interface in (self._control, self._receive):
            if _Call(interface.isConnected):
                _Call(interface.disconnect)

    def _StopCause(self) -> str | None:
        """"protective stop", "emergency stop", or None, from the robot's safety status."""
        return _StopCauseOf(int(self._receive.getSafetyStatusBits()))

    def _Send(self, status: UrDriverStatus, target: np.ndarray) -> UrDriverStatus:
        # A servoJ on a control link that has dropped makes ur-rtde reconnect inside the call,
        # which crashed the process (a segfault in its socket code, seen against the emulator
        # on a loaded machine): a link it already knows to be down is a fault, not a send.
        # servoJ's speed and acceleration are unused by the controller in servo mode.
        try:
            connected, ok = _ServoJ(self._control, target.tolist(), 0.0, 0.0, self._period,
                                    self._lookahead, self._gain)
        except RtdeProcessError as e:
            self._Disconnect()
            return self._Fault(status, f"lost the connection to the robot: {e}")
        except Exception:  # noqa: BLE001 - ur-rtde raised: counted as a refusal.
            connected, ok = True, False
        if not connected:
            self._Disconnect()
            return self._Fault(status, "lost the connection to the robot (RTDE control)")
        if not ok:
            # Name the stop if the robot reports one (the refusal can come first).
            try:
                deadline = self._clock() + 0.05
                while (cause := self._StopCause()) is None and self._clock() < deadline:
                    time.sleep(0.002)
            except Exception:  # noqa: BLE001 - a dead link: reported as the refusal.
                cause = None
            return self._Fault(status, cause or (
                "the robot refused servoJ: its control program stopped, by the RTDE watchdog "
                f"(no command for over {1000 / self._watchdog_min_frequency:.0f} ms: "
                f"hardware.ur5e.watchdog_min_frequency = {self._watchdog_min_frequency:g} Hz; "
                "a lower value allows longer gaps, a busy machine makes them) or from the "
                "pendant"))
        return replace(status, target=target, commands_sent=status.commands_sent + 1)

    def _Fault(self, status: UrDriverStatus, reason: str) -> UrDriverStatus:
        # servoStop waits for the control script's answer: on a control link already down it
        # blocks (ur-rtde's child is then given up on after its reply timeout), so only a link
        # still up is asked (a refused servoJ can come from a link that just dropped).
        if self._linked and _Call(self._control.isConnected):
            _Call(self._control.servoStop)
        message = f"fault: {reason}. The arm is stopped; clear the cause, then re-arm."
        return replace(status, mode=FAULT, message=message, faults=status.faults + (reason,))

    def _Settling(self, status: UrDriverStatus) -> UrDriverStatus:
        """After a command the script answered "done": quiet until it is ready again."""
        return replace(status, quiet_until=self._clock() + self._settle)

    def _control_kick(self) -> None:
        # Keeps the watchdog fed while nothing is streamed (it stops the program otherwise).
        _Call(self._control.kickWatchdog)

    def _CalcQ(self, context, output) -> None:
        q = self.GetStatus(context).q_measured
        output.SetFromVector(q if q is not None else np.full(6, np.nan))

    def _CalcQd(self, context, output) -> None:
        qd = self.GetStatus(context).qd_measured
        output.SetFromVector(qd if qd is not None else np.zeros(6))


def _ReadState(receive) -> tuple:
    """(connected, q, qd, safety_status_bits, timestamp): one round trip through ur-rtde's
    child process (``read_state``), else ur-rtde's own calls. Raises what they raise."""
    read_state = getattr(receive, "read_state", None)
    if read_state is not None:
        return read_state()
    if not receive.isConnected():
        return False, None, None, None, None
    return (True, receive.getActualQ(), receive.getActualQd(), receive.getSafetyStatusBits(),
            receive.getTimestamp())


def _ServoJ(control, *args) -> tuple[bool, bool]:
    """(connected, accepted): servoJ only on a control link that is up; one round trip through
    ur-rtde's child process (``servo_j_checked``). Raises what they raise (RtdeProcessError)."""
    checked = getattr(control, "servo_j_checked", None)
    if checked is not None:
        return checked(*args)
    if not _Call(control.isConnected):
        return False, False
    return True, _Call(control.servoJ, *args)


def _Call(method, *args) -> bool:
    """Calls ur-rtde; an exception (a dead link) counts as a refusal: the next read reports it."""
    try:
        return bool(method(*args))
    except Exception:  # noqa: BLE001 - ur-rtde raises RuntimeError and more.
        return False


class _Fault(Exception):
    """A reason to stop streaming, found while reading the robot."""
