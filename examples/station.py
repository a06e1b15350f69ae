"""The simulated station: build it, list its ports, step it, view it.

The station is the robot and its scene behind the ports every MIRAGE diagram talks to: a UR5e
with a Robotiq 2F-85 on a table with four cubes, the operator's camera, and the servo loops a
UR controller would run. This script builds it from the packaged scenario, prints its ports,
holds the start pose, turns the shoulder and closes the gripper, and saves the operator's view.

    .venv/bin/python examples/station.py             # headless, about 3 s
    .venv/bin/python examples/station.py --meshcat   # also draws it; prints the Meshcat URL
    .venv/bin/python examples/station.py --short --out /tmp/station   # what the test runs
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # Headless: the image goes to a file.
import matplotlib.pyplot as plt
import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import PortDataType
from pydrake.systems.sensors import ImageRgb8U

from mirage_drake import LoadScenario, MakeStation
from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="a shorter run (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    return parser.parse_args()


def DescribePort(port) -> str:
    """'vector of 6', or what an abstract port carries, for the port listing."""
    if port.get_data_type() == PortDataType.kVectorValued:
        return f"vector of {port.size()}"
    value = port.Allocate().get_value()
    if isinstance(value, ImageRgb8U):
        return "ImageRgb8U (RGB image)"
    return f"{type(value).__module__}.{type(value).__name__}".removeprefix("builtins.")


def TcpPosition(q: np.ndarray) -> np.ndarray:
    """The gripper's TCP (m, robot base frame) at joints ``q``: the controller's kinematics."""
    return (ur5e_forward_kinematics(q) @ X_FLANGE_TCP.GetAsMatrix4())[:3, 3]


def main() -> int:
    args = ParseArguments()
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_station_"))
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")

    scenario = LoadScenario()                      # the packaged default; or filename=..., data=...
    station = MakeStation(scenario, meshcat=meshcat)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    q0 = np.array(scenario.arm.initial_positions)
    station.GetInputPort("ur5e.position").FixValue(context, q0)
    station.GetInputPort("gripper.command").FixValue(context, [0.085])
    simulator.AdvanceTo(1.0)
    image = station.GetOutputPort("camera.rgb_image").Eval(context).data   # (160, 160, 3) uint8
    cubes = station.GetOutputPort("objects.positions").Eval(context)      # (4, 3), base frame

    print("station ports (the hardware station exports the same ones):")
    for port in [station.get_input_port(i) for i in range(station.num_input_ports())]:
        print(f"  in   {port.get_name():28s} {DescribePort(port)}")
    for port in [station.get_output_port(i) for i in range(station.num_output_ports())]:
        print(f"  out  {port.get_name():28s} {DescribePort(port)}")

    # Held for 1 s: the servo keeps the start pose.
    q = station.GetOutputPort("ur5e.position_measured").Eval(context)
    drift = np.linalg.norm(TcpPosition(q) - TcpPosition(q0))
    print(f"held the start pose for 1.0 s: TCP {1000 * drift:.2f} mm from the command")
    names = [cube.name for cube in scenario.cubes.cubes]
    for name, p in zip(names, cubes, strict=True):
        print(f"  cube {name:6s} at ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m")

    # Step: turn the shoulder by 0.3 rad (tracked at most at 180 deg/s, like servoJ) and close
    # the gripper on nothing.
    if meshcat is not None:
        meshcat.StartRecording()
    q1 = q0 + [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]
    station.GetInputPort("ur5e.position").FixValue(context, q1)
    station.GetInputPort("gripper.command").FixValue(context, [0.0])
    simulator.AdvanceTo(1.5 if args.short else 3.0)
    q = station.GetOutputPort("ur5e.position_measured").Eval(context)
    opening = station.GetOutputPort("gripper.position_measured").Eval(context)[0]
    moved = np.linalg.norm(TcpPosition(q) - TcpPosition(q0))
    print(f"turned the shoulder 0.3 rad: TCP moved {100 * moved:.1f} cm, joint error "
          f"{np.abs(q - q1).max():.1e} rad; gripper closed to {1000 * opening:.1f} mm")

    view = out / "operator_view.png"
    plt.imsave(view, image)
    print(f"operator's view {image.shape[1]}x{image.shape[0]}: {view}")
    print(f"simulated {context.get_time():.1f} s")
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()  # The page's animation controls replay the motion.
        if sys.stdin.isatty():
            input("Meshcat shows the station; press Enter to exit. ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
