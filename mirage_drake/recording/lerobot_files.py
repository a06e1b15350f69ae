"""The files of the LeRobot export (``recording/lerobot.py``) besides ``meta/info.json``: LeRobot's
per-feature statistics (``meta/stats.json`` and each episode's ``stats/...`` columns: exact for
vectors, from 256-bin histograms for the video) and their JSON form, the Parquet tables (a data
file's frames as Arrow, ``meta/tasks.parquet`` as pandas), and the mp4 video of a camera (PyAV,
LeRobot's encoding settings) with the ``info`` LeRobot reads from it. pyarrow, pandas and PyAV
are imported only inside the functions that write or read with them. ``LeRobotExportError``,
which the whole export raises, is defined here so that the video writer can raise it too.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np

from mirage_drake.core.errors import MirageError

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # The q01..q99 of LeRobot's stats.


class LeRobotExportError(MirageError, RuntimeError):
    """A recording cannot be exported, or the dataset folder cannot be written."""


class _Stats:
    """LeRobot's per-feature statistics: min, max, mean, std, count and q01..q99.

    Vectors: exact, NaN ignored (a lost tracking frame's gaze is NaN). Video: per channel, of
    pixel values / 255, shape (3, 1, 1), from exact 256-bin histograms of the frames written.
    """

    @staticmethod
    def vector(values: np.ndarray) -> dict:
        values = np.asarray(values, dtype=float).reshape(len(values), -1)
        with warnings.catch_warnings():  # An all-NaN column (gaze never tracked) is NaN.
            warnings.simplefilter("ignore", RuntimeWarning)
            stats = {"min": np.nanmin(values, axis=0), "max": np.nanmax(values, axis=0),
                     "mean": np.nanmean(values, axis=0), "std": np.nanstd(values, axis=0),
                     "count": np.array([len(values)])}
            for q in QUANTILES:
                stats[f"q{round(q * 100):02d}"] = np.nanquantile(values, q, axis=0)
        return stats

    @staticmethod
    def histogram(image: np.ndarray) -> np.ndarray:
        """(3, 256) counts of each channel's pixel values."""
        return np.stack([np.bincount(image[:, :, c].ravel(), minlength=256) for c in range(3)])

    @staticmethod
    def video(histogram: np.ndarray, frames: int) -> dict:
        levels = np.arange(256) / 255.0
        total = histogram.sum(axis=1, keepdims=True).astype(float)
        mean = (histogram * levels).sum(axis=1) / total[:, 0]
        std = np.sqrt((histogram * (levels - mean[:, None]) ** 2).sum(axis=1) / total[:, 0])
        present = histogram > 0
        cumulative = np.cumsum(histogram, axis=1) / total
        stats = {"min": np.array([levels[np.argmax(p)] for p in present]),
                 "max": np.array([levels[255 - np.argmax(p[::-1])] for p in present]),
                 "mean": mean, "std": std}
        for q in QUANTILES:
            stats[f"q{round(q * 100):02d}"] = np.array(
                [levels[np.searchsorted(c, q)] for c in cumulative])
        stats = {k: v.reshape(3, 1, 1) for k, v in stats.items()}
        stats["count"] = np.array([frames])
        return stats


def _json_ready(stats: dict) -> dict:
    """Stats as JSON lists; a non-finite number (an all-NaN column) becomes null."""

    def clean(value):
        if isinstance(value, list):
            return [clean(v) for v in value]
        return value if isinstance(value, int) or math.isfinite(value) else None

    return {key: {stat: clean(np.asarray(v).tolist()) for stat, v in feature.items()}
            for key, feature in stats.items()}


def _frame_table(columns: dict[str, list]):
    """The frames of one data file as an Arrow table: a vector feature is a fixed-size list
    of float32 (what ``datasets`` makes of LeRobot's ``Sequence(length=n)``), a one-element
    feature a plain float32 column, the indices int64."""
    # Lazy: pyarrow loads only to write Parquet.
    import pyarrow as pa

    arrays, names = [], []
    for key, parts in columns.items():
        values = np.concatenate(parts)
        if values.ndim == 1:
            arrays.append(pa.array(values))
        elif values.shape[1] == 1:
            arrays.append(pa.array(values[:, 0]))
        else:
            flat = pa.array(values.reshape(-1))
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, values.shape[1]))
        names.append(key)
    return pa.Table.from_arrays(arrays, names=names)


def _write_tasks(tasks: list[str], path: Path) -> None:
    """meta/tasks.parquet as LeRobot writes it: a pandas frame indexed by the task text."""
    # Lazy: pandas (half a second) loads only to write or read the table.
    import pandas as pd

    frame = pd.DataFrame({"task_index": np.arange(len(tasks), dtype=np.int64)},
                         index=pd.Index(tasks, dtype=object))
    frame.to_parquet(path)


class _VideoFile:
    """One mp4 of a camera: frames appended at i / fps (pts i in a 1 / fps time base)."""

    def __init__(self, path: Path, fps: int, height: int, width: int, codec: str):
        # Lazy: PyAV loads only to encode or read video.
        import av

        if codec == "libsvtav1":
            # SVT-AV1 prints its configuration on stderr unless told otherwise (its own
            # variable: 1 = errors only); a value the user set is kept.
            os.environ.setdefault("SVT_LOG", "1")
        if height % 2 or width % 2:
            raise LeRobotExportError(
                f"The operator's view is {width}x{height}: yuv420p video needs even sides.")
        if codec not in av.codecs_available:
            raise LeRobotExportError(
                f"This PyAV ({av.__version__}) has no {codec} encoder; export with --vcodec "
                f"{'h264' if codec != 'h264' else 'libsvtav1'}, or install PyAV's own wheel "
                "(pip install av), which has both.")
        path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(path), "w")
        # LeRobot's own encoding settings: yuv420p, a key frame every 2 frames (fast random
        # access), CRF 30; SVT-AV1's fastest preset.
        options = {"g": "2", "crf": "30"}
        if codec == "libsvtav1":
            options["preset"] = "12"
        self._stream = self._container.add_stream(codec, rate=fps, options=options)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        # Lazy: PyAV loads only to encode or read video.
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()


def video_info(path: str | Path) -> dict:
    """The ``info`` of a video feature in meta/info.json, read from the file (as LeRobot)."""
    # Lazy: PyAV loads only to encode or read video.
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }
