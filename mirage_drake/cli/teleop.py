"""Driving the robot live: ``mirage teleop`` (the teleop diagram on the simulated station, driven
from the Meshcat page, a headset over the network, or a recording) and ``mirage hardware`` (the
same diagram on a real UR5e and its gripper, or on ``mirage emulate-ur``). Both take the
operator source flags (``--source`` and the headset server's)."""

from __future__ import annotations

import argparse
import contextlib
import sys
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
    tagged_override,
)
from mirage_drake.core.errors import MirageError


def _say(line: str) -> None:
    print(line, flush=True)

# The network source's flags and the NetworkHeadsetSource field each sets.
_HEADSET_FLAGS = {"token": "token", "host": "host", "headset_port": "headset_port",
                  "page_port": "page_port", "control_lease": "control_lease_s",
                  "https_cert": "https_cert", "https_key": "https_key",
                  "https_address": "https_address", "https_port": "https_port"}


def _source_override(args, base=None) -> dict:
    """``--source`` and its flags as a scenario override of ``operator`` (nothing when none is
    given: the scenario's own source, by default the Meshcat keyboard). A flag changes the
    file's source of that kind (``base``: the scenario loaded without the flags) field by
    field; the flags of another kind are refused."""
    from mirage_drake.scenario import OPERATOR_SOURCES

    headset = {field: getattr(args, flag) for flag, field in _HEADSET_FLAGS.items()
               if getattr(args, flag) is not None}
    if args.source is None and not headset and args.replay is None:
        return {}
    kind = args.source or ("network" if headset else "replay")
    misplaced = [f"--{flag.replace('_', '-')}" for flag, field in _HEADSET_FLAGS.items()
                 if field in headset] if kind != "network" else []
    if args.replay is not None and kind != "replay":
        misplaced.append("--replay")
    if misplaced:
        raise MirageError(f"{', '.join(misplaced)} belong to another operator source than "
                          f"--source {kind}: leave them out.")
    fields = dict(headset)
    if args.replay is not None:
        fields["recording"] = str(args.replay)
    current = (base or load_scenario(args)).operator
    return {"operator": tagged_override(current, OPERATOR_SOURCES[kind], **fields)}


def _add_source_arguments(parser: argparse.ArgumentParser) -> None:
    from mirage_drake.core.operator_input import DEFAULT_CONTROL_LEASE_S

    parser.add_argument("--source", choices=("meshcat", "network", "replay"),
                        help="keyboard/gamepad in the Meshcat page, a headset over the network "
                        "protocol, or a recorded session (--replay) (default: the scenario's "
                        "operator, the Meshcat keyboard unless it says otherwise)")
    parser.add_argument("--replay", type=Path, metavar="FILE.mcap",
                        help="--source replay: the recording whose operator input to play")
    parser.add_argument("--token", help="--source network: the shared token")
    parser.add_argument("--host",
                        help="--source network: interface to listen on (default: this machine)")
    parser.add_argument("--headset-port", type=int,
                        help="--source network: WebSocket port (default: a free one)")
    parser.add_argument("--page-port", type=int,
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
    parser.add_argument("--https-port", type=int,
                        help="--source network: the HTTPS port, on every interface "
                        "(default: 8443)")
    parser.add_argument("--control-lease", type=float, metavar="SECONDS",
                        help="--source network: a headset that sends no valid frame for this "
                        f"long loses control and is closed (default: {DEFAULT_CONTROL_LEASE_S:g})")


def add_teleop_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    add_condition_argument(parser)
    _add_source_arguments(parser)
    add_meshcat_arguments(parser)
    add_duration_argument(parser)


def run_teleop(args) -> int:
    from pydrake.common.value import AbstractValue

    from mirage_drake.core.simulation import MakeSimulator
    from mirage_drake.display.meshcat_status import MakeOperatorStatus, OperatorPrompt
    from mirage_drake.station.operator_source import MakeOperatorSource
    from mirage_drake.station.teleop import MakeTeleopDiagram

    scenario = load_scenario(args, teleop={"condition": args.condition}, **LIVE,
                             **_source_override(args))
    meshcat = make_meshcat(args)
    with contextlib.ExitStack() as closing:
        source = MakeOperatorSource(scenario, meshcat, closing=closing, say=_say)
        diagram = MakeTeleopDiagram(scenario, meshcat, source)
        simulator = MakeSimulator(diagram, scenario.simulator)
        if diagram.HasInputPort("prompt"):  # The headset's prompt (its state messages).
            diagram.GetInputPort("prompt").FixValue(simulator.get_mutable_context(),
                                                    AbstractValue.Make(OperatorPrompt(source)))
        simulator.Initialize()
        print(f"Meshcat: {meshcat.web_url()}  (condition {args.condition}; Ctrl-C to stop)")
        sys.stdout.flush()
        with replay_to_html(meshcat, args.html):
            run_live(simulator, args.duration,
                     MakeOperatorStatus(diagram, meshcat, scenario, source),
                     realtime_priority=scenario.teleop.realtime_priority)
    return 0


def add_hardware_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument("--robot-ip", required=True,
                        help="the UR controller's address (127.0.0.1: mirage emulate-ur)")
    parser.add_argument("--gripper-interface", choices=("socket", "modbus"),
                        help="the Robotiq URCap socket, or Modbus RTU (default: the scenario's, "
                        "socket)")
    parser.add_argument("--gripper-port", type=int,
                        help="the gripper's TCP port: the URCap socket's (default 63352), or "
                        "with modbus the RS485 URCap's (default 54321)")
    parser.add_argument("--gripper-device", metavar="DEVICE",
                        help="Modbus RTU over this serial device (e.g. /dev/ttyUSB0) instead "
                        "of the tool's RS-485 over TCP; implies --gripper-interface modbus")
    parser.add_argument("--no-gripper", action="store_true", help="run without a gripper")
    parser.add_argument("--camera", help="OpenCV capture for the operator's view (device "
                        "index, file or URL; MMIPN needs one)")
    add_condition_argument(parser)
    _add_source_arguments(parser)
    add_meshcat_arguments(parser)
    add_duration_argument(parser, help="seconds to run (default: until Ctrl-C)")


def _hardware_scenario(args):
    """The scenario with ``mirage hardware``'s flags applied while loading."""
    given = [flag for flag, value in (("--gripper-interface", args.gripper_interface),
                                      ("--gripper-device", args.gripper_device),
                                      ("--gripper-port", args.gripper_port)) if value is not None]
    if args.no_gripper and given:
        raise MirageError(f"--no-gripper runs without a gripper: leave out {', '.join(given)}.")
    base = load_scenario(args)  # The file's, which the flags change.
    gripper = {}
    if given or args.no_gripper:
        from mirage_drake.scenario import NoGripper, RobotiqModbusLink, RobotiqSocketLink

        link = base.hardware.gripper.link
        kind = (NoGripper if args.no_gripper
                else RobotiqModbusLink if args.gripper_device is not None
                or args.gripper_interface == "modbus"
                else RobotiqSocketLink if args.gripper_interface == "socket" else type(link))
        fields = {}
        if not isinstance(link, kind) and hasattr(link, "host") and kind is not NoGripper:
            fields["host"] = link.host  # Another kind of link to the same controller.
        if args.gripper_device is not None:
            fields["modbus_device"] = args.gripper_device
        if args.gripper_port is not None:
            # The port is the Modbus bridge's where the gripper is on Modbus (by flag or file).
            fields["rs485_port" if kind is RobotiqModbusLink else "port"] = args.gripper_port
        gripper["link"] = tagged_override(link, kind, **fields)
    hardware = {"ur5e": {"robot_ip": args.robot_ip}, "gripper": gripper}
    if args.camera is not None:
        hardware["camera"] = args.camera
    return load_scenario(args, teleop={"condition": args.condition}, hardware=hardware, **LIVE,
                         **_source_override(args, base))


def run_hardware(args) -> int:
    from mirage_drake.session.hardware import RunHardwareSession
    from mirage_drake.station.operator_source import MakeOperatorSource

    scenario = _hardware_scenario(args)
    meshcat = make_meshcat(args)
    print(f"mirage hardware: UR5e at {args.robot_ip}, condition {args.condition}, source "
          f"{type(scenario.operator).__name__}", file=sys.stderr)
    with contextlib.ExitStack() as closing:
        return RunHardwareSession(
            scenario, meshcat, lambda: MakeOperatorSource(scenario, meshcat, closing=closing,
                                                          say=_say),
            duration=args.duration)
