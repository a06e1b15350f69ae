"""Cost of one 500 Hz control tick, and of the IK alone, beside the alternatives.

Prints p50 and p99 (microseconds), all in one process on the same poses:
  - one control tick of the MIRAGE chain (wall time, and this thread's CPU time):
    IncrementalMapping + VirtualAdmittance + ModeSwitcher + CommandGuard + UrAnalyticIK + the
    joint limiter (PositionServo), each its own System, advanced by Drake's Simulator (the
    real per-tick cost), the hand circling with the clutch held and the admittance pulling
    toward four cubes;
  - our closed-form IK alone (`closest_ik_solution`), against `ur-analytic-ik` (C++, the
    independent implementation) and Drake's numerical `InverseKinematics` (SNOPT/IPOPT, warm
    started) on the same poses;
  - the framework's floor: seven Python Systems of the chain's shape (an abstract input, a
    periodic unrestricted update, a cache entry and a feedthrough output) that compute
    nothing, advanced the same way: what the tick costs before any System does its work;
  - the budget: the 2000 us control period.

Run: python benchmarks/bench_control.py
"""

from __future__ import annotations

import time

import numpy as np
import ur_analytic_ik
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from mirage_drake.core.kinematics import (
    ClosestIkSolver,
    closest_ik_solution,
    ur5e_forward_kinematics,
)
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.models.ur5e import (
    UR5E_HOME_POSITIONS,
    UR5E_POSITION_LOWER,
    UR5E_POSITION_UPPER,
    AddUr5e,
)
from mirage_drake.systems.command_guard import CommandGuard
from mirage_drake.systems.incremental_mapping import IncrementalMapping
from mirage_drake.systems.mode_switcher import ModeSwitcher
from mirage_drake.systems.position_servo import PositionServo
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource
from mirage_drake.systems.ur_analytic_ik import UrAnalyticIK
from mirage_drake.systems.vertical_grasp_planner import VerticalGraspPlanner
from mirage_drake.systems.virtual_admittance import VirtualAdmittance

DT = 0.002
TICKS = 3000


def percentiles(samples_s) -> tuple[float, float]:
    us = 1e6 * np.asarray(samples_s)
    return float(np.percentile(us, 50)), float(np.percentile(us, 99))


def control_chain_ticks() -> tuple[list[float], list[float]]:
    """Wall and CPU time (this thread's) of each 2 ms tick of the chain, the hand circling
    with the clutch held. On a shared machine the wall time includes waiting for a core; the
    CPU time does not."""
    builder = DiagramBuilder()

    def hand(t):
        return OperatorInput(controller_position=[0.05 * np.sin(t), 1.2, 0.3 + 0.05 * np.cos(t)],
                             grip=True)

    source = builder.AddSystem(ScriptedOperatorSource(hand, rate=1 / DT))
    X0 = RigidTransform(ur5e_forward_kinematics(UR5E_HOME_POSITIONS)) @ X_FLANGE_TCP
    measured = builder.AddSystem(ConstantValueSource(_value(X0)))
    joints = builder.AddSystem(ConstantVectorSource(UR5E_HOME_POSITIONS))
    zero = builder.AddSystem(ConstantVectorSource([0.0]))
    objects = builder.AddSystem(ConstantValueSource(_value(np.array(
        [[0.1, 0.45, 0.025], [-0.2, 0.5, 0.025], [0.0, 0.6, 0.025], [0.25, 0.4, 0.025]]))))
    mapping = builder.AddSystem(IncrementalMapping())
    admittance = builder.AddSystem(VirtualAdmittance())
    planner = builder.AddSystem(VerticalGraspPlanner(0.013))
    mode = builder.AddSystem(ModeSwitcher())
    guard = builder.AddSystem(CommandGuard())  # The scenario's defaults.
    ik = builder.AddSystem(UrAnalyticIK())
    limiter = builder.AddSystem(PositionServo(
        initial_position=None, lower=UR5E_POSITION_LOWER, upper=UR5E_POSITION_UPPER,
        max_speed=np.full(6, 1.5), period=DT, feedthrough=True))
    builder.Connect(source.get_output_port(), mapping.GetInputPort("operator_input"))
    builder.Connect(measured.get_output_port(), mapping.GetInputPort("X_RT_measured"))
    builder.Connect(zero.get_output_port(), mapping.GetInputPort("paused"))
    builder.Connect(mapping.GetOutputPort("X_RT_desired"), admittance.GetInputPort("X_RT_desired"))
    builder.Connect(objects.get_output_port(), admittance.GetInputPort("objects_positions"))
    builder.Connect(zero.get_output_port(), admittance.GetInputPort("paused"))
    builder.Connect(admittance.GetOutputPort("X_RT_commanded"),
                    mode.GetInputPort("X_RT_commanded"))
    builder.Connect(source.get_output_port(), mode.GetInputPort("operator_input"))
    builder.Connect(measured.get_output_port(), mode.GetInputPort("X_RT_measured"))
    builder.Connect(measured.get_output_port(), planner.GetInputPort("X_RT_measured"))
    builder.Connect(planner.GetOutputPort("grasp_target"), mode.GetInputPort("grasp_target"))
    builder.Connect(mode.GetOutputPort("X_RT_desired"), guard.GetInputPort("X_RT_desired"))
    builder.Connect(measured.get_output_port(), guard.GetInputPort("X_RT_measured"))
    builder.Connect(guard.GetOutputPort("X_RT_guarded"), ik.GetInputPort("X_RT_desired"))
    builder.Connect(joints.get_output_port(), ik.GetInputPort("position_measured"))
    builder.Connect(ik.GetOutputPort("position_commanded"),
                    limiter.GetInputPort("position_commanded"))
    builder.Connect(joints.get_output_port(), limiter.GetInputPort("position_measured"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = simulator.get_context()
    ticks, cpu = [], []
    for _ in range(TICKS):
        # The wall clock inside the CPU clock: thread_time is a system call that stalls for
        # milliseconds now and then on a virtual machine, and must not be timed as the tick.
        start_cpu = time.thread_time()
        start = time.perf_counter()
        simulator.AdvanceTo(context.get_time() + DT)
        ticks.append(time.perf_counter() - start)
        cpu.append(time.thread_time() - start_cpu)
    assert ik.GetOutputPort("status").Eval(ik.GetMyContextFromRoot(context))[0] == 0
    return ticks, cpu


def _value(x):
    return AbstractValue.Make(x)


class _EmptyStage(LeafSystem):
    """A System shaped like the chain's (input, periodic unrestricted update, cache entry for
    the next state, feedthrough output) that does no work: the framework's share of a tick."""

    def __init__(self):
        super().__init__()
        self._input = self.DeclareAbstractInputPort("X_in", _value(RigidTransform()))
        self._state = self.DeclareDiscreteState(8)
        self.DeclarePeriodicUnrestrictedUpdateEvent(DT, 0.0, self._Update)
        self._next = self.DeclareCacheEntry("next", ValueProducer(
            allocate=lambda: _value(RigidTransform()),
            calc=lambda c, value: value.set_value(self._input.Eval(c))),
            {self.all_input_ports_ticket(), self.xd_ticket()})
        self.DeclareAbstractOutputPort("X_out", lambda: _value(RigidTransform()),
                                       lambda c, o: o.set_value(self._next.Eval(c)),
                                       prerequisites_of_calc={self._next.ticket()})

    def _Update(self, context, state) -> None:
        self._next.Eval(context)
        state.get_mutable_discrete_state(self._state).SetFromVector(np.zeros(8))


def framework_floor_ticks(stages: int = 7) -> list[float]:
    """Wall time of each tick of ``stages`` empty Systems in a chain (the chain has six plus
    its operator source)."""
    builder = DiagramBuilder()
    previous = builder.AddSystem(ConstantValueSource(_value(RigidTransform()))).get_output_port()
    for _ in range(stages):
        stage = builder.AddSystem(_EmptyStage())
        builder.Connect(previous, stage.get_input_port())
        previous = stage.get_output_port()
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = simulator.get_context()
    ticks = []
    for _ in range(TICKS):
        start = time.perf_counter()
        simulator.AdvanceTo(context.get_time() + DT)
        ticks.append(time.perf_counter() - start)
    return ticks


def ik_poses(n=1000, seed=0):
    """Reachable flange poses along a random walk from the home pose, with the previous joints
    as the reference (what a control loop asks)."""
    rng = np.random.default_rng(seed)
    q = UR5E_HOME_POSITIONS.copy()
    pairs = []
    for _ in range(n):
        q_next = q + rng.normal(scale=0.01, size=6)
        pairs.append((ur5e_forward_kinematics(q_next), q))
        q = q_next
    return pairs


def time_each(function, pairs) -> list[float]:
    return time_interleaved([function], pairs)[0]


def time_interleaved(functions, pairs, rounds: int = 5) -> list[list[float]]:
    """Each function's time per pose, the functions taking turns on every pose, over
    ``rounds`` passes: a machine whose speed drifts (a virtual one's does) slows them alike."""
    samples = [[] for _ in functions]
    for _ in range(rounds):
        for X, q in pairs:
            for function, times in zip(functions, samples, strict=True):
                start = time.perf_counter()
                function(X, q)
                times.append(time.perf_counter() - start)
    return samples


def drake_numerical_ik():
    plant = MultibodyPlant(0.0)
    ur5e = AddUr5e(plant, (np.zeros(6), np.zeros(6)))
    plant.Finalize()
    context = plant.CreateDefaultContext()

    def solve(X, q):
        ik = InverseKinematics(plant, context)
        X = RigidTransform(X)
        ik.AddPositionConstraint(ur5e.flange_frame, [0, 0, 0], plant.world_frame(),
                                 X.translation() - 1e-5, X.translation() + 1e-5)
        ik.AddOrientationConstraint(ur5e.flange_frame, RotationMatrix(), plant.world_frame(),
                                    X.rotation(), 1e-4)
        result = Solve(ik.prog(), q)
        return result.GetSolution(ik.q()) if result.is_success() else None

    return solve


def main() -> None:
    pairs = ik_poses()
    chain_wall, chain_cpu = control_chain_ticks()
    chain, chain_cpu = percentiles(chain_wall), percentiles(chain_cpu)
    floor = percentiles(framework_floor_ticks())
    limited = ClosestIkSolver(UR5E_POSITION_LOWER, UR5E_POSITION_UPPER)
    ours, ours_limited, theirs = (percentiles(times) for times in time_interleaved(
        [closest_ik_solution, limited.Solve,
         lambda X, q: ur_analytic_ik.ur5e.inverse_kinematics_closest(X, *q)], pairs))
    numerical_solve = drake_numerical_ik()
    numerical = percentiles(time_each(numerical_solve, pairs[:200]))
    print(f"control tick benchmark ({TICKS} ticks at 500 Hz; IK on {len(pairs)} poses)")
    print(f"{'':58s} {'p50 us':>9s} {'p99 us':>9s}")
    rows = [
        ("one control tick: mapping, VA, modes, guard, IK, limiter", chain),
        ("  the same ticks, CPU time of this thread", chain_cpu),
        ("  floor: 7 empty Systems of the same shape (framework)", floor),
        ("IK alone: mirage_drake closest_ik_solution (Python)", ours),
        ("  with the UR5e's joint limits, as UrAnalyticIK runs it", ours_limited),
        ("compared: ur-analytic-ik inverse_kinematics_closest (C++)", theirs),
        ("compared: Drake InverseKinematics, numerical, warm start", numerical),
        ("budget: the control period", (2000.0, 2000.0)),
    ]
    for name, (p50, p99) in rows:
        print(f"{name:58s} {p50:9.1f} {p99:9.1f}")
    print(f"IK with limits against ur-analytic-ik (the poses taken in turns, {len(pairs)} poses x "
          f"5): {ours_limited[0] / theirs[0]:.2f}x at p50, {ours_limited[1] / theirs[1]:.2f}x at "
          "p99 (issue 12: within 1.5x)")


if __name__ == "__main__":
    main()
