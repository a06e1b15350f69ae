"""`mirage export --lerobot`: a real recording written as a LeRobotDataset v3.0, read back with
pyarrow and PyAV (and with LeRobot's own reader where one is installed) and compared with the
recording."""

import json
import os
import subprocess
import sys
import textwrap

import av
import numpy as np
import pyarrow.parquet as pq
import pytest

from mirage_drake.cli.main import main
from mirage_drake.recording.encoding import decode_compressed_image
from mirage_drake.recording.lerobot import CAMERA_KEY, CODEBASE_VERSION, FEATURES
from mirage_drake.recording.mcap import read_recording

FPS = 30
VIDEO = f"videos/{CAMERA_KEY}/chunk-000/file-000.mp4"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two grasp attempts of the baseline task (seed 3), recorded: a block cut short."""
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.task.dataset_generation import CapturingGraspPlanner
    from mirage_drake.task.runner import RunTask

    scenario = LoadScenario()
    planner = CapturingGraspPlanner(scenario.teleop.grasp.grasp_height, subject=0)
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    RunTask(scenario, blocks=1, seed=3, record=str(path), grasp_planner=planner,
            on_target=planner.SetTarget, stop_when=lambda: len(planner.samples) >= 2)
    return path


@pytest.fixture(scope="module")
def dataset(recording, tmp_path_factory):
    """The recording exported twice over (two recordings, so two data and video files)."""
    out = tmp_path_factory.mktemp("export") / "dataset"
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    assert main(["export", "--lerobot", str(out), str(recording), str(recording)]) == 0
    # The AV1 encoder run as root turned its caller to SCHED_FIFO 99 (and so every thread and
    # process it started after, browsers in later tests included): the export restores it.
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    return out


def _attempts(recording_path):
    return [m for _, m in read_recording(recording_path).messages("/task/events")
            if m["type"] == "attempt"]


def _latest_before(messages, t):
    return [m for time, m in messages if time <= t + 1e-6][-1]


def _frames(dataset):
    return pq.read_table(dataset / "data/chunk-000/file-000.parquet").to_pydict()


def test_each_frame_holds_the_latest_message_at_or_before_its_time(recording, dataset):
    """Joints, commands, gripper, TCP and operator input at chosen frames are the recording's
    latest-before samples on the start + k / fps grid of the attempt."""
    log = read_recording(recording)
    frames = _frames(dataset)
    joints, commands = log.messages("/robot/joint_positions"), log.messages("/robot/joint_commands")
    gripper, tcp = log.messages("/gripper/opening"), log.messages("/robot/tcp_pose")
    operator = log.messages("/operator/input")
    episodes = np.array(frames["episode_index"])
    for episode, attempt in enumerate(_attempts(recording)):
        rows = np.flatnonzero(episodes == episode)
        span = attempt["time"] - attempt["start_time"]
        assert len(rows) == int(np.floor(span * FPS + 1e-6)) + 1
        for k in (0, 1, len(rows) // 3, len(rows) // 2, len(rows) - 1):
            row, t = rows[k], attempt["start_time"] + k / FPS
            assert frames["frame_index"][row] == k
            assert frames["timestamp"][row] == pytest.approx(k / FPS, abs=1e-6)
            q = _latest_before(joints, t)["data"]
            np.testing.assert_array_equal(frames["observation.joint_positions"][row],
                                          np.float32(q))
            np.testing.assert_array_equal(frames["action"][row],
                                          np.float32(_latest_before(commands, t)["data"]))
            opening = _latest_before(gripper, t)["data"][0]
            assert frames["observation.gripper_opening"][row] == np.float32(opening)
            np.testing.assert_array_equal(frames["observation.state"][row],
                                          np.float32([*q, opening]))
            pose = _latest_before(tcp, t)
            p, o = pose["position"], pose["orientation"]
            np.testing.assert_array_equal(frames["observation.tcp_pose"][row], np.float32(
                [p["x"], p["y"], p["z"], o["w"], o["x"], o["y"], o["z"]]))
            hand = _latest_before(operator, t)
            np.testing.assert_array_equal(
                frames["observation.operator.controller_pose"][row],
                np.float32([*hand["controller_position"], *hand["controller_orientation"]]))
            np.testing.assert_array_equal(frames["observation.operator.gaze"][row], np.float32(
                [*hand["gaze_left_origin"], *hand["gaze_left_direction"],
                 *hand["gaze_right_origin"], *hand["gaze_right_direction"]]))
            assert frames["observation.operator.buttons"][row] == [
                float(hand["grip"]), float(hand["button_a"])]
    # The grasp button is pressed inside every episode (its decision).
    buttons = np.array(frames["observation.operator.buttons"])
    for episode in range(len(_attempts(recording))):
        assert buttons[episodes == episode, 1].max() == 1.0


def test_the_video_has_a_frame_per_row_and_shows_the_view_from_the_decision_on(recording,
                                                                                 dataset):
    """The mp4 has one frame per parquet row at i / fps; before the grasp decision a frame is
    black (age -1), from it on it is the recorded view (age counting from 0)."""
    frames = _frames(dataset)
    log = read_recording(recording)
    views = log.messages("/camera/operator_view")
    with av.open(str(dataset / VIDEO)) as container:
        decoded = [(frame.time, frame.to_ndarray(format="rgb24"))
                   for frame in container.decode(video=0)]
    assert len(decoded) == len(frames["index"])
    np.testing.assert_allclose([t for t, _ in decoded], np.arange(len(decoded)) / FPS, atol=1e-6)
    episodes, age = np.array(frames["episode_index"]), frames["observation.operator_view_age"]
    for episode, attempt in enumerate(_attempts(recording)):
        rows = np.flatnonzero(episodes == episode)
        times = attempt["start_time"] + np.arange(len(rows)) / FPS
        first = rows[np.argmax(times >= attempt["decision_time"] - 1e-6)]
        view = decode_compressed_image(
            next(m for t, m in views if abs(t - attempt["decision_time"]) < 1e-6))
        assert decoded[first - 1][1].max() <= 8 and age[first - 1] == -1.0  # Black before.
        for row in (first, rows[-1]):
            assert np.abs(decoded[row][1].astype(int) - view).mean() < 4.0  # AV1 at CRF 30.
        assert age[first] == pytest.approx(0.0, abs=1e-6)
        assert age[rows[-1]] == pytest.approx(times[-1] - attempt["decision_time"], abs=1e-5)


def test_tasks_episodes_and_info_agree_with_the_recording(recording, dataset):
    """The task text is each attempt's prompt; episodes point at their rows and video spans;
    info.json's totals and features match what the files hold."""
    attempts = _attempts(recording) * 2  # The recording was given twice.
    info = json.loads((dataset / "meta/info.json").read_text())
    tasks = pq.read_table(dataset / "meta/tasks.parquet").to_pandas()
    episodes = pq.read_table(dataset / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    rows = sum(pq.read_metadata(dataset / f"data/chunk-000/file-00{i}.parquet").num_rows
               for i in (0, 1))
    assert info["codebase_version"] == CODEBASE_VERSION == "v3.0"
    assert info["total_episodes"] == len(attempts) == len(episodes["episode_index"])
    assert info["total_frames"] == rows == sum(episodes["length"])
    assert info["total_tasks"] == len(tasks) == len({a["target"] for a in attempts})
    assert info["fps"] == FPS and info["splits"] == {"train": f"0:{len(attempts)}"}
    assert set(FEATURES) | {CAMERA_KEY, "timestamp", "frame_index", "episode_index", "index",
                            "task_index"} == set(info["features"])
    assert info["features"][CAMERA_KEY]["shape"] == [160, 160, 3]
    assert info["features"][CAMERA_KEY]["info"]["video.fps"] == FPS
    task_of = {name: int(index) for name, index in zip(tasks.index, tasks["task_index"],
                                                       strict=True)}
    frames = _frames(dataset)
    start = 0
    for i, attempt in enumerate(attempts):
        assert episodes["tasks"][i] == [f"grasp the {attempt['target']} cube"]
        assert episodes["mirage_outcome"][i] == attempt["outcome"]
        assert episodes["dataset_from_index"][i] == start
        start += episodes["length"][i]
        assert episodes["dataset_to_index"][i] == start
        file_index = i // (len(attempts) // 2)
        assert episodes["data/file_index"][i] == file_index
        assert episodes[f"videos/{CAMERA_KEY}/file_index"][i] == file_index
        span = (episodes[f"videos/{CAMERA_KEY}/to_timestamp"][i]
                - episodes[f"videos/{CAMERA_KEY}/from_timestamp"][i])
        assert span == pytest.approx(episodes["length"][i] / FPS)
        if file_index == 0:
            first = episodes["dataset_from_index"][i]
            assert frames["task_index"][first] == task_of[episodes["tasks"][i][0]]
    with av.open(str(dataset / VIDEO.replace("file-000", "file-001"))) as container:
        assert container.streams.video[0].frames == rows - len(frames["index"])
    stats = json.loads((dataset / "meta/stats.json").read_text())
    assert stats["observation.joint_positions"]["count"] == [rows]
    assert np.shape(stats[CAMERA_KEY]["mean"]) == (3, 1, 1)


def test_refusals_say_what_was_wrong_and_what_to_do(recording, dataset, tmp_path, capsys):
    """A non-empty folder (without --overwrite, or holding no dataset), a recording without
    the robot topics, and a file that is not MCAP are refused with a message, not a
    traceback; --overwrite replaces a dataset."""
    from mirage_drake.recording.mcap import RecordingWriter

    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["export", "--lerobot", str(busy), str(recording)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert main(["export", "--lerobot", str(busy), "--overwrite", str(recording)]) == 2
    assert "holds no LeRobot dataset" in capsys.readouterr().err
    assert (busy / "notes.txt").read_text() == "mine"
    assert main(["export", "--lerobot", str(dataset), str(recording)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    partial = tmp_path / "events-only.mcap"
    with RecordingWriter(partial) as writer:
        writer.write("/task/events", 0.0, {"type": "block_start", "time": 0.0, "block": 1})
    assert main(["export", "--lerobot", str(tmp_path / "a"), str(partial)]) == 2
    err = capsys.readouterr().err
    assert "lacks /robot/joint_positions" in err and "mirage sim --record" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a recording")
    assert main(["export", "--lerobot", str(tmp_path / "b"), str(junk)]) == 2
    assert "not an MCAP recording" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    replaced = tmp_path / "replaced"
    assert main(["export", "--lerobot", str(replaced), "--fps", "10", str(recording)]) == 0
    assert main(["export", "--lerobot", str(replaced), "--overwrite", str(recording)]) == 0
    assert json.loads((replaced / "meta/info.json").read_text())["fps"] == FPS


def test_a_cut_recording_gives_the_attempts_it_completed(recording, tmp_path, capsys):
    """A recording cut after its first attempt (a killed writer) exports that attempt, with a
    warning."""
    first_end = _attempts(recording)[0]["time"]
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    # Keep whole chunks up to a little after the first outcome: find the byte length whose
    # recording first holds it.
    for fraction in np.linspace(0.3, 0.95, 14):
        cut.write_bytes(data[:int(len(data) * fraction)])
        log = read_recording(cut)
        done = [m for _, m in log.messages("/task/events") if m["type"] == "attempt"] \
            if "/task/events" in log.topics else []
        if len(done) == 1 and log.end_time() > first_end:
            break
    else:
        pytest.fail("no cut of the recording holds exactly one attempt")
    out = tmp_path / "cut-dataset"
    assert main(["export", "--lerobot", str(out), str(cut)]) == 0
    assert "was cut" in capsys.readouterr().err
    assert json.loads((out / "meta/info.json").read_text())["total_episodes"] == 1


def _lerobot_python() -> str | None:
    """An interpreter where LeRobot's dataset class imports: $MIRAGE_LEROBOT_PYTHON (e.g. the
    venv scripts/lerobot-reader-venv makes), else this one."""
    for python in (os.environ.get("MIRAGE_LEROBOT_PYTHON"), sys.executable):
        if python and subprocess.run(
                [python, "-c", "import lerobot.datasets.lerobot_dataset"],
                capture_output=True, timeout=120).returncode == 0:
            return python
    return None


def test_lerobots_own_reader_loads_the_dataset(recording, dataset):
    """LeRobotDataset (lerobot 0.4.x) opens the export offline: its length, episodes, task text,
    state values and decoded video frames are ours."""
    python = _lerobot_python()
    if python is None:
        pytest.skip("lerobot is not importable here (it pins torch < 2.11, so it is no "
                    "dependency); set MIRAGE_LEROBOT_PYTHON to an interpreter that has it, "
                    "e.g. one made by scripts/lerobot-reader-venv")
    frames = _frames(dataset)
    row = len(frames["index"]) // 2
    script = textwrap.dedent(f"""
        import json, sys
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        ds = LeRobotDataset("mirage/export", root={str(dataset)!r})
        item = ds[{row}]
        print(json.dumps({{"length": len(ds), "episodes": ds.num_episodes, "task": item["task"],
                           "state": item["observation.state"].tolist(),
                           "image_shape": list(item["{CAMERA_KEY}"].shape),
                           "image_mean": float(item["{CAMERA_KEY}"].mean()),
                           "backend": ds.video_backend}}))
    """)
    done = subprocess.run([python, "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    info = json.loads((dataset / "meta/info.json").read_text())
    assert seen["length"] == info["total_frames"] and seen["episodes"] == info["total_episodes"]
    episode = frames["episode_index"][row]
    target = _attempts(recording)[episode]["target"]
    assert seen["task"] == f"grasp the {target} cube"
    np.testing.assert_allclose(seen["state"], frames["observation.state"][row], rtol=1e-6)
    assert seen["image_shape"] == [3, 160, 160]
    with av.open(str(dataset / VIDEO)) as container:
        ours = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)][row]
    assert seen["image_mean"] == pytest.approx(ours.mean() / 255, abs=2e-3)



def test_an_attempt_that_timed_out_is_an_episode_of_black_frames(tmp_path):
    """A recording whose only attempt timed out has no operator view at all: its episode's
    video is black throughout and the view's age is -1 on every frame."""
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.task.runner import RunTask

    path, attempts = tmp_path / "timeout.mcap", []
    RunTask(LoadScenario(), blocks=1, seed=3, record=str(path), max_trial_seconds=0.5,
            progress=lambda line: attempts.append(line) if "attempt" in line else None,
            stop_when=lambda: len(attempts) >= 1)
    assert "timeout" in attempts[0]
    assert "/camera/operator_view" not in read_recording(path).topics
    out = tmp_path / "dataset"
    assert main(["export", "--lerobot", str(out), "--vcodec", "h264", str(path)]) == 0
    frames = _frames(out)
    assert len(frames["index"]) == 16  # 0.5 s at 30 fps, both ends included.
    assert set(frames["observation.operator_view_age"]) == {-1.0}
    with av.open(str(out / VIDEO)) as container:
        video = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(video) == 16 and max(int(image.max()) for image in video) <= 8
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert episodes["mirage_outcome"] == ["timeout"]
