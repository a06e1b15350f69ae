"""The ``mirage`` command line: the demo's JSON report, errors without tracebacks."""

import json
import os
import subprocess
import sys
from pathlib import Path

from test_realtime import CanRunRealtime

from mirage_drake.cli.main import main


def test_demo_json_reports_a_held_cube(capsys):
    """`mirage demo --json` prints exactly one JSON object saying the cube was held."""
    assert main(["demo", "--cube", "blue", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    report = json.loads(out[0])
    assert report["cube"] == "blue" and report["held"] is True
    assert report["cube_lift_m"] > 0.095
    assert report["hold_tcp_drift_mm"] < 1.0 and report["tracking_error_mm"] < 1.0
    assert report["simulated_time_s"] > 0 and report["wall_time_s"] > 0


def test_unknown_cube_and_bad_scenario_give_a_message_not_a_traceback(tmp_path, capsys):
    """User mistakes exit with status 2 and one readable line."""
    assert main(["demo", "--cube", "purple"]) == 2
    assert "No cube named 'purple'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("cubes: {placement: {bogus: 1}}\n")
    assert main(["demo", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "cubes.placement.bogus" in err and "Traceback" not in err


def test_console_script_and_module_entry_points_exist():
    """The installed `mirage` script and `python -m mirage_drake` both answer --help."""
    script = Path(sys.executable).parent / "mirage"  # Installed beside the venv's python.
    assert script.exists(), f"{script} missing: is the package installed (pip install -e .)?"
    for command in ([str(script)], [sys.executable, "-m", "mirage_drake"]):
        result = subprocess.run([*command, "--help"], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        assert "demo" in result.stdout and "view" in result.stdout


def test_teleop_command_starts_meshcat_and_lists_the_keys(capsys):
    """`mirage teleop` prints the URL and the key map, then runs the diagram."""
    assert main(["teleop", "--condition", "va", "--duration", "0.2"]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "http://" in out and "G: grip (clutch) on/off" in out and "Space: grasp" in out
    # The status line (a line a second when stderr is not a terminal).
    status = [line for line in captured.err.splitlines() if line.startswith("t ")]
    assert status, captured.err
    # The loop ran real-time where this user may (teleop.realtime_priority: 80), and this
    # thread is back at normal priority after it.
    assert ("the live loop: real-time priority SCHED_FIFO 80" if CanRunRealtime() else
            "the live loop: normal priority: SCHED_FIFO 80 was refused") in captured.err
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert all(field in status[0] for field in ("clutch on", "direct", "TCP (", "target -",
                                                "IK ok", "input age", "RTF"))


def test_the_status_line_rewrites_itself_on_a_terminal():
    """On a terminal the line is redrawn in place (carriage return), then ended."""
    import io

    from pydrake.systems.analysis import Simulator

    from mirage_drake.core.operator_input import OperatorInput
    from mirage_drake.display.status_line import TeleopStatusLine
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    diagram = MakeTeleopDiagram(LoadScenario(), source=ScriptedOperatorSource(
        lambda t: OperatorInput(controller_position=[0, 1.2, 0.3], grip=False)))
    simulator = Simulator(diagram)
    terminal = Terminal()
    line = TeleopStatusLine(diagram, stream=terminal, period_s=0.0)
    for _ in range(3):
        simulator.AdvanceTo(simulator.get_context().get_time() + 0.05)
        line.Update(simulator.get_context())
    line.Finish()
    text = terminal.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert "clutch off" in text


def test_help_does_not_import_torch():
    """`mirage --help` and flag parsing stay fast: torch loads only for the MMIPN commands."""
    code = ("import sys; from mirage_drake.cli.main import build_parser; "
            "build_parser().parse_args(['train', '--data', 'd', '--out', 'm.pt']); "
            "print(sorted(m for m in ('torch', 'cv2') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "[]"


def test_hardware_gripper_flags_set_the_scenario(capsys, tmp_path):
    """`mirage hardware`'s gripper flags choose the interface and where it is."""
    from mirage_drake.cli.main import build_parser
    from mirage_drake.cli.teleop import _hardware_scenario

    def gripper(*flags):
        args = build_parser().parse_args(["hardware", "--robot-ip", "10.0.0.2", *flags])
        return _hardware_scenario(args).hardware.gripper

    default = gripper().link
    assert (type(default).__name__, default.port) == ("RobotiqSocketLink", 63352)
    assert gripper("--gripper-port", "63000").link.port == 63000
    modbus = gripper("--gripper-interface", "modbus", "--gripper-port", "54000").link
    assert (type(modbus).__name__, modbus.rs485_port, modbus.modbus_device) == (
        "RobotiqModbusLink", 54000, "")
    serial = gripper("--gripper-device", "/dev/ttyUSB0").link
    assert (type(serial).__name__, serial.modbus_device) == ("RobotiqModbusLink", "/dev/ttyUSB0")
    assert type(gripper("--no-gripper").link).__name__ == "NoGripper"
    # A file's Modbus link keeps its fields; --gripper-port then sets the bridge's port.
    file = tmp_path / "modbus.yaml"
    file.write_text("hardware: {gripper: {link: !RobotiqModbusLink {slave_id: 7}}}\n")
    filed = build_parser().parse_args([
        "hardware", "--robot-ip", "10.0.0.2", "--gripper-port", "54001", "--scenario", str(file)])
    link = _hardware_scenario(filed).hardware.gripper.link
    assert (link.slave_id, link.rs485_port) == (7, 54001)
    assert main(["hardware", "--robot-ip", "10.0.0.2", "--no-gripper", "--gripper-device",
                 "/dev/ttyUSB0"]) == 2
    assert "leave out --gripper-device" in capsys.readouterr().err


def _subsystem_names(diagram, depth):
    """The names of the subsystems ``depth`` levels down (1: the diagram's own)."""
    names = []
    for system in diagram.GetSystems():
        names.append(system.get_name())
        if depth > 1 and hasattr(system, "GetSystems"):
            names += _subsystem_names(system, depth - 1)
    return names


def test_diagram_command_writes_a_graph_naming_every_system(tmp_path, capsys):
    """`mirage diagram` writes Graphviz text (.dot) and an SVG drawn by dot; both name every
    System of the condition's diagram (the grasp planner included), and --depth 2 opens the
    station."""
    import contextlib
    import shutil

    from mirage_drake.cli.diagram import MakeDiagramForPicture
    from mirage_drake.scenario import LoadScenario

    scenario = LoadScenario()
    scenario.teleop.condition = "mirage"
    with contextlib.ExitStack() as closing:
        diagram = MakeDiagramForPicture(scenario, "simulated", closing)
    top, deep = _subsystem_names(diagram, 1), _subsystem_names(diagram, 2)
    assert {"grasp_planner", "admittance", "mode_switcher", "station"} <= set(top)
    assert len(deep) > len(top) + 5  # The station's plant, scene graph, camera, servos...

    assert main(["diagram", "--condition", "mirage", "--out", str(tmp_path / "d.dot")]) == 0
    text = (tmp_path / "d.dot").read_text()
    assert text.startswith("digraph")
    assert all(f"name={name}" in text for name in top), text
    assert "MmipnGraspPlanner" in text and "VirtualAdmittance" in text
    assert main(["diagram", "--condition", "mirage", "--depth", "2",
                 "--out", str(tmp_path / "deep.dot")]) == 0
    text = (tmp_path / "deep.dot").read_text()
    assert all(f"name={name}" in text for name in deep)

    if shutil.which("dot") is None:  # scripts/setup installs Graphviz; say it, do not skip.
        assert main(["diagram", "--out", str(tmp_path / "d.svg")]) == 2
        assert "apt-get install graphviz" in capsys.readouterr().err
        return
    assert main(["diagram", "--condition", "mirage", "--out", str(tmp_path / "d.svg")]) == 0
    svg = (tmp_path / "d.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    assert all(f"name={name}" in svg for name in top)


def test_diagram_command_refuses_an_unknown_format(tmp_path, capsys):
    assert main(["diagram", "--out", str(tmp_path / "d.jpg")]) == 2
    assert "use one of .dot" in capsys.readouterr().err


def test_help_lists_every_command_on_one_line_and_every_flag_has_help():
    """`mirage --help` names each subcommand once, on one line with its help; each flag of
    each subcommand has help text, and its default shows (unless it has none)."""
    import argparse

    from mirage_drake.cli.main import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    text = parser.format_help()
    for name, subparser in commands.choices.items():
        lines = [line for line in text.splitlines() if line.split()[:1] == [name]]
        assert len(lines) == 1 and len(lines[0].split()) > 1, (name, text)
        helped = subparser.format_help()
        for action in subparser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"mirage {name} {action.option_strings or action.dest}: no help"
            if (action.option_strings and not action.required
                    and action.default not in (None, False, True)):
                assert "default" in subparser._get_formatter()._get_help_string(action), \
                    (name, action.option_strings)
        assert "%(" not in helped


def test_the_readme_documents_every_command():
    import argparse

    from mirage_drake.cli.main import build_parser

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    commands = next(a for a in build_parser()._actions
                    if isinstance(a, argparse._SubParsersAction))
    for name in commands.choices:
        assert f"`mirage {name}" in readme or f"mirage {name}`" in readme, name
