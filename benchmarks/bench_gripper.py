"""How fresh the gripper's state is: polls per second of each Robotiq link against the emulator.

The station reads the gripper through a link whose worker thread polls it in a loop. Here each
link polls as fast as it can (``poll_period=0``) for ``--seconds`` against the UR emulator's one
gripper model, side by side in one process:

1. compared: the URCap socket (``RobotiqSocketGripper``): six ``GET`` round trips per poll
   (POS, OBJ, STA, ACT, PRE, FLT);
2. Modbus RTU over TCP (``RobotiqModbusGripper(host=...)``, as the RS485 URCap forwards the
   tool's RS-485): one function-4 read of three registers per poll;
3. Modbus RTU over a serial device (``RobotiqModbusGripper(device=...)``, pyserial on the
   emulator's pseudo-terminal: no baud-rate delay, so an upper bound for a real line).

The poll time is taken around each poll; on a real 115200-baud line a Modbus poll adds about
2.3 ms of wire time (19 bytes at 10 bits each, and the silences that end RTU frames), while the
URCap socket goes over Ethernet.

Run: python benchmarks/bench_gripper.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mirage_drake.hardware.emulator import UrEmulator
from mirage_drake.hardware.robotiq_modbus import RobotiqModbusGripper
from mirage_drake.hardware.robotiq_socket import RobotiqSocketGripper


def _measure(gripper, seconds: float) -> dict:
    """Polls per second and the poll time's percentiles, counted around the worker's polls."""
    durations = []
    poll = gripper._poll_once  # The worker's own poll, timed where it runs.

    def timed_poll():
        start = time.perf_counter()
        poll()
        durations.append(time.perf_counter() - start)

    with gripper:
        gripper.activate(timeout=5.0)
        durations.clear()
        gripper._poll_once = timed_poll
        time.sleep(seconds)
        count = len(durations)
    ms = np.asarray(durations[:count]) * 1e3
    return {"polls_per_s": count / seconds, "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    ports = {"rtde_port": 0, "dashboard_port": 0, "script_ports": (0, 0, 0), "gripper_port": 0,
             "rs485_port": 0, "gripper_activation_time": 0.1}
    with UrEmulator(**ports) as emulator:
        links = {
            "URCap socket (compared)": RobotiqSocketGripper(
                "127.0.0.1", emulator.gripper_port, poll_period=0.0),
            "Modbus RTU over TCP": RobotiqModbusGripper(
                host="127.0.0.1", port=emulator.rs485_port, poll_period=0.0),
            "Modbus RTU over a pty": RobotiqModbusGripper(
                device=emulator.open_modbus_pty(), poll_period=0.0),
        }
        print(f"{'link':28s} {'polls/s':>9s} {'p50 ms':>8s} {'p99 ms':>8s}")
        for name, gripper in links.items():
            r = _measure(gripper, args.seconds)
            print(f"{name:28s} {r['polls_per_s']:9.0f} {r['p50_ms']:8.3f} {r['p99_ms']:8.3f}")


if __name__ == "__main__":
    main()
