"""PositionServo: samples a position command like a robot controller's servo loop.

The UR controller's servoJ takes one joint target per 2 ms cycle and tracks it; the Robotiq
gripper takes a target opening. This system plays that part for the simulated station: it
samples the command at the control period, refuses what the robot would refuse, and hands the
plant's PD actuators a desired state.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def LimitStep(current: np.ndarray, goal: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    """The point toward ``goal`` at most ``max_step`` (per joint) away from ``current``.

    The whole step is scaled (not each joint on its own), so a limited move keeps its
    direction and the TCP stays on its path.
    """
    step = goal - current
    ratio = float((np.abs(step) / max_step).max())
    return current + (step / ratio if ratio > 1.0 else step)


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
        output ``state_desired`` (2n): [position, velocity] for the PD actuators (from the
            discrete state only, unless ``feedthrough``).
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
        self._max_step = np.asarray(max_speed, dtype=float) * period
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
        # State: [servo target (n), previous servo target (n), rejected count (1)].
        self._state = self.DeclareDiscreteState(np.concatenate([initial, initial, [0.0]]))
        # An unrestricted update, as every System of the control chain: all of them then
        # update from the same context in one pass, so each output feeding through the chain
        # is computed once per tick (a discrete update would run after the unrestricted ones
        # and make them compute their outputs again from the new state).
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        if feedthrough:
            self._desired_port = self.DeclareVectorOutputPort(
                "state_desired", 2 * n, self._CalcStepTowardCommand,
                prerequisites_of_calc={self.xd_ticket(),
                                       self._command_port.ticket()})
        else:
            self._desired_port = self.DeclareVectorOutputPort(
                "state_desired", 2 * n, self._CalcStateDesired,
                prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("commands_rejected", 1, self._CalcRejected,
                                     prerequisites_of_calc={self.xd_ticket()})

    def SetPosition(self, context, position: np.ndarray) -> None:
        """Sets the servo to hold ``position`` (e.g. the measured position at start)."""
        position = np.clip(np.asarray(position, dtype=float), self._lower, self._upper)
        state = context.get_mutable_discrete_state(self._state)
        values = state.get_value().copy()
        values[: 2 * self._n] = np.concatenate([position, position])
        state.set_value(values)

    def _Initialize(self, context, state) -> None:
        q = self._measured_port.Eval(context)
        state.get_mutable_discrete_state(self._state).SetFromVector(
            np.concatenate([q, q, [0.0]]))

    def _Update(self, context, state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        n = self._n
        new = x.copy()  # [new target, this target (the previous one next tick), rejected]
        if self._feedthrough:
            # What the output showed this tick becomes the last output (its cached value).
            new[:n] = self._desired_port.Eval(context)[:n]
            new[2 * n] += not np.isfinite(self._command_port.Eval(context)).all()
        else:
            new[:n], rejected = self._Step(x[:n], self._command_port.Eval(context))
            new[2 * n] += rejected
        new[n:2 * n] = x[:n]
        state.get_mutable_discrete_state(self._state).set_value(new)

    def _Step(self, target: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, bool]:
        """(the next servo target from ``target`` toward ``command``, whether it was refused)."""
        if np.isfinite(command).all():
            goal = np.minimum(np.maximum(command, self._lower), self._upper)
            return LimitStep(target, goal, self._max_step), False
        return target, True  # Ignored (and counted by the caller); the target holds.

    def _CalcStepTowardCommand(self, context, output: BasicVector) -> None:
        last = context.get_discrete_state(self._state).get_value()[:self._n]
        new, _ = self._Step(last, self._command_port.Eval(context))
        output.SetFromVector(np.concatenate([new, (new - last) / self._period]))

    def _CalcStateDesired(self, context, output: BasicVector) -> None:
        x = context.get_discrete_state(self._state).get_value()
        n = self._n
        value = x[:2 * n].copy()
        value[n:] = (value[:n] - value[n:]) / self._period
        output.SetFromVector(value)

    def _CalcRejected(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[2 * self._n])
