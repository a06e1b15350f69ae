"""Record a teleoperation run, replay its operator input through a new diagram, compare.

``AddTeleopRecorder`` logs a teleop diagram's outputs to an MCAP file (it opens in Foxglove):
the operator input at 90 Hz, joints, TCP, mode and IK status at 100 Hz, the cubes at 10 Hz.
``ReplayOperatorSource`` plays a recording's operator input back as an operator source; the
same scenario then reproduces the robot's motion. The script records a scripted run under VA,
replays it, and prints the largest joint difference between the two.

    .venv/bin/python examples/replay.py             # headless, about 4 s
    .venv/bin/python examples/replay.py --meshcat   # draw the replay (real time)
    .venv/bin/python examples/replay.py --short --out /tmp/replay   # what the test runs
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from mirage_drake import LoadScenario, MakeTeleopDiagram
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.recording.mcap import Recording, RecordingWriter, read_recording
from mirage_drake.systems.mcap_recorder import AddTeleopRecorder
from mirage_drake.systems.replay_operator_source import ReplayOperatorSource
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw the replay in Meshcat")
    parser.add_argument("--short", action="store_true", help="a shorter run (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    return parser.parse_args()


def Hand(t: float) -> OperatorInput:
    """The clutch held from 0.1 s to 2.4 s; the hand 8 cm right, 5 cm up and 10 cm forward."""
    s = np.clip((t - 0.2) / 1.5, 0.0, 1.0)
    return OperatorInput(controller_position=[0.08 * s, 1.2 + 0.05 * s, 0.3 + 0.1 * s],
                         grip=0.1 < t < 2.4)


def RecordRun(source, path: Path, seconds: float, meshcat: Meshcat | None = None) -> Recording:
    """Runs the teleop diagram (condition va) with ``source`` for ``seconds``, logged to
    ``path``; returns the recording, read back."""
    scenario = LoadScenario(data="teleop: {condition: va}")
    builder = DiagramBuilder()
    teleop = builder.AddNamedSystem("teleop", MakeTeleopDiagram(scenario, meshcat, source))
    with RecordingWriter(path, metadata={"condition": "va", "example": "replay.py"}) as writer:
        AddTeleopRecorder(builder, teleop, writer)
        simulator = Simulator(builder.Build())
        if meshcat is not None:
            simulator.set_target_realtime_rate(1.0)
        simulator.AdvanceTo(seconds)
    return read_recording(path)


def Joints(recording: Recording, topic: str) -> np.ndarray:
    """(n, 6) joint values of a vector topic."""
    return np.array([message["data"] for _, message in recording.messages(topic)])


def main() -> int:
    args = ParseArguments()
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_replay_"))
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()} (draws the replay)")
    seconds = 2.0 if args.short else 3.0

    original = RecordRun(ScriptedOperatorSource(Hand), out / "original.mcap", seconds)
    print(f"recorded {seconds:.1f} s into {out / 'original.mcap'}:")
    for topic in sorted(original.topics):
        print(f"  {topic:26s} {len(original.messages(topic)):4d} messages")

    source = ReplayOperatorSource(out / "original.mcap")
    print(f"replaying {source.end_time - source.start_time:.2f} s of operator input at "
          f"{1 / source.period:.0f} Hz through a new diagram")
    replayed = RecordRun(source, out / "replay.mcap", seconds, meshcat)

    tcp = [m["position"] for _, m in original.messages("/robot/tcp_pose")]
    moved = np.subtract([tcp[-1][k] for k in "xyz"], [tcp[0][k] for k in "xyz"])
    print(f"the original run moved the TCP {100 * np.linalg.norm(moved):.1f} cm")
    for topic in ("/robot/joint_commands", "/robot/joint_positions"):
        a, b = Joints(original, topic), Joints(replayed, topic)
        print(f"{topic}: the arm moved up to {np.ptp(a, axis=0).max():.3f} rad; the replay's "
              f"max joint difference {np.abs(a - b).max():.1e} rad over {len(a)} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
