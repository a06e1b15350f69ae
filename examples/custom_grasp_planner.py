"""Your own grasp planner in the mode switcher: grasp the cube the operator looks at.

A grasp planner is a Drake System with a ``grasp_target`` output (3, m). When the operator
presses A, the ModeSwitcher evaluates that output, once; the supervised grasp then goes there.
The paper's planners are ``VerticalGraspPlanner`` (below the gripper) and
``MmipnGraspPlanner``. The short way to write one: subclass ``GraspPlannerSystem``, name the
inputs it uses (here the object positions and the gaze history; ``MakeTeleopDiagram`` connects
them by name) and write ``Plan(request) -> xyz``. This one picks the cube nearest to the
operator's two gaze rays. A scripted operator keeps the hand still, looks at a cube that is not
below the gripper and presses A; the grasp goes to that cube and lifts it.

    .venv/bin/python examples/custom_grasp_planner.py             # headless, about 4 s
    .venv/bin/python examples/custom_grasp_planner.py --cube red  # look at the red cube
    .venv/bin/python examples/custom_grasp_planner.py --meshcat   # watch it (real time)
    .venv/bin/python examples/custom_grasp_planner.py --short     # what the test runs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from mirage_drake import LoadScenario
from mirage_drake.core.frames import HeadsetToRobot
from mirage_drake.core.grasp_planning import GraspRequest
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.station.headset import HeadsetCalibration
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.grasp_planner_system import GraspPlannerSystem
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

PRESS_AT = 0.5  # s: the operator presses A.
IPD = 0.063  # m between the eyes.


class NearestGazeGraspPlanner(GraspPlannerSystem):
    """Grasps the object nearest to the operator's gaze rays, at ``grasp_height``.

    The gaze arrives in the headset frame {H}; ``calibration`` (the mapping's) turns it into
    the robot base frame. Each object's distance to a ray is its distance to the ray's closest
    point ahead of the eye, averaged over the two eyes.
    """

    def __init__(self, calibration: HeadsetToRobot, grasp_height: float):
        super().__init__(inputs=("objects_positions", "gaze_history"))
        self._calibration = calibration
        self._grasp_height = grasp_height
        self.choices: list[int] = []  # The object chosen at each request, for the printout.

    def Plan(self, request: GraspRequest) -> np.ndarray:
        objects = np.asarray(request.objects_positions, dtype=float).reshape(-1, 3)
        gaze = request.gaze[-1]  # The latest frame: left origin, direction, right origin, dir.
        distances = np.zeros(len(objects))
        for origin_H, direction_H in ((gaze[0:3], gaze[3:6]), (gaze[6:9], gaze[9:12])):
            origin = self._calibration.position(origin_H)
            direction = self._calibration.vector(direction_H)
            direction = direction / np.linalg.norm(direction)
            offset = objects - origin
            along = np.maximum(offset @ direction, 0.0)[:, None]
            distances += np.linalg.norm(offset - along * direction, axis=1) / 2
        chosen = int(np.argmin(distances))
        self.choices.append(chosen)
        return np.array([objects[chosen, 0], objects[chosen, 1], self._grasp_height])


class LookAndPress:
    """The scripted operator: the hand still (clutch off), both eyes on ``look_at_R`` (robot
    frame, m; set once the cubes are placed), A pressed at ``PRESS_AT`` for one tenth of a
    second."""

    def __init__(self, calibration: HeadsetToRobot, head_R: np.ndarray):
        self._A_T = calibration.A.T  # {R} -> {H} (the calibration's offset is zero here).
        self._head_H = self._A_T @ head_R
        self.look_at_R = np.zeros(3)

    def __call__(self, t: float) -> OperatorInput:
        target_H = self._A_T @ self.look_at_R
        eyes = [self._head_H + [side * IPD / 2, 0.0, 0.0] for side in (-1, 1)]
        rays = [(target_H - eye) / np.linalg.norm(target_H - eye) for eye in eyes]
        return OperatorInput(
            controller_position=[0.0, 1.2, 0.3], grip=False,
            button_a=PRESS_AT <= t < PRESS_AT + 0.1, head_position=self._head_H,
            gaze_left_origin=eyes[0], gaze_left_direction=rays[0],
            gaze_right_origin=eyes[1], gaze_right_direction=rays[1])


def ParseArguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="stop once the cube is lifted (CI)")
    parser.add_argument("--out", type=Path, help="output folder (accepted; nothing is written)")
    parser.add_argument("--cube", help="the cube to look at (default: the nearest to the "
                        "gripper, which is still not below it)")
    return parser.parse_args()


def main() -> int:
    args = ParseArguments()
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")
    scenario = LoadScenario()
    calibration = HeadsetCalibration(scenario)
    planner = NearestGazeGraspPlanner(calibration, scenario.teleop.grasp.grasp_height)
    operator = LookAndPress(calibration, np.asarray(scenario.camera.eye_position))
    diagram = MakeTeleopDiagram(scenario, meshcat, source=ScriptedOperatorSource(operator),
                                grasp_planner=planner)
    simulator = Simulator(diagram)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()

    names = [cube.name for cube in scenario.cubes.cubes]
    cubes = diagram.GetOutputPort("objects.positions").Eval(context)
    tcp = diagram.GetOutputPort("X_RT_measured").Eval(context).translation()
    target = (names.index(args.cube) if args.cube
              else int(np.argmin(np.linalg.norm(cubes[:, :2] - tcp[:2], axis=1))))
    operator.look_at_R = cubes[target]
    print(f"the operator looks at the {names[target]} cube, "
          f"{100 * np.linalg.norm(cubes[target, :2] - tcp[:2]):.1f} cm from below the gripper "
          f"(where vertical descent would grasp), and presses A at {PRESS_AT} s")

    # Run until the grasp has handed control back (or at most 15 s).
    simulator.AdvanceTo(PRESS_AT + 0.2)
    while (diagram.GetOutputPort("supervised").Eval(context)[0] > 0.5
           and context.get_time() < 15.0):
        simulator.AdvanceTo(context.get_time() + 0.1)
    if not args.short:
        simulator.AdvanceTo(context.get_time() + 1.0)  # Hold it up a moment.

    grasp_target = diagram.GetOutputPort("grasp_target").Eval(context)
    lifted = diagram.GetOutputPort("objects.positions").Eval(context)[target, 2] - cubes[target, 2]
    print(f"the planner chose the {names[planner.choices[0]]} cube; the supervised grasp went "
          f"to ({grasp_target[0]:+.3f}, {grasp_target[1]:+.3f}) m, "
          f"{1000 * np.linalg.norm(grasp_target[:2] - cubes[target, :2]):.1f} mm from its centre")
    print(f"the {names[target]} cube was lifted {100 * lifted:.1f} cm "
          f"({'grasp success' if lifted > 0.05 else 'grasp failed'}); "
          f"simulated {context.get_time():.1f} s")
    return 0 if lifted > 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
