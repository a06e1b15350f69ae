"""Loading a scenario: the packaged files, YAML over the defaults, checked field by field."""

# No "from __future__ import annotations": yaml_load_typed reads the real field types.

from importlib import resources
from pathlib import Path

import yaml  # PyYAML, a dependency of Drake's Python package.
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mirage_drake.core.errors import ScenarioError
from mirage_drake.core.yaml_schema import DumpYamlKeepingTags, LoadYamlKeepingTags, SchemaProblem
from mirage_drake.scenario.changes import MigrateScenarioText, OldFieldProblem, OldFields
from mirage_drake.scenario.checks import ValidateScenario
from mirage_drake.scenario.types import Scenario

DEFAULT_SCENARIO_FILE = "default.yaml"


def PackagedScenarios() -> list[str]:
    """The names of the scenarios shipped in ``mirage_drake/scenarios`` (``default``, the
    clutter ones), each loadable by name: ``LoadScenario(filename="clutter8")``."""
    folder = resources.files("mirage_drake.scenarios")
    return sorted(entry.name.removesuffix(".yaml") for entry in folder.iterdir()
                  if entry.name.endswith(".yaml"))


def PackagedScenarioFile(name: str) -> Path:
    """The file of the packaged scenario ``name`` (see ``PackagedScenarios``)."""
    return Path(str(resources.files("mirage_drake.scenarios") / f"{name}.yaml"))


def LoadScenario(*, filename: str | Path | None = None, data: str | None = None,
                 overrides: dict | None = None) -> Scenario:
    """Loads a scenario from a YAML file or a YAML string, over the defaults.

    A loaded scenario is not changed afterwards by anything in this package: a command's flags,
    a study's condition and a run's seed are ``overrides`` given here, and a runner that needs
    another value works on its own copy.

    Args:
        filename: A YAML file, or the name of one shipped in the package (``clutter6``,
            ``clutter8``; see ``PackagedScenarios``) where no such file exists. With neither
            argument (nor ``data``), the default scenario of the package.
        data: YAML text (for tests and ``--scenario-text``). Applied after ``filename``.
        overrides: Nested fields, e.g. ``{"seed": 3, "teleop": {"condition": "va"}}``,
            applied last and checked like the file's. A choice between kinds is a
            ``Tagged`` value (``core.yaml_schema``): ``{"hardware": {"gripper": {"link":
            Tagged("NoGripper", {})}}}``.

    Raises:
        ScenarioError: The file is missing or not YAML, a field is unknown or has the wrong
            type, or a value is out of range. The message names the field by its full path.
    """
    if filename is None and data is None:
        filename = PackagedScenarioFile(DEFAULT_SCENARIO_FILE.removesuffix(".yaml"))
    scenario = Scenario()
    sources = []
    if filename is not None:
        if not Path(filename).is_file() and str(filename) in PackagedScenarios():
            filename = PackagedScenarioFile(str(filename))
        if not Path(filename).is_file():
            raise ScenarioError(f"Scenario file {filename} does not exist (the scenarios "
                                f"shipped in the package, by name: "
                                f"{', '.join(PackagedScenarios())}).")
        sources.append((str(filename), Path(filename).read_text()))
    if data is not None:
        sources.append(("<data>", data))
    if overrides:
        sources.append(("<overrides>", DumpYamlKeepingTags(overrides)))
    for name, text in sources:
        try:
            document = LoadYamlKeepingTags(text)
        except yaml.YAMLError as e:
            raise ScenarioError(f"Scenario {name} is not valid YAML: {e}") from e
        if document is None:
            continue
        old = OldFieldProblem(document)
        if old:
            raise ScenarioError(f"Scenario {name} is written for an older version: {old}")
        # Drake's loader names neither the path of an unknown field nor that of a badly typed
        # one, so the document is checked against the schema first.
        problem = SchemaProblem(document, Scenario, "")
        if problem:
            raise ScenarioError(f"Invalid scenario {name}: {problem}")
        try:
            scenario = yaml_load_typed(schema=Scenario, data=text, defaults=scenario)
        except RuntimeError as e:  # What the schema check above does not know (Drake's types).
            raise ScenarioError(f"Invalid scenario {name}: {e}") from e
    ValidateScenario(scenario)
    return scenario


def UpgradeStoredScenario(text: str) -> str:
    """A scenario that a study folder or a dataset stored (YAML text), in today's fields.

    A text written before fields moved into Drake's configs (``changes.py``) comes back as
    today's full scenario (``yaml_dump_typed``), so those folders still resume, reuse and
    reproduce; a text of today's fields comes back unchanged.
    """
    try:
        document = LoadYamlKeepingTags(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"A stored scenario is not valid YAML: {e}") from e
    if not OldFields(document):
        return text
    return yaml_dump_typed(LoadScenario(data=MigrateScenarioText(text)))
