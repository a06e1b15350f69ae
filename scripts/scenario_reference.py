#!/usr/bin/env python3
"""Writes the field reference of docs/scenario.md from mirage_drake/scenario.py.

Every field of ``Scenario``, section by section, with its type, its default and the comment
that documents it in the source (its unit and range), and which Drake config each section
corresponds to. ``tests/test_docs.py`` checks that the page holds what this prints, so the
reference cannot drift from the code: after changing a field, run

    .venv/bin/python scripts/scenario_reference.py --write
"""

import argparse
import ast
import dataclasses
import typing
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "mirage_drake" / "scenario.py"
PAGE = ROOT / "docs" / "scenario.md"
MARK = "<!-- The reference below is written by scripts/scenario_reference.py: do not edit. -->"
DRAKE = "https://drake.mit.edu/pydrake/"
# Which Drake config a section stands for (its own fields named as Drake names them).
DRAKE_CONFIGS = {
    "physics": f"the contact settings of Drake's [`MultibodyPlantConfig`]({DRAKE}"
               "pydrake.multibody.plant.html#pydrake.multibody.plant.MultibodyPlantConfig): "
               "`plant_time_step` is its `time_step`, `contact_model`, "
               "`discrete_contact_approximation` and `sap_near_rigid_threshold` its own, "
               "`sampled_output_ports` its `use_sampled_output_ports`; the collision filter "
               "and the shapes are this project's",
    "camera": f"the fields of Drake's [`CameraConfig`]({DRAKE}"
              "pydrake.systems.sensors.html#pydrake.systems.sensors.CameraConfig) that the "
              "operator's view needs: `width`, `height`, `fov_y` (here in degrees), "
              "`clipping` (`near`, `far`), and its pose `X_PB` given as an eye and a target",
    "visualization": f"the Meshcat part of Drake's [`VisualizationConfig`]({DRAKE}"
                     "pydrake.visualization.html#pydrake.visualization.VisualizationConfig): "
                     "`publish_period`, `publish_proximity` (`show_collision_geometry`), "
                     "`publish_contacts` (`show_contact_forces`)",
}


def _Comments(source_lines: list[str], node: ast.AnnAssign) -> str:
    """The comment lines right above a field and the comment at the end of its line(s)."""
    above = []
    line = node.lineno - 2
    while line >= 0 and source_lines[line].strip().startswith("#"):
        above.insert(0, source_lines[line].strip().lstrip("#").strip())
        line -= 1
    after = []
    for number in range(node.lineno - 1, node.end_lineno):
        code = source_lines[number]
        if "#" in code and not code.strip().startswith("#"):
            after.append(code.split("#", 1)[1].strip())
    return " ".join(above + after)


def _FieldComments() -> dict[str, dict[str, str]]:
    source = SOURCE.read_text()
    lines = source.splitlines()
    found = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.ClassDef):
            found[node.name] = {item.target.id: _Comments(lines, item) for item in node.body
                                if isinstance(item, ast.AnnAssign)}
    return found


def _TypeName(annotation) -> str:
    if dataclasses.is_dataclass(annotation):
        return annotation.__name__
    if typing.get_origin(annotation) is list:
        return f"list[{_TypeName(typing.get_args(annotation)[0])}]"
    return getattr(annotation, "__name__", str(annotation))


def _Default(value) -> str:
    if dataclasses.is_dataclass(value):
        return ""
    if isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
        return f"{len(value)} ({', '.join(getattr(v, 'name', '?') for v in value)})"
    text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
    return text.removesuffix("\n...").replace("|", "\\|")


def _Sections(cls, instance, path, comments):
    """(path, class, rows) for ``cls`` and each config nested in it, depth first."""
    rows, nested = [], []
    for field in dataclasses.fields(cls):
        value = getattr(instance, field.name)
        kind = field.type
        name = f"{path}.{field.name}" if path else field.name
        if dataclasses.is_dataclass(kind):
            nested.append((name, kind, value))
            rows.append((field.name, kind.__name__, "", f"see [`{name}`](#{_Anchor(name)})"))
            continue
        inner = typing.get_args(kind)[0] if typing.get_origin(kind) is list else None
        if inner is not None and dataclasses.is_dataclass(inner):
            nested.append((name + "[]", inner, value[0] if value else inner()))
        rows.append((field.name, _TypeName(kind), _Default(value),
                     comments.get(cls.__name__, {}).get(field.name, "")))
    yield path, cls, rows
    for name, kind, value in nested:
        yield from _Sections(kind, value, name, comments)


def _Anchor(path: str) -> str:
    return path.replace(".", "").replace("[]", "").lower()


def Reference() -> str:
    from mirage_drake.scenario import Scenario

    comments = _FieldComments()
    out = [MARK, ""]
    for path, cls, rows in _Sections(Scenario, Scenario(), "", comments):
        title = path or "the top level"
        out.append(f"### `{title}` {{#{_Anchor(path) or 'top'}}}")
        out.append("")
        doc = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n    ", " ")
        out.append(f"`{cls.__name__}`: {doc}")
        section = path.split(".")[0] if path else ""
        if path in DRAKE_CONFIGS:
            out.append(f"Drake: {DRAKE_CONFIGS[path]}.")
        elif section and path == section:
            out.append("Drake has no config for this: it is this project's own.")
        out.append("")
        out.append("| field | type | default | what it is |")
        out.append("|---|---|---|---|")
        for name, kind, default, text in rows:
            shown = f"`{default}`" if default else ""
            text = text.replace("|", "\\|")
            out.append(f"| `{name}` | {kind} | {shown} | {text} |")
        out.append("")
    return "\n".join(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite docs/scenario.md's "
                        "reference (the page's text above it is kept)")
    args = parser.parse_args()
    reference = Reference()
    if not args.write:
        print(reference)
        return 0
    page = PAGE.read_text()
    head = page.split(MARK)[0].rstrip() + "\n\n"
    PAGE.write_text(head + reference)
    print(f"wrote {PAGE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
