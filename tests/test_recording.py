"""Session logs: the MCAP format, crash safety, McapRecorder, AddTeleopRecorder and replay."""

import gc
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import fields, replace

import numpy as np
import pytest
from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from mirage_drake.cli.main import main
from mirage_drake.core.errors import RecordingError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.recording.encoding import (
    decode_compressed_image,
    decode_object_positions,
    decode_operator_input,
    decode_pose,
    decode_vector,
    encode_compressed_image,
    encode_object_positions,
    encode_operator_input,
    encode_pose,
    encode_vector,
)
from mirage_drake.recording.mcap import RecordingWriter, RecoverRecording, read_recording
from mirage_drake.recording.schemas import (
    COMPRESSED_IMAGE_SCHEMA,
    OBJECT_POSITIONS_SCHEMA,
    OPERATOR_INPUT_SCHEMA,
    POSE_SCHEMA,
    vector_schema,
)
from mirage_drake.systems.mcap_recorder import (
    AddTeleopRecorder,
    Channel,
    McapRecorder,
    VectorChannel,
)
from mirage_drake.systems.replay_operator_source import ReplayOperatorSource
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

RATE = 90.0


def _script(t: float) -> OperatorInput:
    """A hand that moves, holds the grip from 0.1 s to 0.3 s and presses A after 0.25 s."""
    return OperatorInput(
        controller_position=np.array([0.1 * t, 1.2 + 0.05 * np.sin(10 * t), 0.3]),
        controller_orientation=RollPitchYaw(0.0, t, 0.0).ToQuaternion().wxyz(),
        grip=0.1 < t < 0.3,
        button_a=t > 0.25,
        head_position=np.array([0.0, 1.6, -0.2]),
        gaze_left_direction=np.array([0.0, -np.sin(t), np.cos(t)]),
    )


def _frame_at(t: float) -> OperatorInput:
    """What ScriptedOperatorSource holds after its sample at ``t``."""
    return replace(_script(t), time=t)


def _assert_same_frame(actual: OperatorInput, expected: OperatorInput) -> None:
    for f in fields(OperatorInput):
        a, e = getattr(actual, f.name), getattr(expected, f.name)
        if isinstance(e, np.ndarray):
            np.testing.assert_array_equal(a, e, err_msg=f.name)
        else:
            assert a == e, f.name


def _operator_channel() -> Channel:
    return Channel(
        "/operator/input",
        1.0 / RATE,
        "abstract",
        encode=encode_operator_input,
        schema=OPERATOR_INPUT_SCHEMA,
        model_value=OperatorInput(),
    )


def _record_script(path, duration: float) -> None:
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("operator_source", ScriptedOperatorSource(_script, RATE))
    with RecordingWriter(path) as writer:
        recorder = builder.AddNamedSystem("recorder", McapRecorder(writer, [_operator_channel()]))
        builder.Connect(
            source.get_output_port(), recorder.get_input_port_for_topic("/operator/input")
        )
        Simulator(builder.Build()).AdvanceTo(duration)


def test_round_trip_keeps_every_message_schema_and_metadata(tmp_path):
    """What the writer writes, the reader gives back equal; the closed file has a summary."""
    path = tmp_path / "session.mcap"
    frames = [_frame_at(k / RATE) for k in range(5)]
    frames.append(
        replace(frames[-1], time=5 / RATE, controller_position=np.array([np.nan, 1.0, 2.0]))
    )  # NaN -> null.
    X = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [0.1, 0.45, 0.2])
    image = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    objects = np.array([[0.1, 0.5, 0.025], [-0.1, 0.6, 0.025]])
    q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    metadata = {"condition": "va", "scenario": "teleop:\n  condition: va\n", "seed": 7}
    joint_schema = vector_schema("mirage.JointPositions", "UR5e joint angles (rad)")
    with RecordingWriter(path, metadata=metadata) as writer:
        for frame in frames:
            writer.write(
                "/operator/input", frame.time, encode_operator_input(frame), OPERATOR_INPUT_SCHEMA
            )
        writer.write("/robot/tcp_pose", 0.01, encode_pose(X), POSE_SCHEMA)
        writer.write("/robot/joint_positions", 0.01, encode_vector(q), joint_schema)
        writer.write(
            "/objects/positions", 0.1, encode_object_positions(objects), OBJECT_POSITIONS_SCHEMA
        )
        writer.write(
            "/camera/operator_view",
            0.2,
            encode_compressed_image(image, 0.2),
            COMPRESSED_IMAGE_SCHEMA,
        )
        writer.write("/task/events", 0.3, {"type": "attempt", "outcome": "success"})

    recording = read_recording(path)
    assert not recording.truncated and recording.error is None
    assert recording.topics == sorted(
        [
            "/operator/input",
            "/robot/tcp_pose",
            "/objects/positions",
            "/robot/joint_positions",
            "/camera/operator_view",
            "/task/events",
        ]
    )
    assert recording.metadata["condition"] == "va"
    assert recording.metadata["scenario"] == metadata["scenario"]
    assert recording.metadata["seed"] == "7"  # MCAP metadata values are strings.
    assert "version" in recording.metadata
    read_frames = recording.messages("/operator/input")
    assert [t for t, _ in read_frames] == pytest.approx([f.time for f in frames], abs=1e-9)
    for (_, message), frame in zip(read_frames, frames, strict=True):
        _assert_same_frame(decode_operator_input(message), frame)
    ((t, pose),) = recording.messages("/robot/tcp_pose")
    assert t == pytest.approx(0.01)
    np.testing.assert_allclose(decode_pose(pose).GetAsMatrix4(), X.GetAsMatrix4(), atol=1e-15)
    np.testing.assert_array_equal(
        decode_vector(recording.messages("/robot/joint_positions")[0][1]), q
    )
    np.testing.assert_array_equal(
        decode_object_positions(recording.messages("/objects/positions")[0][1]), objects
    )
    ((_, png),) = recording.messages("/camera/operator_view")
    assert png["format"] == "png" and png["timestamp"] == {"sec": 0, "nsec": 200_000_000}
    np.testing.assert_array_equal(decode_compressed_image(png), image)
    assert recording.messages("/task/events")[0][1]["outcome"] == "success"
    assert recording.schema_name("/robot/tcp_pose") == "foxglove.Pose"
    assert recording.schema("/camera/operator_view") == COMPRESSED_IMAGE_SCHEMA
    assert recording.schema("/robot/joint_positions") == joint_schema
    assert recording.schema("/task/events") is None  # Schemaless JSON.

    with open(path, "rb") as f:  # The seeking reader needs the summary of a closed file.
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(frames) + 5
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert sum(1 for _ in reader.iter_messages()) == len(frames) + 5


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from mirage_drake.recording.mcap import RecordingWriter

    writer = RecordingWriter(sys.argv[1], metadata={"role": "killed"})
    print("ready", flush=True)
    start, i = time.monotonic(), 0
    while sys.argv[2] == "steady" or i < 10:  # 200 messages per second.
        writer.write("/counter", i * 0.005,
                     {"i": i, "wall": time.time(), "payload": [i * 0.5] * 8},
                     {"title": "test.Counter", "type": "object"})
        i += 1
        time.sleep(max(0.0, start + i * 0.005 - time.monotonic()))
    print("idle", flush=True)
    time.sleep(60)  # "idle": nothing more to write, until SIGKILL.
""")


def _run_and_kill(tmp_path, mode: str, wait_s: float):
    """Runs KILLED_WRITER, waits for its line ``ready`` (steady) or ``idle``, then ``wait_s``,
    then SIGKILLs it. Returns the log path and the wall time of the kill."""
    script = tmp_path / "writer.py"
    script.write_text(KILLED_WRITER)
    path = tmp_path / f"killed_{mode}.mcap"
    process = subprocess.Popen(
        [sys.executable, str(script), str(path), mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert process.stdout.readline().strip() == b"ready", process.stderr.read()
        if mode == "idle":
            assert process.stdout.readline().strip() == b"idle", process.stderr.read()
        time.sleep(wait_s)
        killed_at = time.time()
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return path, killed_at


def _assert_intact_counter(recording) -> list:
    messages = recording.messages("/counter")
    counters = [m["i"] for _, m in messages]
    assert counters == list(range(len(counters)))  # Nothing corrupt, nothing skipped.
    for t, m in messages:
        assert t == pytest.approx(m["i"] * 0.005, abs=1e-9)
        assert m["payload"] == [m["i"] * 0.5] * 8
    return messages


def test_killed_writer_leaves_a_readable_file_up_to_its_last_moments(tmp_path):
    """After SIGKILL the log has no footer, and every message up to ~0.6 s before the kill."""
    path, killed_at = _run_and_kill(tmp_path, "steady", 1.5)
    with pytest.raises(McapError):  # The seeking reader needs the footer.
        with open(path, "rb") as f:
            list(make_reader(f).iter_messages())

    recording = read_recording(path)
    assert recording.truncated and recording.error
    assert recording.metadata["role"] == "killed"
    messages = _assert_intact_counter(recording)
    assert messages[-1][1]["wall"] > killed_at - 0.6


def test_killed_idle_writer_has_flushed_everything_it_wrote(tmp_path):
    """A writer that stopped writing has its last messages on disk within ~0.5 s."""
    path, _ = _run_and_kill(tmp_path, "idle", 0.6)
    recording = read_recording(path)
    assert recording.truncated
    assert len(_assert_intact_counter(recording)) == 10


def _streamed_messages(path) -> list:
    """(topic, log time, publish time, sequence, bytes) of every complete message of ``path``
    in file order, by mcap's streaming reader (stopping at a cut)."""
    topics, messages = {}, []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, McapChannel):
                    topics[record.id] = record.topic
                elif isinstance(record, McapMessage):
                    messages.append(
                        (
                            topics[record.channel_id],
                            record.log_time,
                            record.publish_time,
                            record.sequence,
                            record.data,
                        )
                    )
        except McapError:  # The cut.
            pass
    return messages


def _seeking_reader_messages(path) -> list:
    """What ``_streamed_messages`` gives, by mcap's seeking reader (which needs the footer)."""
    with open(path, "rb") as f:
        return [
            (channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, channel, m in make_reader(f, validate_crcs=True).iter_messages()
        ]


def test_recover_gives_a_killed_recording_the_footer_the_seeking_reader_needs(tmp_path, capsys):
    """``mirage recover`` rewrites a SIGKILLed log; mcap's seeking reader, which fails on the
    cut file, reads from the copy its summary and the same messages the streaming read gives."""
    path, _ = _run_and_kill(tmp_path, "steady", 1.0)
    # The seeking reader reads the footer at a fixed place: the 37 bytes (footer and magic)
    # before the end. A killed file ends with the message index of its last chunk; there,
    # the bytes that would be the footer's record length hold the next entry's log time in
    # their high half, a length far beyond the reader's 4 GiB limit.
    with open(path, "rb") as f, pytest.raises(RecordLengthLimitExceeded):
        make_reader(f).get_summary()
    expected = _streamed_messages(path)
    assert len(expected) > 50 and {topic for topic, *_ in expected} == {"/counter"}

    out = tmp_path / "recovered.mcap"
    assert main(["recover", str(path), str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line and "was cut" in line
    assert f"recovered {len(expected)} messages on 1 topic into {out}" in line

    assert _seeking_reader_messages(out) == expected  # Topics, order, times, bytes.
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(expected)
        assert summary.statistics.message_end_time == expected[-1][1]
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 0
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("test.Counter", "jsonschema")
        (metadata,) = reader.iter_metadata()
        assert metadata.name == "mirage" and metadata.metadata["role"] == "killed"
    recovered = read_recording(out)
    assert not recovered.truncated
    assert recovered.messages("/counter") == read_recording(path).messages("/counter")


def _write_varied_file(path) -> None:
    """An MCAP file, written by mcap's own writer, with what a recording may hold beyond
    RecordingWriter's: two schemas, a schemaless channel, channel metadata, metadata records,
    an attachment, publish times and sequences apart from the log times, and 100 chunks."""
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=512)
        writer.start(profile="test-profile", library="test-library 1.0")
        writer.add_metadata("mirage", {"condition": "va"})
        writer.add_metadata("other", {"note": "kept too"})
        writer.add_attachment(5, 6, "calibration.yaml", "application/yaml", b"scale: 0.3\n")
        pose = writer.register_schema("foxglove.Pose", "jsonschema", b'{"type": "object"}')
        vector = writer.register_schema("mirage.Vector", "jsonschema", b'{"type": "array"}')
        channels = [
            writer.register_channel("/pose", "json", pose, {"frame": "robot"}),
            writer.register_channel("/vector", "json", vector),
            writer.register_channel("/events", "json", 0),
        ]
        for i in range(3000):
            writer.add_message(
                channels[i % 3],
                log_time=1000 * i,
                data=b'{"i": %d}' % i,
                publish_time=1000 * i + 7,
                sequence=3000 - i,
            )
        writer.finish()


def test_recover_keeps_schemas_channels_metadata_attachments_and_every_message(tmp_path):
    """A cut file written by mcap's writer comes back with its header, schemas, channels and
    their metadata, metadata records, attachment and its complete messages unchanged; a
    complete file is rewritten whole and said not to be cut."""
    whole = tmp_path / "whole.mcap"
    _write_varied_file(whole)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])

    for source, expect_cut in ((cut, True), (whole, False)):
        out = tmp_path / f"recovered_{source.name}"
        result = RecoverRecording(source, out)
        expected = _streamed_messages(source)
        assert result.truncated == expect_cut and (result.error is not None) == expect_cut
        assert result.message_count == len(expected) > 1000
        assert result.topics == ("/events", "/pose", "/vector")
        assert (result.schema_count, result.metadata_count, result.attachment_count) == (2, 2, 1)
        assert result.dropped_message_count == 0
        assert _seeking_reader_messages(out) == expected
        with open(out, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            header = reader.get_header()
            assert (header.profile, header.library) == ("test-profile", "test-library 1.0")
            summary = reader.get_summary()
            channels = {
                c.topic: (
                    c.message_encoding,
                    c.metadata,
                    summary.schemas[c.schema_id].name if c.schema_id else None,
                )
                for c in summary.channels.values()
            }
            assert channels == {
                "/pose": ("json", {"frame": "robot"}, "foxglove.Pose"),
                "/vector": ("json", {}, "mirage.Vector"),
                "/events": ("json", {}, None),
            }
            assert {s.name: s.data for s in summary.schemas.values()} == {
                "foxglove.Pose": b'{"type": "object"}',
                "mirage.Vector": b'{"type": "array"}',
            }
            assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [
                ("mirage", {"condition": "va"}),
                ("other", {"note": "kept too"}),
            ]
            (attachment,) = reader.iter_attachments()
            assert (attachment.create_time, attachment.log_time, attachment.name) == (
                5,
                6,
                "calibration.yaml",
            )
            assert (attachment.media_type, attachment.data) == ("application/yaml", b"scale: 0.3\n")
    assert _seeking_reader_messages(tmp_path / "recovered_whole.mcap") == (
        _seeking_reader_messages(whole)
    )


def test_recover_refuses_to_overwrite_its_input_and_files_that_are_not_mcap(tmp_path, capsys):
    """``mirage recover`` exits 2 with a readable error, writing nothing, when the output is
    the input (however spelled) or the input is missing or not MCAP."""
    path = tmp_path / "cut.mcap"
    _write_varied_file(path)
    data = path.read_bytes()[:5000]
    path.write_bytes(data)
    (tmp_path / "sub").mkdir()
    for output in (path, tmp_path / "sub" / ".." / "cut.mcap"):
        assert main(["recover", str(path), str(output)]) == 2
        assert "is the input" in capsys.readouterr().err
    assert path.read_bytes() == data
    garbage = tmp_path / "notes.txt"
    garbage.write_text("not a recording\n")
    assert main(["recover", str(garbage), str(tmp_path / "out.mcap")]) == 2
    assert "not an MCAP recording" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "nope.mcap"), str(tmp_path / "out.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "notes.txt", "sub"]


def test_metrics_warns_on_stderr_when_its_recording_was_cut(tmp_path, capsys):
    """``mirage metrics`` on a cut file prints its summary and, on stderr, a warning that
    names ``mirage recover``; on a complete file it prints no warning."""
    whole = tmp_path / "whole.mcap"
    with RecordingWriter(whole, chunk_size=1024) as writer:
        for i in range(400):  # No task topics: the metrics of a run that did nothing.
            writer.write("/counter", i * 0.01, {"i": i})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.7)])
    assert main(["metrics", str(whole), "--json"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["metrics", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("{")  # The summary still comes, on stdout.
    assert "warning" in captured.err and "was cut" in captured.err
    assert f"mirage recover {cut}" in captured.err


def test_dropped_writer_still_finishes_its_file(tmp_path):
    """A RecordingWriter garbage-collected without close() writes its footer all the same."""
    path = tmp_path / "dropped.mcap"
    writer = RecordingWriter(path)
    writer.write("/a", 0.0, {"data": [1.0]})
    del writer
    gc.collect()
    recording = read_recording(path)
    assert not recording.truncated and recording.message_count("/a") == 1


def test_a_file_cut_anywhere_reads_as_a_truncated_prefix(tmp_path):
    """A log cut short keeps a prefix of its messages, in order, and says it is truncated."""
    path = tmp_path / "whole.mcap"
    with RecordingWriter(path, chunk_size=1024) as writer:
        for i in range(400):
            writer.write("/counter", i * 0.01, {"i": i})
    data = path.read_bytes()
    whole = read_recording(path).messages("/counter")
    for fraction in (0.2, 0.5, 0.9, 0.999):
        cut = tmp_path / f"cut_{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        recording = read_recording(cut)
        assert recording.truncated
        messages = recording.messages("/counter") if "/counter" in recording.topics else []
        assert messages == whole[: len(messages)]
        if fraction >= 0.5:
            assert len(messages) > 0


def test_recorder_writes_each_channel_at_its_period(tmp_path):
    """McapRecorder writes t = 0 once, then every channel at its own period, with its values."""
    path = tmp_path / "recorder.mcap"
    X = RigidTransform(RollPitchYaw(0.0, 0.0, 0.5), [0.2, 0.4, 0.3])
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("operator_source", ScriptedOperatorSource(_script, RATE))
    joints = builder.AddNamedSystem("joints", ConstantVectorSource(np.arange(6.0)))
    pose = builder.AddNamedSystem("pose", ConstantValueSource(AbstractValue.Make(X)))
    with RecordingWriter(path) as writer:
        recorder = builder.AddNamedSystem(
            "recorder",
            McapRecorder(
                writer,
                [
                    _operator_channel(),
                    VectorChannel("/robot/joint_positions", 0.01, 6),
                    Channel(
                        "/robot/tcp_pose",
                        0.05,
                        "abstract",
                        encode=encode_pose,
                        schema=POSE_SCHEMA,
                        model_value=RigidTransform(),
                    ),
                    VectorChannel("/unconnected", 0.01, 2),
                ],
            ),
        )
        assert recorder.get_input_port_for_topic("/robot/tcp_pose").get_name() == "robot_tcp_pose"
        builder.Connect(
            source.get_output_port(), recorder.get_input_port_for_topic("/operator/input")
        )
        builder.Connect(
            joints.get_output_port(), recorder.get_input_port_for_topic("/robot/joint_positions")
        )
        builder.Connect(
            pose.get_output_port(), recorder.get_input_port_for_topic("/robot/tcp_pose")
        )
        Simulator(builder.Build()).AdvanceTo(0.5)

    recording = read_recording(path)
    assert "/unconnected" not in recording.topics
    joint_messages = recording.messages("/robot/joint_positions")
    np.testing.assert_allclose([t for t, _ in joint_messages], np.arange(51) * 0.01, atol=1e-9)
    for _, message in joint_messages:
        np.testing.assert_array_equal(decode_vector(message), np.arange(6.0))
    pose_messages = recording.messages("/robot/tcp_pose")
    np.testing.assert_allclose([t for t, _ in pose_messages], np.arange(11) * 0.05, atol=1e-9)
    for _, message in pose_messages:
        np.testing.assert_allclose(
            decode_pose(message).GetAsMatrix4(), X.GetAsMatrix4(), atol=1e-15
        )
    operator_messages = recording.messages("/operator/input")
    np.testing.assert_allclose([t for t, _ in operator_messages], np.arange(46) / RATE, atol=1e-9)
    # A publish at t sees the frame sampled one period earlier (t = 0: the initial sample).
    for k, (_, message) in enumerate(operator_messages):
        _assert_same_frame(decode_operator_input(message), _frame_at(max(k - 1, 0) * (1.0 / RATE)))


@pytest.mark.parametrize("start_time", [0.0, 0.005, 0.02, 1.0 / 3.0])
def test_recorder_writes_the_initial_time_once(tmp_path, start_time):
    """Whatever the start time, on a channel's grid or not, it is in the log exactly once."""
    path = tmp_path / "start.mcap"
    builder = DiagramBuilder()
    joints = builder.AddNamedSystem("joints", ConstantVectorSource(np.arange(6.0)))
    with RecordingWriter(path) as writer:
        recorder = builder.AddNamedSystem(
            "recorder",
            McapRecorder(
                writer, [VectorChannel("/fast", 0.01, 6), VectorChannel("/headset", 1.0 / RATE, 6)]
            ),
        )
        builder.Connect(joints.get_output_port(), recorder.get_input_port_for_topic("/fast"))
        builder.Connect(joints.get_output_port(), recorder.get_input_port_for_topic("/headset"))
        simulator = Simulator(builder.Build())
        simulator.get_mutable_context().SetTime(start_time)
        simulator.AdvanceTo(start_time + 0.1)
    recording = read_recording(path)
    for topic, period in (("/fast", 0.01), ("/headset", 1.0 / RATE)):
        times = np.array([t for t, _ in recording.messages(topic)])
        assert times[0] == pytest.approx(start_time, abs=1e-9)
        assert np.all(np.diff(times) > 1e-6), topic  # No time written twice.
        later = times[1:] / period  # Then on the channel's grid.
        np.testing.assert_allclose(later, np.round(later), atol=1e-6)


def test_replay_reproduces_the_recorded_frames_then_lets_go(tmp_path):
    """Replayed and re-recorded, the frames equal the originals at the same times; then
    ``finished`` is 1 and the replayed operator has released grip and A."""
    original = tmp_path / "original.mcap"
    _record_script(original, 0.5)
    replay = ReplayOperatorSource(original)
    assert replay.period == 1.0 / RATE
    builder = DiagramBuilder()
    builder.AddNamedSystem("replay", replay)
    path = tmp_path / "replayed.mcap"
    with RecordingWriter(path) as writer:
        recorder = builder.AddNamedSystem(
            "recorder",
            McapRecorder(
                writer, [_operator_channel(), VectorChannel("/replay/finished", 1.0 / RATE, 1)]
            ),
        )
        builder.Connect(
            replay.get_operator_input_output_port(),
            recorder.get_input_port_for_topic("/operator/input"),
        )
        builder.Connect(
            replay.get_finished_output_port(), recorder.get_input_port_for_topic("/replay/finished")
        )
        Simulator(builder.Build()).AdvanceTo(0.7)

    expected = read_recording(original).messages("/operator/input")
    replayed = read_recording(path).messages("/operator/input")
    assert replayed[: len(expected)] == expected  # Same times, same messages.
    finished = read_recording(path).messages("/replay/finished")
    for (t, message), (t_finished, flag) in zip(replayed, finished, strict=True):
        assert t == t_finished
        if t <= 0.5 + 1e-9:
            assert flag["data"] == [0.0]
        elif t > 0.5 + 1.5 / RATE:  # Set at the update after the last frame, seen next.
            frame = decode_operator_input(message)
            assert flag["data"] == [1.0]
            assert not frame.grip and not frame.button_a
            last = decode_operator_input(expected[-1][1])
            _assert_same_frame(frame, replace(last, time=frame.time, grip=False, button_a=False))


def test_replay_source_holds_what_the_original_source_held(tmp_path):
    """Between samples, the replay source outputs exactly what ScriptedOperatorSource did."""
    path = tmp_path / "original.mcap"
    _record_script(path, 0.3)
    replay = ReplayOperatorSource(path)
    original = ScriptedOperatorSource(_script, RATE)
    simulators = [Simulator(replay), Simulator(original)]
    for simulator in simulators:
        simulator.Initialize()
    for k in range(int(0.3 * RATE) - 1):  # The last frame logged is sampled at 0.3 - 1/90.
        outputs = []
        for system, simulator in zip((replay, original), simulators, strict=True):
            simulator.AdvanceTo((k + 0.5) / RATE)
            outputs.append(system.GetOutputPort("operator_input").Eval(simulator.get_context()))
        _assert_same_frame(*outputs)
        _assert_same_frame(outputs[0], _frame_at(k * (1.0 / RATE)))
        assert replay.get_finished_output_port().Eval(simulators[0].get_context())[0] == 0.0


def _stand_in_teleop_diagram():
    """A diagram exporting the outputs AddTeleopRecorder reads, with known constant values."""
    values = {
        "ur5e.position_measured": np.linspace(-1.0, 1.0, 6),
        "ur5e.velocity_estimated": np.full(6, 0.1),
        "ur5e.position_commanded": np.linspace(-0.9, 1.1, 6),
        "gripper.position_measured": np.array([0.085]),
        "supervised": np.array([1.0]),
        "clutch_engaged": np.array([0.0]),
        "grasp_target": np.array([0.1, 0.5, 0.02]),
        "ik_status": np.array([0.0]),
        "X_RT_measured": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.1, 0.45, 0.2]),
        "X_RT_guarded": RigidTransform(RollPitchYaw(np.pi, 0.0, 0.1), [0.1, 0.46, 0.2]),
        "objects.positions": np.array([[0.1, 0.5, 0.025], [0.2, 0.6, 0.025]]),
    }
    builder = DiagramBuilder()
    for name, value in values.items():
        system = (
            ConstantVectorSource(value)
            if isinstance(value, np.ndarray) and value.ndim == 1
            else ConstantValueSource(AbstractValue.Make(value))
        )
        builder.AddNamedSystem(name, system)
        builder.ExportOutput(system.get_output_port(), name)
    source = builder.AddNamedSystem("operator_source", ScriptedOperatorSource(_script, RATE))
    builder.ExportOutput(source.get_output_port(), "operator_input")
    diagram = builder.Build()
    diagram.set_name("stand_in_teleop")
    return diagram, values


def test_add_teleop_recorder_logs_every_exported_output(tmp_path):
    """AddTeleopRecorder logs each teleop output on its topic, at its rate, with its value."""
    teleop, values = _stand_in_teleop_diagram()
    builder = DiagramBuilder()
    builder.AddNamedSystem("teleop", teleop)
    path = tmp_path / "teleop.mcap"
    with RecordingWriter(path, metadata={"condition": "baseline"}) as writer:
        AddTeleopRecorder(builder, teleop, writer, headset_rate=RATE)
        Simulator(builder.Build()).AdvanceTo(0.2)

    recording = read_recording(path)
    topics = {
        "/robot/joint_positions": "ur5e.position_measured",
        "/robot/joint_velocities": "ur5e.velocity_estimated",
        "/robot/joint_commands": "ur5e.position_commanded",
        "/gripper/opening": "gripper.position_measured",
        "/mode/supervised": "supervised",
        "/mode/clutch_engaged": "clutch_engaged",
        "/mode/grasp_target": "grasp_target",
        "/ik/status": "ik_status",
    }
    assert set(recording.topics) == set(topics) | {
        "/operator/input",
        "/robot/tcp_pose",
        "/robot/tcp_target",
        "/objects/positions",
    }
    for topic, name in topics.items():
        messages = recording.messages(topic)
        assert len(messages) == 21, topic  # 100 Hz for 0.2 s, t = 0 included.
        np.testing.assert_allclose(decode_vector(messages[-1][1]), values[name])
    for topic, name in {
        "/robot/tcp_pose": "X_RT_measured",
        "/robot/tcp_target": "X_RT_guarded",
    }.items():
        assert recording.schema_name(topic) == "foxglove.Pose"
        np.testing.assert_allclose(
            decode_pose(recording.messages(topic)[-1][1]).GetAsMatrix4(),
            values[name].GetAsMatrix4(),
            atol=1e-15,
        )
    objects = recording.messages("/objects/positions")
    assert [t for t, _ in objects] == pytest.approx([0.0, 0.1, 0.2])
    np.testing.assert_array_equal(
        decode_object_positions(objects[0][1]), values["objects.positions"]
    )
    assert len(recording.messages("/operator/input")) == 19  # 90 Hz for 0.2 s.


def test_add_teleop_recorder_names_missing_outputs(tmp_path):
    """A diagram without the teleop outputs is refused with the missing names."""
    builder = DiagramBuilder()
    inner = DiagramBuilder()
    source = inner.AddNamedSystem("operator_source", ScriptedOperatorSource(_script, RATE))
    inner.ExportOutput(source.get_output_port(), "operator_input")
    teleop = builder.AddNamedSystem("teleop", inner.Build())
    with RecordingWriter(tmp_path / "x.mcap") as writer:
        with pytest.raises(RecordingError, match="ur5e.position_measured"):
            AddTeleopRecorder(builder, teleop, writer)


def test_missing_empty_and_garbage_files_raise_recording_error(tmp_path):
    """A missing, empty or non-MCAP file raises RecordingError saying which and why."""
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording(tmp_path / "nope.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match="empty"):
        read_recording(empty)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(np.random.default_rng(1).bytes(4096))
    with pytest.raises(RecordingError, match="not an MCAP"):
        read_recording(garbage)
    with pytest.raises(RecordingError, match="does not exist"):
        ReplayOperatorSource(tmp_path / "nope.mcap")


def test_replay_of_a_log_without_operator_input_names_its_topics(tmp_path):
    """ReplayOperatorSource on a log without the topic says which topics the log has."""
    path = tmp_path / "other.mcap"
    with RecordingWriter(path) as writer:
        writer.write("/robot/joint_positions", 0.0, encode_vector(np.zeros(6)))
    with pytest.raises(RecordingError, match="/robot/joint_positions"):
        ReplayOperatorSource(path)


def test_writer_refuses_bad_times_changed_schemas_and_writes_after_close(tmp_path):
    """The writer raises RecordingError for negative times, a changed schema, a closed file."""
    writer = RecordingWriter(tmp_path / "w.mcap")
    writer.write("/a", 0.0, {"data": [1.0]}, vector_schema())
    with pytest.raises(RecordingError, match="non-negative"):
        writer.write("/a", -1.0, {"data": [1.0]})
    with pytest.raises(RecordingError, match="schema"):
        writer.write("/a", 0.1, encode_pose(RigidTransform()), POSE_SCHEMA)
    writer.close()
    with pytest.raises(RecordingError, match="closed"):
        writer.write("/a", 0.2, {"data": [1.0]})
    assert read_recording(tmp_path / "w.mcap").message_count("/a") == 1
