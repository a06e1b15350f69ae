"""A hardware dry run: the teleop diagram on the hardware station, against the UR emulator.

``MakeHardwareStation(scenario, meshcat)`` builds the real station: ur-rtde's
RTDEControlInterface and RTDEReceiveInterface for the UR5e (servoJ at 500 Hz), the Robotiq
URCap socket for the gripper, and the same ports as the simulated station, so
``MakeTeleopDiagram(..., station=station)`` drives it unchanged. Instead of a robot, this script
starts the UR controller emulator (``UrEmulatorProcess``: the emulator in a child process,
since ur-rtde holds the GIL while it blocks), drives the arm for a couple of seconds from a
scripted hand, in real time, and stops everything cleanly.

ur-rtde connects to the controller's standard ports (30004, 29999, 30001-30003, and 63352 for
the gripper) and cannot be told others, so the emulator listens on a loopback address of its
own (127.x.y.z, on Linux; ``--host 127.0.0.1`` is what ``mirage emulate-ur`` uses), where those
ports are free whatever else runs on 127.0.0.1. If they are taken there after all, the script
exits with status 3 and names them. Needs ur-rtde (``pip install 'mirage-drake[hardware]'``).

    .venv/bin/python examples/hardware_dry_run.py             # 3 s of driving, about 7 s
    .venv/bin/python examples/hardware_dry_run.py --meshcat   # the measured robot in Meshcat
    .venv/bin/python examples/hardware_dry_run.py --short     # 1.5 s (what the test runs)

For a real UR5e: ``mirage hardware --robot-ip IP`` (see the README, "Hardware").
"""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake import LoadScenario, MakeHardwareStation, MakeTeleopDiagram
from mirage_drake.core.errors import MirageError
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

PORTS_BUSY = 3  # Exit status when the standard UR ports are taken.
# The emulated robot at the address it listens on. The watchdog is lowered from its default
# 10 Hz: on a loaded 2-core machine the loop can stall for over 100 ms, which would stop the
# program. The gripper is reached at the robot's address (the URCap runs on the controller).
SCENARIO = """
hardware:
  ur5e: {{robot_ip: {host}, watchdog_min_frequency: 2.0}}
  gripper: {{link: !RobotiqSocketLink {{}}}}
"""


def LoopbackAddressOfItsOwn() -> str:
    """127.x.y.z (Linux routes all of 127/8 to the loopback); 127.0.0.1 elsewhere."""
    if not sys.platform.startswith("linux"):
        return "127.0.0.1"
    return ".".join(["127", *(str(random.randint(1, 254)) for _ in range(3))])


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="a shorter run (CI)")
    parser.add_argument("--out", type=Path, help="output folder (accepted; nothing is written)")
    parser.add_argument("--host", help="the emulator's address (default: 127.x.y.z at random)")
    return parser.parse_args()


def Hand(t: float) -> OperatorInput:
    """Clutch held from 0.1 s; the hand 10 cm forward (robot +y: 3 cm) from 0.3 s to 1.3 s."""
    s = float(np.clip((t - 0.3) / 1.0, 0.0, 1.0))
    return OperatorInput(controller_position=[0.0, 1.2, 0.3 + 0.1 * s], grip=t > 0.1)


def main() -> int:
    args = ParseArguments()
    try:  # ur-rtde is an extra: say what to install rather than fail on the import.
        import rtde_control  # noqa: F401

        from mirage_drake.hardware.emulator import BusyPorts, UrEmulatorProcess
    except ImportError as e:
        print(f"needs ur-rtde: pip install 'mirage-drake[hardware]' ({e})")
        return 1
    host = args.host or LoopbackAddressOfItsOwn()
    busy = BusyPorts(host=host)
    if busy:
        print(f"the standard UR ports {busy} are taken on {host} (another emulator or "
              "test?); ur-rtde cannot use others. Nothing was run.")
        return PORTS_BUSY
    scenario = LoadScenario(data=SCENARIO.format(host=host))
    q0 = np.asarray(scenario.arm.initial_positions)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")
    seconds = 1.5 if args.short else 3.0

    try:
        emulator = UrEmulatorProcess(host=host, initial_q=q0, gripper_activation_time=0.2).start()
    except OSError as e:  # Taken since the check.
        print(f"the UR emulator could not bind the standard ports: {e}. Nothing was run.")
        return PORTS_BUSY
    print(f"UR emulator running in a child process: RTDE on {emulator.host}:"
          f"{emulator.rtde_port}, gripper on port {emulator.gripper_port}")
    station = None
    try:
        station = MakeHardwareStation(scenario, meshcat)  # Connects, uploads the program.
        diagram = MakeTeleopDiagram(scenario, meshcat, source=ScriptedOperatorSource(Hand),
                                    station=station)
        driver = station.GetSubsystemByName("ur5e_driver")
        simulator = Simulator(diagram)
        simulator.set_target_realtime_rate(1.0)  # A real robot's clock: real time.
        context = simulator.get_mutable_context()
        driver_context = driver.GetMyContextFromRoot(context)
        simulator.Initialize()
        while context.get_time() < seconds:
            simulator.AdvanceTo(min(seconds, context.get_time() + 0.5))
            status = driver.GetStatus(driver_context)
            print(f"[{context.get_time():4.1f} s] arm {status.mode}: {status.commands_sent} "
                  f"servoJ targets sent")
        measured = diagram.GetOutputPort("ur5e.position_measured").Eval(context)
        opening = diagram.GetOutputPort("gripper.position_measured").Eval(context)[0]
    except MirageError as e:
        print(f"the dry run failed: {e}")
        return 1
    finally:
        if station is not None:  # servoStop, stopScript, disconnect; close the gripper link.
            station.GetSubsystemByName("ur5e_driver").Stop()
            if station.HasSubsystemNamed("gripper_driver"):
                station.GetSubsystemByName("gripper_driver").Close()
        actual_q = emulator.actual_q
        emulator.stop()

    moved = ur5e_forward_kinematics(actual_q)[:3, 3] - ur5e_forward_kinematics(q0)[:3, 3]
    print(f"the emulated arm's flange moved ({100 * moved[0]:+.1f}, {100 * moved[1]:+.1f}, "
          f"{100 * moved[2]:+.1f}) cm (the hand 10 cm forward: 3 cm along +y); the station "
          f"measured it within {np.abs(measured - actual_q).max():.1e} rad")
    print(f"gripper opening {1000 * opening:.1f} mm (held open); the arm was stopped, the "
          "emulator shut down")
    return 0


if __name__ == "__main__":
    sys.exit(main())
