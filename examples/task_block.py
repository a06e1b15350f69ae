"""One block of the paper's task, a SimulatedOperator wired by hand, then the paper's metrics.

``mirage sim`` (``RunTask``) does all of this for you; here it is spelled out. The simulated
operator is the diagram's operator source: ``MakeTeleopDiagram`` connects the inputs it shares
with the robot (the cubes, the TCP, the supervised flag, the gripper) and exports the one it
does not, ``target_index``, which this script sets to prompt a cube. The task's rules are
``TaskLogic`` (plain Python): each grasp decision (the operator's A press) is an attempt,
judged from the plant: success = the target cube lifted 5 cm and held for 0.5 s.
``ComputeMetrics`` then gives the paper's measures from the task's events and the 10 Hz hand
samples.

    .venv/bin/python examples/task_block.py                 # 2 trials, about 8 s
    .venv/bin/python examples/task_block.py --trials 4      # the paper's block of four
    .venv/bin/python examples/task_block.py --meshcat       # watch it (real time)
    .venv/bin/python examples/task_block.py --short         # 1 trial (what the test runs)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from mirage_drake.operator_model.profile import LoadOperatorProfile, ParticipantProfile
from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.simulated_operator import SimulatedOperator
from mirage_drake.task.logic import TaskLogic
from mirage_drake.task.metrics import HAND_SAMPLE_PERIOD, ComputeMetrics, HandSamples
from mirage_drake.task.runner import HOLD_FOR_SUCCESS, LIFT_FOR_SUCCESS, PROMPT_GAP, PrintSummary

MAX_TRIAL_SECONDS = 60.0  # s simulated without a grasp decision: the attempt times out.


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="one trial (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    parser.add_argument("--trials", type=int, help="trials in the block, 1-4 (default 2)")
    parser.add_argument("--condition", choices=CONDITIONS, default="baseline")
    parser.add_argument("--operator", default="expert", help="novice, expert or a YAML file")
    parser.add_argument("--seed", type=int, default=0, help="the operator's and the task's")
    return parser.parse_args()


def main() -> int:
    args = ParseArguments()
    trials = args.trials or (1 if args.short else 2)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")
    scenario = LoadScenario()
    scenario.teleop.condition = args.condition

    # The operator: a participant drawn from the profile's population, who knows the headset
    # calibration and the motion scale (as participants learn them in the tutorial).
    profile = ParticipantProfile(LoadOperatorProfile(args.operator), args.seed)
    operator = SimulatedOperator(
        profile, calibration=HeadsetCalibration(scenario), k_m=scenario.teleop.mapping.k_m,
        eye_position_R=np.asarray(scenario.camera.eye_position), seed=args.seed,
        grasp_height=scenario.teleop.grasp.grasp_height,
        headset_rate=scenario.teleop.headset_rate)
    diagram = MakeTeleopDiagram(scenario, meshcat, source=operator)
    simulator = Simulator(diagram)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()
    target_index = diagram.GetInputPort("target_index")  # Exported from the operator: -1 = none.
    target_index.FixValue(context, [-1.0])

    # The cubes, in the station's plant (ground truth, to judge the grasps).
    plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    names = [cube.name for cube in scenario.cubes.cubes]
    bodies = [plant.GetBodyByName(f"cube_{name}") for name in names]
    resting_z = scenario.cubes.size / 2

    def Now() -> float:
        return context.get_time()

    def Supervised() -> bool:
        return diagram.GetOutputPort("supervised").Eval(context)[0] > 0.5

    # The 10 Hz hand samples the paper's hand-path metrics use.
    times, hand, supervised_flags = [], [], []

    def Step() -> None:
        simulator.AdvanceTo(Now() + HAND_SAMPLE_PERIOD)
        frame = diagram.GetOutputPort("operator_input").Eval(context)
        times.append(Now())
        hand.append(np.array(frame.controller_position, dtype=float))
        supervised_flags.append(Supervised())

    def HeldCube() -> int | None:
        """The cube lifted 5 cm and between the fingers, if any."""
        tcp = diagram.GetOutputPort("X_RT_measured").Eval(context).translation()
        for index, body in enumerate(bodies):
            p = plant.EvalBodyPoseInWorld(plant_context, body).translation()
            if (p[2] >= resting_z + LIFT_FOR_SUCCESS
                    and np.linalg.norm(p - tcp) < 0.75 * scenario.cubes.size):
                return index
        return None

    def JudgeGrasp(target: int) -> tuple[str, int | None]:
        """The outcome of a grasp that just handed control back, and the cube lifted."""
        held = HeldCube()
        if held is None:
            return "miss", None
        if held != target:
            return "wrong_cube", held
        for _ in range(round(HOLD_FOR_SUCCESS / HAND_SAMPLE_PERIOD)):
            Step()  # Held for 0.5 s?
            if HeldCube() != target:
                return "drop", target
        return "success", target

    events: list[dict] = []  # The task's events, for the metrics.

    def Log(new_events: list[dict]) -> None:
        for event in new_events:
            events.append(event)
            if event["type"] == "trial_start":
                print(f"[{event['time']:6.1f} s] trial {event['trial']}: grasp {event['target']}")
            elif event["type"] == "attempt":
                print(f"[{event['time']:6.1f} s]   attempt {event['attempt']}: "
                      f"{event['outcome']}")

    task = TaskLogic(names, blocks=1, rng=np.random.default_rng(args.seed),
                     trials_per_block=trials)
    simulator.Initialize()
    Log(task.StartBlock(Now()))
    while task.target is not None:
        target = names.index(task.target)
        target_index.FixValue(context, [float(target)])  # The prompt.
        Log(task.StartAttempt(Now()))
        prompt = Now()
        while not Supervised() and Now() - prompt < MAX_TRIAL_SECONDS:
            Step()  # The operator reaches, aligns and presses A: the supervised grasp starts.
        if not Supervised():
            Log(task.RecordAttempt(Now(), "timeout"))
        else:
            decision = Now()
            poses_before = [RigidTransform(plant.EvalBodyPoseInWorld(plant_context, b))
                            for b in bodies]
            while Supervised():
                Step()  # Open, descend, close, lift; then control comes back.
            outcome, held = JudgeGrasp(target)
            Log(task.RecordAttempt(Now(), outcome, None if held is None else names[held],
                                   decision))
            if held is not None:  # The lifted cube goes back where it lay.
                plant.SetFreeBodyPose(plant_context, bodies[held], poses_before[held])
                plant.SetFreeBodySpatialVelocity(plant_context, bodies[held],
                                                 SpatialVelocity.Zero())
        if task.target is not None:  # A pause with no prompt: the operator lets go.
            target_index.FixValue(context, [-1.0])
            for _ in range(round(PROMPT_GAP / HAND_SAMPLE_PERIOD)):
                Step()

    samples = HandSamples(np.array(times), np.array(hand).reshape(-1, 3),
                          np.array(supervised_flags, dtype=bool))
    summary = ComputeMetrics(events, samples, Now(), scenario.teleop.condition)
    print(f"one block of {trials} trial(s), operator {args.operator}, seed {args.seed}:")
    PrintSummary(summary)
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_task_block_"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "events.json").write_text(json.dumps(events, indent=1))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"events and summary: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
