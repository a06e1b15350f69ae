"""MIRAGE on Drake: shared-control VR teleoperation of a UR5e with a Robotiq 2F-85.

The package builds every part of the paper's framework as a Drake System. What a user imports
first is here::

    from mirage_drake import LoadScenario, MakeStation, MakeTeleopDiagram

- ``LoadScenario``: the scenario (``mirage_drake.scenario``), from a packaged name, a file or text.
- ``MakeStation``: the simulated station (``mirage_drake.station.simulated``).
- ``MakeHardwareStation``: the real one, with the same ports (``mirage_drake.station.hardware``).
- ``MakeTeleopDiagram``: the operator source, the assistance and the IK around a station
  (``mirage_drake.station.teleop``).
- ``MakeOperatorSource``: the operator source the scenario names (``scenario.operator``: the
  Meshcat keyboard, a network headset, a recording, the simulated operator;
  ``mirage_drake.station.operator_source``).

The layers and what each may import are in ``docs/layout.md``.
"""

from importlib import import_module

from mirage_drake.core.version import __version__

# Each name is imported when first used, so `import mirage_drake` (and `mirage --help`) does not
# load Drake.
_EXPORTS = {
    "LoadScenario": "mirage_drake.scenario",
    "MakeStation": "mirage_drake.station.simulated",
    "MakeHardwareStation": "mirage_drake.station.hardware",
    "MakeTeleopDiagram": "mirage_drake.station.teleop",
    "MakeOperatorSource": "mirage_drake.station.operator_source",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mirage_drake' has no attribute {name!r}")
