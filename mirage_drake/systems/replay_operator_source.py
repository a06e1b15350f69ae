"""ReplayOperatorSource: the operator input of a session log, played back in a new simulation."""

from __future__ import annotations

import bisect
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.errors import RecordingError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.recording.encoding import decode_operator_input
from mirage_drake.recording.mcap import Recording, read_recording

TIME_TOLERANCE_S = 1e-9  # Event times and recorded stamps that differ by less are the same.
TIME_STAMPS = ("frame", "log")


class ReplayOperatorSource(LeafSystem):
    """Plays back recorded OperatorInput frames, sampled like a headset stream.

    A periodic unrestricted update at the recorded rate (and one at initialization) sets the
    state to the recorded frame whose time stamp is the latest at or before the context time
    (a zero-order hold), so downstream systems see what they saw when the log was made: the
    same frames at the same instants, in the same order relative to their own updates.

    Time stamps: with ``time_stamps="frame"`` (the default) a frame is placed at its own
    ``OperatorInput.time``, which the package's sources set to the simulation time when they
    sample. The MCAP log time is one recorder period later (a Drake publish sees values
    before the same instant's updates), so ``time_stamps="log"`` replays one frame late; use
    it only for sources whose frames carry another clock (e.g. a headset's).

    Before the first frame the first frame is output released (``grip`` and ``button_a``
    False). From the first update after the last frame, the last frame is held released
    (the replayed operator lets go, stamped with the context time) and ``finished`` is 1.

    Ports:
        output ``operator_input`` (OperatorInput): abstract state, no direct feedthrough.
        output ``finished`` (1): 0 while frames remain, 1 after the last one.
    """

    def __init__(
        self,
        recording_or_path: Recording | str | Path,
        topic: str = "/operator/input",
        *,
        rate: float | None = None,
        time_stamps: str = "frame",
    ):
        """
        Args:
            recording_or_path: A Recording, or the MCAP file to read.
            topic: The topic of the OperatorInput frames.
            rate: Sampling rate (Hz). Default: the recording's frame rate (the median frame
                interval, rounded to 1 mHz so that 90 Hz gives exactly the period 1/90).
            time_stamps: "frame" (``OperatorInput.time``) or "log" (MCAP log time).

        Raises:
            RecordingError: The file cannot be read, the topic is absent (the message names
                the topics there are) or empty, or the frames' time stamps cannot place them.
        """
        super().__init__()
        if time_stamps not in TIME_STAMPS:
            raise RecordingError(
                f"ReplayOperatorSource: time_stamps must be one of "
                f"{TIME_STAMPS}; got {time_stamps!r}."
            )
        recording = (
            recording_or_path
            if isinstance(recording_or_path, Recording)
            else read_recording(recording_or_path)
        )
        messages = recording.messages(topic)
        if not messages:
            raise RecordingError(f"{recording.path}: the topic {topic} has no messages.")
        frames = [decode_operator_input(message) for _, message in messages]
        log_times = [t for t, _ in messages]
        if time_stamps == "frame":
            _CheckFrameStamps(recording, topic, frames, log_times)
            stamps = [frame.time for frame in frames]
        else:
            stamps = log_times
        # One frame per stamp (the recorder may log a frame twice); the last one logged wins.
        by_stamp = dict(zip(stamps, frames, strict=True))
        self._times = sorted(by_stamp)
        self._frames = tuple(by_stamp[t] for t in self._times)
        if rate is None:
            rate = _FrameRate(self._times)
        if not rate > 0:
            raise RecordingError(f"ReplayOperatorSource: rate must be positive; got {rate}.")
        self._period = 1.0 / rate
        self._frame_state = self.DeclareAbstractState(
            AbstractValue.Make(_Released(self._frames[0], self._times[0]))
        )
        self._finished_state = self.DeclareDiscreteState(1)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Sample)
        self._operator_input_port = self.DeclareStateOutputPort("operator_input", self._frame_state)
        self._finished_port = self.DeclareStateOutputPort("finished", self._finished_state)

    @property
    def period(self) -> float:
        """The sampling period (s)."""
        return self._period

    @property
    def start_time(self) -> float:
        """The time stamp of the first frame (s)."""
        return self._times[0]

    @property
    def end_time(self) -> float:
        """The time stamp of the last frame (s); ``finished`` is 1 one period later."""
        return self._times[-1]

    def get_operator_input_output_port(self):
        return self._operator_input_port

    def get_finished_output_port(self):
        return self._finished_port

    def FrameAt(self, time_s: float) -> tuple[OperatorInput, bool]:
        """The frame the source holds from an update at ``time_s``, and whether it finished."""
        i = bisect.bisect_right(self._times, time_s + TIME_TOLERANCE_S) - 1
        if i < 0:
            return _Released(self._frames[0], time_s), False
        if i == len(self._times) - 1 and time_s > self._times[-1] + TIME_TOLERANCE_S:
            return _Released(self._frames[-1], time_s), True
        return self._frames[i], False

    def _Sample(self, context, state) -> None:
        frame, finished = self.FrameAt(context.get_time())
        state.get_mutable_abstract_state(int(self._frame_state)).set_value(frame)
        state.get_mutable_discrete_state(int(self._finished_state)).SetAtIndex(0, float(finished))


def _Released(frame: OperatorInput, time_s: float) -> OperatorInput:
    return frame.evolve(time=float(time_s), grip=False, button_a=False)


def _FrameRate(times: list[float]) -> float:
    if len(times) < 2:
        return 90.0  # One frame: any rate holds it; use the headset's.
    return round(1.0 / float(np.median(np.diff(times))), 3)


def _CheckFrameStamps(
    recording: Recording, topic: str, frames: list[OperatorInput], log_times: list[float]
) -> None:
    """Frame stamps must be simulation times: not decreasing, never after their log time."""
    stamps = np.array([frame.time for frame in frames])
    hint = (
        "; replay by log time with ReplayOperatorSource(..., time_stamps='log') if the "
        "frames carry another clock"
    )
    if not np.all(np.isfinite(stamps)):
        raise RecordingError(
            f"{recording.path}: {topic} has frames without a finite time stamp{hint}."
        )
    if np.any(np.diff(stamps) < 0):
        raise RecordingError(
            f"{recording.path}: the frame time stamps of {topic} go backwards{hint}."
        )
    if np.any(stamps > np.array(log_times) + 1e-6):
        raise RecordingError(
            f"{recording.path}: frames of {topic} are stamped after the "
            f"simulation time they were logged at{hint}."
        )
    if len(stamps) > 2 and stamps[0] == stamps[-1]:
        raise RecordingError(
            f"{recording.path}: every frame of {topic} has the time stamp "
            f"{stamps[0]} (its source does not stamp frames){hint}."
        )
