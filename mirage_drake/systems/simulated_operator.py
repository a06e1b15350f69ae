"""SimulatedOperator: a model of a person in the headset, as an operator source.

It sees only what a person sees (the cubes, the gripper, whether the robot is running a grasp,
whether the gripper holds something) and acts only through the controller, the buttons, the
head and the eyes. It never reads which condition runs. Success, times and paths emerge from
running the diagram; the profile (``mirage_drake.operator_model.profile``) holds every
parameter.

One attempt, as the phases of a small state machine (``Phase``):

    WAIT_TARGET  nothing to do (target_index -1), or between attempts.
    REACT        a target is shown: the reaction time passes, the eyes saccade to it; then the
                 operator looks, judges where the TCP is relative to a point straight above the
                 cube (with the depth misjudged along the viewing ray) and plans the hand motion
                 hand = A^T * robot / k_m.
    ENGAGE       the grip is pressed (clutch on).
    STROKE       a minimum-jerk submovement with the grip held, with tremor, drift and endpoint
                 scatter; it ends at the edge of the comfortable range if the plan goes further.
    RELEASE      the grip is released (the robot freezes) ...
    RETURN       ... and the hand goes back past its rest position, then ENGAGE again and the
                 rest of the plan (re-clutching).
    ASSESS       after the visual feedback delay the operator looks again (same biases: a
                 belief, not the truth) and makes a corrective submovement while the perceived
                 horizontal misalignment exceeds the threshold (or the height is off by more
                 than its tolerance), up to the profile's maximum; the height is kept when it
                 is within its tolerance.
    VERIFY       holds still for the verification time, then
    PRESS        presses A (one rising edge) and
    AWAIT_GRASP  waits, grip released, while ``supervised`` is 1.
    RELEASE_WAIT if the gripper came back closed (holding something, or closed on nothing), waits
    RELEASE_PRESS and presses A again to open it,
    SETTLE       until it has opened; then WAIT_TARGET, which starts the next attempt on
                 whatever target_index shows (a task runner changes it; an unchanged index means
                 "try again"). A change of target_index before the press abandons the attempt.

Gaze runs alongside: the eyes reach the prompted cube a saccade latency after the prompt,
before the hand moves, and fixate it while the hand travels (the gripper when there is no
target), saccades at the profile's rate, glances at the gripper with the profile's probability
for the transport and, once the hand has first stopped (the looks, the corrections, the
verification), with its alignment probability, as people check an alignment; each eye has its own
fixation offset (redrawn at each saccade) and sample jitter, so the two rays verge near the
fixation point. The head is at the scenario's eye position (frame H), swaying slightly, looking
at the workspace. Everything the output carries is in the headset frame H (Unity, left-handed,
y up). The body faces H's +z (the headset's forward at calibration).

Randomness: each update draws from ``np.random.default_rng([seed, tag, step])`` with ``step``
the headset sample index, and tremor, drift and sway are fixed functions of time drawn from the
seed at construction, so a run is reproducible from the seed and the state holds no generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.errors import MirageError
from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.core.immutable import Immutable
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.operator_model.gaze import EyeRays, LookAtRotation, QuaternionFromRotationMatrix
from mirage_drake.operator_model.mechanics import (
    AttemptMechanics,
    Correction,
    CorrectionKind,
    TimePart,
)
from mirage_drake.operator_model.perception import PerceivedAlignmentError, SamplePerceptionDraw
from mirage_drake.operator_model.profile import OperatorProfile, ValidateOperatorProfile
from mirage_drake.operator_model.reach import (
    BandLimitedSignal,
    FittsDuration,
    FractionWithinRange,
    MinJerkPosition,
    ScatterEndpoint,
)
from mirage_drake.scenario import TeleopConfig

# m above the floor: the eye height the scenario's eye position is given for (the default
# scenario camera, 0.85 m above a 0.75 m table); the profile's head.eye_height moves the eyes
# up or down from there.
REFERENCE_EYE_HEIGHT = 1.60
GRIPPER_CLOSED_BELOW = 0.08  # m: a measured opening below this means closed (or holding).
MIN_STROKE = 0.01  # m of hand travel: a shorter stroke cut by the range re-clutches first.
SETTLE_TIMEOUT = 1.5  # s: the longest wait for the gripper to open after a release press.


class Phase(IntEnum):
    """The operator's phases (the ``phase`` output carries the number)."""

    WAIT_TARGET = 0
    REACT = 1
    ENGAGE = 2
    STROKE = 3
    RELEASE = 4
    RETURN = 5
    ASSESS = 6
    VERIFY = 7
    PRESS = 8
    AWAIT_GRASP = 9
    RELEASE_WAIT = 10
    RELEASE_PRESS = 11
    SETTLE = 12


# Phases of one approach: a new target_index abandons them.
_APPROACH_PHASES = {Phase.REACT, Phase.ENGAGE, Phase.STROKE, Phase.RELEASE, Phase.RETURN,
                    Phase.ASSESS, Phase.VERIFY}
_GRIP_PHASES = {Phase.ENGAGE, Phase.STROKE, Phase.ASSESS, Phase.VERIFY, Phase.PRESS}
_BUTTON_A_PHASES = {Phase.PRESS, Phase.RELEASE_PRESS}
# Phases of the final alignment: the hand has stopped near the target and is checked.
_ALIGNMENT_PHASES = {Phase.ASSESS, Phase.VERIFY, Phase.PRESS, Phase.AWAIT_GRASP}


class GazeTarget(IntEnum):
    """What the eyes fixate."""

    GRIPPER = 0  # No target: the operator watches the gripper.
    TARGET = 1  # The prompted cube.
    GLANCE = 2  # A glance at the gripper while a target is set.


def _zeros(*shape) -> np.ndarray:
    return np.zeros(shape)


@dataclass(frozen=True)
class _OperatorState(Immutable):
    """The operator's mind and body between headset samples (never mutated; see Immutable)."""

    phase: int = Phase.WAIT_TARGET
    phase_start: float = 0.0  # s
    target_index: int = -1  # The cube this attempt goes for.
    target_onset: float = 0.0  # s, when it was shown.
    attempts: int = 0
    grasp_decisions: int = 0  # A presses that asked for a grasp.
    corrections: int = 0  # Corrective submovements in this attempt.
    remaining: np.ndarray = field(default_factory=lambda: _zeros(3))  # H, m: planned, not done.
    hand_from: np.ndarray = field(default_factory=lambda: _zeros(3))  # H, m: intended hand path
    hand_to: np.ndarray = field(default_factory=lambda: _zeros(3))  # from, to, over the move.
    move_start: float = 0.0  # s
    move_duration: float = 1.0  # s
    persistent: np.ndarray = field(default_factory=lambda: _zeros(3))  # Per-attempt draws.
    supervised_seen: bool = False
    gaze_target: int = GazeTarget.GRIPPER
    gaze_offsets: np.ndarray = field(default_factory=lambda: _zeros(2, 2))  # rad, [eye, axis].
    next_saccade: float = 0.0  # s
    glance_end: float = 0.0  # s
    # Bookkeeping only (nothing above depends on it): this attempt's mechanics, and the TCP at
    # the last sample (its speed when the operator judges it).
    mechanics: AttemptMechanics = field(default_factory=AttemptMechanics)
    last_tcp: np.ndarray = field(default_factory=lambda: _zeros(3))  # R, m.
    # profile.strategy (zero with it off): the learned bias, the last look's TCP and intent.
    model_bias_R: np.ndarray = field(default_factory=lambda: _zeros(3))  # m.
    look_tcp: np.ndarray = field(default_factory=lambda: _zeros(3))  # R, m.
    look_intent_R: np.ndarray = field(default_factory=lambda: _zeros(3))  # m.


@dataclass(frozen=True)
class _Seen:
    """What the operator perceives of the world at one sample."""

    time: float
    target_index: int  # -1: none (or out of range).
    objects: np.ndarray  # (n, 3), robot frame.
    tcp: np.ndarray  # (3,), robot frame.
    supervised: bool
    gripper_closed: bool


class SimulatedOperator(LeafSystem):
    """A simulated person driving the teleoperation through a headset.

    Args:
        profile: Every parameter of the person (``LoadOperatorProfile``,
            ``ParticipantProfile``).
        calibration: The headset-to-robot mirror the mapping uses (``HeadsetCalibration``); the
            operator knows it, as participants learn it in the tutorial.
        k_m: The mapping's motion scale (robot m per hand m), known to the operator likewise.
        eye_position_R: The eyes (m, robot base frame) of an operator of eye height
            ``REFERENCE_EYE_HEIGHT`` (the scenario's ``camera.eye_position``).
        seed: All of this operator's randomness (>= 0).
        grasp_height: m above the table where the vertical grasp meets the cube: the operator
            aligns the TCP straight above that point.
        look_at_R: Where the head looks (m, robot frame): the workspace centre (the scenario's
            ``camera.target_position``).
        headset_rate: Hz, how often the headset samples (the scenario's
            ``teleop.headset_rate``: the cell's device, not the person's).

    Ports:
        input ``target_index`` (1): index of the cube to grasp in ``objects_positions``, -1 =
            none (unconnected: -1).
        input ``objects_positions`` ((n, 3) array, robot frame, m).
        input ``X_RT_measured`` (RigidTransform): the TCP (pinch point), robot frame.
        input ``supervised`` (1): 1 while the robot runs a supervised grasp (unconnected: 0).
        input ``gripper_position_measured`` (1, m): the opening (unconnected: open).
        output ``operator_input`` (OperatorInput, frame H): from state only, sampled at
            ``headset_rate``.
        output ``phase`` (1): the ``Phase`` number; ``attempts`` (1); ``grasp_decisions`` (1):
            A presses that asked for a grasp; ``gaze_target`` (1): what the eyes fixate, the
            ``GazeTarget`` number (the eye tracker's rays in ``operator_input`` miss it by the
            fixation offset and jitter); ``mechanics`` (``AttemptMechanics``): what it did in
            the attempt so far, its corrective strokes and the time of each part
            (``mirage_drake.operator_model.mechanics``; bookkeeping that changes nothing);
            ``robot_model_bias`` (3, m, robot frame): the robot's motion against the meant one,
            as learned (``profile.strategy.adaptation_rate``; zero without adaptation).
    """

    def __init__(
        self,
        profile: OperatorProfile,
        *,
        calibration: HeadsetToRobot,
        k_m: float,
        eye_position_R,
        seed: int,
        grasp_height: float = 0.013,
        look_at_R=(0.0, 0.45, 0.0),
        headset_rate: float = TeleopConfig.headset_rate,
    ):
        super().__init__()
        ValidateOperatorProfile(profile, source_name=profile.name)
        if int(seed) < 0 or k_m <= 0 or not (math.isfinite(headset_rate) and headset_rate >= 1):
            raise MirageError(f"SimulatedOperator needs seed >= 0, k_m > 0 and headset_rate >= 1 "
                              f"Hz, got {seed}, {k_m}, {headset_rate}.")
        self._profile = profile
        self._calibration = calibration
        self._k_m = float(k_m)
        self._seed = int(seed)
        self._grasp_height = float(grasp_height)
        self._headset_rate = float(headset_rate)
        self._period = 1.0 / self._headset_rate
        A_T = calibration.A.T

        # The head (frame H): the eye position, moved to this operator's eye height.
        eye_R = np.asarray(eye_position_R, dtype=float) + [
            0.0,
            0.0,
            profile.head.eye_height - REFERENCE_EYE_HEIGHT,
        ]
        self._head_H = A_T @ (eye_R - calibration.offset)
        self._up_H = A_T @ np.array([0.0, 0.0, 1.0])
        look_H = A_T @ (np.asarray(look_at_R, dtype=float) - calibration.offset)
        R_head = LookAtRotation(look_H - self._head_H, self._up_H)
        self._head_right_H = R_head[:, 0]
        self._head_quaternion = QuaternionFromRotationMatrix(R_head)
        # The hand's rest (frame H; the body faces H's +z, so [right, up, forward] = x, y, z).
        self._rest_H = self._head_H + np.asarray(profile.hand.rest_offset, dtype=float)
        # The hand's tolerance in hand space for Fitts' law: the operator's own threshold.
        self._fitts_width = 2 * profile.reach.correction_threshold / self._k_m

        # Smooth random signals, fixed by the seed (functions of time, no state).
        signals = np.random.default_rng([self._seed, 7])
        hand = profile.hand
        self._tremor = BandLimitedSignal(signals, rms=hand.tremor_rms, band=tuple(hand.tremor_band))
        self._drift = BandLimitedSignal(
            signals, rms=hand.drift_rms, band=(0.05, hand.drift_max_frequency)
        )
        self._sway = BandLimitedSignal(
            signals, rms=profile.head.sway_rms, band=(0.05, profile.head.sway_max_frequency)
        )

        self._target_port = self.DeclareVectorInputPort("target_index", 1)
        self._objects_port = self.DeclareAbstractInputPort(
            "objects_positions", AbstractValue.Make(np.zeros((0, 3)))
        )
        self._tcp_port = self.DeclareAbstractInputPort(
            "X_RT_measured", AbstractValue.Make(RigidTransform())
        )
        self._supervised_port = self.DeclareVectorInputPort("supervised", 1)
        self._gripper_port = self.DeclareVectorInputPort("gripper_position_measured", 1)

        initial = _OperatorState(hand_from=self._rest_H.copy(), hand_to=self._rest_H.copy())
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self._message = self.DeclareAbstractState(AbstractValue.Make(OperatorInput()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Update)
        self._output_port = self.DeclareStateOutputPort("operator_input", self._message)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "phase",
            1,
            lambda c, o: o.SetAtIndex(0, self._get(c).phase),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "attempts",
            1,
            lambda c, o: o.SetAtIndex(0, self._get(c).attempts),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "grasp_decisions",
            1,
            lambda c, o: o.SetAtIndex(0, self._get(c).grasp_decisions),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "robot_model_bias",
            3,
            lambda c, o: o.SetFromVector(self._get(c).model_bias_R),
            prerequisites_of_calc=ticket,
        )
        self.DeclareAbstractOutputPort(
            "mechanics",
            lambda: AbstractValue.Make(AttemptMechanics()),
            lambda c, o: o.set_value(self._get(c).mechanics),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "gaze_target",
            1,
            lambda c, o: o.SetAtIndex(0, self._get(c).gaze_target),
            prerequisites_of_calc=ticket,
        )

    # Accessors.
    def get_operator_input_output_port(self):
        return self._output_port

    def profile(self) -> OperatorProfile:
        return self._profile

    def headset_rate(self) -> float:
        """Hz: how often it samples, as the cell's headset does (teleop.headset_rate)."""
        return self._headset_rate

    def head_position_H(self) -> np.ndarray:
        """The head's (cyclopean eye's) position without sway (m, frame H)."""
        return self._head_H.copy()

    def hand_rest_H(self) -> np.ndarray:
        """The hand's rest position (m, frame H)."""
        return self._rest_H.copy()

    def _get(self, context) -> _OperatorState:
        return context.get_abstract_state(int(self._state)).get_value()

    # Events.
    def _Initialize(self, context, state) -> None:
        seen = self._Look(context)
        rng = np.random.default_rng([self._seed, 1, 0])
        s = self._get(context)
        s = self._Saccade(s, GazeTarget.GRIPPER, seen.time, rng)
        self._Store(state, s, self._Message(s, seen, rng))

    def _Update(self, context, state) -> None:
        seen = self._Look(context)
        step = int(round(seen.time / self._period))
        rng = np.random.default_rng([self._seed, 0, step])
        s = self._get(context)
        for _ in range(8):  # Zero-duration phases may chain within one sample.
            following = self._Transition(s, seen, rng)
            if following is s:
                break
            s = following
        s = self._UpdateGaze(s, seen, rng).evolve(last_tcp=seen.tcp)
        self._Store(state, s, self._Message(s, seen, rng))

    def _Store(self, state, s: _OperatorState, message: OperatorInput) -> None:
        state.get_mutable_abstract_state(int(self._state)).set_value(s)
        state.get_mutable_abstract_state(int(self._message)).set_value(message)

    def _Look(self, context) -> _Seen:
        objects = np.array(self._objects_port.Eval(context), dtype=float).reshape(-1, 3)
        tcp = np.array(self._tcp_port.Eval(context).translation())  # A copy of the cache.
        index = -1
        if self._target_port.HasValue(context):
            value = float(self._target_port.Eval(context)[0])
            if np.isfinite(value) and 0 <= int(round(value)) < len(objects):
                index = int(round(value))
        supervised = (
            self._supervised_port.HasValue(context) and self._supervised_port.Eval(context)[0] > 0.5
        )
        closed = (
            self._gripper_port.HasValue(context)
            and self._gripper_port.Eval(context)[0] < GRIPPER_CLOSED_BELOW
        )
        return _Seen(
            time=context.get_time(),
            target_index=index,
            objects=objects,
            tcp=tcp,
            supervised=bool(supervised),
            gripper_closed=bool(closed),
        )

    # The body.
    def _Hand(self, s: _OperatorState, t: float) -> np.ndarray:
        """The intended hand position (m, H) at time t."""
        return MinJerkPosition(s.hand_from, s.hand_to, s.move_duration, t - s.move_start)

    def _Head(self, t: float) -> np.ndarray:
        return self._head_H + self._sway(t)

    def _Eye_R(self, t: float) -> np.ndarray:
        return self._calibration.position(self._Head(t))

    def _Hold(self, s: _OperatorState, t: float) -> _OperatorState:
        """Stops the hand where it is now."""
        here = self._Hand(s, t)
        return s.evolve(hand_from=here, hand_to=here, move_start=t, move_duration=1.0)

    def _Move(self, s: _OperatorState, t: float, end: np.ndarray, duration: float):
        return s.evolve(
            hand_from=s.hand_to.copy(),
            hand_to=np.asarray(end, dtype=float),
            move_start=t,
            move_duration=duration,
        )

    @staticmethod
    def _Enter(s: _OperatorState, phase: Phase, t: float) -> _OperatorState:
        part = TimePart(Phase(s.phase).name, s.mechanics.judgments > 0)
        return s.evolve(phase=int(phase), phase_start=t,
                        mechanics=s.mechanics.Spent(part, t - s.phase_start))

    # The mind.
    def _PerceivedError_H(
        self, s: _OperatorState, seen: _Seen, rng, *, correction: bool = False
    ) -> tuple[np.ndarray, float, float, np.ndarray]:
        """One look: the hand displacement (m, H) the operator believes aligns the TCP above
        the target, the perceived horizontal and vertical misalignments (m, robot frame), and
        the misalignment the displacement corrects (m, robot frame).

        The approach aims at the pre-grasp height too; a ``correction`` keeps the height when
        it seems within the profile's height tolerance (the vertical grasp does not need it,
        and the depth noise along the steep viewing ray would otherwise shake it up and down).
        """
        p = self._profile.perception
        cube = seen.objects[s.target_index]
        draw = SamplePerceptionDraw(
            rng,
            depth_noise=p.depth_noise,
            lateral_noise_deg=p.lateral_noise_deg,
            persistence=p.depth_noise_persistence,
            persistent=s.persistent,
        )
        error_R = PerceivedAlignmentError(
            seen.tcp,
            [cube[0], cube[1], self._grasp_height],
            cube,
            self._Eye_R(seen.time),
            pre_grasp_height=self._profile.reach.pre_grasp_height,
            depth_bias=p.depth_bias,
            draw=draw,
        )
        horizontal, vertical = float(np.linalg.norm(error_R[:2])), abs(float(error_R[2]))
        if correction and vertical <= self._profile.reach.height_tolerance:
            error_R = np.array([error_R[0], error_R[1], 0.0])
        # The operator's model of the mapping: robot displacement = k_m A hand displacement.
        return self._calibration.A.T @ error_R / self._k_m, horizontal, vertical, error_R

    # The strategy's adaptation (profile.strategy.adaptation_rate; nothing changes when 0).
    def _Looked(self, s: _OperatorState, seen: _Seen, error_R: np.ndarray) -> _OperatorState:
        """Remembers a look that plans a motion: the TCP then, and the motion meant."""
        if self._profile.strategy.adaptation_rate == 0:
            return s
        return s.evolve(look_tcp=seen.tcp.copy(), look_intent_R=np.array(error_R, dtype=float))

    def _Planned(self, s: _OperatorState, remaining: np.ndarray,
                 error_R: np.ndarray) -> np.ndarray:
        """The hand displacement for ``error_R``, with the learned bias taken off."""
        if self._profile.strategy.adaptation_rate == 0:
            return remaining
        return self._calibration.A.T @ (np.asarray(error_R) - s.model_bias_R) / self._k_m

    def _Learned(self, s: _OperatorState, seen: _Seen) -> _OperatorState:
        """After a planned motion, the error-driven update of the robot model: a share of the
        difference between the TCP's motion since the look and the motion meant."""
        rate = self._profile.strategy.adaptation_rate
        if rate == 0:
            return s
        surprise = (seen.tcp - s.look_tcp) - s.look_intent_R
        return s.evolve(model_bias_R=s.model_bias_R + rate * surprise)

    def _StartStroke(self, s: _OperatorState, t: float, rng) -> _OperatorState:
        reach, hand = self._profile.reach, self._profile.hand
        wanted = s.remaining
        if np.linalg.norm(wanted) < 1e-4:
            return self._Enter(s.evolve(remaining=np.zeros(3)), Phase.ASSESS, t)
        fraction = FractionWithinRange(s.hand_to, wanted, self._rest_H, hand.comfortable_range)
        planned = fraction * wanted
        if fraction < 1 and np.linalg.norm(planned) < MIN_STROKE:
            return self._Enter(s, Phase.RELEASE, t)  # Out of range: re-clutch first.
        actual = ScatterEndpoint(
            planned,
            rng,
            extent_error=reach.extent_error,
            direction_error_deg=reach.direction_error_deg,
        )
        duration = FittsDuration(
            float(np.linalg.norm(planned)),
            self._fitts_width,
            intercept=reach.fitts_intercept,
            slope=reach.fitts_slope,
            min_duration=reach.min_duration,
        )
        s = self._Move(s, t, s.hand_to + actual, duration)
        return self._Enter(s.evolve(remaining=wanted - planned), Phase.STROKE, t)

    def _StartAttempt(self, s: _OperatorState, index: int, t: float, rng) -> _OperatorState:
        s = s.evolve(
            target_index=index,
            target_onset=t,
            attempts=s.attempts + 1,
            corrections=0,
            persistent=rng.standard_normal(3),
        )
        return self._Enter(s, Phase.REACT, t).evolve(mechanics=AttemptMechanics())

    def _Transition(self, s: _OperatorState, seen: _Seen, rng) -> _OperatorState:
        """The next state, or ``s`` itself when nothing changes at this sample."""
        t, phase = seen.time, Phase(s.phase)
        elapsed = t - s.phase_start
        timing, reach, hand = self._profile.timing, self._profile.reach, self._profile.hand
        moved = t >= s.move_start + s.move_duration - 1e-9
        if phase in _APPROACH_PHASES and seen.target_index != s.target_index:
            s = self._Hold(s, t)  # A new prompt, or none: abandon this approach.
            if seen.target_index < 0:
                return self._Enter(s.evolve(target_index=-1), Phase.WAIT_TARGET, t)
            return self._StartAttempt(s, seen.target_index, t, rng)
        if phase == Phase.WAIT_TARGET:
            if seen.supervised:
                return s
            if seen.gripper_closed:
                return self._Enter(s, Phase.RELEASE_WAIT, t)
            if seen.target_index >= 0:
                return self._StartAttempt(s, seen.target_index, t, rng)
            return s
        if phase == Phase.REACT:
            if elapsed < timing.reaction_time:
                return s
            remaining, _, _, error_R = self._PerceivedError_H(s, seen, rng)
            s = self._Looked(s, seen, error_R)
            remaining = self._Planned(s, remaining, error_R)
            return self._Enter(s.evolve(remaining=remaining, corrections=0), Phase.ENGAGE, t)
        if phase == Phase.ENGAGE:
            return self._StartStroke(s, t, rng) if elapsed >= hand.clutch_toggle_time else s
        if phase == Phase.STROKE:
            if not moved:
                return s
            if np.linalg.norm(s.remaining) > 1e-4:
                return self._Enter(s, Phase.RELEASE, t)
            return self._Enter(s, Phase.ASSESS, t)
        if phase == Phase.RELEASE:
            if elapsed < hand.clutch_toggle_time:
                return s
            direction = s.remaining / max(np.linalg.norm(s.remaining), 1e-12)
            start = self._rest_H - hand.reclutch_backoff * hand.comfortable_range * direction
            duration = FittsDuration(
                float(np.linalg.norm(start - s.hand_to)),
                hand.comfortable_range,
                intercept=reach.fitts_intercept,
                slope=reach.fitts_slope,
                min_duration=reach.min_duration,
            )
            return self._Enter(self._Move(s, t, start, duration), Phase.RETURN, t)
        if phase == Phase.RETURN:
            return self._Enter(s, Phase.ENGAGE, t) if moved else s
        if phase == Phase.ASSESS:
            if elapsed < reach.correction_pause:
                return s
            tcp_speed = float(np.linalg.norm(seen.tcp - s.last_tcp)) / self._period
            strategy = self._profile.strategy
            if (0 < strategy.wait_for_still_speed < tcp_speed
                    and elapsed < reach.correction_pause + strategy.max_wait):
                return s  # Move and wait: the robot is still settling.
            s = self._Learned(s, seen)
            remaining, horizontal, vertical, error_R = self._PerceivedError_H(
                s, seen, rng, correction=True)
            mechanics = s.mechanics.Judged(tcp_speed)
            off = horizontal > reach.correction_threshold or vertical > reach.height_tolerance
            if off and s.corrections < reach.max_corrections:
                kind = CorrectionKind(error_R, self._Eye_R(t), seen.objects[s.target_index])
                mechanics = mechanics.Corrected(Correction(
                    t, kind, float(np.linalg.norm(error_R)), tcp_speed))
                s = self._Looked(s.evolve(corrections=s.corrections + 1, mechanics=mechanics),
                                 seen, error_R)
                s = s.evolve(remaining=self._Planned(s, remaining, error_R))
                return self._StartStroke(s, t, rng)
            s = s.evolve(mechanics=mechanics)
            return self._Enter(s, Phase.VERIFY, t)
        if phase == Phase.VERIFY:
            if elapsed < timing.verification_time:
                return s
            return self._Enter(s.evolve(grasp_decisions=s.grasp_decisions + 1), Phase.PRESS, t)
        if phase == Phase.PRESS:
            if elapsed < timing.press_duration:
                return s
            return self._Enter(s.evolve(supervised_seen=False), Phase.AWAIT_GRASP, t)
        if phase == Phase.AWAIT_GRASP:
            if seen.supervised:
                return s if s.supervised_seen else s.evolve(supervised_seen=True)
            if s.supervised_seen:
                done = Phase.RELEASE_WAIT if seen.gripper_closed else Phase.WAIT_TARGET
                return self._Enter(s, done, t)
            if elapsed >= timing.grasp_start_timeout:
                # No grasp started: look again (engaging the clutch first).
                return self._Enter(s.evolve(remaining=np.zeros(3)), Phase.ENGAGE, t)
            return s
        if phase == Phase.RELEASE_WAIT:
            return self._Enter(s, Phase.RELEASE_PRESS, t) if elapsed >= timing.release_delay else s
        if phase == Phase.RELEASE_PRESS:
            return self._Enter(s, Phase.SETTLE, t) if elapsed >= timing.press_duration else s
        if phase == Phase.SETTLE:
            if not seen.gripper_closed or elapsed >= SETTLE_TIMEOUT:
                return self._Enter(s, Phase.WAIT_TARGET, t)
            return s
        raise AssertionError(f"Unknown phase {phase}")

    # The eyes.
    def _Saccade(self, s: _OperatorState, target: GazeTarget, t: float, rng) -> _OperatorState:
        gaze = self._profile.gaze
        offsets = np.deg2rad(gaze.fixation_offset_deg) * rng.standard_normal((2, 2))
        fixation = max(gaze.min_fixation, rng.exponential(1.0 / gaze.saccade_rate))
        return s.evolve(
            gaze_target=int(target),
            gaze_offsets=offsets,
            next_saccade=t + fixation,
            glance_end=t + gaze.glance_duration,
        )

    def _UpdateGaze(self, s: _OperatorState, seen: _Seen, rng) -> _OperatorState:
        gaze, t = self._profile.gaze, seen.time
        attending = (
            s.phase != Phase.WAIT_TARGET
            and s.target_index >= 0
            and t >= s.target_onset + gaze.saccade_latency
        )
        default = GazeTarget.TARGET if attending else GazeTarget.GRIPPER
        current = GazeTarget(s.gaze_target)
        if current == GazeTarget.GLANCE:
            if default == GazeTarget.GRIPPER:
                return s.evolve(gaze_target=int(GazeTarget.GRIPPER))  # Already looking.
            return self._Saccade(s, default, t, rng) if t >= s.glance_end else s
        if current != default:
            return self._Saccade(s, default, t, rng)
        if t < s.next_saccade:
            return s
        glance = default == GazeTarget.TARGET and rng.random() < self._GlanceProbability(s)
        return self._Saccade(s, GazeTarget.GLANCE if glance else default, t, rng)

    def _GlanceProbability(self, s: _OperatorState) -> float:
        """The chance that the next saccade goes to the gripper: the transport's, or once the
        hand has first stopped near the target, the alignment's (when the profile sets it)."""
        gaze = self._profile.gaze
        aligning = s.phase in _ALIGNMENT_PHASES or (
            s.phase in _APPROACH_PHASES and s.corrections > 0
        )
        if aligning and gaze.alignment_glance_probability is not None:
            return gaze.alignment_glance_probability
        return gaze.gripper_glance_probability

    # The message.
    def _Message(self, s: _OperatorState, seen: _Seen, rng) -> OperatorInput:
        t, profile = seen.time, self._profile
        A_T, offset = self._calibration.A.T, self._calibration.offset
        head = self._Head(t)
        if s.gaze_target == GazeTarget.TARGET and 0 <= s.target_index < len(seen.objects):
            fixation_R = seen.objects[s.target_index]
        else:
            fixation_R = seen.tcp
        jitter = np.deg2rad(profile.gaze.jitter_deg) * rng.standard_normal((2, 2))
        left, d_left, right, d_right = EyeRays(
            head,
            self._head_right_H,
            profile.head.ipd,
            A_T @ (fixation_R - offset),
            self._up_H,
            s.gaze_offsets[0] + jitter[0],
            s.gaze_offsets[1] + jitter[1],
        )
        hand = (
            self._Hand(s, t)
            + self._tremor(t)
            + self._drift(t)
            + profile.hand.tracking_noise * rng.standard_normal(3)
        )
        phase = Phase(s.phase)
        return OperatorInput(
            time=t,
            controller_position=hand,
            grip=phase in _GRIP_PHASES,
            button_a=phase in _BUTTON_A_PHASES,
            head_position=head,
            head_orientation=self._head_quaternion.copy(),
            gaze_left_origin=left,
            gaze_left_direction=d_left,
            gaze_right_origin=right,
            gaze_right_direction=d_right,
        )
