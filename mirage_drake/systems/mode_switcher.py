"""ModeSwitcher: direct shared control, and the supervised grasp the grasp button starts."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from mirage_drake.core.errors import MirageError
from mirage_drake.core.grasp_planning import TIME_WINDOW
from mirage_drake.core.immutable import Immutable
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING
from mirage_drake.scenario import Scenario, SupervisedGraspConfig, TeleopConfig

DIRECT, SUPERVISED = 0, 1
HISTORY_LENGTH = TIME_WINDOW  # Frames of robot motion and gaze kept for the planner.


@dataclass(frozen=True)
class Segment:
    """One move of the supervised grasp: from X_start to X_end with a minimum-jerk profile."""

    name: str
    duration: float  # s
    X_start: RigidTransform
    X_end: RigidTransform
    gripper: float  # m, the opening commanded during the segment.


@dataclass(frozen=True)
class _ModeState(Immutable):
    mode: int = DIRECT
    start_time: float = 0.0  # When the supervised grasp began.
    segments: tuple[Segment, ...] = ()
    gripper: float = GRIPPER_MAX_OPENING  # m, the opening commanded in direct mode.
    button_a_was_down: bool = False
    last_history_time: float = -np.inf
    robot_history: tuple = ()  # Recent TCP positions.
    gaze_history: tuple = ()  # Recent 12-value gaze vectors.
    grasp_target: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    grasps_started: int = 0


def min_jerk(s: float) -> float:
    """The minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] (human-like, no jerk at the
    ends)."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def interpolate(X_a: RigidTransform, X_b: RigidTransform, s: float) -> RigidTransform:
    """Straight line in position and slerp in orientation, at fraction ``s``."""
    p = (1 - s) * X_a.translation() + s * X_b.translation()
    R_a, R_b = X_a.rotation(), X_b.rotation()
    if R_a.matrix().tolist() == R_b.matrix().tolist():
        return RigidTransform(R_a, p)  # Exactly the segment's orientation (no turn to limit).
    q = R_a.ToQuaternion().slerp(s, R_b.ToQuaternion())
    return RigidTransform(RotationMatrix(q), p)


class ModeSwitcher(LeafSystem):
    """Switches between direct shared control and the supervised grasp.

    Direct: the TCP target is the admittance output x_r; the gripper stays as it was. A press
    of the grasp button (rising edge of A) while the gripper is open evaluates the planner's
    ``grasp_target`` (in the event, never in an output, so the planner's inputs, such as the
    rendered view, are computed only then) and starts the supervised grasp from the
    direct-control target (so the target does not jump at the switch), with its orientation:
    open, move above the target (if the planner chose one off to the side), descend to it,
    close, lift, then hand control back holding the object. A press while holding opens the
    gripper. ``supervised`` is 1 during the grasp: the mapping follows this system's target
    and the admittance rests, so control returns exactly where the grasp ended, without a
    jump.

    Ports:
        input ``operator_input`` (OperatorInput), ``X_RT_commanded`` (RigidTransform, the
            direct-control target), ``X_RT_measured`` (RigidTransform), ``grasp_target`` (3,
            m: a planner's output; evaluated only at a grasp request; NaN: no grasp, the
            operator keeps control), ``halted`` (1; optional): while 1 (a real
            arm halted by a fault or a stale operator) no grasp starts, a running one ends
            where it is, the gripper as it was, so it never resumes along a stale trajectory,
            and the target is the measured TCP (where the halted arm stands).
        output ``X_RT_desired`` (RigidTransform), ``gripper_command`` (1, m), ``supervised``
            (1), ``grasp_target`` (3, m; NaN before the first grasp), ``X_RT_reanchor``
            (RigidTransform: while the operator is not in control, the target the robot is
            sent to, the supervised path or a halted arm's measured TCP; for the mapping to
            re-anchor on. It does not depend on ``X_RT_commanded``, so the mapping may feed
            through without an algebraic loop), ``tcp_history`` ((T, 3), m) and
            ``gaze_history`` ((T, 12)): the last T = 3 measured TCP positions and gaze frames
            sampled at ``history_rate``, oldest first, up to now, for the planner.
    """

    def __init__(self, config: SupervisedGraspConfig | None = None, *,
                 history_rate: float = TeleopConfig.headset_rate,
                 period: float = Scenario.time_step):
        """``config``: the supervised grasp's speed, open and close times and lift (the
        scenario's ``teleop.grasp``; None: its defaults); ``history_rate``: Hz of the planner's
        histories (the headset's, ``teleop.headset_rate``); ``period``: the control period."""
        super().__init__()
        config = config or SupervisedGraspConfig()
        self._speed, self._open_seconds = config.speed, config.open_seconds
        self._close_seconds, self._lift_height = config.close_seconds, config.lift_height
        self._history_period = 1.0 / history_rate
        self._operator_port = self.DeclareAbstractInputPort(
            "operator_input", AbstractValue.Make(OperatorInput()))
        self._commanded_port = self.DeclareAbstractInputPort(
            "X_RT_commanded", AbstractValue.Make(RigidTransform()))
        self._measured_port = self.DeclareAbstractInputPort(
            "X_RT_measured", AbstractValue.Make(RigidTransform()))
        self._planner_port = self.DeclareVectorInputPort("grasp_target", 3)
        self._halted_port = self.DeclareVectorInputPort("halted", 1)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_ModeState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        ticket = {self.abstract_state_ticket(self._state), self.time_ticket(),
                  self.input_port_ticket(self._commanded_port.get_index()),
                  self.input_port_ticket(self._measured_port.get_index()),
                  self.input_port_ticket(self._halted_port.get_index())}
        # The target while the operator is not in control, computed once per tick for the
        # two outputs that show it (the supervised path is interpolated once).
        self._override = self.DeclareCacheEntry(
            "the target while the operator is not in control", ValueProducer(
                allocate=lambda: AbstractValue.Make(RigidTransform()),
                calc=lambda c, value: value.set_value(self._OverrideTarget(c))),
            ticket - {self.input_port_ticket(self._commanded_port.get_index())})
        self.DeclareAbstractOutputPort(
            "X_RT_desired", lambda: AbstractValue.Make(RigidTransform()), self._CalcTarget,
            prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("gripper_command", 1, self._CalcGripper,
                                     prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(
            "X_RT_reanchor", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._override.Eval(c)),
            prerequisites_of_calc={self._override.ticket()})
        self.DeclareVectorOutputPort(
            "supervised", 1, lambda c, o: o.SetAtIndex(0, float(self._get(c).mode == SUPERVISED)),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort(
            "grasp_target", 3, lambda c, o: o.SetFromVector(self._get(c).grasp_target),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        history_ticket = {self.abstract_state_ticket(self._state), self.time_ticket(),
                          self.input_port_ticket(self._operator_port.get_index()),
                          self.input_port_ticket(self._measured_port.get_index())}
        self.DeclareAbstractOutputPort(
            "tcp_history", lambda: AbstractValue.Make(np.zeros((0, 3))),
            lambda c, o: o.set_value(np.array(self._History(c, self._get(c))[0]).reshape(-1, 3)),
            prerequisites_of_calc=history_ticket)
        self.DeclareAbstractOutputPort(
            "gaze_history", lambda: AbstractValue.Make(np.zeros((0, 12))),
            lambda c, o: o.set_value(np.array(self._History(c, self._get(c))[1]).reshape(-1, 12)),
            prerequisites_of_calc=history_ticket)

    def _get(self, context) -> _ModeState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _active_segment(self, context, state: _ModeState) -> tuple[Segment, float] | None:
        """The segment running now and its progress in [0, 1], or None when it is done."""
        t = context.get_time() - state.start_time
        for segment in state.segments:
            if t < segment.duration:
                return segment, t / segment.duration
            t -= segment.duration
        return None

    def _HistoryDue(self, context, state: _ModeState) -> bool:
        return context.get_time() - state.last_history_time >= self._history_period - 1e-9

    def _History(self, context, state: _ModeState) -> tuple[tuple, tuple]:
        """The TCP and gaze histories up to now: the stored ones, with this tick's sample when
        one is due (the update stores the same)."""
        if not self._HistoryDue(context, state):
            return state.robot_history, state.gaze_history
        message: OperatorInput = self._operator_port.Eval(context)
        gaze = message.gaze_vector() if message.is_finite() else None
        p_measured = self._measured_port.Eval(context).translation()
        return ((state.robot_history + (p_measured,))[-HISTORY_LENGTH:],
                (state.gaze_history + ((gaze,) if gaze is not None else
                                       state.gaze_history[-1:]))[-HISTORY_LENGTH:])

    def _Update(self, context, state_out) -> None:
        state = self._get(context)
        message: OperatorInput = self._operator_port.Eval(context)
        now = context.get_time()
        new = state  # Written back only when something changed (most ticks nothing does).
        if self._HistoryDue(context, state):
            robot_history, gaze_history = self._History(context, state)
            new = new.evolve(last_history_time=now, robot_history=robot_history,
                             gaze_history=gaze_history)
        pressed = bool(message.button_a) and message.is_finite()
        rising = pressed and not state.button_a_was_down
        if pressed != state.button_a_was_down:
            new = new.evolve(button_a_was_down=pressed)
        if self._Aborted(context):
            if state.mode == SUPERVISED:
                active = self._active_segment(context, state)
                gripper = (active[0] if active is not None else state.segments[-1]).gripper
                new = new.evolve(mode=DIRECT, segments=(), gripper=gripper)
        elif state.mode == SUPERVISED:
            if self._active_segment(context, state) is None:
                last = state.segments[-1]
                new = new.evolve(mode=DIRECT, segments=(), gripper=last.gripper)
        elif rising:
            if state.gripper < GRIPPER_MAX_OPENING - 1e-6:
                new = new.evolve(gripper=GRIPPER_MAX_OPENING)  # Release what it holds.
            else:
                new = self._StartGrasp(context, new)
        if new is not state:
            state_out.get_mutable_abstract_state(int(self._state)).set_value(new)

    def _Aborted(self, context) -> bool:
        return self._halted_port.HasValue(context) and self._halted_port.Eval(context)[0] > 0.5

    def _StartGrasp(self, context, state: _ModeState) -> _ModeState:
        if not self._planner_port.HasValue(context):
            raise MirageError("The ModeSwitcher's grasp_target input is not connected: "
                              "connect a grasp planner's grasp_target output to it (e.g. "
                              "VerticalGraspPlanner's, as MakeTeleopDiagram does).")
        target = np.array(self._planner_port.Eval(context), dtype=float)
        if not np.all(np.isfinite(target)):
            return state  # A planner that cannot answer leaves the operator in control.
        # The motion starts where direct control last sent the robot, in its orientation.
        X_start = RigidTransform(self._commanded_port.Eval(context))
        R = X_start.rotation()
        X_above = RigidTransform(R, [target[0], target[1], X_start.translation()[2]])
        X_grasp = RigidTransform(R, target)
        X_lifted = RigidTransform(R, target + [0, 0, self._lift_height])
        open_, closed = GRIPPER_MAX_OPENING, 0.0
        segments = (
            Segment("open", self._open_seconds, X_start, X_start, open_),
            Segment("align", self._travel_time(X_start, X_above), X_start, X_above, open_),
            Segment("descend", self._travel_time(X_above, X_grasp), X_above, X_grasp, open_),
            Segment("close", self._close_seconds, X_grasp, X_grasp, closed),
            Segment("lift", self._travel_time(X_grasp, X_lifted), X_grasp, X_lifted, closed),
        )
        return state.evolve(mode=SUPERVISED, start_time=context.get_time(), segments=segments,
                            grasp_target=target, grasps_started=state.grasps_started + 1)

    def _travel_time(self, X_a: RigidTransform, X_b: RigidTransform) -> float:
        # A minimum-jerk move peaks at 1.875 times its mean speed: keep the peak at `speed`.
        distance = np.linalg.norm(X_b.translation() - X_a.translation())
        return max(1.875 * distance / self._speed, 0.05)

    def _CalcTarget(self, context, output) -> None:
        if self._get(context).mode == SUPERVISED or self._Aborted(context):
            output.set_value(self._override.Eval(context))
        else:
            output.set_value(self._commanded_port.Eval(context))

    def _OverrideTarget(self, context) -> RigidTransform:
        """The target while the operator is not in control: a halted arm's measured TCP, the
        supervised path, or (in direct control, unused) the measured TCP."""
        state = self._get(context)
        if self._Aborted(context) or state.mode != SUPERVISED:
            return self._measured_port.Eval(context)
        active = self._active_segment(context, state)
        if active is None:  # Finished, not yet switched back: hold the end.
            return state.segments[-1].X_end
        segment, s = active
        return interpolate(segment.X_start, segment.X_end, min_jerk(s))

    def _CalcGripper(self, context, output) -> None:
        state = self._get(context)
        active = self._active_segment(context, state) if state.mode == SUPERVISED else None
        if active is not None:
            output.SetAtIndex(0, active[0].gripper)
        elif state.mode == SUPERVISED:
            output.SetAtIndex(0, state.segments[-1].gripper)
        else:
            output.SetAtIndex(0, state.gripper)
