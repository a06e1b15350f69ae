"""ArUco perception on Drake's rendered images: error (mm) against the plant and detection rate.

The station's cubes carry their markers (``cubes.aruco_markers``); its own camera, the
operator's view from beside the table (``scenario.camera``, here ``--size`` pixels square
instead of 160), renders each seeded layout once, and ``ArucoObjectPositions`` finds the cubes
in it with each corner refinement and each estimate. In every ``--occlude-every``-th layout the
arm is first moved so that the gripper hangs between the camera and one cube (the layout's
``seed % 4``-th), 10 cm above it. Printed: per configuration, how many cubes were found (in the
clear layouts; in the occluded ones, the hidden cube and the others), the distribution of the
centre errors (mm, against the plant's cube centres), and the detection's time per image.

Run: python benchmarks/bench_aruco.py [--seeds 20] [--size 960] [--occlude-every 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mirage_drake.core.kinematics import closest_ik_solution, ur5e_forward_kinematics
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.scenario import LoadScenario, Scenario
from mirage_drake.station.perception import MakeArucoObjectPositions
from mirage_drake.station.simulated import MakeStation


def OccludingJoints(scenario: Scenario, top: np.ndarray, above: float = 0.10) -> np.ndarray:
    """Arm joints that put the gripper between the camera and a cube's top face ``top``: the
    gripper's body ``above`` m over the cube's top, on the ray to the camera (the flange
    facing down, as at the start)."""
    eye = np.asarray(scenario.camera.eye_position, dtype=float)
    ray = (eye - top) / np.linalg.norm(eye - top)
    point = top + ray * (above / ray[2])
    q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
    X = ur5e_forward_kinematics(q0)
    X[:3, 3] = point + [0.0, 0.0, 0.08]  # The flange, 8 cm above the gripper's body.
    return closest_ik_solution(X, q0)


def _Stats(errors_mm: list[float]) -> str:
    if not errors_mm:
        return "no detections"
    e = np.asarray(errors_mm)
    return (f"median {np.median(e):5.2f}  p90 {np.percentile(e, 90):5.2f}  "
            f"p95 {np.percentile(e, 95):5.2f}  max {e.max():6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeded layouts")
    parser.add_argument("--size", type=int, default=960, help="camera image side (pixels)")
    parser.add_argument("--occlude-every", type=int, default=3,
                        help="every n-th layout has the gripper over a cube (0: none)")
    args = parser.parse_args()
    text = (f"cubes: {{aruco_markers: true}}\n"
            f"camera: {{sensor: {{width: {args.size}, height: {args.size}}}}}")
    scenario = LoadScenario(data=text)
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    arm = plant.GetModelInstanceByName("ur5e")
    q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
    bodies = [plant.GetBodyByName(f"cube_{c.name}") for c in scenario.cubes.cubes]
    n = len(bodies)
    configurations = {}
    for refinement in ("subpix", "apriltag"):
        for estimate in ("table", "pose"):
            per = scenario.hardware.perception
            per.corner_refinement, per.estimate = refinement, estimate
            configurations[(refinement, estimate)] = MakeArucoObjectPositions(scenario)
    results = {key: {"clear": [0, 0], "hidden": [0, 0], "others": [0, 0], "errors": [],
                     "seconds": []}
               for key in configurations}
    render_s = []
    for seed in range(args.seeds):
        poses = sample_cube_poses(scenario.cubes, np.random.default_rng(seed))
        for body, X in zip(bodies, poses, strict=True):
            plant.SetFreeBodyPose(plant_context, body, X)
        truth = np.array([X.translation() for X in poses])
        occluded = args.occlude_every > 0 and seed % args.occlude_every == args.occlude_every - 1
        hidden = seed % n if occluded else -1
        plant.SetPositions(plant_context, arm, OccludingJoints(
            scenario, truth[hidden] + [0, 0, scenario.cubes.size / 2]) if occluded else q0)
        start = time.perf_counter()
        image = station.GetOutputPort("camera.rgb_image").Eval(context).data.copy()
        render_s.append(time.perf_counter() - start)
        for key, dut in configurations.items():
            start = time.perf_counter()
            centres, _ = dut.DetectInImage(image)
            results[key]["seconds"].append(time.perf_counter() - start)
            found = np.all(np.isfinite(centres), axis=1)
            r = results[key]
            for i in range(n):
                group = "clear" if not occluded else ("hidden" if i == hidden else "others")
                r[group][0] += int(found[i])
                r[group][1] += 1
                if found[i]:
                    r["errors"].append(1000 * float(np.linalg.norm(centres[i] - truth[i])))
    occluded_layouts = sum(args.occlude_every > 0 and s % args.occlude_every
                           == args.occlude_every - 1 for s in range(args.seeds))
    print(f"{args.seeds} seeded layouts ({occluded_layouts} with the gripper over a cube), "
          f"{n} cubes each, {args.size} x {args.size} operator view, 4 cm markers on 5 cm cubes; "
          f"render {1000 * np.median(render_s):.0f} ms per image (median)")
    for (refinement, estimate), r in results.items():
        found = "  ".join(f"{g} {r[g][0]}/{r[g][1]}" for g in ("clear", "hidden", "others")
                          if r[g][1])
        print(f"{refinement:9s} {estimate:6s} found: {found}")
        print(f"{'':16s} error (mm): {_Stats(r['errors'])}; detection "
              f"{1000 * np.median(r['seconds']):.1f} ms per image (median)")


if __name__ == "__main__":
    main()
