"""Station speed over a 10 s simulated hold-and-grasp, and grasp reliability, old against new.

Prints, side by side in one process:
  - the real-time factor of the hold-and-grasp (the `mirage demo` motion) headless, for the
    physics configuration before issue 12 (``OLD``) and the default one, each change alone
    between them, and the other discrete solvers. The runs advance in turns, 50 ms of
    simulated time each, so that the load of a shared machine falls on all of them alike;
    the factor is given against wall time and against this process's CPU time (which a busy
    machine disturbs less);
  - the default with Meshcat drawing (with and without its contact arrows), and with the
    operator camera rendered on a 10 Hz timer, the design we avoid;
  - grasp reliability: the same seeded vertical grasps for the old configuration, the new one
    with the plant stepping at the control period (the default until the plant's step was
    split from it), and the new one (seed -> cube placement, which cube, and an offset of the
    grasp from the cube's centre);
  - the camera render time (first image and warm), against the 2 ms control period and the
    paper's MMIPN inference time (249.3 ms), the budget a grasp decision has.

Run: python benchmarks/bench_station.py [--seeds 20] [--no-sweep]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from dataclasses import dataclass

import numpy as np
import yaml
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING, X_FLANGE_TCP
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.simulated import MakeStation
from mirage_drake.task.grasp_demo import GraspDemo, plan_joint_path

HOLD_SECONDS = 10.0 - sum(GraspDemo.SEGMENT_SECONDS)  # So the whole run is 10 s simulated.
WINDOW = 0.05  # s of simulated time each run advances in its turn.

# The plant stepping at the 2 ms control period, as it did until 2026-12-24 (with the SAP
# near-rigid threshold that keeps its contact stiffness there).
PLANT_AT_CONTROL_PERIOD = {"time_step": 0.002, "sap_near_rigid_threshold": 1.0}

# The first configuration, in today's scenario fields.
OLD_SETTINGS = {
    "plant": {"contact_model": "hydroelastic_with_fallback", "use_sampled_output_ports": True,
              **PLANT_AT_CONTROL_PERIOD},
    "physics": {"collision_filter": "none", "pad_geometry": "box", "cube_geometry": "box",
                "hydroelastic": ["pads", "housing", "table", "floor", "cubes"]},
    "gripper": {"command_period": 0.002},
    "camera": {"own_scene_graph": False},
}


def scenario_text(base: dict, **changes: dict) -> str:
    """YAML for ``base`` with the sections in ``changes`` updated field by field."""
    settings = copy.deepcopy(base)
    for section, values in changes.items():
        settings.setdefault(section, {}).update(values)
    return yaml.safe_dump(settings, sort_keys=False)


OLD = scenario_text(OLD_SETTINGS)
NEW = ""  # The defaults.
# The default before the plant's step was split from the control period (2026-12-24): what the
# studies committed before then ran.
NEW_2MS = scenario_text({}, plant=PLANT_AT_CONTROL_PERIOD)


def new_with(**changes: dict) -> str:
    return scenario_text({}, **changes)


# (label, scenario text): the old configuration and each change of the new one alone on top of
# it; the new one and each change undone alone, or another solver, or a longer step.
SWEEP = [
    ("old: hydroelastic, no filter, box pads and cubes", OLD),
    ("  old + collision filter (task)", scenario_text(
        OLD_SETTINGS, physics={"collision_filter": "task"})),
    ("  old + camera in its own scene graph", scenario_text(
        OLD_SETTINGS, camera={"own_scene_graph": True})),
    ("  old + outputs not sampled", scenario_text(
        OLD_SETTINGS, plant={"use_sampled_output_ports": False})),
    ("  old + gripper command every 10 ms", scenario_text(
        OLD_SETTINGS, gripper={"command_period": 0.01})),
    ("  old + point contact (box pads, box cubes)", scenario_text(
        OLD_SETTINGS, plant={"contact_model": "point"})),
    ("  old + point contact, sphere pads, cube corners", scenario_text(
        OLD_SETTINGS, plant={"contact_model": "point"},
        physics={"pad_geometry": "spheres", "cube_geometry": "corners"})),
    ("  old + hydroelastic only pads and cubes, corners", scenario_text(
        OLD_SETTINGS, physics={"hydroelastic": ["pads", "cubes"], "cube_geometry": "corners"})),
    ("new (default): all of the above, plant step 4 ms", NEW),
    ("  new, plant step 2 ms, threshold 1.0", NEW_2MS),
    ("  new, plant step 4 ms, near-rigid threshold 1.0", new_with(plant={
        "sap_near_rigid_threshold": 1.0})),
    ("  new, plant step 6 ms, near-rigid threshold 0.33", new_with(plant={
        "time_step": 0.006, "sap_near_rigid_threshold": 0.33})),
    ("  new, every part hydroelastic (boxes)", new_with(physics={
        "hydroelastic": ["pads", "housing", "table", "floor", "cubes"],
        "cube_geometry": "box"})),
    ("  new, point contact, sphere pads", new_with(
        plant={"contact_model": "point"}, physics={"pad_geometry": "spheres"})),
    ("  new, point contact, box pads", new_with(plant={"contact_model": "point"})),
    ("  new, no collision filter", new_with(physics={"collision_filter": "none"})),
    ("  new, arm self-collision filter only", new_with(physics={"collision_filter": "arm_self"})),
    ("  new, camera in the plant's scene graph", new_with(camera={"own_scene_graph": False})),
    ("  new, outputs sampled", new_with(plant={"use_sampled_output_ports": True})),
    ("  new, gripper command every 10 ms", new_with(gripper={"command_period": 0.01})),
    ("  new, similar", new_with(plant={"discrete_contact_approximation": "similar"})),
    ("  new, lagged", new_with(plant={"discrete_contact_approximation": "lagged"})),
    ("  new, tamsi (ignores the PD gains)", new_with(
        plant={"discrete_contact_approximation": "tamsi"})),
]
NEW_ROW = 8


@dataclass
class Run:
    label: str
    demo: GraspDemo
    wall: float = 0.0
    cpu: float = 0.0


def run_side_by_side(runs: list[Run]) -> None:
    """Advances every run to its end, in turns of WINDOW simulated seconds."""
    end = max(run.demo.end_time for run in runs)
    t = 0.0
    while t < end - 1e-9:
        t = min(t + WINDOW, end)
        for run in runs:
            if run.demo.simulator.get_context().get_time() >= run.demo.end_time:
                continue
            wall, cpu = time.perf_counter(), time.process_time()
            run.demo.simulator.AdvanceTo(min(t, run.demo.end_time))
            run.wall += time.perf_counter() - wall
            run.cpu += time.process_time() - cpu


def cube_held(demo: GraspDemo) -> bool:
    """The demo's cube ended at least 9 cm up and between the pads."""
    context = demo.simulator.get_context()
    plant = demo.station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    body = plant.GetBodyByName(f"cube_{demo.cube}")
    p_cube = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    p_tcp = (plant.GetFrameByName("flange").CalcPoseInWorld(plant_context)
             @ X_FLANGE_TCP).translation()
    return bool(p_cube[2] > 0.09 and np.linalg.norm(p_cube - p_tcp) < 0.05)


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


@dataclass
class GraspOutcome:
    lift_m: float  # How far the cube rose from its resting height, at the end of the hold.
    creep_mm: float  # How far it slid down in the gripper over the last second of the hold.
    success: bool  # Lifted >= 5 cm, still between the pads, at the end of the hold.

    @property
    def firm(self) -> bool:
        """Lifted the full 10 cm (>= 9.5) and crept under 0.5 mm in the last second."""
        return self.success and self.lift_m >= 0.095 and abs(self.creep_mm) < 0.5


GRASP_HEIGHT = 0.013  # m, the pinch point above the table (teleop.grasp.grasp_height).
# The fingers slide along the gripper base's y axis; the TCP frame has the base's orientation.
FINGER_CLOSING_AXIS_TCP = np.array([0.0, 1.0, 0.0])
GRASP_OFFSET = 0.005  # m, the largest horizontal offset of the grasp from the cube's centre.
# s: settle, align above the cube, descend, close, lift 10 cm, hold.
GRASP_SEGMENTS = (0.5, 2.0, 1.5, 1.0, 1.5, 1.5)


def seeded_grasp(scenario_text: str, seed: int,
                 offset: tuple[float, float] | None = None) -> GraspOutcome:
    """A vertical grasp as the teleoperation's supervised grasp makes it, through the ports.

    The seed places the cubes and picks the cube (seed mod 4) and an offset of up to 5 mm from
    its centre. The gripper keeps its starting orientation (it does not turn to the cube's
    yaw, which is random in +-45 deg, as in the task), goes above the target, descends to the
    grasp height, closes, lifts 10 cm and holds 1.5 s. ``offset`` (m: across the pads, along
    the closing axis) replaces the random one.
    """
    scenario = LoadScenario(data=f"seed: {seed}\n{scenario_text}")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    plant = station.GetSubsystemByName("plant")
    cube = scenario.cubes.cubes[seed % len(scenario.cubes.cubes)].name
    body = plant.GetBodyByName(f"cube_{cube}")
    p_cube = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), body).translation()
    rng = np.random.default_rng(seed)
    angle, radius = rng.uniform(0, 2 * np.pi), GRASP_OFFSET * np.sqrt(rng.uniform())
    xy = p_cube[:2] + radius * np.array([np.cos(angle), np.sin(angle)])

    q0 = np.asarray(scenario.arm.initial_positions, dtype=float)
    R = (RigidTransform(ur5e_forward_kinematics(q0)) @ X_FLANGE_TCP).rotation()
    if offset is not None:
        closing = R.matrix() @ FINGER_CLOSING_AXIS_TCP  # Horizontal: the TCP points down.
        across = np.cross([0.0, 0.0, 1.0], closing)
        xy = p_cube[:2] + offset[0] * across[:2] + offset[1] * closing[:2]
    above, grasp, lifted = (RigidTransform(R, [*xy, GRASP_HEIGHT + dz]) for dz in (0.1, 0, 0.1))
    q_above = plan_joint_path([above], q0)
    q_grasp = plan_joint_path([grasp], q_above[-1])
    q_lifted = plan_joint_path([lifted], q_grasp[-1])
    settle, align, descend, close, lift, hold = GRASP_SEGMENTS
    times, points, t = [0.0], [q0], settle
    for path, duration in ((q_above, align), (q_grasp, descend), ([q_grasp[-1]], close),
                           (q_lifted, lift), ([q_lifted[-1]], hold)):
        times += list(t + np.linspace(0, duration, len(path) + 1)[1:])
        points += list(path)
        t += duration
    t_close, t_end = settle + align + descend, t
    arm = builder.AddNamedSystem("arm_trajectory", TrajectorySource(
        PiecewisePolynomial.FirstOrderHold(times, np.array(points).T)))
    grip = builder.AddNamedSystem("gripper_trajectory", TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold([0.0, t_close, t_end + 1],
                                          [[GRIPPER_MAX_OPENING, 0.0, 0.0]])))
    builder.Connect(arm.get_output_port(), station.GetInputPort("ur5e.position"))
    builder.Connect(grip.get_output_port(), station.GetInputPort("gripper.command"))
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    flange = plant.GetFrameByName("flange")

    def cube_z() -> float:
        return float(plant.EvalBodyPoseInWorld(plant_context, body).translation()[2])

    simulator.AdvanceTo(settle)
    z_rest = cube_z()
    simulator.AdvanceTo(t_end - 1.0)
    z_hold = cube_z()
    simulator.AdvanceTo(t_end)
    p_tcp = (flange.CalcPoseInWorld(plant_context) @ X_FLANGE_TCP).translation()
    p = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    lift = cube_z() - z_rest
    between = np.linalg.norm(p - p_tcp) < scenario.cubes.size
    return GraspOutcome(lift, 1000 * (z_hold - cube_z()), bool(lift >= 0.05 and between))


def render_times(scenario_texts: list[str], n: int = 20) -> list[tuple[float, float]]:
    """Seconds for the first image of a new station and the median of the next ``n``, for
    each scenario, the warm images taken in turns."""
    stations = []
    for text in scenario_texts:
        station = MakeStation(LoadScenario(data=text))
        stations.append((station, station.CreateDefaultContext()))
    first, warm = [], [[] for _ in stations]
    for station, context in stations:
        start = time.perf_counter()
        station.GetOutputPort("camera.rgb_image").Eval(context)
        first.append(time.perf_counter() - start)
    for i in range(n):
        for (station, context), times in zip(stations, warm, strict=True):
            plant = station.GetSubsystemByName("plant")
            plant_context = plant.GetMyMutableContextFromRoot(context)
            q = plant.GetPositions(plant_context)
            q[0] += 1e-3 * (i + 1)  # A changed state, so the image is really re-rendered.
            plant.SetPositions(plant_context, q)
            start = time.perf_counter()
            station.GetOutputPort("camera.rgb_image").Eval(context)
            times.append(time.perf_counter() - start)
    return [(f, statistics.median(w)) for f, w in zip(first, warm, strict=True)]


def print_runs(title: str, runs: list[Run]) -> None:
    """One row per run; the speed-up is the first row's CPU time over the row's."""
    print(title)
    print(f"{'configuration':52s} {'RTF wall':>8s} {'RTF cpu':>8s} {'speed-up':>8s}  cube held")
    reference = runs[0].cpu
    for run in runs:
        print(f"{run.label:52s} {run.demo.end_time / run.wall:8.2f} "
              f"{run.demo.end_time / run.cpu:8.2f} {reference / run.cpu:8.2f}  "
              f"{cube_held(run.demo)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeded grasps per configuration")
    parser.add_argument("--no-sweep", action="store_true",
                        help="only old and new, not each change alone")
    args = parser.parse_args()

    GraspDemo(LoadScenario(), hold_seconds=0.5).Run()  # Warm-up (caches, first meshes): not timed.
    sweep = SWEEP if not args.no_sweep else [SWEEP[0], SWEEP[NEW_ROW], SWEEP[NEW_ROW + 1]]
    runs = [Run(label, GraspDemo(LoadScenario(data=text), hold_seconds=HOLD_SECONDS))
            for label, text in sweep]
    run_side_by_side(runs)
    end = runs[0].demo.end_time
    print_runs(f"station benchmark: {end:.1f} s simulated hold-and-grasp, headless, control "
               f"period {LoadScenario().time_step * 1000:.0f} ms, runs side by side (speed-up: "
               "against the old configuration, in CPU time)", runs)

    meshcat = Meshcat()
    new = LoadScenario()
    arrows = LoadScenario(data="visualization: {publish_contacts: true}")
    drawn = [Run("new, headless", GraspDemo(new, hold_seconds=HOLD_SECONDS)),
             Run("new, Meshcat at 32 Hz (no contact arrows, the default)",
                 GraspDemo(new, meshcat=meshcat, hold_seconds=HOLD_SECONDS)),
             Run("new, Meshcat at 32 Hz with contact arrows",
                 GraspDemo(arrows, meshcat=meshcat, hold_seconds=HOLD_SECONDS)),
             Run("compared: new, camera rendered on a 10 Hz timer",
                 GraspDemo(new, hold_seconds=HOLD_SECONDS))]
    camera_on_a_timer(drawn[-1].demo)
    run_side_by_side(drawn)
    print()
    print_runs("drawing and rendering, runs side by side (speed-up: against the first row)",
               drawn)
    print(f"{'real time (the operator needs >= 1.0)':52s} {1.0:8.2f}")

    print()
    print(f"grasp reliability: {args.seeds} seeded vertical grasps (cube = seed mod 4, offset "
          f"<= {1000 * GRASP_OFFSET:.0f} mm, gripper yaw fixed), lift 10 cm, hold 1.5 s; "
          "success: >= 5 cm up and between the pads")
    columns = (("old", OLD), ("new, plant 2 ms", NEW_2MS), ("new", NEW))
    print(f"{'seed':>4s} {'cube':>7s}" + "".join(
        f"   {label + ' lift mm':>23s} {'creep':>6s} {'ok':>3s}" for label, _ in columns))
    names = [c.name for c in new.cubes.cubes]
    counts, firm = [0] * len(columns), [0] * len(columns)
    for seed in range(args.seeds):
        outcomes = [seeded_grasp(text, seed) for _, text in columns]
        cells = []
        for i, o in enumerate(outcomes):
            counts[i] += o.success
            firm[i] += o.firm
            ok = "yes" if o.success else "NO"
            cells.append(f"   {1000 * o.lift_m:23.1f} {o.creep_mm:6.2f} {ok:>3s}")
        print(f"{seed:4d} {names[seed % len(names)]:>7s}" + "".join(cells))
    print("grasp success: " + ", ".join(
        f"{label} {n}/{args.seeds}" for (label, _), n in zip(columns, counts, strict=True))
        + "; firm (lift >= 9.5 cm, creep < 0.5 mm): " + ", ".join(
        f"{label} {n}/{args.seeds}" for (label, _), n in zip(columns, firm, strict=True)))

    print()
    renders = render_times([NEW, new_with(camera={"own_scene_graph": False})])
    for label, (first, warm) in zip(("its own scene graph (new)", "the plant's scene graph"),
                                    renders, strict=True):
        sensor = new.camera.sensor
        print(f"camera render, {sensor.width}x{sensor.height} RGB (VTK), {label}: "
              f"first {1000 * first:.0f} ms, warm median {1000 * warm:.1f} ms")
    print(f"  compared: control period {1000 * new.time_step:.0f} ms; "
          "paper's MMIPN inference per grasp decision 249.3 ms")


if __name__ == "__main__":
    main()
