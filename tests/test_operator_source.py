"""MakeOperatorSource: each kind of the scenario's ``operator`` loads from YAML and builds its
System, in one place; the command line's source flags become the scenario's ``operator``."""

import contextlib
import socket

import pytest
from pydrake.geometry import Meshcat

from mirage_drake import MakeOperatorSource, MakeTeleopDiagram
from mirage_drake.cli.main import build_parser
from mirage_drake.cli.teleop import _source_override
from mirage_drake.core.errors import MirageError
from mirage_drake.scenario import LoadScenario
from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource
from mirage_drake.systems.network_operator_source import NetworkOperatorSource
from mirage_drake.systems.replay_operator_source import ReplayOperatorSource
from mirage_drake.systems.simulated_operator import SimulatedOperator
from mirage_drake.task.runner import RunTask


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def test_the_default_is_the_meshcat_keyboard_and_needs_a_meshcat(meshcat):
    scenario = LoadScenario()
    assert type(scenario.operator).__name__ == "MeshcatKeyboardSource"
    said = []
    assert isinstance(MakeOperatorSource(scenario, meshcat, say=said.append),
                      MeshcatTeleopSource)
    assert any("Meshcat page" in line for line in said)
    with pytest.raises(MirageError, match="needs a Meshcat"):
        MakeOperatorSource(scenario)


def test_the_simulated_operator_from_yaml_is_the_tasks(tmp_path):
    scenario = LoadScenario(data="operator: !SimulatedOperatorSource {profile: novice}\n"
                                 "teleop: {headset_rate: 72}")
    source = MakeOperatorSource(scenario)
    assert isinstance(source, SimulatedOperator)
    assert source.profile().name.startswith("novice_p") and source.headset_rate() == 72.0
    diagram = MakeTeleopDiagram(scenario)  # No source given: the scenario's.
    assert isinstance(diagram.GetSubsystemByName("operator_source"), SimulatedOperator)


def test_a_replay_needs_its_recording_and_plays_it(tmp_path):
    with pytest.raises(MirageError, match="operator.recording"):
        MakeOperatorSource(LoadScenario(data="operator: !ReplaySource {}"))
    log = tmp_path / "run.mcap"
    RunTask(LoadScenario(), blocks=1, max_trial_seconds=0.2, record=str(log))
    scenario = LoadScenario(data=f"operator: !ReplaySource {{recording: '{log}'}}")
    assert isinstance(MakeOperatorSource(scenario), ReplayOperatorSource)


def test_a_network_headset_needs_a_token_and_its_servers_close_with_the_stack(meshcat):
    with pytest.raises(MirageError, match="needs a token"):
        MakeOperatorSource(LoadScenario(data="operator: !NetworkHeadsetSource {}"), meshcat)
    scenario = LoadScenario(data="operator: !NetworkHeadsetSource {token: t0k3n}")
    said = []
    with contextlib.ExitStack() as closing:
        source = MakeOperatorSource(scenario, meshcat, closing=closing, say=said.append)
        assert isinstance(source, NetworkOperatorSource)
        assert source.url.startswith("ws://127.0.0.1:")
        assert any("WebXR page" in line and "t0k3n" in line for line in said)
    host, port = source.url.removeprefix("ws://").split(":")
    with pytest.raises(OSError):  # Closed with the stack: nothing listens there any more.
        socket.create_connection((host, int(port.split("/")[0])), timeout=1).close()


@pytest.mark.parametrize("data, named", [
    ("operator: !Keyboard {}", "operator.*choices"),
    ("operator: !NetworkHeadsetSource {token: x, control_lease_s: 0}", "operator.control_lease_s"),
    ("operator: !NetworkHeadsetSource {token: x, https_cert: c.pem}", "operator.https"),
    ("operator: !ReplaySource {file: a.mcap}", "operator.file"),
])
def test_bad_sources_are_refused_naming_the_field(data, named):
    with pytest.raises(Exception, match=named):
        LoadScenario(data=data)


def _flags(*argv):
    args = build_parser().parse_args(["teleop", *argv])
    return LoadScenario(overrides=_source_override(args)).operator


def test_the_source_flags_become_the_scenarios_operator(tmp_path):
    assert type(_flags()).__name__ == "MeshcatKeyboardSource"
    network = _flags("--source", "network", "--token", "abc", "--headset-port", "9001")
    assert (type(network).__name__, network.token, network.headset_port, network.page_port) == (
        "NetworkHeadsetSource", "abc", 9001, 0)
    assert _flags("--token", "abc").token == "abc"  # A headset flag alone: the network source.
    replay = _flags("--source", "replay", "--replay", "run.mcap")
    assert (type(replay).__name__, replay.recording) == ("ReplaySource", "run.mcap")
    with pytest.raises(MirageError, match="--token belong to another operator source"):
        _flags("--source", "meshcat", "--token", "abc")
    # A file's headset keeps its fields; a flag changes one.
    file = tmp_path / "headset.yaml"
    file.write_text("operator: !NetworkHeadsetSource {token: filed, page_port: 8000}\n")
    args = build_parser().parse_args(["teleop", "--scenario", str(file), "--headset-port", "9"])
    headset = LoadScenario(filename=file, overrides=_source_override(args)).operator
    assert (headset.token, headset.page_port, headset.headset_port) == ("filed", 8000, 9)
