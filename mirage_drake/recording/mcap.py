"""Session logs: MCAP files of JSON messages that Foxglove opens, and the code that reads them.

A log is an MCAP file (https://mcap.dev) with one channel per topic, JSON message encoding
(``json``) and JSON Schema schemas (``jsonschema``). Foxglove's own types (``foxglove.Pose``,
``foxglove.CompressedImage``) use the field layout Foxglove documents, so its panels show them;
the project's own messages (``mirage.OperatorInput``, ``mirage.Vector``, ...) carry their units
in their schemas. Message times (MCAP ``log_time`` and ``publish_time``) are the *simulation*
time in nanoseconds; the wall clock appears only in the metadata's ``created_utc``.

Crashes: the writer keeps chunks small and hands every finished chunk to the operating system at
once, and it finishes the chunk in progress at least every ``flush_period_s`` of wall time (on
the next write, and from a background thread while nothing is written). A process killed with
SIGKILL therefore leaves a file whose complete records reach to within about that period of the
kill. Such a file has no footer: ``read_recording`` reads it with the streaming reader, keeps
every complete record and reports ``truncated=True``. Tools that seek (mcap's ``SeekingReader``,
which ``mcap.reader.make_reader`` returns for a file, and others that read the summary) need the
footer; ``RecoverRecording`` (``mirage recover``) rewrites a cut file with its index, summary and
footer.

JSON has no NaN or infinity: non-finite numbers are written as ``null`` and the decoders
(``recording/encoding.py``) turn them back into NaN. The channels' schemas are in
``recording/schemas.py``.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import threading
import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from mirage_drake.core.errors import RecordingError
from mirage_drake.core.version import __version__
from mirage_drake.recording.encoding import _Nanoseconds

METADATA_NAME = "mirage"  # The name of the MCAP metadata record that holds the session's.
RECORDING_FORMAT = "mirage-mcap-1"  # Written into the metadata as "recording_format".
MESSAGE_ENCODING = "json"
CHUNK_SIZE = 32 * 1024  # Bytes of uncompressed messages per chunk (RecordingWriter's default).
MCAP_MAGIC = b"\x89MCAP0\r\n"
SCHEMA_ENCODING = "jsonschema"

# --- Writing ----------------------------------------------------------------------------------


def _JsonDefault(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def _Finite(value):
    """``value`` with every non-finite float replaced by None (JSON null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _Finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_Finite(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return _Finite(value.tolist())
    return value


def _Json(value) -> bytes:
    try:
        text = json.dumps(value, separators=(",", ":"), allow_nan=False, default=_JsonDefault)
    except ValueError:  # NaN or infinity somewhere: write them as null.
        text = json.dumps(
            _Finite(value), separators=(",", ":"), allow_nan=False, default=_JsonDefault
        )
    return text.encode("utf-8")


class _FlushingStream:
    """A file whose every write is handed to the operating system at once.

    The MCAP writer writes to its stream only when a chunk (or a metadata record, or the
    summary) is complete, so this flushes exactly once per finished chunk; what the OS holds
    survives SIGKILL.
    """

    def __init__(self, file):
        self._file = file

    def write(self, data) -> int:
        count = self._file.write(data)
        self._file.flush()
        return count

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()


def _Finish(writer: Writer, file, lock: threading.Lock, stop: threading.Event) -> None:
    """Writes the summary and footer and closes the file (once: weakref.finalize's callback)."""
    stop.set()
    with lock:
        try:
            writer.finish()
        finally:
            file.close()


def _FlushLoop(ref: weakref.ref, stop: threading.Event, period_s: float) -> None:
    """Finishes a chunk that has waited ``period_s``, while the writer lives and is open."""
    while not stop.wait(period_s / 2):  # Due at most 1.5 periods after a write.
        writer = ref()
        if writer is None:
            return
        writer._FlushIfDue()
        del writer


class RecordingWriter:
    """Writes a session log: MCAP, one channel per topic, JSON messages, simulation times.

    Usage::

        with RecordingWriter("session.mcap", metadata={"condition": "va"}) as writer:
            writer.write("/robot/tcp_pose", t, encode_pose(X_RT), POSE_SCHEMA)

    ``close()`` (or leaving the ``with`` block) writes the summary and footer; a writer that is
    garbage-collected or still open at interpreter exit is closed then. Thread-safe.

    Args:
        path: The file to create (its folder must exist); an existing file is replaced.
        metadata: Key-value metadata of the session (scenario YAML, condition, seed, ...),
            stored in the MCAP metadata record named "mirage". MCAP metadata values are
            strings: a non-string value is stored as its JSON text (``42`` -> ``"42"``).
            ``version`` (the package's), ``recording_format`` and ``created_utc`` are added
            unless given.
        chunk_size: Bytes of (uncompressed) messages per chunk; the writer loses at most the
            chunk in progress in a crash.
        flush_period_s: Wall-clock seconds (> 0) after which the chunk in progress is finished
            and written even when it is not full.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Any] | None = None,
        *,
        chunk_size: int = CHUNK_SIZE,
        flush_period_s: float = 0.25,
    ):
        if flush_period_s <= 0:
            raise RecordingError(f"flush_period_s must be positive; got {flush_period_s}.")
        self._path = Path(path)
        try:
            file = open(self._path, "wb")  # Closed by the finalizer.
        except OSError as e:
            raise RecordingError(f"Cannot create the recording {self._path}: {e}.") from e
        self._writer = Writer(
            _FlushingStream(file), chunk_size=chunk_size, compression=CompressionType.ZSTD
        )
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._flush_period_s = flush_period_s
        self._channels: dict[str, tuple[int, dict | None]] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._sequence = 0
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._writer.start(profile="", library=f"mirage_drake {__version__}")
        self._writer.add_metadata(METADATA_NAME, _MetadataStrings(metadata))
        self._finalizer = weakref.finalize(
            self, _Finish, self._writer, file, self._lock, self._stop
        )
        self._thread = threading.Thread(
            target=_FlushLoop,
            args=(weakref.ref(self), self._stop, flush_period_s),
            name=f"RecordingWriter flush {self._path.name}",
            daemon=True,
        )
        self._thread.start()

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._path

    @property
    def closed(self) -> bool:
        """True once ``close()`` has run."""
        return not self._finalizer.alive

    def write(
        self,
        topic: str,
        time_s: float,
        message: Mapping[str, Any],
        schema: Mapping[str, Any] | None = None,
    ) -> None:
        """Writes one message.

        Args:
            topic: The channel (e.g. "/robot/joint_positions"); created on first use.
            time_s: Simulation time (s, >= 0): the message's log and publish time.
            message: A JSON-serializable dict (numpy arrays and scalars are accepted).
            schema: The topic's JSON Schema; its ``title`` names it (the topic when absent).
                Needed only on the first write of a topic (None then: a schemaless channel);
                a later, different schema is an error.

        Raises:
            RecordingError: The writer is closed, the time is negative or not finite, the
                message is not JSON-serializable, or the topic's schema changed.
        """
        nanoseconds = _Nanoseconds(time_s)
        try:
            data = _Json(message)
        except TypeError as e:
            raise RecordingError(f"The message for {topic} cannot be written as JSON: {e}.") from e
        with self._lock:
            if self.closed:
                raise RecordingError(f"The recording {self._path} is closed; cannot write {topic}.")
            channel_id = self._Channel(topic, schema)
            self._writer.add_message(
                channel_id,
                log_time=nanoseconds,
                data=data,
                publish_time=nanoseconds,
                sequence=self._sequence,
            )
            self._sequence += 1
            self._unflushed += 1
            self._FlushIfDueLocked()

    def flush(self) -> None:
        """Finishes the chunk in progress and hands everything to the operating system."""
        with self._lock:
            if not self.closed:
                self._FlushLocked()

    def close(self) -> None:
        """Writes the summary and footer and closes the file (a second call does nothing)."""
        self._finalizer()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _Channel(self, topic: str, schema: Mapping[str, Any] | None) -> int:
        known = self._channels.get(topic)
        if known is not None:
            channel_id, registered = known
            if schema is not None and schema is not registered and schema != registered:
                raise RecordingError(
                    f"The topic {topic} was first written with the schema "
                    f"{(registered or {}).get('title', 'none')!r}; a different schema "
                    f"({schema.get('title')!r}) cannot follow."
                )
            return channel_id
        schema_id = 0  # Schemaless.
        if schema is not None:
            name = str(schema.get("title", topic))
            data = json.dumps(schema).encode("utf-8")
            schema_id = self._schemas.get((name, data))
            if schema_id is None:
                schema_id = self._writer.register_schema(name, SCHEMA_ENCODING, data)
                self._schemas[(name, data)] = schema_id
        channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id)
        self._channels[topic] = (channel_id, schema)
        return channel_id

    def _FlushIfDue(self) -> None:
        with self._lock:
            if not self.closed:
                self._FlushIfDueLocked()

    def _FlushIfDueLocked(self) -> None:
        if self._unflushed and time.monotonic() - self._last_flush >= self._flush_period_s:
            self._FlushLocked()

    def _FlushLocked(self) -> None:
        self._writer.flush()
        self._unflushed = 0
        self._last_flush = time.monotonic()


def _MetadataStrings(metadata: Mapping[str, Any] | None) -> dict[str, str]:
    strings = {
        "version": __version__,
        "recording_format": RECORDING_FORMAT,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    for key, value in (metadata or {}).items():
        strings[str(key)] = value if isinstance(value, str) else _Json(value).decode("utf-8")
    return strings


# --- Reading ----------------------------------------------------------------------------------


class Recording:
    """A session log read into memory (messages are decoded from JSON on first access).

    Attributes:
        path: The file read.
        metadata: The "mirage" metadata record (strings to strings); empty if absent.
        truncated: True when the file had no valid footer (the writer was killed, or the file
            was cut): every complete record before the cut was kept.
        error: Why reading stopped early, when ``truncated``; else None.
    """

    def __init__(
        self,
        path: Path,
        metadata: dict[str, str],
        truncated: bool,
        error: str | None,
        channels: dict[int, Channel],
        schemas: dict[int, Schema],
        messages: dict[int, list[tuple[int, bytes]]],
    ):
        self.path = path
        self.metadata = metadata
        self.truncated = truncated
        self.error = error
        self._channels = {channel.topic: channel for channel in channels.values()}
        self._schemas = schemas
        self._raw = {
            channel.topic: messages.get(channel_id, []) for channel_id, channel in channels.items()
        }
        self._decoded: dict[str, list[tuple[float, dict]]] = {}

    @property
    def topics(self) -> list[str]:
        """The topics of the log, sorted."""
        return sorted(self._channels)

    def message_count(self, topic: str) -> int:
        """How many messages ``topic`` has."""
        return len(self._Raw(topic))

    def schema(self, topic: str) -> dict | None:
        """The JSON Schema of ``topic`` (None for a schemaless channel)."""
        channel = self._Channel(topic)
        schema = self._schemas.get(channel.schema_id)
        if schema is None or schema.encoding != SCHEMA_ENCODING:
            return None
        return json.loads(schema.data)

    def schema_name(self, topic: str) -> str:
        """The name of ``topic``'s schema ("" when schemaless)."""
        schema = self._schemas.get(self._Channel(topic).schema_id)
        return "" if schema is None else schema.name

    def messages(self, topic: str) -> list[tuple[float, dict]]:
        """The messages of ``topic`` as (simulation time in s, dict), sorted by time.

        Raises:
            RecordingError: The log has no such topic (the message names those it has), or a
                message is not JSON.
        """
        decoded = self._decoded.get(topic)
        if decoded is None:
            channel = self._Channel(topic)
            if channel.message_encoding != MESSAGE_ENCODING:
                raise RecordingError(
                    f"{self.path}: topic {topic} has message encoding "
                    f"{channel.message_encoding!r}, not JSON."
                )
            raw = sorted(self._Raw(topic), key=lambda item: item[0])
            try:
                decoded = [(log_time / 1e9, json.loads(data)) for log_time, data in raw]
            except ValueError as e:
                raise RecordingError(f"{self.path}: a message of {topic} is not JSON: {e}.") from e
            self._decoded[topic] = decoded
        return list(decoded)

    def end_time(self) -> float:
        """The time of the last message of any topic (s); 0 for an empty log."""
        return max((max(t for t, _ in raw) / 1e9 for raw in self._raw.values() if raw), default=0.0)

    def _Channel(self, topic: str) -> Channel:
        channel = self._channels.get(topic)
        if channel is None:
            raise RecordingError(
                f"{self.path} has no topic {topic!r}; its topics are: "
                f"{', '.join(self.topics) or 'none'}."
            )
        return channel

    def _Raw(self, topic: str) -> list[tuple[int, bytes]]:
        self._Channel(topic)
        return self._raw[topic]

    def __repr__(self) -> str:
        return f"Recording({str(self.path)!r}, topics={self.topics}, truncated={self.truncated})"


def read_recording(path: str | Path) -> Recording:
    """Reads a session log, also one whose writer was killed (no footer).

    The streaming reader returns every complete record in file order and fails at the cut
    (end of file, a short record, a chunk whose CRC or compression is broken); what was read
    before is kept and ``Recording.truncated`` is True.

    Raises:
        RecordingError: The file is missing, unreadable, empty or not an MCAP file.
    """
    path = Path(path)
    with _OpenMcap(path) as file:
        return _Read(path, _CompleteRecords(file))


def _OpenMcap(path: Path):
    """``path`` opened for reading at its start, once its first bytes are the MCAP magic.

    Raises:
        RecordingError: The file is missing, unreadable, empty or not an MCAP file.
    """
    try:
        file = open(path, "rb")
    except FileNotFoundError as e:
        raise RecordingError(f"No recording at {path}: the file does not exist.") from e
    except OSError as e:
        raise RecordingError(f"Cannot read the recording {path}: {e}.") from e
    head = file.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        file.close()
        if not head:
            raise RecordingError(f"{path} is empty: it is not an MCAP recording.")
        raise RecordingError(
            f"{path} is not an MCAP recording (it does not start with the MCAP magic bytes)."
        )
    file.seek(0)
    return file


class _CompleteRecords:
    """The complete records of an MCAP stream in file order (chunks opened), up to a cut.

    Iterate once; afterwards ``truncated`` says whether the file was cut and ``error`` why.
    """

    def __init__(self, file):
        self._records = StreamReader(file, validate_crcs=True).records
        self.footer = False
        self.error: str | None = None

    def __iter__(self):
        try:
            for record in self._records:
                if isinstance(record, Footer):
                    self.footer = True
                yield record
        except Exception as e:  # Past the magic, any failure is a cut: EndOfFile, a short
            # record (struct.error), a broken chunk (CRC, zstd, lz4), a bad trailing magic.
            name = type(e).__name__
            if name == "error":  # struct.error, zlib.error: name the module.
                name = f"{type(e).__module__}.error"
            self.error = f"{name}: {e}" if str(e) else name
        if self.error is None and not self.footer:
            self.error = "no footer"

    @property
    def truncated(self) -> bool:
        """True when reading stopped before a valid footer."""
        return self.error is not None


def _Read(path: Path, records: _CompleteRecords) -> Recording:
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    messages: dict[int, list[tuple[int, bytes]]] = {}
    metadata: dict[str, str] = {}
    for record in records:
        if isinstance(record, Message):
            messages.setdefault(record.channel_id, []).append((record.log_time, record.data))
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Metadata):
            if record.name == METADATA_NAME:
                metadata.update(record.metadata)
    # A message whose channel record was lost cannot be named: drop it.
    messages = {cid: items for cid, items in messages.items() if cid in channels}
    return Recording(path, metadata, records.truncated, records.error, channels, schemas, messages)


# --- Recovering a cut file ---------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class RecoverySummary:
    """What ``RecoverRecording`` read and wrote.

    Attributes:
        input_path: The file read.
        output_path: The complete MCAP file written.
        truncated: True when the input was cut (no valid footer); False for a complete input,
            which is rewritten all the same.
        error: Why reading the input stopped, when ``truncated`` (e.g. "EndOfFile",
            "no footer"); else None.
        message_count: Messages written (every complete message of the input whose channel
            is known).
        topics: The topics of the channels written, sorted.
        schema_count: Schemas written.
        metadata_count: Metadata records written (every one, not only "mirage").
        attachment_count: Attachment records written.
        dropped_message_count: Complete messages left out because their channel record was
            lost (0 for any file RecordingWriter wrote: a channel precedes its messages).
    """

    input_path: Path
    output_path: Path
    truncated: bool
    error: str | None
    message_count: int
    topics: tuple[str, ...]
    schema_count: int
    metadata_count: int
    attachment_count: int
    dropped_message_count: int


def RecoverRecording(
    in_path: str | Path, out_path: str | Path, *, chunk_size: int = CHUNK_SIZE
) -> RecoverySummary:
    """Rewrites a cut MCAP file (a killed writer's) as a complete one, with index and footer.

    Every complete record of the input is read with the streaming reader, as
    ``read_recording`` does, and written through mcap's ``Writer``: the header's profile and
    library, the schemas, the channels (with their metadata), every metadata record and
    attachment, and the messages in file order with their log time, publish time, sequence
    and bytes unchanged. The output has chunk and message indexes, the summary (schemas,
    channels, statistics, chunk/metadata/attachment indexes) and the footer, which
    ``mcap.reader.make_reader`` and Foxglove need to seek. Schema and channel ids may be
    renumbered (the writer numbers them from 1 in the order first seen). A channel whose
    schema record was lost is written schemaless. A complete input is rewritten all the
    same (``truncated`` False).

    The output is written to a temporary file beside ``out_path`` and renamed onto it at the
    end, so a failure leaves no half-written output.

    Args:
        in_path: The cut (or complete) MCAP file; it is only read.
        out_path: The file to write (its folder must exist); an existing file is replaced,
            unless it is ``in_path``.
        chunk_size: Bytes of uncompressed messages per chunk of the output.

    Raises:
        RecordingError: ``out_path`` is ``in_path``; the input is missing, unreadable, empty
            or not an MCAP file; the output cannot be written.
    """
    in_path, out_path = Path(in_path), Path(out_path)
    if out_path.resolve() == in_path.resolve() or (
        out_path.exists() and in_path.exists() and os.path.samefile(in_path, out_path)
    ):
        raise RecordingError(
            f"mirage recover writes a new file: the output {out_path} is the input. "
            "Give another output path (the input is left as it is)."
        )
    temporary = out_path.with_name(f".{out_path.name}.{os.getpid()}.partial")
    with _OpenMcap(in_path) as source:
        try:
            with open(temporary, "wb") as file:
                records = _CompleteRecords(source)
                counts = _Rewrite(records, Writer(file, chunk_size=chunk_size))
            os.replace(temporary, out_path)
        except OSError as e:
            raise RecordingError(f"Cannot write the recovered file {out_path}: {e}.") from e
        finally:
            temporary.unlink(missing_ok=True)
    return RecoverySummary(
        input_path=in_path,
        output_path=out_path,
        truncated=records.truncated,
        error=records.error,
        **counts,
    )


def _Rewrite(records: _CompleteRecords, writer: Writer) -> dict:
    """Writes ``records`` through ``writer`` and finishes it; returns RecoverySummary's counts."""
    schema_ids: dict[int, int] = {}  # Input id -> output id.
    channel_ids: dict[int, int] = {}
    topics: set[str] = set()
    messages = metadata = attachments = dropped = 0
    started = False
    for record in records:
        if not started:  # A header is the first record of an MCAP file that has one.
            header = record if isinstance(record, Header) else Header("", "")
            writer.start(profile=header.profile, library=header.library)
            started = True
            if isinstance(record, Header):
                continue
        if isinstance(record, Message):
            channel_id = channel_ids.get(record.channel_id)
            if channel_id is None:
                dropped += 1
                continue
            writer.add_message(
                channel_id,
                log_time=record.log_time,
                data=record.data,
                publish_time=record.publish_time,
                sequence=record.sequence,
            )
            messages += 1
        elif isinstance(record, Schema):
            # A schema or channel repeated (in later chunks, in the summary) is written once.
            if record.id != 0 and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
        elif isinstance(record, Channel):
            if record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    dict(record.metadata),
                )
                topics.add(record.topic)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            metadata += 1
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            attachments += 1
        # The rest (indexes, statistics, summary offsets, data end, footer) the writer makes.
    if not started:  # Cut before the header: an empty, complete file.
        writer.start(profile="", library=f"mirage_drake {__version__}")
    writer.finish()
    return {
        "message_count": messages,
        "topics": tuple(sorted(topics)),
        "schema_count": len(schema_ids),
        "metadata_count": metadata,
        "attachment_count": attachments,
        "dropped_message_count": dropped,
    }
