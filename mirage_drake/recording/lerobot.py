"""``mirage export --lerobot``: session recordings as a LeRobot dataset (LeRobotDataset v3.0).

One episode per grasp *attempt* of the task: from the attempt's prompt (``attempt_start``, the
target shown, the operator in control) to the moment its outcome was judged (the ``attempt``
event of ``/task/events``), so each episode has exactly one task text, "grasp the red cube",
and one outcome. Frames lie on a fixed grid, ``start + k / fps``; every value of a frame is the
latest message of its topic at or before the frame's time (1 us of slack for the nanosecond
rounding of MCAP log times).

The operator's view (``/camera/operator_view``) is recorded once per attempt, at its grasp
decision (the grasp button), not continuously. The video therefore holds that image from the
decision to the episode's end; the frames before it (and every frame of an attempt that timed
out) are black, and ``observation.operator_view_age`` says how old the image shown is (s; -1
where the frame is black).

The layout is LeRobotDataset v3.0 as lerobot 0.4.x writes and reads it
(``lerobot.datasets.lerobot_dataset.CODEBASE_VERSION``)::

    meta/info.json                     schema, fps, totals, path templates
    meta/stats.json                    per-feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet                 task text (the index) -> task_index
    meta/episodes/chunk-000/file-000.parquet   one row per episode: length, tasks, offsets into
                                       the data and video files, per-episode stats, and the
                                       attempt it came from (mirage_* columns)
    data/chunk-000/file-NNN.parquet    one file per recording: one row per frame
    videos/observation.images.operator_view/chunk-000/file-NNN.mp4   one per recording: its
                                       episodes one after the other (frame i at i / fps)

It is written with pyarrow and PyAV (lerobot itself cannot share this environment: it pins an
older torch). ``FEATURES`` below lists what a frame holds.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mirage_drake.core.realtime import SchedulingPolicyKept
from mirage_drake.core.yaml_schema import LoadYamlKeepingTags
from mirage_drake.recording.encoding import decode_compressed_image, decode_operator_input
from mirage_drake.recording.lerobot_files import (
    LeRobotExportError,
    _frame_table,
    _json_ready,
    _Stats,
    _VideoFile,
    _write_tasks,
    video_info,
)
from mirage_drake.recording.mcap import read_recording

CODEBASE_VERSION = "v3.0"  # LeRobotDataset layout version written into meta/info.json.
DEFAULT_FPS = 30  # Frames per second (LeRobot's usual rate; the robot topics are 100 Hz).
MAX_FPS = 100  # The robot topics' rate: a finer grid would only repeat samples.
VIDEO_CODECS = ("libsvtav1", "h264")  # libsvtav1: LeRobot's default; h264: plays anywhere.
DEFAULT_VIDEO_CODEC = "libsvtav1"
ROBOT_TYPE = "ur5e_robotiq_2f85"
CHUNKS_SIZE = 1000  # Files per chunk folder (LeRobot's default).
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's defaults, written into info.json; one file per
VIDEO_FILES_SIZE_IN_MB = 200  # recording stays far below both (about 1 MB per block).
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
TIME_SLACK_S = 1e-6  # A message this much after a frame's time still counts as before it.
CAMERA_KEY = "observation.images.operator_view"
CAMERA_TOPIC = "/camera/operator_view"

_XYZ_WXYZ = ["x", "y", "z", "qw", "qx", "qy", "qz"]
_JOINTS = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
_GAZE = [f"{eye}_{part}_{axis}" for eye in ("left", "right") for part in ("origin", "direction")
         for axis in "xyz"]

# Each frame's features (besides LeRobot's timestamp, frame_index, episode_index, index and
# task_index): name -> (dtype, names, what it is). All float32.
FEATURES: dict[str, tuple[str, list[str], str]] = {
    "observation.state": (
        "float32", [f"{j}.pos" for j in _JOINTS] + ["gripper.opening"],
        "/robot/joint_positions (rad, base to wrist 3) and /gripper/opening (m, 0 to 0.085)"),
    "action": (
        "float32", [f"{j}.pos" for j in _JOINTS],
        "/robot/joint_commands: the joint angles sent to the robot (rad)"),
    "observation.joint_positions": (
        "float32", [f"{j}.pos" for j in _JOINTS], "/robot/joint_positions (rad)"),
    "observation.gripper_opening": (
        "float32", ["gripper.opening"], "/gripper/opening (m)"),
    "observation.tcp_pose": (
        "float32", _XYZ_WXYZ,
        "/robot/tcp_pose: the TCP in the robot base frame {R} (m; unit quaternion w, x, y, z)"),
    "observation.operator.controller_pose": (
        "float32", _XYZ_WXYZ,
        "/operator/input: the right controller in the headset frame {H} (m; quaternion)"),
    "observation.operator.head_pose": (
        "float32", _XYZ_WXYZ, "/operator/input: the headset in {H} (m; quaternion)"),
    "observation.operator.gaze": (
        "float32", _GAZE, "/operator/input: each eye's origin (m) and unit gaze direction in {H}"),
    "observation.operator.buttons": (
        "float32", ["grip", "button_a"],
        "/operator/input: 1 while held (grip: the clutch; A: the grasp request)"),
    "observation.operator.tracking_valid": (
        "float32", ["tracking_valid"], "/operator/input: 0 while the headset lost tracking"),
    "observation.operator_view_age": (
        "float32", ["age_s"],
        "seconds since the operator's view in the video was taken; -1 where it is black"),
}
REQUIRED_TOPICS = ("/task/events", "/robot/joint_positions", "/robot/joint_commands",
                   "/gripper/opening", "/robot/tcp_pose", "/operator/input")


@dataclass(frozen=True, kw_only=True)
class AttemptEpisode:
    """One grasp attempt of a recording: the span an episode covers.

    Attributes:
        block, trial, attempt: 1-based, as in ``/task/events`` (attempt counts in the block).
        target: The cube prompted ("red").
        outcome: ``success``, ``wrong_cube``, ``miss``, ``drop`` or ``timeout``.
        start_time_s: The prompt (s, simulation time): the episode's first frame.
        decision_time_s: The grasp decision (s); a timeout's is its time limit.
        end_time_s: When the outcome was judged (s): the episode's last frame is at or before.
    """

    block: int
    trial: int
    attempt: int
    target: str
    outcome: str
    start_time_s: float
    decision_time_s: float
    end_time_s: float

    @property
    def task(self) -> str:
        """The task text: the prompt's instruction ("grasp the red cube")."""
        return f"grasp the {self.target} cube"


@dataclass(frozen=True, kw_only=True)
class ExportSummary:
    """What ``export_lerobot_dataset`` wrote.

    Attributes:
        output: The dataset folder.
        recordings: The recordings read, in order.
        episodes: Episodes written (one per complete attempt).
        frames: Frames written (all episodes).
        tasks: The distinct task texts, by task_index.
        fps: Frames per second.
        cut_recordings: The recordings that had been cut (a killed writer): their complete
            attempts were exported.
    """

    output: Path
    recordings: tuple[Path, ...]
    episodes: int
    frames: int
    tasks: tuple[str, ...]
    fps: int
    cut_recordings: tuple[Path, ...]


def attempt_episodes(recording) -> list[AttemptEpisode]:
    """The complete attempts of a recording (``read_recording``'s), in time order.

    An attempt is complete once its outcome is in ``/task/events``; an attempt still running
    when the recording ended (or was cut) is left out.

    Raises:
        LeRobotExportError: The recording has no ``/task/events``, or it predates the
            attempts' prompt times (``start_time``).
    """
    _require_topics(recording, ("/task/events",))
    episodes = []
    for _, event in recording.messages("/task/events"):
        if event.get("type") != "attempt":
            continue
        if "start_time" not in event:
            raise LeRobotExportError(
                f"{recording.path} was recorded before the attempts' prompt times were logged "
                "(its attempt events lack start_time), so the episodes have no start. Record "
                "the run again with mirage sim --record.")
        episodes.append(AttemptEpisode(
            block=int(event["block"]), trial=int(event["trial"]), attempt=int(event["attempt"]),
            target=str(event["target"]), outcome=str(event["outcome"]),
            start_time_s=float(event["start_time"]),
            decision_time_s=float(event.get("decision_time", event["time"])),
            end_time_s=float(event["time"])))
    return episodes


def frame_times(episode: AttemptEpisode, fps: int) -> np.ndarray:
    """The episode's frame times (s): ``start + k / fps`` up to its end (inclusive)."""
    count = int(math.floor((episode.end_time_s - episode.start_time_s) * fps + 1e-6)) + 1
    return episode.start_time_s + np.arange(max(count, 1)) / fps


def latest_before(message_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    """For each of ``times``, the index of the last message at or before it (-1: none).

    ``message_times`` is sorted (s); a message up to ``TIME_SLACK_S`` after a time counts.
    """
    return np.searchsorted(message_times, np.asarray(times) + TIME_SLACK_S, side="right") - 1


def export_lerobot_dataset(
    recordings: Sequence[str | Path],
    output: str | Path,
    *,
    fps: int = DEFAULT_FPS,
    video_codec: str = DEFAULT_VIDEO_CODEC,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ExportSummary:
    """Writes the recordings' grasp attempts as a LeRobotDataset v3.0 in ``output``.

    The dataset is built in a temporary folder beside ``output`` and moved there at the end,
    so a failure leaves no half-written dataset.

    Args:
        recordings: ``mirage sim --record`` files (MCAP); a cut one (killed writer) gives its
            complete attempts.
        output: The dataset folder to create; it must not exist or be empty, unless
            ``overwrite`` (then it must hold a LeRobot dataset, which is replaced).
        fps: Frames per second of the grid (1 to 100).
        video_codec: ``libsvtav1`` (AV1, LeRobot's default) or ``h264``.
        overwrite: Replace an existing LeRobot dataset in ``output``.
        progress: Called with one line per recording.

    Raises:
        LeRobotExportError: Bad settings; ``output`` is in the way; a recording lacks a topic,
            has no complete attempt at all (none of them has), or its camera size differs.
        RecordingError: A recording is missing, not MCAP, or unreadable.
    """
    say = progress or (lambda line: None)
    if not recordings:
        raise LeRobotExportError("Give at least one recording (RUN.mcap) to export.")
    if not (isinstance(fps, int) and 1 <= fps <= MAX_FPS):
        raise LeRobotExportError(
            f"fps must be a whole number from 1 to {MAX_FPS} (the robot topics are logged at "
            f"100 Hz); got {fps}.")
    if video_codec not in VIDEO_CODECS:
        raise LeRobotExportError(
            f"Unknown video codec {video_codec!r}; use one of {', '.join(VIDEO_CODECS)}.")
    output = Path(output)
    _check_output(output, overwrite)
    paths = tuple(Path(p) for p in recordings)
    staging = output.with_name(f".{output.name}.{os.getpid()}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        with SchedulingPolicyKept():  # The AV1 encoder, as root, would leave this thread RT.
            summary = _write_dataset(paths, staging, fps, video_codec, read_recording, say,
                                     output)
        if output.exists():
            shutil.rmtree(output)
        os.replace(staging, output)
    except OSError as e:
        raise LeRobotExportError(f"Cannot write the dataset {output}: {e}.") from e
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return summary


def _check_output(output: Path, overwrite: bool) -> None:
    if output.exists() and not output.is_dir():
        raise LeRobotExportError(f"{output} is a file; give a folder for the dataset.")
    if not output.exists() or not any(output.iterdir()):
        return
    if not overwrite:
        raise LeRobotExportError(
            f"{output} is not empty; give a new folder, or --overwrite to replace the "
            "LeRobot dataset in it.")
    if not (output / "meta" / "info.json").is_file():
        raise LeRobotExportError(
            f"{output} is not empty and holds no LeRobot dataset (no meta/info.json): "
            "--overwrite replaces only a dataset. Give a new or empty folder.")


def _require_topics(recording, topics: Sequence[str]) -> None:
    missing = [t for t in topics if t not in recording.topics]
    if missing:
        raise LeRobotExportError(
            f"{recording.path} lacks {', '.join(missing)}: it is not a full mirage sim "
            "recording. Record the run with mirage sim --record (or mirage hardware / teleop "
            "with their recording), which logs every modality.")


@dataclass
class _Series:
    """A topic's messages as arrays: sorted times (s) and one row of values per message."""

    times: np.ndarray
    values: np.ndarray

    def at(self, times: np.ndarray, topic: str, path: Path) -> np.ndarray:
        index = latest_before(self.times, times)
        if len(index) and index[0] < 0:
            raise LeRobotExportError(
                f"{path}: {topic} has no message at or before {float(times[0]):.3f} s, where "
                "an attempt starts; the recording is malformed (its first message is at "
                f"{float(self.times[0]) if len(self.times) else math.nan:.3f} s).")
        return self.values[index]


def _series(recording, topic: str, row: Callable[[dict], list]) -> _Series:
    messages = recording.messages(topic)
    times = np.array([t for t, _ in messages], dtype=float)
    values = np.array([row(m) for _, m in messages], dtype=float).reshape(len(messages), -1)
    return _Series(times, values)


def _vector_row(message: dict) -> list:
    return [math.nan if v is None else v for v in message["data"]]


def _pose_row(message: dict) -> list:
    p, q = message["position"], message["orientation"]
    return [p["x"], p["y"], p["z"], q["w"], q["x"], q["y"], q["z"]]


def _operator_row(message: dict) -> list:
    frame = decode_operator_input(message)
    return [*frame.controller_position, *frame.controller_orientation,
            *frame.head_position, *frame.head_orientation,
            *frame.gaze_left_origin, *frame.gaze_left_direction,
            *frame.gaze_right_origin, *frame.gaze_right_direction,
            float(frame.grip), float(frame.button_a), float(frame.tracking_valid)]


def _camera_size(recording) -> tuple[int, int]:
    """(height, width) of the operator's view, from the scenario in the metadata
    (``camera.sensor``, or ``camera`` itself in a recording made before the scenario held
    Drake's CameraConfig)."""
    try:
        camera = LoadYamlKeepingTags(recording.metadata["scenario"])["camera"]
        size = camera.get("sensor", camera)
        return int(size["height"]), int(size["width"])
    except (KeyError, TypeError, ValueError, yaml.YAMLError) as e:
        raise LeRobotExportError(
            f"{recording.path}: its metadata holds no scenario with a camera size ({e!r}); "
            "record the run with mirage sim --record.") from e


class _Recording:
    """One recording's topics as arrays, its attempts and its operator views."""

    def __init__(self, recording):
        _require_topics(recording, REQUIRED_TOPICS)
        self.path = recording.path
        self.episodes = attempt_episodes(recording)
        self.image_shape = (*_camera_size(recording), 3)
        self._series = {
            "/robot/joint_positions": _series(recording, "/robot/joint_positions", _vector_row),
            "/robot/joint_commands": _series(recording, "/robot/joint_commands", _vector_row),
            "/gripper/opening": _series(recording, "/gripper/opening", _vector_row),
            "/robot/tcp_pose": _series(recording, "/robot/tcp_pose", _pose_row),
            "/operator/input": _series(recording, "/operator/input", _operator_row),
        }
        # A run whose attempts all timed out has no view, and so no such topic.
        self._images = (recording.messages(CAMERA_TOPIC) if CAMERA_TOPIC in recording.topics
                        else [])
        self._image_times = np.array([t for t, _ in self._images], dtype=float)
        self._decoded: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # Image, its histogram.
        black = np.zeros(self.image_shape, dtype=np.uint8)
        self._black = (black, _Stats.histogram(black))

    def at(self, topic: str, times: np.ndarray) -> np.ndarray:
        """The latest values of ``topic`` at or before ``times``, one row per time."""
        return self._series[topic].at(times, topic, self.path)

    def frames(self, episode: AttemptEpisode, times: np.ndarray) -> dict[str, np.ndarray]:
        """The episode's FEATURES at ``times`` (float32 arrays, one row per frame)."""
        q = self.at("/robot/joint_positions", times)
        g = self.at("/gripper/opening", times)
        o = self.at("/operator/input", times)
        _, age = self._views(episode, times)
        frame = {
            "observation.state": np.concatenate([q, g], axis=1),
            "action": self.at("/robot/joint_commands", times),
            "observation.joint_positions": q,
            "observation.gripper_opening": g,
            "observation.tcp_pose": self.at("/robot/tcp_pose", times),
            "observation.operator.controller_pose": o[:, 0:7],
            "observation.operator.head_pose": o[:, 7:14],
            "observation.operator.gaze": o[:, 14:26],
            "observation.operator.buttons": o[:, 26:28],
            "observation.operator.tracking_valid": o[:, 28:29],
            "observation.operator_view_age": age[:, None],
        }
        return {key: np.asarray(v, dtype=np.float32) for key, v in frame.items()}

    def write_video(self, episode: AttemptEpisode, times: np.ndarray, video) -> np.ndarray:
        """Appends the episode's frames to ``video``; returns their (3, 256) histogram."""
        which, age = self._views(episode, times)
        histogram = np.zeros((3, 256), dtype=np.int64)
        for index, shown in zip(which, age >= 0, strict=True):
            image, image_histogram = self._image(int(index)) if shown else self._black
            video.write(image)
            histogram += image_histogram
        return histogram

    def _views(self, episode: AttemptEpisode, times: np.ndarray):
        """Per frame: the index of the view shown, and its age (s; -1: black)."""
        if not len(self._image_times):
            return np.full(len(times), -1), np.full(len(times), -1.0)
        which = latest_before(self._image_times, times)
        shown_time = self._image_times[np.maximum(which, 0)]
        # Only the episode's own view: an image from before its prompt is not shown.
        shown = (which >= 0) & (shown_time >= episode.start_time_s - TIME_SLACK_S)
        return which, np.where(shown, np.maximum(times - shown_time, 0.0), -1.0)

    def _image(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        if index not in self._decoded:
            image = decode_compressed_image(self._images[index][1])
            if image.shape != self.image_shape:
                raise LeRobotExportError(
                    f"{self.path}: the view at {self._image_times[index]:.3f} s is "
                    f"{image.shape[1]}x{image.shape[0]}, not the scenario's "
                    f"{self.image_shape[1]}x{self.image_shape[0]}.")
            self._decoded[index] = (image, _Stats.histogram(image))
        return self._decoded[index]


def _write_dataset(paths, root: Path, fps: int, codec: str, read_recording, say,
                   output: Path) -> ExportSummary:
    # Lazy: pyarrow loads only to write Parquet.
    import pyarrow as pa
    import pyarrow.parquet as pq

    tasks: dict[str, int] = {}
    episode_rows: list[dict] = []
    all_frames: dict[str, list] = {}
    video_histogram = np.zeros((3, 256), dtype=np.int64)
    total_frames = files = 0
    image_shape = video_path = None
    cut = []
    for path in paths:
        recording = read_recording(path)
        if recording.truncated:
            cut.append(path)
            print(f"mirage export: warning: {path} was cut ({recording.error}); its complete "
                  "attempts are exported.", file=sys.stderr)
        source = _Recording(recording)
        if not source.episodes:
            say(f"{path}: no complete attempt, skipped")
            continue
        if image_shape is not None and source.image_shape != image_shape:
            raise LeRobotExportError(
                f"{path}: its operator's view is {source.image_shape[1]}x"
                f"{source.image_shape[0]}, that of the recordings before it {image_shape[1]}x"
                f"{image_shape[0]}; one dataset has one camera size. Export them into "
                "separate datasets.")
        image_shape = source.image_shape
        chunk, file_index = divmod(files, CHUNKS_SIZE)
        files += 1
        video_path = root / VIDEO_PATH.format(video_key=CAMERA_KEY, chunk_index=chunk,
                                              file_index=file_index)
        video = _VideoFile(video_path, fps, image_shape[0], image_shape[1], codec)
        columns: dict[str, list] = {}
        file_from = total_frames
        for episode in source.episodes:
            times = frame_times(episode, fps)
            count = len(times)
            task_index = tasks.setdefault(episode.task, len(tasks))
            episode_index = len(episode_rows)
            frame = source.frames(episode, times)
            frame["timestamp"] = (np.arange(count) / fps).astype(np.float32)
            frame["frame_index"] = np.arange(count, dtype=np.int64)
            frame["episode_index"] = np.full(count, episode_index, dtype=np.int64)
            frame["index"] = np.arange(total_frames, total_frames + count, dtype=np.int64)
            frame["task_index"] = np.full(count, task_index, dtype=np.int64)
            video_from = video.frames
            histogram = source.write_video(episode, times, video)
            video_histogram += histogram
            stats = {key: _Stats.vector(v) for key, v in frame.items()}
            stats[CAMERA_KEY] = _Stats.video(histogram, count)
            for key, values in frame.items():
                columns.setdefault(key, []).append(values)
                all_frames.setdefault(key, []).append(values)
            episode_rows.append({
                "episode_index": episode_index,
                "tasks": [episode.task],
                "length": count,
                "data/chunk_index": chunk,
                "data/file_index": file_index,
                "dataset_from_index": total_frames,
                "dataset_to_index": total_frames + count,
                f"videos/{CAMERA_KEY}/chunk_index": chunk,
                f"videos/{CAMERA_KEY}/file_index": file_index,
                f"videos/{CAMERA_KEY}/from_timestamp": video_from / fps,
                f"videos/{CAMERA_KEY}/to_timestamp": video.frames / fps,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
                **{f"stats/{key}/{stat}": np.asarray(value).tolist()
                   for key, feature in stats.items() for stat, value in feature.items()},
                "mirage_recording": str(path),
                "mirage_block": episode.block,
                "mirage_trial": episode.trial,
                "mirage_attempt": episode.attempt,
                "mirage_outcome": episode.outcome,
                "mirage_start_time_s": episode.start_time_s,
                "mirage_decision_time_s": episode.decision_time_s,
                "mirage_end_time_s": episode.end_time_s,
            })
            total_frames += count
        video.close()
        data_path = root / DATA_PATH.format(chunk_index=chunk, file_index=file_index)
        data_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(_frame_table(columns), data_path, compression="snappy")
        say(f"{path}: {len(source.episodes)} episodes, {total_frames - file_from} frames")
    if not episode_rows:
        raise LeRobotExportError(
            "No recording holds a complete attempt (an attempt event in /task/events): "
            "nothing to export. Record at least one grasp attempt.")
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episode_rows),
        "total_frames": total_frames,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(episode_rows)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": _feature_schema(image_shape, video_info(video_path)),
    }
    episodes_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), episodes_path, compression="snappy")
    _write_tasks(list(tasks), root / TASKS_PATH)
    stats = {key: _Stats.vector(np.concatenate(parts)) for key, parts in all_frames.items()}
    stats[CAMERA_KEY] = _Stats.video(video_histogram, total_frames)
    (root / "meta" / "stats.json").write_text(json.dumps(_json_ready(stats), indent=4))
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return ExportSummary(output=output, recordings=paths, episodes=len(episode_rows),
                         frames=total_frames, tasks=tuple(tasks), fps=fps,
                         cut_recordings=tuple(cut))


def _feature_schema(image_shape, info: dict) -> dict:
    features = {}
    for key, (dtype, names, _) in FEATURES.items():
        features[key] = {"dtype": dtype, "shape": [len(names)], "names": names}
    features[CAMERA_KEY] = {"dtype": "video", "shape": list(image_shape),
                            "names": ["height", "width", "channels"], "info": info}
    for key in ("timestamp",):
        features[key] = {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        features[key] = {"dtype": "int64", "shape": [1], "names": None}
    return features
