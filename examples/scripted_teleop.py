"""Teleoperation from a script: MakeTeleopDiagram with a ScriptedOperatorSource, under VA.

The operator source is a function of time that returns what a headset would send (an
``OperatorInput``, in the headset's Unity frame). With the clutch (grip) held, the hand moves
10 cm forward, then 30 cm down; the incremental mapping scales that by k_m = 0.3, and in
condition ``va`` the virtual admittance adds a pull toward the cubes (the APF force). The script
reads the TCP (``X_RT_measured``) and the admittance's force as it runs and saves a plot of both.

    .venv/bin/python examples/scripted_teleop.py             # headless, about 3 s
    .venv/bin/python examples/scripted_teleop.py --meshcat   # watch it in Meshcat (real time)
    .venv/bin/python examples/scripted_teleop.py --short --out /tmp/teleop   # what the test runs
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # Headless: the plot goes to a file.
import matplotlib.pyplot as plt
import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake import LoadScenario, MakeTeleopDiagram
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

SAMPLE_PERIOD = 0.01  # s between the samples this script reads.


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="a shorter run (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    return parser.parse_args()


def Hand(t: float) -> OperatorInput:
    """Clutch held; the hand 10 cm forward over the first second, then 30 cm down over the
    next (headset frame {H}: Unity, y up, z forward)."""
    forward = 0.1 * np.clip(t, 0.0, 1.0)
    down = 0.3 * np.clip(t - 1.0, 0.0, 1.0)
    return OperatorInput(controller_position=[0.0, 1.2 - down, 0.3 + forward], grip=True)


def main() -> int:
    args = ParseArguments()
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_scripted_teleop_"))
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")
    duration = 2.5 if args.short else 4.0  # s simulated

    scenario = LoadScenario(data="teleop: {condition: va}")
    diagram = MakeTeleopDiagram(scenario, meshcat, source=ScriptedOperatorSource(Hand))
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    # Subsystems are named (see MakeTeleopDiagram); the admittance's force is not exported,
    # so it is read from the subsystem in its own context.
    admittance = diagram.GetSubsystemByName("admittance")
    admittance_context = admittance.GetMyContextFromRoot(context)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)

    times, tcp, force, pull = [], [], [], []
    simulator.Initialize()
    while context.get_time() < duration - 1e-9:
        simulator.AdvanceTo(context.get_time() + SAMPLE_PERIOD)
        X_RT = diagram.GetOutputPort("X_RT_measured").Eval(context)   # the TCP, base frame
        times.append(context.get_time())
        tcp.append(X_RT.translation().copy())
        force.append(admittance.GetOutputPort("force").Eval(admittance_context).copy())
        pull.append(admittance.GetOutputPort("offset").Eval(admittance_context).copy())
    times, tcp, force, pull = map(np.array, (times, tcp, force, pull))

    cubes = diagram.GetOutputPort("objects.positions").Eval(context)
    moved = tcp[-1] - tcp[0]
    print(f"the hand moved 10 cm forward and 30 cm down with the clutch held (k_m = "
          f"{scenario.teleop.mapping.k_m}: 3 cm along +y and 9 cm down for the robot)")
    print(f"the TCP moved {100 * np.linalg.norm(moved):.1f} cm: ({100 * moved[0]:+.1f}, "
          f"{100 * moved[1]:+.1f}, {100 * moved[2]:+.1f}) cm in the robot base frame")
    print(f"the admittance's pull at the end: {1000 * np.linalg.norm(pull[-1]):.1f} mm "
          f"(({1000 * pull[-1][0]:+.1f}, {1000 * pull[-1][1]:+.1f}, "
          f"{1000 * pull[-1][2]:+.1f}) mm); peak APF force "
          f"{np.linalg.norm(force, axis=1).max():.2f} N")

    figure, (top, path, forces) = plt.subplots(1, 3, figsize=(14, 4.2))
    top.plot(tcp[:, 0], tcp[:, 1], "k-", label="TCP (measured)")
    top.plot(*tcp[0, :2], "ko", label="start")
    for cube, p in zip(scenario.cubes.cubes, cubes, strict=True):
        top.plot(p[0], p[1], "s", color=cube.rgba[:3], markersize=10)
    top.set(xlabel="x (m)", ylabel="y (m)", title="TCP path, top view (base frame)",
            aspect="equal")
    top.legend(loc="lower left")
    for axis, name in enumerate("xyz"):
        path.plot(times, 100 * (tcp[:, axis] - tcp[0, axis]), label=f"TCP {name}")
        forces.plot(times, force[:, axis], label=f"F_{name}")
    path.set(xlabel="t (s)", ylabel="cm from the start", title="TCP displacement")
    path.legend()
    forces.plot(times, np.linalg.norm(force, axis=1), "k--", label="|F|")
    forces.set(xlabel="t (s)", ylabel="N", title="APF force on the commanded TCP")
    forces.legend()
    figure.tight_layout()
    plot = out / "tcp_path_and_force.png"
    figure.savefig(plot, dpi=100)
    print(f"plot: {plot}")
    print(f"simulated {context.get_time():.1f} s")
    if meshcat is not None and sys.stdin.isatty():
        input("Meshcat shows the end of the run; press Enter to exit. ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
