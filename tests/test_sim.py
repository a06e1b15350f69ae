"""`mirage sim`: the task end to end with the simulated operator, its recording and metrics."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mirage_drake.cli.main import main
from mirage_drake.cli.simulation import SUMMARY_KEYS
from mirage_drake.recording.encoding import decode_compressed_image
from mirage_drake.recording.mcap import read_recording
from mirage_drake.task.runner import MetricsFromRecording


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """One block of the baseline task, seed 0, recorded (the README's main job)."""
    path = tmp_path_factory.mktemp("sim") / "run.mcap"
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["sim", "--seed", "0", "--record", str(path), "--json"]) == 0
    lines = out.getvalue().strip().splitlines()
    assert len(lines) == 1, lines  # Exactly one JSON object on stdout.
    return path, json.loads(lines[0])


def test_one_block_completes_with_successful_grasps_and_the_documented_keys(recorded_run):
    """The run ends its block, grasps at least once, and prints exactly the documented keys."""
    _, summary = recorded_run
    assert list(summary) == list(SUMMARY_KEYS)
    assert summary["condition"] == "baseline" and summary["blocks"] == 1
    assert summary["successes"] >= 1
    assert 4 <= summary["attempts"] <= 6
    assert summary["hand_path_length_m"] > 0 and summary["sim_time_s"] > 10


def test_metrics_recomputed_from_the_recording_equal_the_run_summary(recorded_run, capsys):
    """`mirage metrics FILE --json` prints the same object the run printed."""
    path, summary = recorded_run
    assert main(["metrics", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == summary


def test_recording_holds_every_modality(recorded_run):
    """Operator input, joints, TCP, mode, objects, task events and grasp-time images."""
    path, summary = recorded_run
    recording = read_recording(path)
    assert not recording.truncated
    for topic in ("/operator/input", "/robot/joint_positions", "/robot/joint_commands",
                  "/robot/tcp_pose", "/mode/supervised", "/objects/positions", "/task/events",
                  "/task/hand_position", "/camera/operator_view", "/gripper/opening"):
        assert recording.messages(topic), topic
    images = recording.messages("/camera/operator_view")
    assert len(images) == summary["attempts"]  # One image per grasp decision.
    assert decode_compressed_image(images[0][1]).shape == (160, 160, 3)
    gaze = recording.messages("/operator/input")[-1][1]
    assert np.isfinite(gaze["gaze_left_direction"]).all()
    assert recording.metadata["condition"] == "baseline"


def test_recording_marks_each_attempts_prompt_and_the_mode_of_each_hand_sample(recorded_run):
    """What the metrics need: an attempt_start before each attempt, the flag on each sample."""
    path, summary = recorded_run
    recording = read_recording(path)
    events = [m for _, m in recording.messages("/task/events")]
    kinds = [e["type"] for e in events if e["type"] in ("attempt_start", "attempt")]
    assert kinds == ["attempt_start", "attempt"] * summary["attempts"]
    attempts = [e for e in events if e["type"] == "attempt"]
    assert all(e["start_time"] < e["decision_time"] <= e["time"] for e in attempts)
    hand = [m for _, m in recording.messages("/task/hand_position")]
    flags = [m["supervised"] for m in hand]
    assert any(flags) and not all(flags)
    # The sample at a grasp decision is the first supervised one of its attempt.
    times = np.array([m["time"] for m in hand])
    for e in attempts:
        if e["outcome"] != "timeout":
            at = int(np.argmin(np.abs(times - e["decision_time"])))
            assert flags[at] and not flags[at - 1]


def test_a_killed_run_leaves_a_readable_recording(tmp_path):
    """SIGKILL mid-run: the file reads up to its last moments and still gives metrics."""
    path = tmp_path / "killed.mcap"
    process = subprocess.Popen([sys.executable, "-m", "mirage_drake", "sim", "--record",
                                str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    try:
        # Wait until the task has started (its first prompt is on stderr), then until the file
        # holds more than 1.5 s of simulation (read while it is written, as after a crash).
        for line in process.stderr:
            if "trial 1" in line:
                break
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            so_far = read_recording(path)
            if ("/robot/joint_positions" in so_far.topics
                    and so_far.messages("/robot/joint_positions")[-1][0] > 1.5):
                break
            time.sleep(0.5)
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    recording = read_recording(path)
    assert recording.truncated
    joints = recording.messages("/robot/joint_positions")
    assert len(joints) > 100 and joints[-1][0] > 1.0
    summary = MetricsFromRecording(str(path))
    assert summary["hand_path_length_m"] >= 0 and summary["sim_time_s"] > 1.0


def test_mmipn_samples_rebuilt_from_a_recording_match_the_live_capture(tmp_path):
    """`mirage dataset` captures at the planner; the recording rebuilds the same samples."""
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.task.dataset_generation import (
        CapturingGraspPlanner,
        ExtractSamplesFromRecording,
    )
    from mirage_drake.task.runner import RunTask

    scenario = LoadScenario()
    counts = []
    planner = CapturingGraspPlanner(0.013, subject=0, on_sample=counts.append)
    path = tmp_path / "two.mcap"
    RunTask(scenario, blocks=1, seed=3, record=str(path), grasp_planner=planner,
            on_target=planner.SetTarget, stop_when=lambda: len(planner.samples) >= 2)
    rebuilt = ExtractSamplesFromRecording(path)
    assert len(rebuilt) == len(planner.samples) == 2
    assert counts == [1, 2]  # Progress after each sample.
    for live, log in zip(planner.samples, rebuilt, strict=True):
        assert live["target_index"] == log["target_index"]
        np.testing.assert_allclose(log["target_position"], live["target_position"], atol=1e-3)
        np.testing.assert_allclose(log["objects_positions"], live["objects_positions"],
                                   atol=1e-3)
        np.testing.assert_allclose(log["robot_positions"], live["robot_positions"], atol=5e-3)
        np.testing.assert_allclose(log["gaze"][:, [0, 1, 2, 6, 7, 8]],
                                   live["gaze"][:, [0, 1, 2, 6, 7, 8]], atol=1e-2)
        difference = np.abs(log["image"].astype(int) - live["image"].astype(int)).mean()
        assert difference < 3.0  # The robot holds still while the gripper opens.


def test_attempt_offsets_reads_a_study_folders_recordings(recorded_run, tmp_path):
    """scripts/attempt_offsets.py finds each attempt of a run in its recording (one row per
    outcome, the attempts adding up to the run's), and names what is missing without runs/."""
    path, summary = recorded_run
    script = os.path.join(os.path.dirname(__file__), "..", "scripts", "attempt_offsets.py")
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "p01_1_baseline.mcap").symlink_to(path)
    result = subprocess.run([sys.executable, script, str(tmp_path)], capture_output=True,
                            text=True, check=True)
    rows = [line.split() for line in result.stdout.splitlines()[2:]]
    assert sum(int(row[1]) for row in rows) == summary["attempts"]
    success = next(row for row in rows if row[0] == "success")
    assert int(success[1]) == summary["successes"]
    assert all(0 <= float(value) < 300 for row in rows for value in row[2:5])
    empty = subprocess.run([sys.executable, script, str(tmp_path / "runs")], capture_output=True,
                           text=True)
    assert empty.returncode != 0 and "has no recordings of baseline, va" in empty.stderr
