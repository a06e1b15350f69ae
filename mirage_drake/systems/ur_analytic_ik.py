"""UrAnalyticIK: TCP target to UR5e joint command by closed-form IK (the paper's method)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from mirage_drake.core.kinematics import ClosestIkSolver
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.models.ur5e import UR5E_POSITION_LOWER, UR5E_POSITION_UPPER

IK_OK, IK_UNREACHABLE, IK_BRANCH_JUMP = 0, 1, 2


class UrAnalyticIK(LeafSystem):
    """Solves all (up to 8) IK solutions and keeps the one closest to the last command.

    The closest-solution rule (shortest joint distance, after shifting each joint by 2 pi to
    the copy nearest the last command) keeps the command continuous across joint wrap and
    through the wrist singularity. If the target is unreachable, or the closest solution is
    still more than ``max_joint_step`` away (a branch change would swing the arm), the last
    valid command holds and ``status`` says why. The output is never NaN.

    The outputs are what this tick's update will store, solved from the last command and the
    target now (direct feedthrough of ``X_RT_desired``, solved once per tick), so the IK adds
    no tick of delay.

    Ports:
        input ``X_RT_desired`` (RigidTransform, TCP), ``position_measured`` (6, rad; the
            command starts there).
        output ``position_commanded`` (6, rad), ``status`` (1: 0 ok, 1 unreachable, 2 branch
            jump refused), ``failures`` (1: ticks that held).
    """

    def __init__(self, *, X_FT: RigidTransform = X_FLANGE_TCP, max_joint_step: float = 0.2,
                 lower: np.ndarray = UR5E_POSITION_LOWER,
                 upper: np.ndarray = UR5E_POSITION_UPPER, period: float = 0.002):
        super().__init__()
        self._X_TF = X_FT.inverse()
        self._max_joint_step = max_joint_step
        self._solver = ClosestIkSolver(lower, upper)
        self._desired_port = self.DeclareAbstractInputPort(
            "X_RT_desired", AbstractValue.Make(RigidTransform()))
        self._measured_port = self.DeclareVectorInputPort("position_measured", 6)
        self._state = self.DeclareDiscreteState(8)  # [q (6), status, failures]
        # Unrestricted, as every System of the chain (see PositionServo): one pass per tick.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        # [q, status, failures] after this tick, solved once per tick for outputs and update.
        self._next = self.DeclareCacheEntry(
            "the IK state after this tick", ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(8)),
                calc=lambda c, value: value.set_value(self._Next(c))),
            {self.input_port_ticket(self._desired_port.get_index()), self.xd_ticket()})
        deps = {self._next.ticket()}
        self.DeclareVectorOutputPort(
            "position_commanded", 6, lambda c, o: o.SetFromVector(self._next.Eval(c)[:6]),
            prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort(
            "status", 1, lambda c, o: o.SetAtIndex(0, self._next.Eval(c)[6]),
            prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort(
            "failures", 1, lambda c, o: o.SetAtIndex(0, self._next.Eval(c)[7]),
            prerequisites_of_calc=deps)

    def _Initialize(self, context, state) -> None:
        q = self._measured_port.Eval(context)
        state.get_mutable_discrete_state(self._state).SetFromVector(
            np.concatenate([q, [IK_OK, 0.0]]))

    def _Update(self, context, state) -> None:
        state.get_mutable_discrete_state(self._state).SetFromVector(self._next.Eval(context))

    def _Next(self, context) -> np.ndarray:
        """[q, status, failures] after this tick (a pure function of the state and input)."""
        x = context.get_discrete_state(self._state).get_value().tolist()
        q_last, failures = x[:6], x[7]
        q, status = self._SolveList(self._desired_port.Eval(context), q_last)
        if status != IK_OK:
            q, failures = q_last, failures + 1
        return np.array(q + [status, failures])

    def Solve(self, X_RT: RigidTransform, q_reference: np.ndarray) -> tuple[np.ndarray, int]:
        """The closest solution for a TCP pose and its status (q_reference if it failed)."""
        q, status = self._SolveList(X_RT, np.asarray(q_reference, dtype=float).tolist())
        return (np.asarray(q_reference) if status != IK_OK else np.array(q)), status

    def _SolveList(self, X_RT: RigidTransform, q_reference: list[float]) -> tuple[list, int]:
        try:
            q = self._solver.SolveList(X_RT @ self._X_TF, q_reference)
        except ValueError:  # A malformed (e.g. non-finite) pose: treat as unreachable, hold.
            return q_reference, IK_UNREACHABLE
        if q is None:
            return q_reference, IK_UNREACHABLE
        if max([abs(a - b) for a, b in zip(q, q_reference, strict=True)]) > self._max_joint_step:
            return q_reference, IK_BRANCH_JUMP
        return q, IK_OK
