"""The ``mirage`` command line.

    mirage demo     the station holding its pose, then a grasp-and-lift (headless by default)
    mirage view     the station in Meshcat, holding its pose; prints the URL
    mirage teleop   drive the robot from the Meshcat page (keyboard or gamepad)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mirage_drake.errors import MirageError


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario YAML file (default: packaged)")
    parser.add_argument("--seed", type=int, help="seed for the cube placement (overrides file)")


def _add_meshcat_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, help="Meshcat port (default: first free from 7000)")
    parser.add_argument("--html", type=Path,
                        help="write a self-contained HTML replay of the run to this file")


def _load_scenario(args):
    from mirage_drake.scenario import LoadScenario

    scenario = LoadScenario(filename=args.scenario) if args.scenario else LoadScenario()
    if args.seed is not None:
        scenario.seed = args.seed
    return scenario


def _make_meshcat(args):
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    if args.port is not None:
        params.port = args.port
    try:
        meshcat = Meshcat(params)
    except RuntimeError as e:
        raise MirageError(f"Cannot start Meshcat on port {args.port}: {e}. "
                          "Pick another port with --port.") from e
    return meshcat


def _write_html(meshcat, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)


def _cmd_demo(args) -> int:
    from mirage_drake.grasp_demo import RunGraspDemo

    scenario = _load_scenario(args)
    meshcat = _make_meshcat(args) if (args.meshcat or args.html) else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    print(f"station: seed {scenario.seed}, holding the start pose, then grasping "
          f"{args.cube or scenario.cubes.cubes[0].name}...", file=sys.stderr)
    start = time.perf_counter()
    report = RunGraspDemo(scenario, cube=args.cube, meshcat=meshcat)
    wall = time.perf_counter() - start
    if args.html:
        _write_html(meshcat, args.html)
    if args.json:
        print(json.dumps(report.as_dict() | {"wall_time_s": wall}))
    else:
        print(f"hold:  TCP drift {report.hold_tcp_drift_mm:.3f} mm over the hold")
        print(f"track: TCP error {report.tracking_error_mm:.3f} mm against the command")
        print(f"grasp: cube '{report.cube}' lifted {100 * report.cube_lift_m:.1f} cm, "
              f"gripper opening {1000 * report.gripper_opening_m:.1f} mm, "
              f"{'held' if report.held else 'NOT held'}")
        print(f"time:  {report.simulated_time_s:.1f} s simulated in {wall:.1f} s "
              f"(real-time factor {report.simulated_time_s / wall:.2f})")
    return 0 if report.held else 1


def _cmd_view(args) -> int:
    import numpy as np
    from pydrake.systems.analysis import Simulator

    from mirage_drake.station import MakeStation

    scenario = _load_scenario(args)
    meshcat = _make_meshcat(args)
    station = MakeStation(scenario, meshcat)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    station.GetInputPort("ur5e.position").FixValue(
        context, np.asarray(scenario.arm.initial_positions))
    station.GetInputPort("gripper.command").FixValue(context, [scenario.gripper.initial_opening])
    print(f"Meshcat: {meshcat.web_url()}  (the station holds its pose; Ctrl-C to stop)",
          flush=True)
    if args.html:
        meshcat.StartRecording()
    _run_in_real_time(simulator, args.duration)
    if args.html:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        _write_html(meshcat, args.html)
    return 0


def _run_in_real_time(simulator, duration) -> None:
    """Advances in real time until ``duration`` simulated seconds (or forever) or Ctrl-C."""
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_context()
    end = duration if duration is not None else float("inf")
    try:
        while context.get_time() < end:
            simulator.AdvanceTo(min(end, context.get_time() + 0.1))
    except KeyboardInterrupt:
        pass


def _cmd_teleop(args) -> int:
    from pydrake.systems.analysis import Simulator

    from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource
    from mirage_drake.teleop import HeadsetCalibration, MakeTeleopDiagram

    scenario = _load_scenario(args)
    scenario.teleop.condition = args.condition
    meshcat = _make_meshcat(args)
    source = MeshcatTeleopSource(meshcat, calibration=HeadsetCalibration(scenario))
    diagram = MakeTeleopDiagram(scenario, meshcat, source)
    simulator = Simulator(diagram)
    simulator.Initialize()
    print(f"Meshcat: {meshcat.web_url()}  (condition {args.condition}; Ctrl-C to stop)")
    print("Open the page, click into it, and drive with the keys listed in its control panel:")
    for name in source.button_names:
        print(f"  {name}")
    print("or a gamepad: left stick moves, right stick up/down and yaw, right bumper = clutch,"
          " A = grasp.", flush=True)
    if args.html:
        meshcat.StartRecording()
    _run_in_real_time(simulator, args.duration)
    if args.html:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        _write_html(meshcat, args.html)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mirage", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = commands.add_parser("demo", help="hold the start pose, then grasp and lift a cube")
    _add_scenario_arguments(demo)
    demo.add_argument("--cube", help="cube to grasp, by colour name (default: the first)")
    demo.add_argument("--meshcat", action="store_true", help="draw the run in Meshcat")
    _add_meshcat_arguments(demo)
    demo.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    demo.set_defaults(run=_cmd_demo)

    view = commands.add_parser("view", help="show the station in Meshcat, holding its pose")
    _add_scenario_arguments(view)
    _add_meshcat_arguments(view)
    view.add_argument("--duration", type=float,
                      help="simulated seconds to run (default: until Ctrl-C)")
    view.set_defaults(run=_cmd_view)

    teleop = commands.add_parser("teleop", help="drive the robot from the Meshcat page")
    _add_scenario_arguments(teleop)
    teleop.add_argument("--condition", choices=("baseline", "va"), default="baseline",
                        help="assistance: none, or virtual admittance (MMIPN comes later)")
    _add_meshcat_arguments(teleop)
    teleop.add_argument("--duration", type=float,
                        help="simulated seconds to run (default: until Ctrl-C)")
    teleop.set_defaults(run=_cmd_teleop)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except MirageError as e:
        print(f"mirage: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
