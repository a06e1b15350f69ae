"""``mirage sim``: the paper's tele-grasping task, run by a simulated operator, measured.

``RunTask`` builds the teleoperation diagram for a condition with a ``SimulatedOperator`` as
its source, then runs the task around the simulator: it places the cubes for each block,
prompts the target (the operator's ``target_index``), watches the plant for the outcome of
each grasp decision, and records everything. The operator never learns the condition: any
difference between conditions comes from the systems.
"""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import DiagramBuilder

from mirage_drake.core.errors import RecordingError
from mirage_drake.core.provenance import CodeVersion
from mirage_drake.core.simulation import MakeSimulator
from mirage_drake.core.version import __version__
from mirage_drake.display.meshcat_status import MeshcatStatusBoard
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.recording.encoding import encode_compressed_image
from mirage_drake.recording.mcap import RecordingWriter, read_recording
from mirage_drake.scenario import Scenario
from mirage_drake.station.operator_source import MakeSimulatedOperator
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.mcap_recorder import AddTeleopRecorder
from mirage_drake.task.logic import TaskLogic
from mirage_drake.task.metrics import HAND_SAMPLE_PERIOD, ComputeMetrics, HandSamples

LIFT_FOR_SUCCESS = 0.05  # m above the resting height (the paper's task).
HOLD_FOR_SUCCESS = 0.5  # s held between the fingers.
PROMPT_GAP = 0.5  # s with no target between attempts (the operator sees the prompt change).


@dataclass
class TaskRun:
    """What a run produced: the summary, the events and the 10 Hz hand samples."""

    summary: dict
    events: list[dict]
    hand: HandSamples

    @property
    def hand_positions(self) -> np.ndarray:
        """(n, 3) m: the controller at 10 Hz through the whole run."""
        return self.hand.positions


class _TaskCubes:
    """Reads and moves the cubes of the station's plant in the root context."""

    def __init__(self, teleop, root_context, scenario: Scenario):
        station = teleop.GetSubsystemByName("station")
        self.plant = station.GetSubsystemByName("plant")
        self.context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.names = [c.name for c in scenario.cubes.cubes]
        self.bodies = [self.plant.GetBodyByName(f"cube_{n}") for n in self.names]
        self.size = scenario.cubes.size
        self.flange = self.plant.GetFrameByName("flange")

    def positions(self) -> np.ndarray:
        return np.array([self.plant.EvalBodyPoseInWorld(self.context, b).translation()
                         for b in self.bodies])

    def place(self, poses) -> None:
        for index, X in enumerate(poses):
            self.place_one(index, X)

    def poses(self) -> list[RigidTransform]:
        return [RigidTransform(self.plant.EvalBodyPoseInWorld(self.context, b))
                for b in self.bodies]

    def place_one(self, index: int, X: RigidTransform) -> None:
        self.plant.SetFreeBodyPose(self.context, self.bodies[index], X)
        self.plant.SetFreeBodySpatialVelocity(self.context, self.bodies[index],
                                              SpatialVelocity.Zero())

    def held_cube(self, tcp: np.ndarray) -> int | None:
        """The cube lifted 5 cm and between the fingers, if any."""
        positions = self.positions()
        lifted = positions[:, 2] >= self.size / 2 + LIFT_FOR_SUCCESS
        near = np.linalg.norm(positions - tcp, axis=1) < 0.75 * self.size
        candidates = np.flatnonzero(lifted & near)
        return int(candidates[0]) if candidates.size else None


def RunTask(
    scenario: Scenario,
    *,
    blocks: int = 1,
    operator: str = "expert",
    seed: int | None = None,
    record: str | None = None,
    meshcat: Meshcat | None = None,
    progress: Callable[[str], None] | None = None,
    max_trial_seconds: float = 60.0,
    grasp_planner=None,
    on_target: Callable[[int], None] | None = None,
    stop_when: Callable[[], bool] | None = None,
    participant_seed: int | None = None,
) -> TaskRun:
    """Runs ``blocks`` blocks of the task under ``scenario.teleop.condition``.

    Args:
        scenario: From ``LoadScenario``; its condition picks the assistance.
        blocks: Blocks of four trials (at most six attempts each).
        operator: An operator profile name (``novice``, ``expert``) or a YAML file.
        seed: One seed for placement, grasp orders and the operator (default: scenario.seed).
        record: An MCAP file to write every modality to.
        meshcat: Draws the run and shows the prompt.
        progress: Called with one line per event (the CLI prints them on stderr).
        max_trial_seconds: Simulated seconds without a grasp decision before the attempt
            counts as a ``timeout``.
        grasp_planner: Overrides the condition's grasp planner (see MakeTeleopDiagram).
        on_target: Called with the target's index (-1: none) whenever the prompt changes.
        stop_when: Checked after every attempt; True ends the run there (dataset making).
        participant_seed: Draws the participant from the operator population (default: from
            ``seed``). A study gives one participant the same value in every condition.
    """
    if seed is None:
        seed = scenario.seed
    else:  # The run's own copy: the caller's scenario stays as it was loaded.
        scenario = copy.deepcopy(scenario)
        scenario.seed = seed
    task_seed, operator_seed, placement_seed = np.random.SeedSequence(seed).spawn(3)
    source = MakeSimulatedOperator(scenario, operator, operator_seed, participant_seed)
    teleop = MakeTeleopDiagram(scenario, meshcat, source, grasp_planner=grasp_planner)
    board = None
    if meshcat is not None:  # The prompt in the scene too (the panel opens collapsed).
        board = MeshcatStatusBoard(meshcat, scenario)
    builder = DiagramBuilder()
    builder.AddNamedSystem("teleop", teleop)
    writer = None
    if record is not None:

        writer = RecordingWriter(record, metadata=_Metadata(scenario, operator, seed, blocks))
        AddTeleopRecorder(builder, teleop, writer, headset_rate=scenario.teleop.headset_rate)
    diagram = builder.Build()
    simulator = MakeSimulator(diagram, scenario.simulator)
    root = simulator.get_mutable_context()
    teleop_context = teleop.GetMyMutableContextFromRoot(root)
    raw_target_port = teleop.GetInputPort("target_index")

    class _Prompt:
        """Sets the operator's target and tells ``on_target``."""

        def FixValue(self, context, value):
            raw_target_port.FixValue(context, value)
            if on_target is not None:
                on_target(int(value[0]))

    target_port = _Prompt()
    target_port.FixValue(teleop_context, [-1.0])
    cubes = _TaskCubes(teleop, root, scenario)
    station = teleop.GetSubsystemByName("station")
    station_context = station.GetMyContextFromRoot(root)
    say = progress or (lambda line: None)
    operator_source = teleop.GetSubsystemByName("operator_source")

    def mechanics() -> dict | None:
        """What the simulated operator did in the attempt so far (operator_model.mechanics)."""
        if not operator_source.HasOutputPort("mechanics"):
            return None
        port = operator_source.GetOutputPort("mechanics")
        return port.Eval(operator_source.GetMyContextFromRoot(root)).AsDict()

    def with_mechanics(attempt_events, taken):
        if taken is not None:
            attempt_events[0]["mechanics"] = taken
        return attempt_events

    task = TaskLogic(cubes.names, blocks, np.random.default_rng(task_seed))
    placement_rng = np.random.default_rng(placement_seed)
    events: list[dict] = []
    hand_times: list[float] = []
    hand: list[np.ndarray] = []
    hand_supervised: list[bool] = []
    hand_clutch: list[bool] = []
    wall_start = time.perf_counter()

    def log(new_events):
        for event in new_events:
            events.append(event)
            if writer is not None:
                writer.write("/task/events", event["time"], event)
            if event["type"] != "attempt_start":  # The trial and attempt lines say enough.
                say(_Describe(event, blocks))
        if meshcat is not None and task.target is not None:
            prompt = (f"Block {task.block}/{blocks}, trial {task.trial}/{len(task.order)}: "
                      f"grasp the {task.target} cube")
            _ShowPrompt(meshcat, prompt)
            board.Show([prompt, f"condition {scenario.teleop.condition}, operator {operator}"])

    def step():
        simulator.AdvanceTo(root.get_time() + HAND_SAMPLE_PERIOD)
        message = teleop.GetOutputPort("operator_input").Eval(teleop_context)
        p = np.asarray(message.controller_position, dtype=float).copy()
        now, mode = root.get_time(), supervised()
        hand_times.append(now)
        hand.append(p)
        hand_supervised.append(mode)
        hand_clutch.append(bool(message.grip))
        if writer is not None:
            # The sample carries its own time (the log time is rounded to nanoseconds), so
            # `mirage metrics` finds it in the same attempt as the live run did.
            writer.write("/task/hand_position", now,
                         {"time": now, "position": p.tolist(), "supervised": mode,
                          "clutch": bool(message.grip)})

    def supervised() -> bool:
        return bool(teleop.GetOutputPort("supervised").Eval(teleop_context)[0] > 0.5)

    def tcp() -> np.ndarray:
        return teleop.GetOutputPort("X_RT_measured").Eval(teleop_context).translation().copy()

    try:
        simulator.Initialize()
        while not task.done and not (stop_when and stop_when()):
            cubes.place(sample_cube_poses(scenario.cubes, placement_rng))
            log(task.StartBlock(root.get_time()))
            while task.target is not None and not (stop_when and stop_when()):
                target = cubes.names.index(task.target)
                target_port.FixValue(teleop_context, [float(target)])
                log(task.StartAttempt(root.get_time()))
                trial_clock = root.get_time()
                while not supervised() and root.get_time() - trial_clock < max_trial_seconds:
                    step()
                if not supervised():
                    log(with_mechanics(task.RecordAttempt(root.get_time(), "timeout"),
                                       mechanics()))
                    _Pause(target_port, teleop_context, step)
                    continue
                decision_time = root.get_time()
                taken = mechanics()
                poses_before = cubes.poses()
                if writer is not None:
                    _WriteCameraImage(writer, station, station_context, decision_time)
                while supervised():
                    step()
                outcome, grasped = _JudgeGrasp(cubes, tcp, step, target)
                log(with_mechanics(task.RecordAttempt(root.get_time(), outcome, grasped,
                                                      decision_time), taken))
                if grasped is not None:
                    # The lifted cube goes back to where it lay: all four stay on the table for
                    # the block, as candidates (for the admittance and for MMIPN).
                    index = cubes.names.index(grasped)
                    cubes.place_one(index, poses_before[index])
                if not task.done:
                    _Pause(target_port, teleop_context, step)
    except BaseException:
        # Ctrl-C (or an error): the recording so far is closed, complete and readable.
        if writer is not None:
            writer.close()
        raise
    sim_time = root.get_time()
    samples = HandSamples(np.array(hand_times), np.array(hand).reshape(-1, 3),
                          np.array(hand_supervised, dtype=bool),
                          np.array(hand_clutch, dtype=bool))
    summary = ComputeMetrics(events, samples, sim_time, scenario.teleop.condition)
    summary["wall_time_s"] = time.perf_counter() - wall_start
    if writer is not None:
        writer.write("/task/summary", sim_time, summary)
        writer.close()
    return TaskRun(summary, events, samples)


def MetricsFromRecording(path: str) -> dict:
    """The run summary recomputed from a recording's task events and 10 Hz hand samples.

    A recording cut short (a killed run) gives the summary of what it holds.

    Raises:
        RecordingError: The recording predates the attempts' prompts in ``/task/events`` and
            the supervised flag in ``/task/hand_position`` (record it again).
    """
    recording = read_recording(path)

    def messages(topic):  # A run killed early may not have reached a topic yet.
        return recording.messages(topic) if topic in recording.topics else []

    events = [message for _, message in messages("/task/events")]
    samples = [m for _, m in messages("/task/hand_position")]
    if (any(e["type"] == "attempt" and "start_time" not in e for e in events)
            or any("supervised" not in m for m in samples)):
        raise RecordingError(f"{path} was recorded before the metrics were timed per attempt "
                             "and the hand path kept to direct shared control: it lacks the "
                             "attempts' prompts or the supervised flag per hand sample. "
                             "Record the run again with mirage sim --record.")
    clutch = (np.array([m["clutch"] for m in samples], dtype=bool)
              if all("clutch" in m for m in samples) else None)  # Older files: not recorded.
    hand = HandSamples(np.array([m["time"] for m in samples], dtype=float),
                       np.array([m["position"] for m in samples], dtype=float).reshape(-1, 3),
                       np.array([m["supervised"] for m in samples], dtype=bool), clutch)
    ends = [e["time"] for e in events if e["type"] == "task_end"]
    sim_time = ends[-1] if ends else (float(hand.times[-1]) if len(hand.times) else 0.0)
    condition = recording.metadata.get("condition", "unknown")
    summary = ComputeMetrics(events, hand, sim_time, condition)
    final = messages("/task/summary")
    if final:
        summary["wall_time_s"] = final[-1][1]["wall_time_s"]
    return summary


def _JudgeGrasp(cubes: _TaskCubes, tcp, step, target: int) -> tuple[str, str | None]:
    """The outcome of a grasp that just returned control: held 0.5 s, wrong, miss, drop."""
    held = cubes.held_cube(tcp())
    if held is None:
        return "miss", None
    if held != target:
        return "wrong_cube", cubes.names[held]
    for _ in range(int(round(HOLD_FOR_SUCCESS / HAND_SAMPLE_PERIOD))):
        step()
        if cubes.held_cube(tcp()) != target:
            return "drop", cubes.names[target]
    return "success", cubes.names[target]


def _Pause(target_port, context, step) -> None:
    """No target for a moment: the operator lets go of what it holds and sees a new prompt."""
    target_port.FixValue(context, [-1.0])
    for _ in range(int(round(PROMPT_GAP / HAND_SAMPLE_PERIOD))):
        step()


def _WriteCameraImage(writer, station, station_context, time_s: float) -> None:
    image = station.GetOutputPort("camera.rgb_image").Eval(station_context).data
    writer.write("/camera/operator_view", time_s, encode_compressed_image(image[:, :, :3],
                                                                           time_s))


def _ShowPrompt(meshcat: Meshcat, text: str) -> None:
    """The prompt in the control panel: a button's label (the board in the scene shows it
    too, without opening the panel)."""
    for name in meshcat.GetButtonNames():
        if name.startswith("Block "):
            meshcat.DeleteButton(name)
    meshcat.AddButton(text)


def _Describe(event: dict, blocks: int) -> str:
    t = f"[{event['time']:7.1f} s sim]"  # Simulated time; the summary gives the wall time.
    kind = event["type"]
    if kind == "block_start":
        return f"{t} block {event['block']}/{blocks}: order {', '.join(event['order'])}"
    if kind == "trial_start":
        return f"{t}   trial {event['trial']}: grasp {event['target']}"
    if kind == "attempt":
        extra = f" ({event['grasped']})" if event["outcome"] == "wrong_cube" else ""
        return f"{t}   attempt {event['attempt']}: {event['outcome']}{extra}"
    if kind == "block_end":
        quality = "perfect" if event["perfect"] else "bad" if event["bad"] else "done"
        return (f"{t} block {event['block']} {quality}: {event['successes']} of "
                f"{event['attempts']} attempts")
    return f"{t} {kind}"


def _Metadata(scenario: Scenario, operator: str, seed: int, blocks: int) -> dict:
    code = CodeVersion()
    return {"condition": scenario.teleop.condition, "operator": str(operator),
            "seed": str(seed), "blocks": str(blocks), "version": __version__,
            "commit": code["commit"] + ("+modified" if code["modified"] else ""),
            "scenario": yaml_dump_typed(scenario)}


def PrintSummary(summary: dict, stream=sys.stdout) -> None:
    """The readable summary ``mirage sim`` and ``mirage metrics`` print."""
    def fmt(value, unit="", scale=1.0, digits=2):
        return "n/a" if value is None else f"{value * scale:.{digits}f}{unit}"

    lines = [
        f"condition            {summary['condition']}",
        f"blocks               {summary['blocks']} ({summary['perfect_blocks']} perfect, "
        f"{summary['bad_blocks']} bad)",
        f"grasps               {summary['successes']} of {summary['attempts']} attempts "
        f"(success rate {fmt(summary['success_rate'], ' %', 100, 0)})",
        f"mean grasp time      {fmt(summary['mean_grasp_time_s'], ' s', digits=1)} per attempt"
        f" ({fmt(summary.get('first_attempt_grasp_time_s'), ' s', digits=1)} per first attempt,"
        f" {fmt(summary.get('grasp_time_per_success_s'), ' s', digits=1)} per success)",
        f"mean block time      {fmt(summary['mean_block_time_s'], ' s', digits=1)}",
        f"hand path            {fmt(summary['hand_path_length_m'], ' m')}, "
        f"{fmt(summary['distance_per_success_m'], ' m')} per successful grasp "
        f"({fmt(summary.get('hand_path_clutched_m'), ' m')} with the clutch held)",
        f"hand speed           {fmt(summary['hand_speed_m_s'], ' m/s', digits=3)}",
        f"simulated time       {summary['sim_time_s']:.1f} s"
        + (f" in {summary['wall_time_s']:.1f} s wall" if "wall_time_s" in summary else ""),
    ]
    print("\n".join(lines), file=stream)
