"""A recorded teleoperation session replays through the real diagram and reproduces the robot."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.recording.mcap import RecordingWriter, read_recording
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.mcap_recorder import AddTeleopRecorder
from mirage_drake.systems.replay_operator_source import ReplayOperatorSource
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource


def _run(source, path, seconds, condition="va"):
    scenario = LoadScenario(data=f"teleop: {{condition: {condition}}}")
    builder = DiagramBuilder()
    teleop = builder.AddNamedSystem("teleop", MakeTeleopDiagram(scenario, source=source))
    with RecordingWriter(path) as writer:
        AddTeleopRecorder(builder, teleop, writer)
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(seconds)
    return read_recording(path)


def test_replay_reproduces_the_joint_trajectory(tmp_path):
    """Joint commands and measured joints of the replay equal those of the original run."""
    def hand(t):
        s = np.clip((t - 0.2) / 1.0, 0, 1)
        return OperatorInput(controller_position=[0.08 * s, 1.2 + 0.05 * s, 0.3 + 0.1 * s],
                             grip=0.1 < t < 1.6)

    original = _run(ScriptedOperatorSource(hand), tmp_path / "original.mcap", 2.0)
    replayed = _run(ReplayOperatorSource(tmp_path / "original.mcap"), tmp_path / "replay.mcap",
                    2.0)
    for topic in ("/robot/joint_commands", "/robot/joint_positions"):
        a = np.array([m["data"] for _, m in original.messages(topic)])
        b = np.array([m["data"] for _, m in replayed.messages(topic)])
        assert a.shape == b.shape and len(a) > 100
        assert np.ptp(a, axis=0).max() > 0.05  # The arm really moved.
        np.testing.assert_allclose(b, a, atol=1e-9)
