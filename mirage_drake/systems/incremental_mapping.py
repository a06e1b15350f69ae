"""IncrementalMapping: the paper's clutched incremental mapping from hand to robot (eq. 1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.core.immutable import Immutable
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.core.poses import is_rigid_pose
from mirage_drake.models.workspace import TcpWorkspace
from mirage_drake.scenario import MappingConfig, Scenario


@dataclass(frozen=True)
class _MappingState(Immutable):
    X_RT_desired: RigidTransform  # The output: where the robot TCP should be.
    clutched: bool = False
    X_RT_anchor: RigidTransform = RigidTransform()  # Robot pose when the clutch engaged.
    p_hand_anchor: np.ndarray = field(default_factory=lambda: np.zeros(3))  # H frame.
    R_hand_anchor: RotationMatrix = RotationMatrix()  # Hand orientation then (robot frame).
    ignored_frames: int = 0  # Non-finite or untracked frames ignored.
    # The last frame handled: the headset samples at 72-90 Hz, this system at 500 Hz, so most
    # ticks see the same (frozen) frame again and have nothing to do.
    last_input: OperatorInput | None = None


class IncrementalMapping(LeafSystem):
    """x_r(t) = x_r(t0) + clutch * k_m * A (p_hand(t) - p_hand(t0)), sampled every ``period``.

    While the clutch (grip) is held, hand displacements since the clutch engaged, mirrored into
    the robot frame and scaled by k_m, move the TCP target from where it was at engagement.
    With ``follow_orientation`` hand rotations turn it (six degrees of freedom); without it
    (the paper's three, the default scenario) the target keeps the orientation it started with
    (the gripper vertical from the home pose) and only moves. Releasing the clutch freezes the
    target so the operator can re-centre the hand; engaging again continues from the frozen
    target, so neither edge makes a jump. Integrating positions rather than velocities means
    no drift.

    With a ``workspace`` the target never leaves it (the box and the arm's reach): where the
    hand pushes past it, the target stops at the edge (sliding along it) and the mapping
    re-anchors there, so moving the hand back moves the robot at once (no dead zone).

    The target is anchored on the measured TCP at start. While ``paused`` is 1 (a supervised
    grasp runs, or a real arm is halted) it follows ``X_RT_reanchor`` (the pose the robot is
    sent to meanwhile; the measured TCP when that port is not connected), so control returns
    to the operator exactly where the robot was sent, without a jump. Frames that are
    non-finite or flagged untracked are ignored (the target holds).

    The outputs are the state this tick's update will store, computed from the state and the
    inputs now (direct feedthrough, computed once per tick in a cache entry): a new headset
    frame reaches the IK in the same tick instead of one tick per stage.

    Ports:
        input ``operator_input`` (OperatorInput), ``X_RT_measured`` (RigidTransform),
            ``paused`` (1), ``X_RT_reanchor`` (RigidTransform; optional).
        output ``X_RT_desired`` (RigidTransform), ``clutch_engaged`` (1), ``ignored_frames``
            (1); all direct feedthrough of the inputs (``X_RT_measured`` only when no
            ``X_RT_reanchor`` is connected).
    """

    def __init__(self, config: MappingConfig | None = None, *,
                 calibration: HeadsetToRobot | None = None, workspace: TcpWorkspace | None = None,
                 period: float = Scenario.time_step):
        """``config``: k_m and whether the orientation follows (the scenario's
        ``teleop.mapping``; None: its defaults); ``calibration``: the headset-to-robot frame
        change, computed once from the scenario (``HeadsetCalibration``; None: the identity);
        ``workspace``: where the target may go (None: anywhere); ``period``: the control
        period."""
        super().__init__()
        config = config or MappingConfig()
        self._k_m = config.k_m
        self._calibration = calibration or HeadsetToRobot()
        self._follow_orientation = config.follow_orientation
        self._workspace = workspace
        self._operator_port = self.DeclareAbstractInputPort(
            "operator_input", AbstractValue.Make(OperatorInput()))
        self._measured_port = self.DeclareAbstractInputPort(
            "X_RT_measured", AbstractValue.Make(RigidTransform()))
        self._paused_port = self.DeclareVectorInputPort("paused", 1)
        self._reanchor_pose_port = self.DeclareAbstractInputPort(
            "X_RT_reanchor", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareAbstractState(
            AbstractValue.Make(_MappingState(RigidTransform())))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Anchor)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        # The state after this tick, computed once per tick for the outputs and the update.
        self._next = self.DeclareCacheEntry(
            "the mapping state after this tick", ValueProducer(
                allocate=lambda: AbstractValue.Make(_MappingState(RigidTransform())),
                calc=lambda c, value: value.set_value(self._Next(c))),
            {self.all_input_ports_ticket(), self.abstract_state_ticket(self._state)})
        next_ticket = {self._next.ticket()}
        self.DeclareAbstractOutputPort(
            "X_RT_desired", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._next.Eval(c).X_RT_desired),
            prerequisites_of_calc=next_ticket)
        self.DeclareVectorOutputPort(
            "clutch_engaged", 1, lambda c, o: o.SetAtIndex(0, float(self._next.Eval(c).clutched)),
            prerequisites_of_calc=next_ticket)
        self.DeclareVectorOutputPort(
            "ignored_frames", 1,
            lambda c, o: o.SetAtIndex(0, self._next.Eval(c).ignored_frames),
            prerequisites_of_calc=next_ticket)

    def _get(self, context) -> _MappingState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _set(self, state, value: _MappingState) -> None:
        state.get_mutable_abstract_state(int(self._state)).set_value(value)

    def _Anchor(self, context, state) -> None:
        # A copy: Eval returns the cached value, which Drake overwrites in place later.
        X = RigidTransform(self._measured_port.Eval(context))
        self._set(state, _MappingState(X_RT_desired=X,
                                       ignored_frames=self._get(context).ignored_frames))

    def _Reanchored(self, context, current: _MappingState) -> _MappingState:
        port = self._reanchor_pose_port
        X = port.Eval(context) if port.HasValue(context) else self._measured_port.Eval(context)
        if not is_rigid_pose(X):  # A robot not yet (or no longer) measured: hold the target.
            return current
        # Without orientation following the target keeps its orientation through re-anchoring.
        R = X.rotation() if self._follow_orientation else current.X_RT_desired.rotation()
        return _MappingState(X_RT_desired=RigidTransform(R, X.translation().copy()),
                             ignored_frames=current.ignored_frames)

    def _Update(self, context, state) -> None:
        next_state = self._next.Eval(context)
        if next_state is not self._get(context):
            self._set(state, next_state)

    def _Next(self, context) -> _MappingState:
        """The state after this tick (a pure function of the state and the inputs)."""
        current = self._get(context)
        if self._paused_port.Eval(context)[0] > 0.5:
            return self._Reanchored(context, current)
        message: OperatorInput = self._operator_port.Eval(context)
        if message is current.last_input:
            return current  # Nothing new: the state stays as it is.
        current = current.evolve(last_input=message)
        if not (message.tracking_valid and message.is_finite()):
            # Hold; engaging again afterwards starts from the held target.
            return current.evolve(clutched=False, ignored_frames=current.ignored_frames + 1)
        if not message.grip:
            return current.evolve(clutched=False)
        # The hand's orientation matters only when the gripper follows it.
        R_hand = (self._calibration.rotation_matrix(message.controller_orientation)
                  if self._follow_orientation else current.R_hand_anchor)
        if not current.clutched:
            return current.evolve(
                clutched=True, X_RT_anchor=current.X_RT_desired,
                p_hand_anchor=np.asarray(message.controller_position, dtype=float).copy(),
                R_hand_anchor=R_hand)
        displacement = self._calibration.vector(
            np.asarray(message.controller_position) - current.p_hand_anchor)
        p = current.X_RT_anchor.translation() + self._k_m * displacement
        R = current.X_RT_anchor.rotation()
        if self._follow_orientation:
            # The hand's rotation since engagement, in the robot frame, applied to the anchor.
            R = R_hand @ current.R_hand_anchor.inverse() @ R
            R = RotationMatrix(Quaternion(R.ToQuaternion().wxyz()))  # Keep it orthonormal.
        X = RigidTransform(R, p)
        if self._workspace is not None:
            X, clamped = self._workspace.Clamp(current.X_RT_desired, X)
            if clamped:  # Re-anchor at the edge: the hand's way back moves the robot at once.
                return current.evolve(
                    X_RT_desired=X, X_RT_anchor=X,
                    p_hand_anchor=np.asarray(message.controller_position, dtype=float).copy(),
                    R_hand_anchor=R_hand)
        return current.evolve(X_RT_desired=X)
