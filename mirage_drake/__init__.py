"""MIRAGE on Drake: shared-control VR teleoperation of a UR5e with a Robotiq 2F-85.

The package builds every part of the paper's framework as a Drake System. Start with
``mirage_drake.scenario.LoadScenario`` and ``mirage_drake.station.MakeStation``.
"""

__version__ = "0.1.0"
