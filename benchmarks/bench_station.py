"""Station speed over a 10 s simulated hold-and-grasp (the `mirage demo` motion).

Prints, side by side in one process on the same motion:
  - the physics real-time factor headless, and with Meshcat drawing;
  - with the operator camera rendered on a 10 Hz timer, the design we avoid (the station renders
    only when an image is asked for), to show what rendering on demand saves;
  - the camera render time (first image and warm), against the 2 ms control period and the
    paper's MMIPN inference time (249.3 ms), the budget a grasp decision has.

Run: python benchmarks/bench_station.py
"""

from __future__ import annotations

import statistics
import time

from pydrake.geometry import Meshcat
from pydrake.systems.framework import EventStatus

from mirage_drake.grasp_demo import GraspDemo
from mirage_drake.scenario import LoadScenario
from mirage_drake.station import MakeStation

HOLD_SECONDS = 10.0 - sum(GraspDemo.SEGMENT_SECONDS)  # So the whole run is 10 s simulated.


def timed_run(demo: GraspDemo) -> tuple[float, bool]:
    start = time.perf_counter()
    report = demo.Run()
    wall = time.perf_counter() - start
    return report.simulated_time_s / wall, report.held


def camera_on_a_timer(demo: GraspDemo, period: float = 0.1) -> None:
    """Evaluates the camera every ``period`` simulated seconds (like a 10 Hz camera driver)."""
    port = demo.station.GetOutputPort("camera.rgb_image")
    next_time = [0.0]

    def monitor(root_context):
        if root_context.get_time() >= next_time[0]:
            port.Eval(demo.station.GetMyContextFromRoot(root_context))
            next_time[0] += period
        return EventStatus.Succeeded()

    demo.simulator.set_monitor(monitor)


def render_times(n: int = 20) -> tuple[float, float]:
    """Seconds for the first image of a new station and the median of the next ``n``."""
    scenario = LoadScenario()
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    port = station.GetOutputPort("camera.rgb_image")
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    start = time.perf_counter()
    port.Eval(context)
    first = time.perf_counter() - start
    warm = []
    q = plant.GetPositions(plant_context)
    for i in range(n):
        q[0] += 1e-3 * (i + 1)  # A changed state, so the image is really re-rendered.
        plant.SetPositions(plant_context, q)
        start = time.perf_counter()
        port.Eval(context)
        warm.append(time.perf_counter() - start)
    return first, statistics.median(warm)


def main() -> None:
    scenario = LoadScenario()
    rows = []
    GraspDemo(scenario, hold_seconds=0.5).Run()  # Warm-up (caches, first meshes): not timed.
    headless = GraspDemo(scenario, hold_seconds=HOLD_SECONDS)
    rows.append(("headless (render on demand: no image asked)", *timed_run(headless)))
    meshcat = Meshcat()
    with_meshcat = GraspDemo(scenario, meshcat=meshcat, hold_seconds=HOLD_SECONDS)
    rows.append(("with Meshcat drawing at 32 Hz", *timed_run(with_meshcat)))
    timer = GraspDemo(scenario, hold_seconds=HOLD_SECONDS)
    camera_on_a_timer(timer)
    rows.append(("compared: camera rendered on a 10 Hz timer", *timed_run(timer)))
    first, warm = render_times()

    print(f"station benchmark: {headless.end_time:.1f} s simulated hold-and-grasp, "
          f"time step {scenario.time_step * 1000:.0f} ms")
    print(f"{'configuration':48s} {'real-time factor':>17s}  cube held")
    for name, rtf, held in rows:
        print(f"{name:48s} {rtf:17.2f}  {held}")
    print(f"{'real time (the operator needs >= 1.0)':48s} {1.0:17.2f}")
    print(f"camera render, {scenario.camera.width}x{scenario.camera.height} RGB (VTK): "
          f"first {1000 * first:.0f} ms, warm median {1000 * warm:.1f} ms")
    print(f"  compared: control period {1000 * scenario.time_step:.0f} ms; "
          "paper's MMIPN inference per grasp decision 249.3 ms")


if __name__ == "__main__":
    main()
