"""McapRecorder: samples input ports at fixed rates and writes them to a session log (MCAP)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from mirage_drake.core.errors import RecordingError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.recording.encoding import (
    encode_object_positions,
    encode_operator_input,
    encode_pose,
    encode_vector,
)
from mirage_drake.recording.mcap import RecordingWriter
from mirage_drake.recording.schemas import (
    OBJECT_POSITIONS_SCHEMA,
    OPERATOR_INPUT_SCHEMA,
    POSE_SCHEMA,
    VECTOR_SCHEMA,
    vector_schema,
)

KINDS = ("vector", "abstract")


@dataclass(frozen=True)
class Channel:
    """One topic of a McapRecorder: which input port it reads, how often, how it is encoded.

    Attributes:
        topic: The MCAP topic (e.g. "/robot/joint_positions"). The input port is named after
            it: "/" becomes "_" and the leading "_" goes ("robot_joint_positions").
        period_s: Sampling period (s, > 0).
        kind: "vector" (a vector input port of ``size``) or "abstract" (an abstract input
            port whose value type is that of ``model_value``).
        encode: Value -> JSON-ready dict. Required for "abstract"; for "vector" the default
            writes ``{"data": [...]}``.
        size: The vector port's size (``kind="vector"`` only).
        schema: The topic's JSON Schema (default: ``mirage.Vector`` for vectors, none for
            abstract values).
        model_value: A value of the abstract port's type (``OperatorInput()``,
            ``RigidTransform()``, ``np.zeros((0, 3))``...).
    """

    topic: str
    period_s: float
    kind: str
    encode: Callable[[Any], dict] | None = None
    size: int | None = None
    schema: dict | None = None
    model_value: Any = None

    @property
    def port_name(self) -> str:
        """The name of the input port that feeds this topic."""
        return self.topic.replace("/", "_").lstrip("_")


class McapRecorder(LeafSystem):
    """Writes its inputs to a RecordingWriter, each at its channel's period.

    Every distinct period gets one periodic publish event (offset 0) that writes the channels
    of that period. The Simulator handles those due at the initial time during
    ``Initialize()``; an initialization publish event writes the channels whose grid misses a
    non-zero start time. Either way the initial time is in the log once per channel. Writing
    is the events' side effect; the system has no state and no outputs. An input that is
    neither connected nor fixed is skipped.

    What a publish at time t sees: Drake handles the publish events of a time after that
    time's discrete and unrestricted updates would have been due but before they run, so a
    value that a system updates at the same instants as the recorder samples appears in the
    log one period late (a 90 Hz operator frame stamped t - 1/90 is logged at t). The frame's
    own time stamp says when it was made; ``ReplayOperatorSource`` uses it.

    Ports:
        input ``<port_name>`` per channel: a vector (``size``) or an abstract value.
    """

    def __init__(self, writer: RecordingWriter, channels: Sequence[Channel]):
        """
        Args:
            writer: Where the messages go; the caller closes it after the simulation.
            channels: The topics to record (distinct topics and port names).

        Raises:
            RecordingError: A channel is malformed (unknown kind, no size or model value, no
                encoder for an abstract value, non-positive period, repeated topic).
        """
        super().__init__()
        self._writer = writer
        self._channels = tuple(channels)
        self._ports = {}
        for channel in self._channels:
            _Validate(channel)
            if channel.topic in self._ports:
                raise RecordingError(f"McapRecorder: the topic {channel.topic} is given twice.")
            if self.HasInputPort(channel.port_name):
                raise RecordingError(
                    f"McapRecorder: topics {channel.topic} and another map to "
                    f"the same port name {channel.port_name!r}."
                )
            if channel.kind == "vector":
                port = self.DeclareVectorInputPort(channel.port_name, channel.size)
            else:
                port = self.DeclareAbstractInputPort(
                    channel.port_name, AbstractValue.Make(channel.model_value)
                )
            self._ports[channel.topic] = port
        periods = sorted({channel.period_s for channel in self._channels})
        for period in periods:
            group = tuple(c for c in self._channels if c.period_s == period)
            # Offset 0, as every periodic event of the package: the recorder then samples at
            # the very instants (the same floating-point times) as the systems it records.
            self.DeclarePeriodicPublishEvent(
                period, 0.0, lambda context, group=group: self._Write(context, group)
            )
        self.DeclareInitializationPublishEvent(self._WriteInitial)

    @property
    def channels(self) -> tuple[Channel, ...]:
        """The channels, in the order given."""
        return self._channels

    def get_input_port_for_topic(self, topic: str):
        """The input port that feeds ``topic``."""
        try:
            return self._ports[topic]
        except KeyError:
            raise RecordingError(
                f"McapRecorder has no topic {topic}; it has {', '.join(self._ports)}."
            ) from None

    def _WriteInitial(self, context) -> None:
        # The Simulator's initialization also handles the periodic publishes due at the
        # initial time (t = 0 is on every grid), so this writes only the channels whose grid
        # misses a start time t0 != 0: each channel has t0 in the log exactly once.
        t0 = context.get_time()
        self._Write(context, [c for c in self._channels if not _OnGrid(t0, c.period_s)])

    def _Write(self, context, channels: Sequence[Channel]) -> None:
        time_s = context.get_time()
        for channel in channels:
            port = self._ports[channel.topic]
            if not port.HasValue(context):
                continue
            value = port.Eval(context)
            encode = channel.encode or encode_vector
            self._writer.write(channel.topic, time_s, encode(value), channel.schema)


def _OnGrid(time_s: float, period_s: float) -> bool:
    """True when a periodic event of ``period_s`` with offset 0 is due at ``time_s``."""
    n = round(time_s / period_s)
    return abs(time_s - n * period_s) <= 1e-9 * max(1.0, abs(time_s))


def _Validate(channel: Channel) -> None:
    where = f"McapRecorder channel {channel.topic!r}"
    if not channel.topic or not channel.port_name:
        raise RecordingError(f"{where}: a topic needs a name (e.g. '/robot/joint_positions').")
    if not channel.period_s > 0:
        raise RecordingError(f"{where}: period_s must be positive; got {channel.period_s}.")
    if channel.kind not in KINDS:
        raise RecordingError(f"{where}: kind must be one of {KINDS}; got {channel.kind!r}.")
    if channel.kind == "vector" and not (channel.size and channel.size > 0):
        raise RecordingError(f"{where}: a vector channel needs size > 0; got {channel.size}.")
    if channel.kind == "abstract":
        if channel.model_value is None:
            raise RecordingError(
                f"{where}: an abstract channel needs a model_value (e.g. "
                "OperatorInput() or RigidTransform())."
            )
        if channel.encode is None:
            raise RecordingError(f"{where}: an abstract channel needs an encode function.")


def VectorChannel(
    topic: str,
    period_s: float,
    size: int,
    title: str = "mirage.Vector",
    description: str = "A vector",
) -> Channel:
    """A vector channel whose schema names the quantity and its unit."""
    schema = (
        VECTOR_SCHEMA
        if title == "mirage.Vector" and description == "A vector"
        else vector_schema(title, description)
    )
    return Channel(topic, period_s, "vector", size=size, schema=schema)


def TeleopChannels(
    headset_rate: float = 90.0, rate: float = 100.0, objects_rate: float = 10.0
) -> list[tuple[str, Channel]]:
    """The topics ``AddTeleopRecorder`` records, each with the diagram output that feeds it.

    Args:
        headset_rate: Operator input rate (Hz).
        rate: Robot, mode and IK rate (Hz).
        objects_rate: Object positions rate (Hz).

    Returns:
        (exported output port name, channel) pairs.
    """
    p, p_head, p_obj = 1.0 / rate, 1.0 / headset_rate, 1.0 / objects_rate
    return [
        (
            "operator_input",
            Channel(
                "/operator/input",
                p_head,
                "abstract",
                encode=encode_operator_input,
                schema=OPERATOR_INPUT_SCHEMA,
                model_value=OperatorInput(),
            ),
        ),
        (
            "ur5e.position_measured",
            VectorChannel(
                "/robot/joint_positions",
                p,
                6,
                "mirage.JointPositions",
                "UR5e measured joint angles (rad), base to wrist 3",
            ),
        ),
        (
            "ur5e.velocity_estimated",
            VectorChannel(
                "/robot/joint_velocities",
                p,
                6,
                "mirage.JointVelocities",
                "UR5e estimated joint velocities (rad/s), base to wrist 3",
            ),
        ),
        (
            "ur5e.position_commanded",
            VectorChannel(
                "/robot/joint_commands",
                p,
                6,
                "mirage.JointCommands",
                "UR5e joint angles sent to the robot (rad), base to wrist 3",
            ),
        ),
        (
            "gripper.position_measured",
            VectorChannel(
                "/gripper/opening",
                p,
                1,
                "mirage.GripperOpening",
                "Robotiq 2F-85 measured opening (m, 0 to 0.085)",
            ),
        ),
        (
            "X_RT_measured",
            Channel(
                "/robot/tcp_pose",
                p,
                "abstract",
                encode=encode_pose,
                schema=POSE_SCHEMA,
                model_value=RigidTransform(),
            ),
        ),
        (
            "X_RT_guarded",
            Channel(
                "/robot/tcp_target",
                p,
                "abstract",
                encode=encode_pose,
                schema=POSE_SCHEMA,
                model_value=RigidTransform(),
            ),
        ),
        (
            "supervised",
            VectorChannel(
                "/mode/supervised",
                p,
                1,
                "mirage.Flag",
                "1 while the supervised grasp runs, 0 under direct shared control",
            ),
        ),
        (
            "clutch_engaged",
            VectorChannel(
                "/mode/clutch_engaged",
                p,
                1,
                "mirage.Flag",
                "1 while the clutch (grip) makes the robot follow the hand",
            ),
        ),
        (
            "grasp_target",
            VectorChannel(
                "/mode/grasp_target",
                p,
                3,
                "mirage.Point",
                "The planned grasp position in the robot base frame {R} (m)",
            ),
        ),
        (
            "ik_status",
            VectorChannel(
                "/ik/status",
                p,
                1,
                "mirage.IkStatus",
                "UrAnalyticIK status code (see mirage_drake.systems.ur_analytic_ik)",
            ),
        ),
        (
            "objects.positions",
            Channel(
                "/objects/positions",
                p_obj,
                "abstract",
                encode=encode_object_positions,
                schema=OBJECT_POSITIONS_SCHEMA,
                model_value=np.zeros((0, 3)),
            ),
        ),
    ]


def AddTeleopRecorder(
    builder: DiagramBuilder,
    teleop_diagram: Diagram,
    writer: RecordingWriter,
    headset_rate: float = 90.0,
    *,
    rate: float = 100.0,
    objects_rate: float = 10.0,
) -> McapRecorder:
    """Adds a McapRecorder named "recorder" that logs a teleop diagram's exported outputs.

    Topics (from ``MakeTeleopDiagram``'s outputs): ``/operator/input`` (``operator_input``,
    at ``headset_rate``); at ``rate``: ``/robot/joint_positions``
    (``ur5e.position_measured``), ``/robot/joint_velocities`` (``ur5e.velocity_estimated``),
    ``/robot/joint_commands`` (``ur5e.position_commanded``), ``/gripper/opening``
    (``gripper.position_measured``), ``/robot/tcp_pose`` (``X_RT_measured``, foxglove.Pose),
    ``/robot/tcp_target`` (``X_RT_guarded``, foxglove.Pose), ``/mode/supervised``,
    ``/mode/clutch_engaged``, ``/mode/grasp_target``, ``/ik/status``; at ``objects_rate``:
    ``/objects/positions`` (``objects.positions``).

    Args:
        builder: The builder that already holds ``teleop_diagram``.
        teleop_diagram: A diagram exporting the outputs above.
        writer: The open log; close it after the simulation.
        headset_rate, rate, objects_rate: Sampling rates (Hz).

    Raises:
        RecordingError: ``teleop_diagram`` lacks some of the outputs (they are named).
    """
    pairs = TeleopChannels(headset_rate, rate, objects_rate)
    missing = [name for name, _ in pairs if not teleop_diagram.HasOutputPort(name)]
    if missing:
        raise RecordingError(
            f"AddTeleopRecorder: the diagram {teleop_diagram.get_name()!r} does not export "
            f"{', '.join(missing)}; MakeTeleopDiagram exports them."
        )
    recorder = builder.AddNamedSystem("recorder", McapRecorder(writer, [c for _, c in pairs]))
    for name, channel in pairs:
        builder.Connect(
            teleop_diagram.GetOutputPort(name), recorder.get_input_port_for_topic(channel.topic)
        )
    return recorder
