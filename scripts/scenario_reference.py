#!/usr/bin/env python3
"""Writes the field reference of docs/scenario.md from mirage_drake/scenario/types.py.

Every field of ``Scenario``, section by section, with its type, its default and the comment
that documents it in the source (its unit and range), and which Drake config each section
corresponds to; for Drake's own configs, every field with the value the scenario gives it
(set here, or Drake's default). ``tests/test_docs.py`` checks that the page holds what this
prints, so the reference cannot drift from the code: after changing a field, run

    .venv/bin/python scripts/scenario_reference.py --write
"""

import argparse
import ast
import dataclasses
import types
import typing
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "mirage_drake" / "scenario" / "types.py"
PAGE = ROOT / "docs" / "scenario.md"
MARK = "<!-- The reference below is written by scripts/scenario_reference.py: do not edit. -->"
DRAKE = "https://drake.mit.edu/pydrake/"
# Drake's own configs the scenario holds, and where Drake documents each.
DRAKE_PAGES = {
    "MultibodyPlantConfig":
        "pydrake.multibody.plant.html#pydrake.multibody.plant.MultibodyPlantConfig",
    "SimulatorConfig": "pydrake.systems.analysis.html#pydrake.systems.analysis.SimulatorConfig",
    "CameraConfig": "pydrake.systems.sensors.html#pydrake.systems.sensors.CameraConfig",
    "VisualizationConfig": "pydrake.visualization.html#pydrake.visualization.VisualizationConfig",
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
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return " or ".join(_TypeName(arg) for arg in typing.get_args(annotation))
    return getattr(annotation, "__name__", str(annotation))


def _Default(value) -> str:
    if dataclasses.is_dataclass(value):
        return ""
    if isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
        return f"{len(value)} ({', '.join(getattr(v, 'name', '?') for v in value)})"
    text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
    return text.removesuffix("\n...").replace("|", "\\|")


def _IsDrakeConfig(kind) -> bool:
    return getattr(kind, "__name__", "") in DRAKE_PAGES


def _DrakeRows(value) -> list[tuple[str, str, str, str]]:
    """One row per field of Drake's config ``value``: its value here, and whether the scenario
    sets it or keeps Drake's default."""
    from pydrake.common.yaml import yaml_dump_typed

    from mirage_drake.core.yaml_schema import LoadYamlKeepingTags, Tagged

    here = LoadYamlKeepingTags(yaml_dump_typed(value))
    drake = LoadYamlKeepingTags(yaml_dump_typed(type(value)()))
    rows = []
    for field in type(value).__fields__:
        mine = here.get(field.name)
        shown = (f"!{mine.tag} {_Default(mine.value)}" if isinstance(mine, Tagged)
                 else _Default(mine))
        origin = "set here" if mine != drake.get(field.name) else "Drake's default"
        rows.append((field.name, _TypeName(field.type), shown, origin))
    return rows


def _Sections(cls, instance, path, comments):
    """(path, class, rows) for ``cls`` and each config nested in it, depth first."""
    rows, nested = [], []
    for field in dataclasses.fields(cls):
        value = getattr(instance, field.name)
        kind = field.type
        name = f"{path}.{field.name}" if path else field.name
        if _IsDrakeConfig(kind):
            nested.append((name, kind, value, field.default_factory.__doc__ or ""))
            rows.append((field.name, kind.__name__, "",
                         f"Drake's own: see [`{name}`](#{_Anchor(name)}). "
                         + comments.get(cls.__name__, {}).get(field.name, "")))
            continue
        if dataclasses.is_dataclass(kind):
            nested.append((name, kind, value, ""))
            rows.append((field.name, kind.__name__, "", f"see [`{name}`](#{_Anchor(name)})"))
            continue
        choices = [arg for arg in typing.get_args(kind) if dataclasses.is_dataclass(arg)]
        if typing.get_origin(kind) in (typing.Union, types.UnionType) and choices:
            # A tagged choice: one section per kind, the default's values in it.
            for choice in choices:
                shown = value if isinstance(value, choice) else choice()
                nested.append((f"{name} !{choice.__name__}", choice, shown, ""))
            links = ", ".join(f"[`!{c.__name__}`](#{_Anchor(f'{name} !{c.__name__}')})"
                              for c in choices)
            rows.append((field.name, "one of " + links, f"!{type(value).__name__}",
                         comments.get(cls.__name__, {}).get(field.name, "")))
            continue
        inner = typing.get_args(kind)[0] if typing.get_origin(kind) is list else None
        if inner is not None and dataclasses.is_dataclass(inner):
            nested.append((name + "[]", inner, value[0] if value else inner(), ""))
        rows.append((field.name, _TypeName(kind), _Default(value),
                     comments.get(cls.__name__, {}).get(field.name, "")))
    yield path, cls, rows, ""
    for name, kind, value, why in nested:
        if _IsDrakeConfig(kind):
            yield name, kind, _DrakeRows(value), why
        else:
            yield from _Sections(kind, value, name, comments)


def _Paragraphs(docstring: str) -> str:
    """A default factory's docstring as Markdown: its first line, then its list."""
    lines = [line.strip() for line in docstring.strip().splitlines()]
    out, item = [], None
    for line in lines:
        if line.startswith("- "):
            if item is not None:
                out.append(item)
            item = line
        elif item is not None and line:
            item += " " + line
        elif line:
            out.append(line if not out or out[-1].startswith("- ") else out.pop() + " " + line)
    if item is not None:
        out.append(item)
    return "\n".join(out)


def _Anchor(path: str) -> str:
    return path.replace(".", "").replace("[]", "").replace(" !", "-").lower()


def Reference() -> str:
    from mirage_drake.scenario import Scenario

    comments = _FieldComments()
    out = [MARK, ""]
    for path, cls, rows, why in _Sections(Scenario, Scenario(), "", comments):
        title = path or "the top level"
        out.append(f"### `{title}` {{#{_Anchor(path) or 'top'}}}")
        out.append("")
        if _IsDrakeConfig(cls):
            out.append(f"Drake's own [`{cls.__name__}`]({DRAKE}{DRAKE_PAGES[cls.__name__]}), "
                       "every field as Drake names and documents it; the default column is the "
                       "value the scenario gives it.")
            if why:
                out.append("")
                out.append(_Paragraphs(why))
        else:
            doc = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n    ", " ")
            out.append(f"`{cls.__name__}`: {doc}")
            if path and "." not in path:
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
