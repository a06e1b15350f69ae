"""The simulated station and task: ``mirage demo`` (hold the start pose, then grasp and lift a
cube), ``mirage view`` (the station in Meshcat), ``mirage sim`` (the tele-grasping task with a
simulated operator, its summary and recording), ``mirage metrics`` (a recording's task
metrics), ``mirage recover`` (a complete copy of a cut recording) and ``mirage diagram`` (a
picture of the teleop diagram, drawn by ``mirage_drake/cli/diagram.py``)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from mirage_drake.cli.common import (
    LIVE,
    add_condition_argument,
    add_duration_argument,
    add_meshcat_arguments,
    add_scenario_arguments,
    load_scenario,
    make_meshcat,
    replay_to_html,
    run_live,
    write_html,
)
from mirage_drake.core.errors import MirageError
from mirage_drake.operator_model.mechanics import MECHANICS_METRICS

SUMMARY_KEYS = ("condition", "blocks", "attempts", "successes", "success_rate", "perfect_blocks",
                "bad_blocks", "mean_grasp_time_s", "mean_block_time_s", "hand_path_length_m",
                "distance_per_success_m", "hand_speed_m_s", "sim_time_s", "wall_time_s",
                "first_attempt_grasp_time_s", "grasp_time_per_success_s", "hand_path_clutched_m",
                *MECHANICS_METRICS)


def _add_json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _add_drawing_arguments(parser: argparse.ArgumentParser) -> None:
    """--meshcat, --wait and the Meshcat flags of a run that may be drawn (demo, sim)."""
    parser.add_argument("--meshcat", action="store_true", help="draw the run in Meshcat")
    parser.add_argument("--wait", action="store_true",
                        help="with --meshcat: start once a browser has the page open, and keep "
                        "the final scene until Ctrl-C")
    add_meshcat_arguments(parser)


def _wait_for_a_browser(args, meshcat) -> None:
    """With --wait, returns once a browser has the Meshcat page open (a run that starts before
    would be over, and its server gone, by the time a user opens the URL)."""
    if args.wait and meshcat is None:
        raise MirageError("--wait needs --meshcat: it waits for a browser on the Meshcat page.")
    if args.wait:
        print("waiting for a browser on the Meshcat page (Ctrl-C to stop)", file=sys.stderr,
              flush=True)
        while meshcat.GetNumActiveConnections() < 1:
            time.sleep(0.1)


def _keep_the_scene(args) -> None:
    """With --wait, keeps the process (and so its Meshcat server) until Ctrl-C."""
    if args.wait:
        print("the final scene stays in Meshcat; Ctrl-C to exit", file=sys.stderr, flush=True)
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass


def _print_summary(summary: dict, as_json: bool) -> None:
    from mirage_drake.task.runner import PrintSummary

    if as_json:
        print(json.dumps({key: summary.get(key) for key in SUMMARY_KEYS}))
    else:
        PrintSummary(summary)


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument("--cube", help="cube to grasp, by colour name (default: the first)")
    _add_drawing_arguments(parser)
    _add_json_argument(parser)


def run_demo(args) -> int:
    from mirage_drake.task.grasp_demo import RunGraspDemo

    scenario = load_scenario(args)
    meshcat = make_meshcat(args) if (args.meshcat or args.html) else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    _wait_for_a_browser(args, meshcat if args.meshcat else None)
    print(f"station: seed {scenario.seed}, holding the start pose, then grasping "
          f"{args.cube or scenario.cubes.cubes[0].name}...", file=sys.stderr)
    start = time.perf_counter()
    report = RunGraspDemo(scenario, cube=args.cube, meshcat=meshcat)
    wall = time.perf_counter() - start
    if args.html:
        write_html(meshcat, args.html)
    if args.json:
        print(json.dumps(report.as_dict() | {"wall_time_s": wall}))
    else:
        print(f"hold:  TCP drift {report.hold_tcp_drift_mm:.3f} mm over the hold")
        print(f"track: TCP error {report.tracking_error_mm:.3f} mm against the command")
        print(f"grasp: cube '{report.cube}' lifted {100 * report.cube_lift_m:.1f} cm, "
              f"gripper opening {1000 * report.gripper_opening_m:.1f} mm, "
              f"{'held' if report.held else 'NOT held'}")
        print(f"time:  {report.simulated_time_s:.1f} s simulated in {wall:.1f} s "
              f"(real-time factor {report.simulated_time_s / wall:.2f})", flush=True)
    _keep_the_scene(args)
    return 0 if report.held else 1


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    add_meshcat_arguments(parser)
    add_duration_argument(parser)


def run_view(args) -> int:
    import numpy as np

    from mirage_drake.core.simulation import MakeSimulator
    from mirage_drake.station.simulated import MakeStation

    scenario = load_scenario(args, **LIVE)
    meshcat = make_meshcat(args)
    station = MakeStation(scenario, meshcat)
    simulator = MakeSimulator(station, scenario.simulator)
    context = simulator.get_mutable_context()
    station.GetInputPort("ur5e.position").FixValue(
        context, np.asarray(scenario.arm.initial_positions))
    station.GetInputPort("gripper.command").FixValue(context, [scenario.gripper.initial_opening])
    print(f"Meshcat: {meshcat.web_url()}  (the station holds its pose; Ctrl-C to stop)",
          flush=True)
    with replay_to_html(meshcat, args.html):
        run_live(simulator, args.duration)
    return 0


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    add_condition_argument(parser)
    parser.add_argument("--blocks", type=int, default=1, help="blocks of four trials (default 1)")
    parser.add_argument("--operator", default="expert",
                        help="operator profile: novice, expert, or a YAML file (default: expert)")
    parser.add_argument("--record", type=Path, help="write every modality to this MCAP file")
    _add_drawing_arguments(parser)
    _add_json_argument(parser)


def run_sim(args) -> int:
    from mirage_drake.scenario import ValidateScenario
    from mirage_drake.task.runner import RunTask
    scenario = load_scenario(args, teleop={"condition": args.condition})
    ValidateScenario(scenario)
    if args.blocks < 1:
        raise MirageError(f"--blocks must be at least 1, got {args.blocks}.")
    meshcat = make_meshcat(args) if (args.meshcat or args.html) else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    _wait_for_a_browser(args, meshcat if args.meshcat else None)
    print(f"mirage sim: condition {args.condition}, {args.blocks} block(s), operator "
          f"{args.operator}, seed {args.seed if args.seed is not None else scenario.seed}",
          file=sys.stderr)
    try:
        with replay_to_html(meshcat, args.html, replay_in_browser=True):
            run = RunTask(scenario, blocks=args.blocks, operator=args.operator, seed=args.seed,
                          record=str(args.record) if args.record else None, meshcat=meshcat,
                          progress=lambda line: print(line, file=sys.stderr, flush=True))
    except KeyboardInterrupt:
        kept = (f"; the recording up to here is complete in {args.record} (mirage metrics "
                "reads it)" if args.record else "")
        print(f"\nmirage sim: interrupted{kept}", file=sys.stderr)
        return 130
    if args.record:
        print(f"recorded {args.record}", file=sys.stderr)
    _print_summary(run.summary, args.json)
    _keep_the_scene(args)
    return 0


def add_metrics_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file from mirage sim --record")
    _add_json_argument(parser)


def run_metrics(args) -> int:
    from mirage_drake.recording.mcap import read_recording
    from mirage_drake.task.runner import MetricsFromRecording

    # MetricsFromRecording takes a path and reads the file again: a second read (about 0.5 s
    # per 45 s block) for a warning that must not be missed.
    recording = read_recording(args.recording)
    if recording.truncated:
        print(f"mirage metrics: warning: {args.recording} was cut ({recording.error}; its "
              f"writer was killed?): these are the metrics of its first "
              f"{recording.end_time():.1f} s. Tools that need the footer fail on it; run "
              f"mirage recover {args.recording} OUT.mcap to write a complete copy.",
              file=sys.stderr)
    _print_summary(MetricsFromRecording(str(args.recording)), args.json)
    return 0


def add_recover_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, metavar="IN.mcap",
                        help="the cut recording (only read)")
    parser.add_argument("output", type=Path, metavar="OUT.mcap",
                        help="the complete copy to write (not IN.mcap)")


def run_recover(args) -> int:
    from mirage_drake.recording.mcap import RecoverRecording

    result = RecoverRecording(args.input, args.output)
    state = f"was cut ({result.error})" if result.truncated else "was complete (not cut)"
    topics = len(result.topics)
    print(f"mirage recover: {args.input} {state}: recovered {result.message_count} messages "
          f"on {topics} topic{'s' if topics != 1 else ''} into {args.output}")
    return 0


def add_diagram_arguments(parser: argparse.ArgumentParser) -> None:
    from mirage_drake.cli.diagram import SOURCES

    add_scenario_arguments(parser)
    add_condition_argument(parser)
    parser.add_argument("--source", choices=SOURCES, default="simulated",
                        help="the operator source: the task's simulated operator, the Meshcat "
                        "keyboard, a headset over the network, or a recording (--replay) "
                        "(default: simulated)")
    parser.add_argument("--replay", type=Path, metavar="FILE.mcap",
                        help="--source replay: the recording")
    parser.add_argument("--depth", type=int, default=1,
                        help="levels of subsystems to open; 2 also opens the station, 0 all "
                        "(default: 1)")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.svg|.dot",
                        help="where to write the picture; the suffix picks the format")


def run_diagram(args) -> int:
    from mirage_drake.cli.diagram import MakeDiagramForPicture, WriteDiagramPicture

    scenario = load_scenario(args, teleop={"condition": args.condition})
    with contextlib.ExitStack() as closing:
        diagram = MakeDiagramForPicture(scenario, args.source, closing, replay=args.replay)
        path = WriteDiagramPicture(diagram, args.out, max_depth=args.depth or None)
    print(f"{path}: the {args.condition} teleop diagram with the {args.source} source "
          f"({len(diagram.GetSystems())} systems at the top level)")
    return 0
