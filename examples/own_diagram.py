"""Your own diagram: the teleop diagram (with its simulated station) in your DiagramBuilder,
beside a System of your own.

The most common thing a Drake user does with a library of Systems: add its diagram to a
builder of one's own, connect a System of one's own to its exported ports, and simulate the
whole. Here the System of your own is a small controller-side monitor, ``ClearanceMonitor``:
it reads the TCP pose (``X_RT_measured``) and the cubes (``objects.positions``) and outputs
the TCP's clearance above the nearest cube's top, in metres, sampled at 10 Hz into its state
(so it is a plain Drake LeafSystem with a periodic update, as the package's own Systems are).
A scripted operator holds the clutch and moves the hand down toward the table.

    .venv/bin/python examples/own_diagram.py               # about 10 s
    .venv/bin/python examples/own_diagram.py --meshcat     # watch it (prints the URL)
    .venv/bin/python examples/own_diagram.py --short --out /tmp/own   # what the test runs
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from mirage_drake import LoadScenario, MakeTeleopDiagram
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource


class ClearanceMonitor(LeafSystem):
    """The TCP's height above the top of the nearest cube (m), sampled every ``period``.

    Ports:
        input ``X_RT_measured`` (RigidTransform), ``objects_positions`` ((n, 3), m; cube
            centres).
        output ``clearance`` (1, m; from the state: no direct feedthrough).
    """

    def __init__(self, cube_size: float, period: float = 0.1):
        super().__init__()
        self._half = cube_size / 2
        self._tcp = self.DeclareAbstractInputPort("X_RT_measured",
                                                  AbstractValue.Make(RigidTransform()))
        self._cubes = self.DeclareAbstractInputPort("objects_positions",
                                                    AbstractValue.Make(np.zeros((0, 3))))
        state = self.DeclareDiscreteState([np.inf])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Sample)
        self.DeclareStateOutputPort("clearance", state)

    def _Sample(self, context, discrete_state) -> None:
        p = self._tcp.Eval(context).translation()
        cubes = np.reshape(self._cubes.Eval(context), (-1, 3))
        nearest = cubes[np.argmin(np.linalg.norm(cubes[:, :2] - p[:2], axis=1))]
        discrete_state.get_mutable_vector().SetAtIndex(0, p[2] - (nearest[2] + self._half))


def Hand(t: float) -> OperatorInput:
    """Clutch held; the hand 40 cm down over two seconds (headset frame: y up)."""
    return OperatorInput(controller_position=[0.0, 1.2 - 0.2 * np.clip(t, 0.0, 2.0), 0.3],
                         grip=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshcat", action="store_true", help="draw in Meshcat (prints its URL)")
    parser.add_argument("--short", action="store_true", help="a shorter run (CI)")
    parser.add_argument("--out", type=Path, help="output folder (default: a temporary one)")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="mirage_own_diagram_"))
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat() if args.meshcat else None
    if meshcat is not None:
        print(f"Meshcat: {meshcat.web_url()}")

    scenario = LoadScenario(data="teleop: {condition: va}")
    builder = DiagramBuilder()
    teleop = builder.AddNamedSystem("teleop", MakeTeleopDiagram(
        scenario, meshcat, source=ScriptedOperatorSource(Hand)))
    monitor = builder.AddNamedSystem("clearance", ClearanceMonitor(scenario.cubes.size))
    builder.Connect(teleop.GetOutputPort("X_RT_measured"),
                    monitor.GetInputPort("X_RT_measured"))
    builder.Connect(teleop.GetOutputPort("objects.positions"),
                    monitor.GetInputPort("objects_positions"))
    builder.ExportOutput(monitor.GetOutputPort("clearance"), "clearance")
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    duration = 1.5 if args.short else 3.0  # s simulated
    samples = []
    while context.get_time() < duration - 1e-9:
        simulator.AdvanceTo(context.get_time() + 0.1)
        samples.append([context.get_time(),
                        float(diagram.GetOutputPort("clearance").Eval(context)[0])])
    (out / "clearance.json").write_text(json.dumps(samples))
    first, last = samples[0][1], samples[-1][1]
    print(f"the diagram: {len(diagram.GetSystems())} systems at the top level (the teleop "
          "diagram and yours)")
    print(f"the TCP's clearance above the nearest cube went from {100 * first:.1f} cm to "
          f"{100 * last:.1f} cm in {context.get_time():.1f} s simulated")
    print(f"samples: {out / 'clearance.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
