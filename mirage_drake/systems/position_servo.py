"""PositionServo: samples a position command like a robot controller's servo loop.

The UR controller's servoJ takes one joint target per 2 ms cycle and tracks it; the Robotiq
gripper takes a target opening. This system plays that part for the simulated station: it
samples the command at the control period, refuses what the robot would refuse, and hands the
plant's PD actuators a desired state.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def LimitStep(current, goal, max_step) -> np.ndarray:
    """The point toward ``goal`` at most ``max_step`` (per joint) away from ``current``.

    The whole step is scaled (not each joint on its own), so a limited move keeps its
    direction and the TCP stays on its path. Scalar Python on the 500 Hz path: for six
    joints numpy's per-call cost is most of the time (the arithmetic is the same, element by
    element, so the result is bit for bit what the array expression gives).
    """
    return np.array(_LimitStepList(_floats(current), _floats(goal), _floats(max_step)))


def _LimitStepList(current: list[float], goal: list[float], max_step: list[float]) -> list[float]:
    """``LimitStep`` on lists of floats, returning one (what the servo's tick works with)."""
    step = [g - c for g, c in zip(goal, current, strict=True)]
    ratio = max([abs(v) / m for v, m in zip(step, max_step, strict=True)])
    if ratio > 1.0:
        return [c + v / ratio for c, v in zip(current, step, strict=True)]
    return [c + v for c, v in zip(current, step, strict=True)]


def _floats(values) -> list[float]:
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


def _AllFinite(command: list[float]) -> bool:
    return all(map(math.isfinite, command))


class PositionServo(LeafSystem):
    """Samples, validates and rate-limits a position command; outputs a desired state.

    Each period the command is latched if it is finite; a non-finite command is ignored (the
    last valid one is held) and counted. The latched target is clipped to the position limits,
    and the servo target moves toward it no faster than the speed limit (the whole step is
    scaled, keeping its direction), so the plant never sees a jump. The desired velocity is
    the servo target's rate of change.

    With ``initial_position=None`` the servo starts at the measured position, read from the
    ``position_measured`` input at initialization (so the first command equals the robot's
    position); otherwise it starts at ``initial_position``.

    With ``feedthrough=True`` (the teleop chain's joint limiter) the output is the limited step
    from the last output toward the command at the input now, so a command reaches the robot
    in the tick that computed it (a sampled servo, the station's, takes it one tick later); the
    state keeps the last output, so the rate limit still holds between ticks.

    Ports:
        input ``position_commanded`` (n): the command (rad or m).
        input ``position_measured`` (n): only with ``initial_position=None``.
        output ``state_desired`` (2n): [position, velocity] for the PD actuators (the
            discrete state itself, unless ``feedthrough``).
        output ``commands_rejected`` (1): how many non-finite commands were ignored.
    """

    def __init__(
        self,
        *,
        initial_position: np.ndarray | None,
        lower: np.ndarray,
        upper: np.ndarray,
        max_speed: np.ndarray,
        period: float,
        feedthrough: bool = False,
    ):
        super().__init__()
        self._lower = np.asarray(lower, dtype=float)
        self._upper = np.asarray(upper, dtype=float)
        self._max_step = (np.asarray(max_speed, dtype=float) * period).tolist()
        self._limits = list(zip(self._lower.tolist(), self._upper.tolist(), strict=True))
        self._period = period
        self._feedthrough = feedthrough
        n = self._lower.size
        self._n = n
        self._command_port = self.DeclareVectorInputPort("position_commanded", n)
        if initial_position is None:
            initial_position = (self._lower + self._upper) / 2  # Replaced at initialization.
            self._measured_port = self.DeclareVectorInputPort("position_measured", n)
            self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        initial = np.clip(np.asarray(initial_position, dtype=float), self._lower, self._upper)
        # State: the desired state [servo target (n), its velocity (n)], and apart the count
        # of rejected commands, so that a sampled servo's outputs are its state groups
        # (computed by Drake, with no Python call each time the plant reads them).
        self._state = self.DeclareDiscreteState(np.concatenate([initial, np.zeros(n)]))
        self._rejected = self.DeclareDiscreteState(1)
        # An unrestricted update, as every System of the control chain: all of them then
        # update from the same context in one pass, so each output feeding through the chain
        # is computed once per tick (a discrete update would run after the unrestricted ones
        # and make them compute their outputs again from the new state).
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        if feedthrough:
            self._desired_port = self.DeclareVectorOutputPort(
                "state_desired", 2 * n, self._CalcStepTowardCommand,
                prerequisites_of_calc={self.discrete_state_ticket(self._state),
                                       self._command_port.ticket()})
        else:
            self._desired_port = self.DeclareStateOutputPort("state_desired", self._state)
        self.DeclareStateOutputPort("commands_rejected", self._rejected)

    def SetPosition(self, context, position: np.ndarray) -> None:
        """Sets the servo to hold ``position`` (e.g. the measured position at start)."""
        position = np.clip(np.asarray(position, dtype=float), self._lower, self._upper)
        context.get_mutable_discrete_state(self._state).set_value(
            np.concatenate([position, np.zeros(self._n)]))

    def _Initialize(self, context, state) -> None:
        q = self._measured_port.Eval(context)
        state.get_mutable_discrete_state(self._state).SetFromVector(
            np.concatenate([q, np.zeros(self._n)]))

    def _Update(self, context, state) -> None:
        if self._feedthrough:
            # What the output showed this tick becomes the last output (its cached value).
            state.get_mutable_discrete_state(self._state).SetFromVector(
                self._desired_port.Eval(context))
            if not _AllFinite(self._command_port.Eval(context).tolist()):
                self._CountRejected(context, state)
            return
        target = context.get_discrete_state(self._state).get_value()[:self._n].tolist()
        new, rejected = self._Step(target, self._command_port.Eval(context).tolist())
        if rejected:
            self._CountRejected(context, state)
        # A refused command holds the target (its velocity becomes zero).
        state.get_mutable_discrete_state(self._state).SetFromVector(
            self._DesiredState(target, new))

    def _CountRejected(self, context, state) -> None:
        count = context.get_discrete_state(self._rejected).GetAtIndex(0)
        state.get_mutable_discrete_state(self._rejected).SetAtIndex(0, count + 1)

    def _Step(self, target: list[float], command: list[float]) -> tuple[list[float], bool]:
        """(the next servo target from ``target`` toward ``command``, whether it was refused)."""
        if not _AllFinite(command):
            return target, True  # Ignored (and counted by the caller); the target holds.
        goal = [min(max(v, lo), hi) for v, (lo, hi) in zip(command, self._limits, strict=True)]
        return _LimitStepList(target, goal, self._max_step), False

    def _DesiredState(self, last: list[float], new: list[float]) -> np.ndarray:
        """[new, its rate of change from ``last``]: what the PD actuators track."""
        period = self._period
        return np.array(new + [(n - o) / period for n, o in zip(new, last, strict=True)])

    def _CalcStepTowardCommand(self, context, output: BasicVector) -> None:
        last = context.get_discrete_state(self._state).get_value()[:self._n].tolist()
        new, _ = self._Step(last, self._command_port.Eval(context).tolist())
        output.SetFromVector(self._DesiredState(last, new))
