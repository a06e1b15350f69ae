"""Drive the simulated robot from the browser: the Meshcat page's keyboard (or a gamepad).

``MeshcatTeleopSource`` turns key presses in the Meshcat page into the ``OperatorInput`` a
headset would send, so the whole MIRAGE diagram runs unchanged. Open the printed URL, click into
the page, and press:

    W / S   hand forward / back     (robot +y / -y)
    A / D   hand left / right       (robot -x / +x)
    R / F   hand up / down          (robot +z / -z)
    Q / E   yaw (only with teleop.mapping.follow_orientation: true)
    G       the grip (clutch) on / off; it starts on
    Space   the A button: a supervised grasp below the gripper (again while holding: release)

Each press moves the hand 1 cm, the robot k_m = 0.3 of that. A gamepad works too: left stick
moves, right stick up/down, right bumper held = clutch, A = grasp. The keys are also buttons in
the page's control panel.

    .venv/bin/python examples/keyboard_teleop.py                  # real time, until Ctrl-C
    .venv/bin/python examples/keyboard_teleop.py --duration 60    # or for 60 s
    .venv/bin/python examples/keyboard_teleop.py --short          # CI: 2 s, no key pressed

Meshcat is always on here (the page is the input device); ``--meshcat`` is accepted and changes
nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake.scenario import CONDITIONS, LoadScenario
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource

REPORT_EVERY = 0.1  # s simulated between checks of the robot's state.


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true",
                        help="accepted; Meshcat is always on (it is the input device)")
    parser.add_argument("--short", action="store_true",
                        help="CI: run 2 s of simulated time with no key pressed, then exit")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: Ctrl-C)")
    parser.add_argument("--condition", choices=CONDITIONS, default="baseline")
    parser.add_argument("--out", type=Path, help="output folder (accepted; nothing is written)")
    return parser.parse_args()


def main() -> int:
    args = ParseArguments()
    scenario = LoadScenario()
    scenario.teleop.condition = args.condition
    meshcat = Meshcat()
    source = MeshcatTeleopSource(meshcat, calibration=HeadsetCalibration(scenario))
    diagram = MakeTeleopDiagram(scenario, meshcat, source)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()

    print(f"Meshcat: {meshcat.web_url()}  (condition {args.condition})")
    print("click into the page, then press (also buttons in its control panel):")
    for name in source.button_names:  # Each label names its key and the robot's direction.
        print(f"  {name}")
    print("or a gamepad: left stick moves, right stick up/down and yaw, right bumper = clutch, "
          "A = grasp")

    end = 2.0 if args.short else (args.duration if args.duration is not None else np.inf)
    if not args.short:
        simulator.set_target_realtime_rate(1.0)  # A person is driving: real time.
        print("running in real time; Ctrl-C to stop")

    def Tcp() -> np.ndarray:
        return diagram.GetOutputPort("X_RT_measured").Eval(context).translation().copy()

    start, last_reported = Tcp(), Tcp()
    was_supervised = False
    try:
        while context.get_time() < end:
            simulator.AdvanceTo(min(end, context.get_time() + REPORT_EVERY))
            supervised = diagram.GetOutputPort("supervised").Eval(context)[0] > 0.5
            if supervised != was_supervised:
                print(f"[{context.get_time():7.1f} s] "
                      + ("grasp started" if supervised else "grasp done: control is yours"))
                was_supervised = supervised
            p = Tcp()
            if np.linalg.norm(p - last_reported) > 0.02:  # Say where the TCP is every 2 cm.
                print(f"[{context.get_time():7.1f} s] TCP at ({p[0]:+.3f}, {p[1]:+.3f}, "
                      f"{p[2]:+.3f}) m")
                last_reported = p
    except KeyboardInterrupt:
        print("stopped (Ctrl-C)")
    moved = np.linalg.norm(Tcp() - start)
    clutch = diagram.GetOutputPort("clutch_engaged").Eval(context)[0] > 0.5
    print(f"simulated {context.get_time():.1f} s: the TCP moved {1000 * moved:.2f} mm "
          f"({'no key pressed' if args.short else 'from the start'}); clutch "
          f"{'engaged' if clutch else 'released'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
