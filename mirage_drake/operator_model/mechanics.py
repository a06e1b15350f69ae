"""What the simulated operator did in one attempt, and why: the mechanics a study reports.

The simulated operator (``SimulatedOperator``) keeps an ``AttemptMechanics`` for the attempt
it is making and shows it on its ``mechanics`` output; the task runner stores it with each
attempt's event, and a study's rows carry its sums (``MechanicsSummary``). Nothing here
changes what the operator does: it is bookkeeping of the decisions the operator model makes.

- Each *look* after a stroke (the ``ASSESS`` phase) is a judgment of where the TCP is; it
  counts as judging a moving TCP when the TCP moved faster than ``MOVING_TCP_SPEED`` over the
  last headset sample (the robot was still settling: the admittance, the servo).
- Each *corrective stroke* has a kind, the largest part of the misalignment it corrects in the
  robot frame: ``height`` (vertical), ``depth`` (horizontal, along the viewing ray from the
  eyes to the target) or ``sideways`` (horizontal, across it); its size is that
  misalignment's length.
- The attempt's time, from its prompt to the grasp decision, in four parts: ``react`` (the
  reaction time), ``transport`` (the first stroke to the first look, re-clutching included),
  ``correcting`` (the looks and the corrective strokes), ``verifying`` (holding still before
  pressing A).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

MOVING_TCP_SPEED = 0.005  # m/s: slower than this the TCP looks still to a person.
CORRECTION_KINDS = ("height", "depth", "sideways")
TIME_PARTS = ("react", "transport", "correcting", "verifying")


def TimePart(phase: str, assessed: bool) -> str | None:
    """The part of an attempt's time the operator's phase (``Phase``'s name) is spent in;
    the moves before the first look are transport, after it correcting."""
    if phase in ("ENGAGE", "STROKE", "RELEASE", "RETURN"):
        return "correcting" if assessed else "transport"
    return {"REACT": "react", "ASSESS": "correcting", "VERIFY": "verifying"}.get(phase)


@dataclass(frozen=True)
class Correction:
    """One corrective stroke."""

    time: float  # s, when the operator decided it.
    kind: str  # One of CORRECTION_KINDS.
    size_m: float  # The perceived misalignment it corrects (robot frame, m).
    tcp_speed_m_s: float  # The TCP's speed when the operator judged it.


@dataclass(frozen=True)
class AttemptMechanics:
    """The mechanics of one attempt so far (see the module's docstring)."""

    corrections: tuple[Correction, ...] = ()
    judgments: int = 0  # Looks after a stroke.
    judged_moving: int = 0  # Of those, looks at a TCP still moving.
    seconds: tuple[float, ...] = (0.0,) * len(TIME_PARTS)  # In TIME_PARTS order.

    def Judged(self, tcp_speed: float) -> AttemptMechanics:
        return replace(self, judgments=self.judgments + 1,
                       judged_moving=self.judged_moving + int(tcp_speed > MOVING_TCP_SPEED))

    def Corrected(self, correction: Correction) -> AttemptMechanics:
        return replace(self, corrections=(*self.corrections, correction))

    def Spent(self, part: str | None, seconds: float) -> AttemptMechanics:
        if part is None or seconds <= 0:
            return self
        index = TIME_PARTS.index(part)
        return replace(self, seconds=tuple(v + seconds if i == index else v
                                           for i, v in enumerate(self.seconds)))

    def AsDict(self) -> dict:
        """JSON-ready: what an attempt event's ``mechanics`` holds."""
        return {"corrections": [{"time": c.time, "kind": c.kind, "size_m": c.size_m,
                                 "tcp_speed_m_s": c.tcp_speed_m_s} for c in self.corrections],
                "judgments": self.judgments, "judged_moving": self.judged_moving,
                "seconds": dict(zip(TIME_PARTS, self.seconds, strict=True))}


def CorrectionKind(error_R, eye_R, target_R) -> str:
    """The largest part of a misalignment (robot frame): height, depth (horizontal, along the
    eyes' line to the target) or sideways (horizontal, across it)."""
    error = np.asarray(error_R, dtype=float)
    view = np.asarray(target_R, dtype=float)[:2] - np.asarray(eye_R, dtype=float)[:2]
    view = view / max(float(np.linalg.norm(view)), 1e-12)
    depth = abs(float(error[:2] @ view))
    sideways = abs(float(error[0] * view[1] - error[1] * view[0]))
    parts = {"height": abs(float(error[2])), "depth": depth, "sideways": sideways}
    return max(CORRECTION_KINDS, key=lambda kind: parts[kind])


# The columns a study's row gets from its attempts' mechanics, per attempt with a decision.
MECHANICS_METRICS = ("corrections_per_attempt",
                     *(f"{kind}_corrections_per_attempt" for kind in CORRECTION_KINDS),
                     "mean_correction_mm", "judged_moving_fraction",
                     *(f"{part}_s_per_attempt" for part in TIME_PARTS))


def MechanicsSummary(events: list[dict]) -> dict:
    """The run's mechanics, from the attempt events that carry them (a simulated operator's):
    per attempt, the corrective strokes (all and by kind), their mean size, the fraction of
    looks at a moving TCP and the seconds in each part. None where no attempt carries them."""
    rows = [e["mechanics"] for e in events if e["type"] == "attempt" and "mechanics" in e]
    if not rows:
        return dict.fromkeys(MECHANICS_METRICS)
    n = len(rows)
    corrections = [c for row in rows for c in row["corrections"]]
    judgments = sum(row["judgments"] for row in rows)
    summary = {"corrections_per_attempt": len(corrections) / n}
    for kind in CORRECTION_KINDS:
        summary[f"{kind}_corrections_per_attempt"] = sum(
            c["kind"] == kind for c in corrections) / n
    summary["mean_correction_mm"] = (1000 * float(np.mean([c["size_m"] for c in corrections]))
                                     if corrections else None)
    summary["judged_moving_fraction"] = (sum(row["judged_moving"] for row in rows) / judgments
                                         if judgments else None)
    for part in TIME_PARTS:
        summary[f"{part}_s_per_attempt"] = sum(row["seconds"][part] for row in rows) / n
    return summary
