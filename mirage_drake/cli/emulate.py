"""``mirage emulate-ur``: run the UR controller emulator until Ctrl-C, for ur-rtde clients.

The lead registers it in ``cli.py``: ``add_arguments(subparser)``, then ``run(args)``.
ur-rtde always uses ports 30004 (RTDE), 29999 (dashboard) and 30003 (script), so change those
only for clients of your own.
"""

from __future__ import annotations

import argparse
import errno
import sys
import time

from mirage_drake.core.interrupts import InstallCtrlC
from mirage_drake.core.realtime import MAX_PRIORITY, RequestRealtimePriority
from mirage_drake.hardware.emulator import UrEmulator
from mirage_drake.models.ur5e import UR5E_HOME_POSITIONS

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the emulator's options to a (sub)parser."""
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1; 0.0.0.0 for all)")
    parser.add_argument("--rtde-port", type=int, default=30004, help="RTDE port (30004)")
    parser.add_argument("--dashboard-port", type=int, default=29999,
                        help="dashboard server port (29999)")
    parser.add_argument("--script-ports", type=int, nargs=3, default=[30001, 30002, 30003],
                        metavar=("PRIMARY", "SECONDARY", "REALTIME"),
                        help="URScript ports (30001 30002 30003)")
    parser.add_argument("--gripper-port", type=int, default=63352,
                        help="Robotiq URCap gripper socket port (63352; -1 for none)")
    parser.add_argument("--rs485-port", type=int, default=None,
                        help="the gripper's Modbus RTU over TCP, as the RS485 URCap serves the "
                             "tool's RS-485 (default 54321 with the standard --gripper-port, "
                             "off when that is changed; -1 for none)")
    parser.add_argument("--initial-q", type=float, nargs=6, metavar="Q",
                        default=[float(v) for v in UR5E_HOME_POSITIONS],
                        help="initial joint positions (rad; default the home pose)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to run (default: until Ctrl-C)")
    parser.add_argument("--realtime-priority", type=int, default=0, metavar="P",
                        help="run under SCHED_FIFO priority P (1-99) where allowed, as a real "
                             "controller keeps its 500 Hz beside a busy client on the same "
                             "machine (default 0: normal priority)")


def run(args: argparse.Namespace) -> int:
    """Runs the emulator; returns the exit status (2 when a port cannot be bound)."""
    if args.duration is not None and args.duration < 0:
        print("error: --duration must be >= 0 seconds", file=sys.stderr)
        return 2
    gripper_port = None if args.gripper_port < 0 else args.gripper_port
    rs485_port = args.rs485_port
    if rs485_port is None:  # Tests that move the gripper socket off 63352 stay off 54321 too.
        rs485_port = 54321 if args.gripper_port == 63352 else -1
    rs485_port = None if rs485_port < 0 else rs485_port
    if not 0 <= args.realtime_priority <= MAX_PRIORITY:
        print(f"error: --realtime-priority must be 0 (normal) or 1-{MAX_PRIORITY}",
              file=sys.stderr)
        return 2
    if args.realtime_priority:  # Before the emulator's threads start: they inherit it.
        print(RequestRealtimePriority(args.realtime_priority, who="the UR emulator")[1],
              flush=True)
    emulator = UrEmulator(host=args.host, rtde_port=args.rtde_port,
                          dashboard_port=args.dashboard_port, script_ports=args.script_ports,
                          gripper_port=gripper_port, rs485_port=rs485_port,
                          initial_q=args.initial_q)
    try:
        emulator.start()
    except OSError as exc:
        hint = ("another emulator or robot bridge is probably running: stop it, or pick other "
                "ports with --rtde-port/--dashboard-port/--script-ports/--gripper-port/"
                "--rs485-port"
                if exc.errno == errno.EADDRINUSE else "check --host")
        print(f"error: {exc.strerror} ({hint})", file=sys.stderr)
        return 2
    try:
        print(f"UR emulator on {args.host}: RTDE {emulator.rtde_port}, dashboard "
              f"{emulator.dashboard_port}, script {', '.join(map(str, emulator.script_ports))}, "
              f"gripper {emulator.gripper_port or 'off'}, gripper Modbus RTU (RS-485 over TCP) "
              f"{emulator.rs485_port or 'off'}", flush=True)
        print("Connect e.g. rtde_control.RTDEControlInterface("
              f"{args.host!r}); Ctrl-C to stop.", flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.1 if deadline is None else max(0.0, min(0.1, deadline -
                                                                   time.monotonic())))
    except KeyboardInterrupt:
        print("stopping", flush=True)
    finally:
        emulator.stop()  # Within its timeout; a second Ctrl-C exits at once meanwhile.
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point: ``python -m mirage_drake.cli.emulate``."""
    InstallCtrlC()
    parser = argparse.ArgumentParser(prog="mirage emulate-ur", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
