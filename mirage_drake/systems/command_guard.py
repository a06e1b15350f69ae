"""CommandGuard: keeps every TCP target finite, inside the workspace, and free of jumps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from mirage_drake.core.immutable import Immutable
from mirage_drake.core.poses import is_rigid_pose
from mirage_drake.models.workspace import TcpWorkspace
from mirage_drake.scenario import GuardConfig, Scenario


@dataclass(frozen=True)
class _GuardState(Immutable):
    X_RT: RigidTransform  # The last guarded target (the output).
    rejected: int = 0  # Non-finite or malformed targets ignored.
    limited: int = 0  # Ticks where the box or a speed limit changed the target.


class CommandGuard(LeafSystem):
    """The last line in TCP space before the IK: finite, in the workspace, speed-limited.

    Each period the incoming target is checked: a non-finite or non-rigid pose is ignored (the
    last guarded target holds); the position is clipped to the workspace box; the step from
    the last guarded target is limited to ``max_tcp_speed * period`` in translation and
    ``max_tcp_angular_speed * period`` in rotation; a step that would leave the arm's reach stops
    at its edge (``TcpWorkspace.Clamp``), so the IK can always follow. The guard starts at the
    measured TCP, so the first command equals where the robot is.

    ``config`` is the scenario's ``teleop.guard``: its ``workspace`` box [x_min, x_max, y_min,
    y_max, z_min, z_max] (m, with the UR5e's reach and the 2F-85's TCP) and the TCP speed
    limits; a ``workspace`` (a ``TcpWorkspace``) given as well is used instead of the box, so
    that the mapping and the guard share one.

    The outputs are what this tick's update will store, from the last guarded target and the
    input now (direct feedthrough of ``X_RT_desired``, computed once per tick), so the guard
    adds no tick of delay.

    Ports:
        input ``X_RT_desired`` (RigidTransform), ``X_RT_measured`` (RigidTransform, read at
            initialization).
        output ``X_RT_guarded`` (RigidTransform), ``rejected`` (1), ``limited`` (1).
    """

    def __init__(self, config: GuardConfig | None = None, *,
                 workspace: TcpWorkspace | None = None, period: float = Scenario.time_step):
        super().__init__()
        config = config or GuardConfig()
        self._workspace = workspace or TcpWorkspace(config.workspace)
        self._max_step = config.max_tcp_speed * period
        self._max_turn = config.max_tcp_angular_speed * period
        self._desired_port = self.DeclareAbstractInputPort(
            "X_RT_desired", AbstractValue.Make(RigidTransform()))
        self._measured_port = self.DeclareAbstractInputPort(
            "X_RT_measured", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_GuardState(RigidTransform())))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        # The state after this tick, computed once per tick for the outputs and the update.
        self._next = self.DeclareCacheEntry(
            "the guard state after this tick", ValueProducer(
                allocate=lambda: AbstractValue.Make(_GuardState(RigidTransform())),
                calc=lambda c, value: value.set_value(self._Next(c))),
            {self.input_port_ticket(self._desired_port.get_index()),
             self.abstract_state_ticket(self._state)})
        deps = {self._next.ticket()}
        self.DeclareAbstractOutputPort(
            "X_RT_guarded", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._next.Eval(c).X_RT), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("rejected", 1,
                                     lambda c, o: o.SetAtIndex(0, self._next.Eval(c).rejected),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("limited", 1,
                                     lambda c, o: o.SetAtIndex(0, self._next.Eval(c).limited),
                                     prerequisites_of_calc=deps)

    def _get(self, context) -> _GuardState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _Initialize(self, context, state) -> None:
        # A copy: Eval returns the cached value, which Drake overwrites in place later.
        X = RigidTransform(self._measured_port.Eval(context))
        state.get_mutable_abstract_state(int(self._state)).set_value(_GuardState(X))

    def _Update(self, context, state) -> None:
        state.get_mutable_abstract_state(int(self._state)).set_value(self._next.Eval(context))

    def _Next(self, context) -> _GuardState:
        """The state after this tick (a pure function of the state and the input)."""
        current = self._get(context)
        X_in = self._desired_port.Eval(context)
        if not is_rigid_pose(X_in):
            return current.evolve(rejected=current.rejected + 1)
        X_out, limited = self.Limit(current.X_RT, X_in)
        return current.evolve(X_RT=X_out, limited=current.limited + int(limited))

    def Limit(self, X_last: RigidTransform, X_in: RigidTransform) -> tuple[RigidTransform, bool]:
        """The guarded target one tick after ``X_last`` toward ``X_in``, and whether a limit
        changed it."""
        p_in = X_in.translation().tolist()
        p_goal = self._workspace.ClipToBox(p_in)
        limited = p_goal != p_in
        # Scalar Python for three numbers (numpy's per-call cost would dominate).
        p_last = X_last.translation().tolist()
        step = [goal - last for goal, last in zip(p_goal, p_last, strict=True)]
        norm = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
        if norm > self._max_step:
            scale = self._max_step / norm
            step = [v * scale for v in step]
            limited = True
        R_last, R_in = X_last.rotation(), X_in.rotation()
        if R_last.matrix().tolist() == R_in.matrix().tolist():  # NaN was refused before.
            R = R_last  # No turn (always so with three degrees of freedom).
        else:
            turn = AngleAxis((R_last.inverse() @ R_in).ToQuaternion())
            if turn.angle() > self._max_turn:
                turn = AngleAxis(self._max_turn, turn.axis())
                limited = True
            R = R_last @ RotationMatrix(turn.rotation())
        p_next = [last + v for last, v in zip(p_last, step, strict=True)]
        # An array, not a list: pydrake converts a list to a vector at several times the cost.
        X_out, clamped = self._workspace.Clamp(X_last, RigidTransform(R, np.array(p_next)))
        return X_out, limited or clamped
