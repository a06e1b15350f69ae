"""The scenario: every setting of a station, loaded from YAML over the defaults.

A scenario file holds one mapping whose keys are the fields of ``Scenario``; every field has a
default, so a file only names what it changes. ``LoadScenario()`` with no argument gives the
default scenario shipped in the package (``mirage_drake/scenarios/default.yaml``). Where Drake
has a config for a part, the scenario holds Drake's own (``plant``, ``simulator``,
``camera.sensor``, ``visualization``); the rest are this package's dataclasses.

``types`` holds the fields, ``loading`` reads files, ``checks`` checks values, ``changes``
knows the fields that moved and rewrites an older file.
"""

from mirage_drake.scenario.checks import ValidateScenario
from mirage_drake.scenario.loading import (
    DEFAULT_SCENARIO_FILE,
    LoadScenario,
    PackagedScenarioFile,
    PackagedScenarios,
    UpgradeStoredScenario,
)
from mirage_drake.scenario.types import *  # noqa: F403 (the fields' types, one namespace)
from mirage_drake.scenario.types import __all__ as _TYPES

__all__ = ["DEFAULT_SCENARIO_FILE", "LoadScenario", "PackagedScenarioFile", "PackagedScenarios",
           "UpgradeStoredScenario", "ValidateScenario", *_TYPES]
