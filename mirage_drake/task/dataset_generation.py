"""``mirage dataset``: MMIPN samples from the simulated operator doing the task.

Each subject is an operator profile with its own participant seed. At every grasp decision the
planner's inputs are stored, exactly as a planner receives them (``GraspRequest``): the
operator's view (160x160x3), the last T = 3 TCP positions and binocular gaze frames (sampled at
the headset rate), the object positions, and the true target's position (the label).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from mirage_drake.core.errors import MirageError, RecordingError
from mirage_drake.core.execution import RunJobs
from mirage_drake.core.grasp_planning import TIME_WINDOW, GraspRequest, last_frames
from mirage_drake.core.yaml_schema import LoadYamlKeepingTags
from mirage_drake.mmipn.dataset import DatasetWriter, DefaultMeta
from mirage_drake.recording.encoding import (
    decode_compressed_image,
    decode_object_positions,
    decode_operator_input,
)
from mirage_drake.recording.mcap import read_recording
from mirage_drake.scenario import LoadScenario, Scenario, UpgradeStoredScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.systems.grasp_planner_system import PLANNER_INPUTS
from mirage_drake.systems.vertical_grasp_planner import VerticalGraspPlanner
from mirage_drake.task.logic import TRIALS_PER_BLOCK
from mirage_drake.task.runner import RunTask


class CapturingGraspPlanner(VerticalGraspPlanner):
    """Stores an MMIPN sample at each grasp request, then grasps straight below the gripper.

    It takes every planner input (``PLANNER_INPUTS``), the operator's view included.
    ``on_sample`` is called with the number of samples after each one (progress).
    """

    def __init__(self, grasp_height: float, subject: int,
                 on_sample: Callable[[int], None] | None = None):
        super().__init__(grasp_height, inputs=tuple(PLANNER_INPUTS))
        self._subject = subject
        self._target = -1
        self._on_sample = on_sample
        self.samples: list[dict] = []

    def SetTarget(self, index: int) -> None:
        """The task's current target (its row in the object positions), -1 for none."""
        self._target = index

    def Plan(self, request: GraspRequest) -> np.ndarray:
        objects = np.asarray(request.objects_positions, dtype=float)
        if 0 <= self._target < len(objects) and request.camera_image is not None:
            self.samples.append({
                "image": np.asarray(request.camera_image(), dtype=np.uint8),
                "robot_positions": last_frames(request.robot_positions, 3),
                "objects_positions": objects,
                "gaze": last_frames(request.gaze, 12),
                "target_position": objects[self._target],
                "target_index": self._target,
                "subject": self._subject,
            })
            if self._on_sample is not None:
                self._on_sample(len(self.samples))
        return super().Plan(request)


def BlockBudget(samples_per_subject: int, cubes: int) -> int:
    """The most blocks a subject runs to make ``samples_per_subject`` grasp decisions.

    A block has min(TRIALS_PER_BLOCK, cubes) trials, each one decision or more (a timeout: none);
    the run stops as soon as it has enough, so the budget only bounds an operator who often
    times out: two blocks more than one decision per trial needs.
    """
    trials = min(TRIALS_PER_BLOCK, cubes)
    return math.ceil(samples_per_subject / trials) + 2


def SubjectProgress(subject: int, subjects: int, asked: int,
                    stream=None) -> Callable[[int], None]:
    """A subject's progress line, "subject 2/3: 36 of 125 decisions (12.5 min)", every
    ``asked // 10`` decisions (about ten lines; the last decision the run reports itself): at
    the paper's 125 a subject takes most of an hour of one worker, which prints these lines."""
    start = time.monotonic()
    step = max(1, asked // 10)

    def report(count: int) -> None:
        if count % step == 0 and count < asked:
            print(f"subject {subject + 1}/{subjects}: {count} of {asked} decisions "
                  f"({(time.monotonic() - start) / 60:.1f} min)", file=stream or sys.stderr,
                  flush=True)

    return report


def _CollectSubject(job: tuple[int, int, str, int, str, int]) -> list[dict]:
    """One subject's samples (a worker's job): runs the task until it has enough decisions."""

    subject, subject_seed, scenario_text, samples_per_subject, operator, subjects = job
    scenario = LoadScenario(data=scenario_text)
    planner = CapturingGraspPlanner(scenario.teleop.grasp.grasp_height, subject,
                                    SubjectProgress(subject, subjects, samples_per_subject))
    blocks = BlockBudget(samples_per_subject, len(scenario.cubes.cubes))
    RunTask(scenario, blocks=blocks, operator=operator, seed=subject_seed,
            grasp_planner=planner, on_target=planner.SetTarget,
            stop_when=lambda: len(planner.samples) >= samples_per_subject)
    return planner.samples[:samples_per_subject]


# A dataset in the making keeps each finished subject here (beside the final files), so that a
# killed run resumes with the subjects still missing; the folder goes once the dataset is written.
PARTS_FOLDER = "subjects_in_progress"
_SAMPLE_KEYS = ("image", "robot_positions", "objects_positions", "gaze", "target_position",
                "target_index", "subject")


def _SaveSubject(folder: Path, subject: int, samples: list[dict]) -> None:
    arrays = {key: np.stack([np.asarray(sample[key]) for sample in samples])
              for key in _SAMPLE_KEYS} if samples else {}
    partial = folder / f"subject_{subject:04d}.tmp.npz"
    np.savez_compressed(partial, **arrays)
    partial.rename(folder / f"subject_{subject:04d}.npz")  # Atomic: whole or absent.


def _LoadSubject(path: Path) -> list[dict]:
    with np.load(path, allow_pickle=False) as data:
        # Each data[key] decompresses the whole array: read each once.
        arrays = {key: data[key] for key in data.files}
    if not arrays:
        return []
    return [{key: (int(arrays[key][i]) if key in ("target_index", "subject")
                   else arrays[key][i]) for key in _SAMPLE_KEYS}
            for i in range(len(arrays["subject"]))]


def GenerateDataset(scenario: Scenario, out: str | Path, *, subjects: int,
                    samples_per_subject: int, seed: int, operator: str = "expert",
                    progress: Callable[[str], None] | None = None, workers: int = 1,
                    ray: str | None = None) -> Path:
    """Runs the task for each subject until it has made ``samples_per_subject`` grasp
    decisions, and writes the dataset (``mirage_drake.mmipn.dataset`` format) to ``out``.

    The subjects are independent runs: ``workers`` and ``ray`` spread them as ``mirage study``
    does (``mirage_drake.core.execution.RunJobs``); the dataset is the same either way.

    Each finished subject is kept in ``out/subjects_in_progress`` until the dataset is
    written: the same call on the same ``out`` after a kill runs only the missing subjects
    (other settings are refused).

    Raises:
        MirageError: ``out`` holds subjects of a dataset with other settings.
    """

    say = progress or (lambda line: None)
    creator = (f"mirage dataset --subjects {subjects} --samples-per-subject "
               f"{samples_per_subject} --seed {seed} --operator {operator}")
    calibration = HeadsetCalibration(scenario)
    meta = DefaultMeta(
        creator=creator, seed=seed, profiles=[f"{operator}_subject{s}" for s in range(subjects)],
        headset_to_robot_matrix=calibration.A, headset_to_robot_offset=calibration.offset)
    subject_seeds = np.random.SeedSequence(seed).generate_state(subjects)
    scenario_text = yaml_dump_typed(scenario)
    parts = Path(out) / PARTS_FOLDER
    parts.mkdir(parents=True, exist_ok=True)
    settings = {"creator": creator, "scenario": scenario_text}
    settings_file = parts / "settings.json"
    stored = json.loads(settings_file.read_text()) if settings_file.exists() else None
    if stored is not None and "scenario" in stored:  # Made before fields moved (changes.py).
        stored["scenario"] = UpgradeStoredScenario(stored["scenario"])
    if stored is not None and stored != settings:
        raise MirageError(
            f"{out} holds part of a dataset made with other settings "
            f"({json.loads(settings_file.read_text())['creator']!r} or another scenario): "
            f"give another --out, or delete {parts} to start again.")
    settings_file.write_text(json.dumps(settings))
    by_subject = {}
    for subject in range(subjects):
        done = parts / f"subject_{subject:04d}.npz"
        if done.exists():
            by_subject[subject] = _LoadSubject(done)
    if by_subject:
        say(f"resuming: {len(by_subject)} of {subjects} subjects already done")
    jobs = [(subject, int(subject_seeds[subject]), scenario_text, samples_per_subject, operator,
             subjects) for subject in range(subjects) if subject not in by_subject]
    for job, samples in RunJobs(_CollectSubject, jobs, workers=workers, ray=ray,
                                description="dataset subjects", show_progress=False,
                                label=lambda job: f"subject {job[0]}"):
        _SaveSubject(parts, job[0], samples)
        by_subject[job[0]] = samples
        # Fewer decisions than asked: the blocks budgeted for the subject ran out first.
        short = (f" (of {samples_per_subject} asked: its budget of blocks ended first)"
                 if len(samples) < samples_per_subject else "")
        say(f"subject {job[0] + 1}/{subjects}: {len(samples)} samples{short}")
    with DatasetWriter(out, meta=meta) as writer:
        for subject in range(subjects):  # In subject order, whichever finished first.
            for sample in by_subject[subject]:
                writer.add(sample)
    for path in parts.iterdir():
        path.unlink()
    parts.rmdir()
    print(f"wrote {out}", file=sys.stderr)
    return Path(out)


def ExtractSamplesFromRecording(path: str | Path, subject: int = 0) -> list[dict]:
    """The MMIPN samples of a ``mirage sim --record`` file, one per grasp decision.

    A recording holds every modality, so the samples can be rebuilt from it: the operator's
    view stored at the decision, the last T = 3 operator frames before the grasp began (gaze)
    with the TCP positions logged nearest those frames, the object positions, and the target
    from the task events. The live capture (``mirage dataset``) samples the planner's own
    histories; these are rebuilt from the logs at their rates, so they agree to the sampling
    (a few milliseconds of motion), not bit for bit.
    """
    recording = read_recording(path)
    needed = ("/task/events", "/camera/operator_view", "/operator/input", "/robot/tcp_pose",
              "/objects/positions", "/mode/supervised")
    missing = [t for t in needed if t not in recording.topics]
    if missing:
        raise RecordingError(f"{path} lacks {', '.join(missing)}: record with mirage sim "
                             "--record to get every modality.")
    scenario = LoadYamlKeepingTags(recording.metadata["scenario"])
    names = [c["name"] for c in scenario["cubes"]["cubes"]]
    frames = recording.messages("/operator/input")
    frame_times = np.array([m["time"] for _, m in frames])
    tcp = recording.messages("/robot/tcp_pose")
    tcp_times = np.array([t for t, _ in tcp])
    supervised = recording.messages("/mode/supervised")
    rising = [t for (t0, a), (t, b) in zip(supervised, supervised[1:], strict=False)
              if a["data"][0] < 0.5 <= b["data"][0]]
    images = recording.messages("/camera/operator_view")
    objects = recording.messages("/objects/positions")
    samples = []
    attempts = [m for _, m in recording.messages("/task/events") if m["type"] == "attempt"]
    for event in attempts:
        decision = event["decision_time"]
        starts = [t for t in rising if decision - 0.2 <= t <= decision + 1e-9]
        image = [m for t, m in images if abs(t - decision) < 1e-6]
        if not starts or not image:
            continue
        start = starts[-1]
        last = np.flatnonzero(frame_times < start - 1e-9)[-TIME_WINDOW:]
        gaze = last_frames([decode_operator_input(frames[i][1]).gaze_vector() for i in last], 12)
        robot = last_frames([_position(tcp[int(np.argmin(np.abs(tcp_times - frame_times[i])))][1])
                             for i in last], 3)
        positions = decode_object_positions([m for t, m in objects if t <= start][-1])
        target = names.index(event["target"])
        samples.append({"image": decode_compressed_image(image[0]), "robot_positions": robot,
                        "objects_positions": positions, "gaze": gaze,
                        "target_position": positions[target], "target_index": target,
                        "subject": subject})
    return samples


def _position(pose_message: dict) -> np.ndarray:
    p = pose_message["position"]
    return np.array([p["x"], p["y"], p["z"]])
