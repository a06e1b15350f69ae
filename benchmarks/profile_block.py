"""Where one block's wall time goes: the plant, contact, each System by name, recording, Meshcat.

Runs one block of the task (default: baseline, expert operator, seed 0, recorded to MCAP as a
study run is) under cProfile and prints a table:
  - each Python System by name (its callbacks, with the numpy, dataclass and pydrake calls they
    make, apportioned by call counts; a helper module such as kinematics.py goes to the Systems
    that call it);
  - recording (the MCAP recorder and writer), the task runner, other Python;
  - Drake's C++ inside the simulator, split by a side measurement at states sampled during the
    run: the plant's discrete step (its contact solve and dynamics) and the geometry queries
    (contact surfaces and point pairs), the rest being the framework (events, ports, caches);
  - with ``--meshcat``, the same block again drawing into Meshcat (no browser): the extra wall
    time is what drawing costs.
Profiling slows Python down; the shares, not the seconds, are the result.

Run: python benchmarks/profile_block.py [--condition C] [--operator expert] [--meshcat]
                                       [--scenario-text YAML]
(``--scenario-text 'plant: {time_step: 0.002, sap_near_rigid_threshold: 1.0}'``: the
physics before the plant's step was split from the control period, for a before-and-after.)
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import pstats
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from pydrake.systems.framework import LeafSystem

import mirage_drake
from mirage_drake.scenario import LoadScenario
from mirage_drake.task.runner import RunTask

PACKAGE = Path(mirage_drake.__file__).parent
# recording/mcap.py, encoding.py, schemas.py and systems/mcap_recorder.py
RECORDING_FILES = {"mcap.py", "encoding.py", "schemas.py", "mcap_recorder.py"}
RUNNER_FILES = {"runner.py", "logic.py", "metrics.py"}  # in task/


def _system_files() -> dict[str, str]:
    """systems/<file>.py -> the System it defines (one System per file)."""
    import importlib
    import pkgutil

    import mirage_drake.systems as systems

    names = {}
    for module_info in pkgutil.iter_modules(systems.__path__):
        module = importlib.import_module(f"mirage_drake.systems.{module_info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, LeafSystem) and cls.__module__ == module.__name__:
                names[f"{module_info.name}.py"] = cls.__name__
    return names


def _owner_of_file(filename: str, systems: dict[str, str]) -> str | None:
    """The table row a function defined in ``filename`` belongs to itself (None: it is a
    helper whose time goes to its callers)."""
    path = Path(filename)
    if PACKAGE not in path.parents:
        return None
    if path.parent.name == "systems":
        if path.name in RECORDING_FILES:
            return "recording (MCAP)"
        return systems.get(path.name, path.stem)
    if path.name in RECORDING_FILES:
        return "recording (MCAP)"
    if path.parent.name == "task" and path.name in RUNNER_FILES:
        return "task runner (task/runner.py, logic.py)"
    if path.parent.name in ("operator_model",):
        return "SimulatedOperator"
    return None  # kinematics.py, workspace.py, frames.py, ...: their callers pay.


def AttributePython(stats: pstats.Stats, systems: dict[str, str]) -> dict[str, float]:
    """Seconds per row: every function's own time, helpers apportioned to their callers."""
    raw = stats.stats  # func -> (cc, nc, tt, ct, callers)
    memo: dict = {}

    def owners(func, depth=0) -> dict[str, float]:
        """Fractions of ``func``'s own time per row."""
        if func in memo:
            return memo[func]
        filename, _, name = func
        row = _owner_of_file(filename, systems)
        if row is not None:
            memo[func] = {row: 1.0}
            return memo[func]
        callers = raw[func][4]
        if depth > 30 or not callers or name == "<built-in method pydrake.systems.analysis." \
                "AdvanceTo>" or "AdvanceTo" in name:
            memo[func] = {"other Python and pydrake calls": 1.0}
            return memo[func]
        memo[func] = {"other Python and pydrake calls": 1.0}  # Breaks cycles.
        total = sum(c[1] for c in callers.values()) or 1
        shares: dict[str, float] = defaultdict(float)
        for caller, counts in callers.items():
            for row, fraction in owners(caller, depth + 1).items():
                shares[row] += fraction * counts[1] / total
        memo[func] = dict(shares)
        return memo[func]

    seconds: dict[str, float] = defaultdict(float)
    for func, (_, _, tottime, _, _) in raw.items():
        if "AdvanceTo" in func[2]:
            continue  # Its own time is Drake's C++ loop: measured apart.
        for row, fraction in owners(func).items():
            seconds[row] += fraction * tottime
    return dict(seconds)


def MeasureDrakeParts(simulator, samples) -> tuple[float, float]:
    """Mean seconds of one plant discrete step and of one contact query, at sampled states."""
    diagram = simulator.get_system()
    teleop = diagram.GetSubsystemByName("teleop") if diagram.HasSubsystemNamed("teleop") \
        else diagram
    station = teleop.GetSubsystemByName("station")
    plant = station.GetSubsystemByName("plant")
    step_times, query_times = [], []
    scratch = plant.CreateDefaultContext()  # Receives the next state.
    discrete = scratch.get_mutable_discrete_state()
    for context in samples:
        plant_context = plant.GetMyContextFromRoot(context)
        x = plant.GetPositionsAndVelocities(plant_context)
        for _ in range(3):
            # A new state (by one rounding step) invalidates the plant's caches, contact
            # results included, so each step is computed afresh.
            x[0] = float(np.nextafter(x[0], np.inf))
            plant.SetPositionsAndVelocities(plant_context, x)
            start = time.perf_counter()
            # The plant steps in a discrete update (outputs not sampled) or an unrestricted
            # one (sampled); the other call finds no event and returns at once.
            plant.CalcForcedDiscreteVariableUpdate(plant_context, discrete)
            plant.CalcForcedUnrestrictedUpdate(plant_context, scratch.get_mutable_state())
            step_times.append(time.perf_counter() - start)
            query = plant.get_geometry_query_input_port().Eval(plant_context)
            start = time.perf_counter()
            query.ComputePointPairPenetration()
            try:
                from pydrake.geometry import HydroelasticContactRepresentation

                query.ComputeContactSurfacesWithFallback(
                    HydroelasticContactRepresentation.kPolygon)
            except RuntimeError:
                pass
            query_times.append(time.perf_counter() - start)
    step = sorted(step_times)[len(step_times) // 2]
    query = sorted(query_times)[len(query_times) // 2]
    return step, query


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--condition", default="baseline")
    parser.add_argument("--operator", default="expert")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--meshcat", action="store_true",
                        help="also run the block drawing into Meshcat and report the extra time")
    parser.add_argument("--scenario-text", default="",
                        help="YAML applied over the default scenario in every run")
    args = parser.parse_args()

    def block_scenario():
        return LoadScenario(data=f"teleop: {{condition: {args.condition}}}\n{args.scenario_text}")

    systems = _system_files()
    scenario = block_scenario()
    samples, simulators = [], []

    def on_target(_index):  # Sample the state at each prompt: the block's typical states.
        if simulators:
            samples.append(simulators[0].get_context().Clone())

    import mirage_drake.task.runner as sim_module

    original = sim_module.Simulator
    sim_module.Simulator = lambda *a, **k: simulators.append(original(*a, **k)) or simulators[-1]
    profiler = cProfile.Profile()
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        profiler.enable()
        run = RunTask(scenario, operator=args.operator, seed=args.seed,
                      record=str(Path(folder) / "block.mcap"), on_target=on_target)
        profiler.disable()
        wall = time.perf_counter() - start
    sim_module.Simulator = original
    stats = pstats.Stats(profiler)
    python = AttributePython(stats, systems)
    steps = int(round(run.summary["sim_time_s"] / scenario.plant.time_step))
    step_s, query_s = MeasureDrakeParts(simulators[0], samples[:12])
    cpp = wall - sum(python.values())
    # The same block without the profiler: cProfile's per-call cost inflates the Python
    # rows, not the C++ ones, so the Python rows are scaled to the unprofiled wall time.
    plain = RunTask(block_scenario(),
                    operator=args.operator, seed=args.seed,
                    record=str(Path(tempfile.mkdtemp()) / "block.mcap")).summary["wall_time_s"]
    scale = max(plain - cpp, 0.0) / max(sum(python.values()), 1e-9)
    plant_s = min(step_s * steps, cpp)
    query_total = min(query_s * steps, plant_s)
    rows = [("Drake C++: plant step: dynamics and contact solve", plant_s - query_total),
            ("Drake C++: plant step: geometry queries (contact surfaces, pairs)", query_total),
            ("Drake C++: framework (events, ports, caches) and the rest", cpp - plant_s)]
    rows += [(name, seconds * scale)
             for name, seconds in sorted(python.items(), key=lambda item: -item[1])]
    summary = run.summary
    print(f"profile of one block: {args.condition}, operator {args.operator}, seed "
          f"{args.seed}, recorded: {summary['sim_time_s']:.1f} s simulated, {plain:.1f} s wall "
          f"({wall:.1f} s under cProfile; Python rows scaled to the plain run), "
          f"{summary['successes']} of {summary['attempts']} grasps")
    print(f"{'part':62s} {'wall s':>8s} {'share':>7s}")
    for name, seconds in rows:
        if seconds >= 0.005 * plain:
            print(f"{name:62s} {seconds:8.2f} {100 * seconds / plain:6.1f}%")
    small = sum(s for _, s in rows if s < 0.005 * plain)
    print(f"{'(each under 0.5 %)':62s} {small:8.2f} {100 * small / plain:6.1f}%")
    print(f"plant step {1e3 * step_s:.3f} ms, geometry query {1e3 * query_s:.3f} ms (median at "
          f"{len(samples[:12])} sampled states), x {steps} steps")
    if args.meshcat:
        from pydrake.geometry import Meshcat

        headless = RunTask(block_scenario(),
                           operator=args.operator, seed=args.seed).summary["wall_time_s"]
        drawn = RunTask(block_scenario(),
                        operator=args.operator, seed=args.seed,
                        meshcat=Meshcat()).summary["wall_time_s"]
        print(f"without the profiler: headless {headless:.1f} s, with Meshcat (no browser) "
              f"{drawn:.1f} s: drawing costs {drawn - headless:.1f} s "
              f"({100 * (drawn - headless) / headless:.0f} % more)")


if __name__ == "__main__":
    main()
