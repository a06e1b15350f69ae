"""One way to make a Simulator: Drake's, configured by the scenario's ``simulator`` section.

Every command's simulator comes from here, so ``simulator`` in a scenario file (Drake's
SimulatorConfig: ``target_realtime_rate``, ``publish_every_time_step``, the integrator) means
the same everywhere.
"""

from __future__ import annotations

from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import Diagram

__all__ = ["MakeSimulator"]


def MakeSimulator(diagram: Diagram, config: SimulatorConfig) -> Simulator:
    """A Simulator of ``diagram`` with Drake's ``ApplySimulatorConfig(config, ...)``.

    The station is discrete (the plant steps at ``plant.time_step``), so the integrator
    settings change nothing in a run's results; ``target_realtime_rate`` paces it (0: as fast
    as it can).
    """
    simulator = Simulator(diagram)
    ApplySimulatorConfig(config, simulator)
    return simulator
