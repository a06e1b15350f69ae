"""The simulated operator's own behaviour, measured: where the eyes go, where the hand stops.

``RunApproach`` closes the loop through the real ``IncrementalMapping`` with a robot that tracks
the mapping's target exactly, fast enough to measure over many attempts; ``ApproachFigures``
summarises attempts as the published figures the operator model is checked against (tests in
tests/test_operator_behaviour.py, the README's table from the command below). What it leaves
out is the robot: its lag, the IK, the joint limiter, contact (``mirage sim`` has them all).

    python -m mirage_drake.task.approach_loop --operator novice_eyehand \
        [--scenario clutter8] [--attempts 40]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from mirage_drake.core.simulation import MakeSimulator
from mirage_drake.mmipn.dataset import TIME_WINDOW
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.operator_model.profile import (
    LoadOperatorProfile,
    OperatorProfile,
    ParticipantProfile,
)
from mirage_drake.scenario import LoadScenario, Scenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.systems.incremental_mapping import IncrementalMapping
from mirage_drake.systems.simulated_operator import GazeTarget, Phase, SimulatedOperator

# m, robot frame: where the TCP starts, 30 cm above the table near the workspace centre.
START_TCP = np.array([0.0, 0.35, 0.30])


@dataclass
class Approach:
    """One attempt, sampled at the headset rate until the first press of A."""

    times: np.ndarray  # (n,) s
    hand: np.ndarray  # (n, 3) controller position, frame H
    tcp: np.ndarray  # (n, 3) robot frame
    phase: np.ndarray  # (n,) Phase numbers
    gaze_target: np.ndarray  # (n,) GazeTarget numbers
    gaze: np.ndarray  # (n, 12) the binocular gaze MMIPN takes (headset frame; NaN: lost)
    objects: np.ndarray  # (m, 3) robot frame
    target: int
    pressed: bool
    participant: int = 0  # Which participant of the population made the attempt.

    @property
    def stop(self) -> np.ndarray:
        """The TCP when A was pressed (robot frame)."""
        return self.tcp[-1]

    def first(self, mask: np.ndarray) -> float | None:
        index = np.flatnonzero(mask)
        return float(self.times[index[0]]) if index.size else None


def RunApproach(scenario: Scenario, profile: OperatorProfile, objects: np.ndarray,
                target: int, seed: int, *, max_seconds: float = 30.0) -> Approach:
    """One attempt of ``profile`` at ``objects[target]`` from ``START_TCP``."""
    calibration = HeadsetCalibration(scenario)
    builder = DiagramBuilder()
    operator = builder.AddSystem(SimulatedOperator(
        profile, calibration=calibration, k_m=scenario.teleop.mapping.k_m,
        eye_position_R=scenario.camera.eye_position, seed=seed,
        grasp_height=scenario.teleop.grasp.grasp_height,
        look_at_R=scenario.camera.target_position, headset_rate=scenario.teleop.headset_rate))
    mapping = builder.AddSystem(IncrementalMapping(
        scenario.teleop.mapping, calibration=calibration,
        period=1.0 / scenario.teleop.headset_rate))
    start = builder.AddSystem(ConstantValueSource(AbstractValue.Make(RigidTransform(START_TCP))))
    builder.Connect(start.get_output_port(), mapping.GetInputPort("X_RT_measured"))
    builder.Connect(start.get_output_port(), mapping.GetInputPort("X_RT_reanchor"))
    builder.Connect(builder.AddSystem(ConstantVectorSource([0.0])).get_output_port(),
                    mapping.GetInputPort("paused"))
    builder.Connect(operator.get_operator_input_output_port(),
                    mapping.GetInputPort("operator_input"))
    builder.Connect(mapping.GetOutputPort("X_RT_desired"), operator.GetInputPort("X_RT_measured"))
    cubes = builder.AddSystem(ConstantValueSource(AbstractValue.Make(np.asarray(objects, float))))
    builder.Connect(cubes.get_output_port(), operator.GetInputPort("objects_positions"))
    builder.Connect(builder.AddSystem(ConstantVectorSource([float(target)])).get_output_port(),
                    operator.GetInputPort("target_index"))
    diagram = builder.Build()
    simulator = MakeSimulator(diagram, scenario.simulator)
    root = simulator.get_mutable_context()
    context = operator.GetMyContextFromRoot(root)
    mapping_context = mapping.GetMyContextFromRoot(root)
    simulator.Initialize()
    period = 1.0 / scenario.teleop.headset_rate
    rows = []
    pressed = False
    while root.get_time() < max_seconds:
        simulator.AdvanceTo(root.get_time() + period)
        message = operator.get_operator_input_output_port().Eval(context)
        tcp = mapping.GetOutputPort("X_RT_desired").Eval(mapping_context).translation()
        rows.append((root.get_time(), np.array(message.controller_position), tcp.copy(),
                     int(operator.GetOutputPort("phase").Eval(context)[0]),
                     int(operator.GetOutputPort("gaze_target").Eval(context)[0]),
                     message.gaze_vector()))
        if message.button_a:
            pressed = True
            break
    times, hand, tcps, phases, gaze_targets, gaze = zip(*rows, strict=True)
    return Approach(np.array(times), np.array(hand), np.array(tcps), np.array(phases),
                    np.array(gaze_targets), np.array(gaze), np.asarray(objects, float), target,
                    pressed)


def OnTarget(approach: Approach) -> np.ndarray:
    """Samples where the eyes fixate the prompted cube."""
    return approach.gaze_target == GazeTarget.TARGET


def Aligning(approach: Approach) -> np.ndarray:
    """Samples from the first look after the approach until the press."""
    return np.cumsum(approach.phase == Phase.ASSESS) > 0


def Transport(approach: Approach) -> np.ndarray:
    """Samples from the hand's first stroke until its first stop near the target."""
    onset = approach.first(approach.phase == Phase.STROKE)
    return (approach.times >= onset) & ~Aligning(approach)


def LeadTime(approach: Approach) -> float:
    """s: from the eyes' arrival on the prompted cube to the hand's first stroke."""
    return approach.first(approach.phase == Phase.STROKE) - approach.first(OnTarget(approach))


def StopError(approach: Approach, eye_R) -> tuple[float, float]:
    """m: the TCP at the press minus the cube, along the horizontal viewing ray from
    ``eye_R`` (positive: beyond the cube, away from the operator) and across it."""
    error = approach.stop[:2] - approach.objects[approach.target][:2]
    ray = approach.objects[approach.target][:2] - np.asarray(eye_R, float)[:2]
    ray /= np.linalg.norm(ray)
    return float(error @ ray), float(ray[0] * error[1] - ray[1] * error[0])


def StoppedNearerANeighbour(approach: Approach) -> bool:
    """Whether the TCP at the press is horizontally nearer another cube than the target."""
    distances = np.linalg.norm(approach.objects[:, :2] - approach.stop[:2], axis=1)
    return int(np.argmin(distances)) != approach.target


def RunApproaches(scenario: Scenario, population: str, attempts: int, *,
                  layout_seed: int = 5, participants: int | None = None) -> list[Approach]:
    """``attempts`` attempts on layouts from the scenario's sampler, each at a random cube, by
    participants drawn from ``population`` (a profile name or YAML file): each attempt its
    own participant, or with ``participants`` that many, each making an equal share of the
    attempts in a row (as a dataset's subjects do)."""

    rng = np.random.default_rng(layout_seed)
    base = LoadOperatorProfile(population)
    runs = []
    for i in range(attempts):
        objects = np.array([X.translation() for X in sample_cube_poses(scenario.cubes, rng)])
        target = int(rng.integers(len(objects)))
        participant = i if participants is None else i * participants // attempts
        profile = ParticipantProfile(base, 100 + participant)
        run = RunApproach(scenario, profile, objects, target, seed=i)
        run.participant = participant
        runs.append(run)
    return runs


def ApproachDataset(runs: list[Approach], scenario: Scenario, *, image_size: int = 8) -> dict:
    """MMIPN samples (``mirage_drake.mmipn.dataset`` arrays) of the attempts that ended in a
    press, one per attempt, its participant the subject: the TCP and the gaze of the last
    ``TIME_WINDOW`` headset frames (a lost gaze frame repeats the one before, as the mode
    switcher's history does), the cubes and the prompted one. The robot tracked exactly and
    nothing was rendered: the image is blank, for models without the image modality (what
    this leaves out of ``mirage dataset``: the arm's lag and the operator's view)."""
    pressed = [run for run in runs if run.pressed and len(run.times) >= TIME_WINDOW]
    gaze = []
    for run in pressed:
        frames = [run.gaze[0]]
        for frame in run.gaze[1:]:
            frames.append(frame if np.isfinite(frame).all() else frames[-1])
        gaze.append(np.array(frames[-TIME_WINDOW:]))
    return {
        "image": np.zeros((len(pressed), image_size, image_size, 3), np.uint8),
        "robot_positions": np.array([run.tcp[-TIME_WINDOW:] for run in pressed], np.float32),
        "objects_positions": np.array([run.objects for run in pressed], np.float32),
        "gaze": np.array(gaze, np.float32),
        "target_position": np.array([run.objects[run.target] for run in pressed], np.float32),
        "target_index": np.array([run.target for run in pressed], np.int64),
        "subject": np.array([run.participant for run in pressed], np.int64),
        "headset_to_robot_matrix": np.reshape(scenario.teleop.mapping.headset_to_robot, (3, 3)),
        "headset_to_robot_offset": np.zeros(3),
    }


def ApproachFigures(runs: list[Approach], scenario: Scenario) -> dict:
    """The figures of a set of attempts (times in s, distances in mm, fractions 0-1)."""
    leads = np.array([LeadTime(run) for run in runs])
    along, across = 1000 * np.array([StopError(run, scenario.camera.eye_position)
                                     for run in runs]).T
    return {
        "attempts": len(runs),
        "decided": sum(run.pressed for run in runs),
        "lead_median_s": float(np.median(leads)),
        "lead_min_s": float(np.min(leads)),
        "transport_on_target": float(np.mean([OnTarget(r)[Transport(r)].mean() for r in runs])),
        "aligning_on_target": float(np.mean([OnTarget(r)[Aligning(r)].mean() for r in runs])),
        "along_mean_mm": float(np.mean(along)),
        "along_sd_mm": float(np.std(along)),
        "across_mean_mm": float(np.mean(across)),
        "across_sd_mm": float(np.std(across)),
        "error_median_mm": float(np.median(np.hypot(along, across))),
        "nearer_neighbour": float(np.mean([StoppedNearerANeighbour(r) for r in runs])),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="The simulated operator's eye-hand figures.")
    parser.add_argument("--operator", default="novice_eyehand", help="profile name or YAML")
    parser.add_argument("--scenario", default=None, help="scenario file or packaged name")
    parser.add_argument("--attempts", type=int, default=40)
    args = parser.parse_args(argv)
    scenario = (LoadScenario(filename=args.scenario) if args.scenario
                else LoadScenario(data="{}"))
    figures = ApproachFigures(RunApproaches(scenario, args.operator, args.attempts), scenario)
    print(f"{args.operator}, {args.scenario or 'default'} scenario, {args.attempts} attempts")
    for key, value in figures.items():
        print(f"  {key:22s} {value:8.3f}" if isinstance(value, float) else
              f"  {key:22s} {value:8d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
