"""The operator's input message: what a headset (or a stand-in for one) sends each frame.

Poses and gaze are in the headset's world frame {H} as Unity gives them: left-handed, y up,
metres; quaternions in (w, x, y, z) order. ``mirage_drake.core.frames`` converts them to the robot's
right-handed base frame at the boundary of each system that uses them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from mirage_drake.core.immutable import Immutable

# s without a valid input frame after which a network source takes control away from its
# headset (the scenario's operator.control_lease_s; the server's default).
DEFAULT_CONTROL_LEASE_S = 3.0


def _zeros3() -> np.ndarray:
    return np.zeros(3)


def _identity_quaternion() -> np.ndarray:
    return np.array([1.0, 0.0, 0.0, 0.0])


def _forward() -> np.ndarray:
    return np.array([0.0, 0.0, 1.0])  # Unity's forward axis.


@dataclass(frozen=True)
class OperatorInput(Immutable):
    """One frame of operator input (SI units, headset frame {H}).

    Attributes:
        time: Time stamp of the frame (s), on the headset's clock or the simulation's.
        controller_position: Right controller position (m), shape (3,).
        controller_orientation: Right controller orientation, unit quaternion (w, x, y, z).
        grip: The grip button, held = clutch engaged (the robot follows the hand).
        button_a: The A button, pressed = grasp request.
        head_position: Headset position (m), shape (3,).
        head_orientation: Headset orientation, unit quaternion (w, x, y, z).
        gaze_left_origin / gaze_right_origin: Eye positions (m), shape (3,).
        gaze_left_direction / gaze_right_direction: Unit gaze directions, shape (3,).
        tracking_valid: False when the headset lost tracking; systems then hold.

    Frozen: a new frame is a new object (``evolve``), so Drake can share it
    between state copies instead of deep-copying it every tick.
    """

    time: float = 0.0
    controller_position: np.ndarray = field(default_factory=_zeros3)
    controller_orientation: np.ndarray = field(default_factory=_identity_quaternion)
    grip: bool = False
    button_a: bool = False
    head_position: np.ndarray = field(default_factory=_zeros3)
    head_orientation: np.ndarray = field(default_factory=_identity_quaternion)
    gaze_left_origin: np.ndarray = field(default_factory=_zeros3)
    gaze_left_direction: np.ndarray = field(default_factory=_forward)
    gaze_right_origin: np.ndarray = field(default_factory=_zeros3)
    gaze_right_direction: np.ndarray = field(default_factory=_forward)
    tracking_valid: bool = True

    def is_finite(self) -> bool:
        """True when every number in the message is finite (a NaN frame must be ignored).

        Several systems ask every control tick while a frame lives for several ticks, so the
        answer is computed once per message and kept (the message is frozen).
        """
        finite = self.__dict__.get("_is_finite")
        if finite is None:
            try:
                values = np.concatenate([np.asarray(getattr(self, name), dtype=float).ravel()
                                         for name in _NUMERIC_FIELDS])
                finite = bool(np.isfinite(values).all())
            except (TypeError, ValueError):  # Not numbers at all.
                finite = False
            object.__setattr__(self, "_is_finite", finite)
        return finite

    def gaze_vector(self) -> np.ndarray:
        """The 12 gaze values MMIPN takes: left origin, left direction, right origin, right
        direction (headset frame)."""
        return np.concatenate([self.gaze_left_origin, self.gaze_left_direction,
                               self.gaze_right_origin, self.gaze_right_direction])


# Every field that holds numbers (all but the buttons and the tracking flag).
_NUMERIC_FIELDS = tuple(f.name for f in fields(OperatorInput)
                        if f.name not in ("grip", "button_a", "tracking_valid"))
