"""The ``mirage`` command line: one subcommand per job (``mirage --help`` lists them, the README
documents each)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from mirage_drake.errors import MirageError
from mirage_drake.interrupts import InstallCtrlC
from mirage_drake.operator_model.mechanics import MECHANICS_METRICS
from mirage_drake.scenario import CONDITIONS


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario YAML file, or a packaged one by "
                        "name: default, clutter6, clutter8 (default: default)")
    parser.add_argument("--seed", type=int, help="seed for the cube placement (overrides file)")


def _add_meshcat_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, help="Meshcat port (default: first free from 7000)")
    parser.add_argument("--contact-forces", action="store_true",
                        help="draw contact forces as arrows in Meshcat (the simulated station; "
                        "visualization.show_contact_forces)")
    parser.add_argument("--html", type=Path,
                        help="write a self-contained HTML replay of the run to this file")


def _add_wait_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wait", action="store_true",
                        help="with --meshcat: start once a browser has the page open, and keep "
                        "the final scene until Ctrl-C")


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


def _load_scenario(args):
    from mirage_drake.scenario import LoadScenario

    scenario = LoadScenario(filename=args.scenario) if args.scenario else LoadScenario()
    if args.seed is not None:
        scenario.seed = args.seed
    if getattr(args, "contact_forces", False):
        scenario.visualization.show_contact_forces = True
    return scenario


def _add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1,
                       help="runs at once in a local process pool (default 1: in this process)")
    where.add_argument("--ray", metavar="auto|ADDRESS",
                       help="run on Ray: 'auto' starts a local cluster, or a cluster address "
                       "(needs the ray extra)")


def _execution(args) -> dict:
    import os

    if args.ray is not None:  # A local Ray cluster gets every core.
        return {"workers": os.cpu_count() or 1, "ray": args.ray}
    return {"workers": args.workers, "ray": None}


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
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    _wait_for_a_browser(args, meshcat if args.meshcat else None)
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
              f"(real-time factor {report.simulated_time_s / wall:.2f})", flush=True)
    _keep_the_scene(args)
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
    with _replay_to_html(meshcat, args.html):
        _run_in_real_time(simulator, args.duration)
    return 0


@contextlib.contextmanager
def _replay_to_html(meshcat, html: Path | None, replay_in_browser: bool = False):
    """Records what Meshcat shows inside the block and, if asked, writes it as HTML;
    ``replay_in_browser`` also records without ``html``, for the page's animation controls (a
    task run: bounded). A live session records only for ``html``: its recording grows with
    every frame and is sent whole at the end, so an hour of it would hold up the stop."""
    if meshcat is None or not (html or replay_in_browser):
        yield
        return
    meshcat.StartRecording()
    try:
        yield
    finally:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        if html:
            _write_html(meshcat, html)


def _run_in_real_time(simulator, duration, status=None, realtime_priority: int = 0) -> None:
    """Advances in real time until ``duration`` simulated seconds (or forever) or Ctrl-C,
    updating ``status`` (a TeleopStatusLine) as it goes; the loop's thread under SCHED_FIFO
    ``realtime_priority`` where allowed (0: normal; ``mirage_drake/realtime.py``)."""
    from mirage_drake.realtime import RealtimePriority

    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_context()
    end = duration if duration is not None else float("inf")
    try:
        with RealtimePriority(realtime_priority, who="the live loop",
                              say=lambda line: print(line, file=sys.stderr, flush=True)):
            while context.get_time() < end:
                simulator.AdvanceTo(min(end, context.get_time() + 0.05))
                if status is not None:
                    status.Update(context)
    except KeyboardInterrupt:  # The first Ctrl-C ends the loop; a second exits at once.
        pass
    finally:
        if status is not None:
            status.Finish()


def _make_operator_source(args, scenario, meshcat, closing: contextlib.ExitStack):
    """The operator source ``--source`` names (teleop and hardware share it).

    Servers it starts are closed by ``closing``: explicitly, before the interpreter shuts down
    (a connected headset would otherwise be closed by a finalizer at exit)."""
    from mirage_drake.teleop import HeadsetCalibration

    if args.source == "network":
        from mirage_drake.network.server import WebXRPageServer
        from mirage_drake.systems.network_operator_source import NetworkOperatorSource

        if not args.token:
            raise MirageError("--source network needs --token: the shared secret the headset "
                              "app sends in its hello.")
        source = NetworkOperatorSource(args.host, args.headset_port, token=args.token,
                                       control_lease_s=args.control_lease)
        closing.callback(source.Close)
        page = WebXRPageServer(args.host, args.page_port)
        closing.callback(page.Close)
        print(f"Headset server: {source.url} (protocol: docs/headset_protocol.md)")
        print("WebXR page (the scene in VR, and the stream): " + page.page_url(
            source.url, args.token, meshcat_url=meshcat.web_url(),
            eye=scenario.camera.eye_position, target=scenario.camera.target_position))
        print("  a Quest over USB: " + "; ".join(
            f"adb reverse tcp:{port} tcp:{port}" for port in (page.port, source.port,
                                                              meshcat.port())))
        https = (args.https_cert, args.https_key, args.https_address)
        if any(v is not None for v in https):
            if not all(v is not None for v in https):
                raise MirageError("HTTPS needs --https-cert, --https-key and --https-address "
                                  "together (README: the headset page over HTTPS).")
            from mirage_drake.network.gateway import HttpsHeadsetGateway

            gateway = HttpsHeadsetGateway(source.url, meshcat.web_url(),
                                          certfile=str(args.https_cert),
                                          keyfile=str(args.https_key), port=args.https_port)
            closing.callback(gateway.Close)
            print("Headset page over HTTPS: " + gateway.page_url(
                args.https_address, args.token, eye=scenario.camera.eye_position,
                target=scenario.camera.target_position))
        return source
    if args.source == "replay":
        from mirage_drake.systems.replay_operator_source import ReplayOperatorSource

        if not args.replay:
            raise MirageError("--source replay needs --replay FILE.mcap (a mirage sim --record "
                              "or mirage teleop recording).")
        return ReplayOperatorSource(str(args.replay))
    from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource

    source = MeshcatTeleopSource(meshcat, calibration=HeadsetCalibration(scenario))
    print("Open the Meshcat page, click into it, and drive with the keys in its control panel:")
    for name in source.button_names:
        print(f"  {name}")
    print("or a gamepad: left stick moves, right stick up/down and yaw, right bumper = "
          "clutch, A = grasp.")
    return source


def _add_source_arguments(parser: argparse.ArgumentParser) -> None:
    from mirage_drake.network.server import DEFAULT_CONTROL_LEASE_S

    parser.add_argument("--source", choices=("meshcat", "network", "replay"), default="meshcat",
                        help="keyboard/gamepad in the Meshcat page, a headset over the network "
                        "protocol, or a recorded session (--replay)")
    parser.add_argument("--replay", type=Path, metavar="FILE.mcap",
                        help="--source replay: the recording whose operator input to play")
    parser.add_argument("--token", help="--source network: the shared token")
    parser.add_argument("--host", default="127.0.0.1",
                        help="--source network: interface to listen on (default: this machine)")
    parser.add_argument("--headset-port", type=int, default=0,
                        help="--source network: WebSocket port (default: a free one)")
    parser.add_argument("--page-port", type=int, default=0,
                        help="--source network: the headset page's HTTP port (default: a free "
                        "one; fix it, --headset-port and --port to run adb reverse once)")
    parser.add_argument("--https-cert", type=Path, metavar="CERT.pem",
                        help="--source network: also serve the headset page over HTTPS with "
                        "this certificate (with --https-key and --https-address), for a headset "
                        "on the LAN without adb")
    parser.add_argument("--https-key", type=Path, metavar="KEY.pem",
                        help="--source network: the certificate's private key")
    parser.add_argument("--https-address",
                        help="--source network: this machine's address as the headset reaches "
                        "it (the name or IP address in the certificate)")
    parser.add_argument("--https-port", type=int, default=8443,
                        help="--source network: the HTTPS port, on every interface "
                        "(default: 8443)")
    parser.add_argument("--control-lease", type=float, default=DEFAULT_CONTROL_LEASE_S,
                        metavar="SECONDS",
                        help="--source network: a headset that sends no valid frame for this "
                        f"long loses control and is closed (default: {DEFAULT_CONTROL_LEASE_S:g})")


def _cmd_teleop(args) -> int:
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator

    from mirage_drake.meshcat_status import MakeOperatorStatus, OperatorPrompt
    from mirage_drake.teleop import MakeTeleopDiagram

    scenario = _load_scenario(args)
    scenario.teleop.condition = args.condition
    meshcat = _make_meshcat(args)
    with contextlib.ExitStack() as closing:
        source = _make_operator_source(args, scenario, meshcat, closing)
        diagram = MakeTeleopDiagram(scenario, meshcat, source)
        simulator = Simulator(diagram)
        if diagram.HasInputPort("prompt"):  # The headset's prompt (its state messages).
            diagram.GetInputPort("prompt").FixValue(simulator.get_mutable_context(),
                                                    AbstractValue.Make(OperatorPrompt(source)))
        simulator.Initialize()
        print(f"Meshcat: {meshcat.web_url()}  (condition {args.condition}; Ctrl-C to stop)")
        sys.stdout.flush()
        with _replay_to_html(meshcat, args.html):
            _run_in_real_time(simulator, args.duration,
                              MakeOperatorStatus(diagram, meshcat, scenario, source),
                              realtime_priority=scenario.teleop.realtime_priority)
    return 0


def _hardware_scenario(args):
    """The scenario with ``mirage hardware``'s flags applied."""
    scenario = _load_scenario(args)
    scenario.teleop.condition = args.condition
    hw = scenario.hardware
    hw.ur5e.robot_ip = args.robot_ip
    given = [flag for flag, value in (("--gripper-interface", args.gripper_interface),
                                      ("--gripper-device", args.gripper_device),
                                      ("--gripper-port", args.gripper_port)) if value is not None]
    if args.no_gripper and given:
        raise MirageError(f"--no-gripper runs without a gripper: leave out {', '.join(given)}.")
    if args.gripper_interface is not None:
        hw.gripper.interface = args.gripper_interface
    if args.gripper_device is not None:
        hw.gripper.interface, hw.gripper.modbus_device = "modbus", args.gripper_device
    if args.gripper_port is not None:
        if hw.gripper.interface == "modbus":
            hw.gripper.rs485_port = args.gripper_port
        else:
            hw.gripper.port = args.gripper_port
    if args.no_gripper:
        hw.gripper.interface = "none"
    if args.camera is not None:
        hw.camera = args.camera
    return scenario


def _cmd_hardware(args) -> int:
    from mirage_drake.hardware.session import RunHardwareSession

    scenario = _hardware_scenario(args)
    meshcat = _make_meshcat(args)
    print(f"mirage hardware: UR5e at {args.robot_ip}, condition {args.condition}, source "
          f"{args.source}", file=sys.stderr)
    with contextlib.ExitStack() as closing:
        return RunHardwareSession(
            scenario, meshcat, lambda: _make_operator_source(args, scenario, meshcat, closing),
            duration=args.duration)


SUMMARY_KEYS = ("condition", "blocks", "attempts", "successes", "success_rate", "perfect_blocks",
                "bad_blocks", "mean_grasp_time_s", "mean_block_time_s", "hand_path_length_m",
                "distance_per_success_m", "hand_speed_m_s", "sim_time_s", "wall_time_s",
                "first_attempt_grasp_time_s", "grasp_time_per_success_s", "hand_path_clutched_m",
                *MECHANICS_METRICS)


def _print_summary(summary: dict, as_json: bool) -> None:
    from mirage_drake.sim import PrintSummary

    if as_json:
        print(json.dumps({key: summary.get(key) for key in SUMMARY_KEYS}))
    else:
        PrintSummary(summary)


def _cmd_sim(args) -> int:
    from mirage_drake.scenario import ValidateScenario
    from mirage_drake.sim import RunTask
    scenario = _load_scenario(args)
    scenario.teleop.condition = args.condition
    ValidateScenario(scenario)
    if args.blocks < 1:
        raise MirageError(f"--blocks must be at least 1, got {args.blocks}.")
    meshcat = _make_meshcat(args) if (args.meshcat or args.html) else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    _wait_for_a_browser(args, meshcat if args.meshcat else None)
    print(f"mirage sim: condition {args.condition}, {args.blocks} block(s), operator "
          f"{args.operator}, seed {args.seed if args.seed is not None else scenario.seed}",
          file=sys.stderr)
    try:
        with _replay_to_html(meshcat, args.html, replay_in_browser=True):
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


def _cmd_metrics(args) -> int:
    from mirage_drake.recording import read_recording
    from mirage_drake.sim import MetricsFromRecording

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


def _cmd_recover(args) -> int:
    from mirage_drake.recording import RecoverRecording

    result = RecoverRecording(args.input, args.output)
    state = f"was cut ({result.error})" if result.truncated else "was complete (not cut)"
    topics = len(result.topics)
    print(f"mirage recover: {args.input} {state}: recovered {result.message_count} messages "
          f"on {topics} topic{'s' if topics != 1 else ''} into {args.output}")
    return 0


def _cmd_export(args) -> int:
    from mirage_drake.lerobot_export import export_lerobot_dataset

    summary = export_lerobot_dataset(
        args.recordings, args.lerobot, fps=args.fps, video_codec=args.vcodec,
        overwrite=args.overwrite, progress=lambda line: print(line, file=sys.stderr))
    print(f"mirage export: wrote {summary.output} (LeRobotDataset v3.0): {summary.episodes} "
          f"episodes, {summary.frames} frames at {summary.fps} fps, {len(summary.tasks)} tasks")
    return 0


def _cmd_dataset(args) -> int:
    from mirage_drake.dataset_generation import GenerateDataset

    if args.merge:
        from mirage_drake.mmipn.dataset import MergeDatasets

        merged = MergeDatasets(args.merge, args.out)
        print(f"wrote {args.out}: {merged['samples']} samples of {merged['subjects']} subjects "
              f"from {len(args.merge)} datasets", file=sys.stderr)
        return 0
    if args.from_recording:
        from mirage_drake.dataset_generation import ExtractSamplesFromRecording
        from mirage_drake.mmipn.dataset import DatasetWriter, DefaultMeta

        meta = DefaultMeta(creator="mirage dataset --from-recording "
                           + " ".join(str(p) for p in args.from_recording))
        with DatasetWriter(args.out, meta=meta) as writer:
            for subject, path in enumerate(args.from_recording):
                samples = ExtractSamplesFromRecording(path, subject=subject)
                for sample in samples:
                    writer.add(sample)
                print(f"{path}: {len(samples)} samples (subject {subject})", file=sys.stderr)
        return 0
    if args.subjects < 1 or args.samples_per_subject < 1:
        raise MirageError("--subjects and --samples-per-subject must be at least 1.")
    scenario = _load_scenario(args)
    try:
        GenerateDataset(scenario, args.out, subjects=args.subjects,
                        samples_per_subject=args.samples_per_subject, seed=args.seed,
                        operator=args.operator,
                        progress=lambda line: print(line, file=sys.stderr, flush=True),
                        **_execution(args))
    except KeyboardInterrupt:
        print(f"\nmirage dataset: interrupted; the finished subjects are kept in {args.out}: "
              "the same command resumes the dataset.", file=sys.stderr)
        return 130
    return 0


def _cmd_study(args) -> int:
    from mirage_drake.study.runner import STUDY_TABLE, RunStudy

    scenario = _load_scenario(args)
    print(f"mirage study: {args.participants} participants x 4 conditions x {args.blocks} "
          f"block(s), operator {args.operator}, seed {args.seed} -> {args.out}", file=sys.stderr)
    table = _resumable("study", args.out / "runs", lambda: RunStudy(
        scenario, args.out, participants=args.participants, blocks=args.blocks,
        seed=args.seed, operator=args.operator, reuse_runs_from=args.reuse_runs_from,
        **_execution(args)))
    if table is None:
        return 130
    means = table.groupby("condition", sort=False)[
        ["success_rate", "mean_grasp_time_s", "hand_path_length_m"]].mean()
    print(means.reindex([c for c in CONDITIONS if c in means.index]).to_string(
        float_format=lambda x: f"{x:.3f}"))
    print(f"wrote {args.out / STUDY_TABLE}; analyse it with: mirage analyze {args.out}",
          file=sys.stderr)
    return 0


def _resumable(command: str, kept: Path, work):
    """What ``work()`` returns; None after a Ctrl-C, having said where the finished runs are
    and that the same command resumes."""
    try:
        return work()
    except KeyboardInterrupt:
        print(f"\nmirage {command}: interrupted; the finished runs are kept in {kept}: the same "
              f"command resumes the {command}.", file=sys.stderr)
        return None


def _cmd_sweep(args) -> int:
    from mirage_drake.study.sweep import SWEEP_TABLE, ParseSetting, RunSweep

    path, values = ParseSetting(args.set)
    print(f"mirage sweep: {path} over {values}, {args.participants} participants x 4 "
          f"conditions x {args.blocks} block(s) each, operator {args.operator}, seed "
          f"{args.seed} -> {args.out}", file=sys.stderr)
    table = _resumable("sweep", args.out, lambda: RunSweep(
        path, values, args.out, scenario_file=args.scenario, participants=args.participants,
        blocks=args.blocks, seed=args.seed, operator=args.operator, **_execution(args)))
    if table is None:
        return 130
    significant = table[table["significant"]].groupby("value", sort=False).size()
    print(f"wrote {args.out / SWEEP_TABLE}: significant effects per value: "
          + ", ".join(f"{value}: {significant.get(value, 0)}" for value in values))
    return 0


def _cmd_diagram(args) -> int:
    from mirage_drake.diagram_picture import MakeDiagramForPicture, WriteDiagramPicture

    scenario = _load_scenario(args)
    scenario.teleop.condition = args.condition
    with contextlib.ExitStack() as closing:
        diagram = MakeDiagramForPicture(scenario, args.source, closing, replay=args.replay)
        path = WriteDiagramPicture(diagram, args.out, max_depth=args.depth or None)
    print(f"{path}: the {args.condition} teleop diagram with the {args.source} source "
          f"({len(diagram.GetSystems())} systems at the top level)")
    return 0


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """One line per command in ``mirage --help``; every flag's help ends with its default
    (unless it says it already, or there is none)."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=24, width=max(100, _TerminalWidth()))

    def add_argument(self, action):
        super().add_argument(action)
        # Room for the longest command name (emulate-ur) beside its help, on one line.
        self._action_max_length = max(self._action_max_length, 16)

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or not action.option_strings or action.required
                or action.default in (None, False, True, argparse.SUPPRESS)):
            return text
        return f"{text} (default: %(default)s)"


def _TerminalWidth() -> int:
    import shutil

    return shutil.get_terminal_size((100, 24)).columns


class _Parser(argparse.ArgumentParser):
    """Every parser of the command line, subcommands included, formats help the same way."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


DESCRIPTION = """MIRAGE shared-control teleoperation on Drake: the simulated task, a headset or the
browser driving the robot, MMIPN, the 2x2 study, and the same diagram on a real UR5e.
`mirage COMMAND --help` gives a command's flags; the README documents each command."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mirage", description=DESCRIPTION)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     parser_class=_Parser, title="commands")

    demo = commands.add_parser("demo", help="hold the start pose, then grasp and lift a cube")
    _add_scenario_arguments(demo)
    demo.add_argument("--cube", help="cube to grasp, by colour name (default: the first)")
    demo.add_argument("--meshcat", action="store_true", help="draw the run in Meshcat")
    _add_wait_argument(demo)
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
    teleop.add_argument("--condition", choices=CONDITIONS,
                        default="baseline", help="the paper's condition (default: baseline)")
    _add_source_arguments(teleop)
    _add_meshcat_arguments(teleop)
    teleop.add_argument("--duration", type=float,
                        help="simulated seconds to run (default: until Ctrl-C)")
    teleop.set_defaults(run=_cmd_teleop)

    hardware = commands.add_parser(
        "hardware", help="run the teleoperation diagram on a real UR5e (or mirage emulate-ur)")
    _add_scenario_arguments(hardware)
    hardware.add_argument("--robot-ip", required=True,
                          help="the UR controller's address (127.0.0.1: mirage emulate-ur)")
    hardware.add_argument("--gripper-interface", choices=("socket", "modbus"),
                          help="the Robotiq URCap socket, or Modbus RTU (default: the scenario's, "
                          "socket)")
    hardware.add_argument("--gripper-port", type=int,
                          help="the gripper's TCP port: the URCap socket's (default 63352), or "
                          "with modbus the RS485 URCap's (default 54321)")
    hardware.add_argument("--gripper-device", metavar="DEVICE",
                          help="Modbus RTU over this serial device (e.g. /dev/ttyUSB0) instead "
                          "of the tool's RS-485 over TCP; implies --gripper-interface modbus")
    hardware.add_argument("--no-gripper", action="store_true", help="run without a gripper")
    hardware.add_argument("--camera", help="OpenCV capture for the operator's view (device "
                          "index, file or URL; MMIPN needs one)")
    hardware.add_argument("--condition", choices=CONDITIONS, default="baseline",
                          help="the paper's condition (default: baseline)")
    _add_source_arguments(hardware)
    _add_meshcat_arguments(hardware)
    hardware.add_argument("--duration", type=float,
                          help="seconds to run (default: until Ctrl-C)")
    hardware.set_defaults(run=_cmd_hardware)

    from mirage_drake.diagram_picture import SOURCES

    diagram = commands.add_parser(
        "diagram", help="draw the teleop diagram (Graphviz .dot, or .svg/.png/.pdf with dot)")
    _add_scenario_arguments(diagram)
    diagram.add_argument("--condition", choices=CONDITIONS, default="baseline",
                         help="the paper's condition (default: baseline)")
    diagram.add_argument("--source", choices=SOURCES, default="simulated",
                         help="the operator source: the task's simulated operator, the Meshcat "
                         "keyboard, a headset over the network, or a recording (--replay) "
                         "(default: simulated)")
    diagram.add_argument("--replay", type=Path, metavar="FILE.mcap",
                         help="--source replay: the recording")
    diagram.add_argument("--depth", type=int, default=1,
                         help="levels of subsystems to open; 2 also opens the station, 0 all "
                         "(default: 1)")
    diagram.add_argument("--out", type=Path, required=True, metavar="FILE.svg|.dot",
                         help="where to write the picture; the suffix picks the format")
    diagram.set_defaults(run=_cmd_diagram)

    from mirage_drake.hardware import emulate_cli

    emulate = commands.add_parser(
        "emulate-ur", help="a UR controller emulator on loopback, for dry runs and tests")
    emulate_cli.add_arguments(emulate)
    emulate.set_defaults(run=emulate_cli.run)

    from mirage_drake.calibrate_cli import add_calibrate_parser

    add_calibrate_parser(commands)

    sim = commands.add_parser("sim", help="run the tele-grasping task with a simulated operator")
    _add_scenario_arguments(sim)
    sim.add_argument("--condition", choices=CONDITIONS,
                     default="baseline", help="the paper's condition (default: baseline)")
    sim.add_argument("--blocks", type=int, default=1, help="blocks of four trials (default 1)")
    sim.add_argument("--operator", default="expert",
                     help="operator profile: novice, expert, or a YAML file (default: expert)")
    sim.add_argument("--record", type=Path, help="write every modality to this MCAP file")
    sim.add_argument("--meshcat", action="store_true", help="draw the run in Meshcat")
    _add_wait_argument(sim)
    _add_meshcat_arguments(sim)
    sim.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sim.set_defaults(run=_cmd_sim)

    metrics = commands.add_parser("metrics", help="the task metrics of a recording")
    metrics.add_argument("recording", type=Path, help="an MCAP file from mirage sim --record")
    metrics.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    metrics.set_defaults(run=_cmd_metrics)

    recover = commands.add_parser(
        "recover", help="rewrite a cut (killed) recording with its index, summary and footer")
    recover.add_argument("input", type=Path, metavar="IN.mcap",
                         help="the cut recording (only read)")
    recover.add_argument("output", type=Path, metavar="OUT.mcap",
                         help="the complete copy to write (not IN.mcap)")
    recover.set_defaults(run=_cmd_recover)

    from mirage_drake import lerobot_export

    export = commands.add_parser(
        "export", help="recordings as a LeRobot dataset (v3.0), one episode per grasp attempt")
    export.add_argument("--lerobot", type=Path, required=True, metavar="DIR",
                        help="the LeRobot dataset folder to write (new or empty)")
    export.add_argument("recordings", type=Path, nargs="+", metavar="RUN.mcap",
                        help="mirage sim --record files; each complete grasp attempt (prompt "
                        "to judged outcome) is one episode, its task 'grasp the red cube'")
    export.add_argument("--fps", type=int, default=lerobot_export.DEFAULT_FPS,
                        help=f"frames per second (1 to {lerobot_export.MAX_FPS}); each value is "
                        "the latest message at or before its frame")
    export.add_argument("--vcodec", choices=lerobot_export.VIDEO_CODECS,
                        default=lerobot_export.DEFAULT_VIDEO_CODEC,
                        help="video codec of the operator-view mp4 (libsvtav1: LeRobot's own)")
    export.add_argument("--overwrite", action="store_true",
                        help="replace the LeRobot dataset already in DIR")
    export.set_defaults(run=_cmd_export)

    dataset = commands.add_parser("dataset", help="MMIPN samples from the simulated operator")
    dataset.add_argument("--subjects", type=int, default=3, help="operator participants")
    dataset.add_argument("--samples-per-subject", type=int, default=125,
                         help="grasp decisions per subject (paper: 125)")
    dataset.add_argument("--seed", type=int, default=0, help="one seed for everything")
    dataset.add_argument("--operator", default="expert",
                         help="profile name (novice, expert) or a YAML file")
    dataset.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    dataset.add_argument("--scenario", type=Path, help="scenario YAML file, or a packaged one by "
                         "name (clutter6, clutter8)")
    dataset.add_argument("--from-recording", type=Path, nargs="+", metavar="FILE.mcap",
                         help="rebuild the samples from mirage sim recordings instead (one "
                         "subject per file)")
    dataset.add_argument("--merge", type=Path, nargs="+", metavar="DIR",
                         help="join these datasets into --out instead (subjects renumbered, so "
                         "each stays one subject; e.g. populations or layouts mixed)")
    _add_execution_arguments(dataset)
    dataset.set_defaults(run=_cmd_dataset)

    study = commands.add_parser("study", help="the paper's 2x2 study with simulated participants")
    study.add_argument("--participants", type=int, default=16, help="default 16 (the paper)")
    study.add_argument("--blocks", type=int, default=10,
                       help="blocks of four trials per condition (default 10, the paper)")
    study.add_argument("--seed", type=int, default=0,
                       help="the study's seed: the same seed gives the same table (default 0)")
    study.add_argument("--operator", default="novice",
                       help="operator population: novice, expert, or a YAML file (default "
                       "novice: the paper's participants were mostly new to VR teleoperation)")
    study.add_argument("--out", type=Path, required=True,
                       help="study folder; an existing one is resumed")
    study.add_argument("--scenario", type=Path, help="scenario YAML file (default: packaged)")
    study.add_argument("--reuse-runs-from", type=Path, metavar="DIR",
                       help="another study folder: take its finished runs that are this study's "
                            "(the same runs and scenario, or baseline and va with only "
                            "teleop.mmipn changed) instead of running them")
    _add_execution_arguments(study)
    study.set_defaults(run=_cmd_study)

    sweep = commands.add_parser(
        "sweep", help="one choice at several values: a small study each, one table of effects")
    sweep.add_argument("--set", required=True, metavar="PATH=V1,V2,...",
                       help="a scenario field (teleop.admittance.stiffness=30,60,120) or an "
                       "operator profile field (operator.reach.height_tolerance=0.01,0.02)")
    sweep.add_argument("--participants", type=int, default=8, help="per value (default 8)")
    sweep.add_argument("--blocks", type=int, default=2,
                       help="blocks per condition (default 2)")
    sweep.add_argument("--seed", type=int, default=0,
                       help="the seed of every value's study (default 0)")
    sweep.add_argument("--operator", default="novice",
                       help="operator population: a profile name or a YAML file (default novice)")
    sweep.add_argument("--scenario", type=Path, help="scenario YAML file (default: packaged)")
    sweep.add_argument("--out", type=Path, required=True,
                       help="sweep folder; an existing one is resumed")
    _add_execution_arguments(sweep)
    sweep.set_defaults(run=_cmd_sweep)

    from mirage_drake.study import analyze_cli

    analyze = commands.add_parser(
        "analyze", help="the paper's statistics, box plots and report for a study table")
    analyze_cli.add_arguments(analyze)
    analyze.set_defaults(run=analyze_cli.run)

    from mirage_drake.mmipn.commands import (
        add_ablation_parser,
        add_evaluate_parser,
        add_train_parser,
    )
    from mirage_drake.network.client import add_vr_client_parser

    add_train_parser(commands)
    add_ablation_parser(commands)
    add_evaluate_parser(commands)
    add_vr_client_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is None:  # Run as the program (not called by a test or a script with its argv).
        InstallCtrlC()  # Once: stop at the next safe point; twice: exit at once.
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except MirageError as e:
        print(f"mirage: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the command stopped where it was, no traceback.
        print("mirage: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
