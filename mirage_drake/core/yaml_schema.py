"""Checking a YAML document against a dataclass schema, naming the offending field.

Drake's ``yaml_load_typed`` names neither the path of an unknown field nor that of a badly typed
value; the scenario and the operator profiles check a document here first, so a user reads
``unknown field 'cubes.placement.bogus'`` or ``camera.sensor.width = 1.5 must be of type int``.
A schema may hold Drake's own configs (their ``__fields__``) and tagged unions (``!Name`` in
YAML picks the alternative of that class name, as Drake's loader does).
"""

import dataclasses
import types
import typing

import yaml  # PyYAML, a dependency of Drake's Python package.


@dataclasses.dataclass(frozen=True)
class Tagged:
    """A YAML node written with a tag (``!FovDegrees {y: 60}``): the tag's name and its value."""

    tag: str
    value: object


class _TagKeepingLoader(yaml.SafeLoader):
    """PyYAML's safe loader, keeping ``!Name`` tags as ``Tagged`` instead of refusing them."""


def _ConstructTagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        value = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        value = loader.construct_sequence(node, deep=True)
    else:
        value = loader.construct_scalar(node)
    return Tagged(tag_suffix, value)


_TagKeepingLoader.add_multi_constructor("!", _ConstructTagged)


def LoadYamlKeepingTags(text: str):
    """``yaml.safe_load`` that reads ``!Name`` tags (as ``Tagged``) where it would refuse them."""
    return yaml.load(text, Loader=_TagKeepingLoader)  # noqa: S506 (a safe loader's subclass)


class _TagKeepingDumper(yaml.SafeDumper):
    """PyYAML's safe dumper, writing ``Tagged`` values as ``!Name {...}``."""


_TagKeepingDumper.add_representer(Tagged, lambda dumper, node: dumper.represent_mapping(
    "!" + node.tag, dict(node.value), flow_style=True))


def DumpYamlKeepingTags(document) -> str:
    """YAML text of plain data in which ``Tagged`` values are written with their tags (the
    inverse of ``LoadYamlKeepingTags`` for mappings), in the document's own order."""
    return yaml.dump(document, Dumper=_TagKeepingDumper, sort_keys=False,
                     default_flow_style=None, width=100)


def _Fields(schema) -> dict | None:
    """A record type's fields and their types: a dataclass's, or a Drake config's
    (``__fields__``), or None for any other type."""
    if dataclasses.is_dataclass(schema):
        return typing.get_type_hints(schema)
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") and hasattr(f, "type")
                                         for f in fields):
        return {f.name: f.type for f in fields}
    return None


def SchemaProblem(node, schema, path: str) -> str | None:
    """Describes the first place where ``node`` does not fit ``schema``, or returns None."""
    where = path or "the top level"
    origin, args = typing.get_origin(schema), typing.get_args(schema)
    if isinstance(node, Tagged):
        if origin not in (typing.Union, types.UnionType):
            return f"{where} has the tag !{node.tag}, but it is not a choice of types."
        chosen = [arg for arg in args if getattr(arg, "__name__", None) == node.tag]
        if not chosen:
            names = ", ".join(f"!{arg.__name__}" for arg in args if _Fields(arg) is not None)
            return f"{where} has the tag !{node.tag}; the choices here: {names}."
        return SchemaProblem(node.value, chosen[0], path)
    hints = _Fields(schema)
    if hints is not None:
        if not isinstance(node, dict):
            return f"{where} must be a mapping of fields, not {node!r}."
        for key, value in node.items():
            if key not in hints:
                known = ", ".join(hints)
                return f"unknown field '{join_field_path(path, key)}' (fields here: {known})."
            problem = SchemaProblem(value, hints[key], join_field_path(path, key))
            if problem:
                return problem
        return None
    if origin in (typing.Union, types.UnionType):
        records = [arg for arg in args if _Fields(arg) is not None]
        if isinstance(node, dict) and records:  # Untagged: the first alternative, as Drake.
            return SchemaProblem(node, records[0], path)
        if any(SchemaProblem(node, arg, path) is None for arg in args):
            return None
        return f"{where} = {node!r} has the wrong type; expected {schema}."
    if origin is list:
        if not isinstance(node, list):
            return f"{where} = {node!r} must be a list."
        for i, item in enumerate(node):
            problem = SchemaProblem(item, args[0], f"{path}[{i}]")
            if problem:
                return problem
        return None
    if origin is dict:
        if not isinstance(node, dict):
            return f"{where} = {node!r} must be a mapping."
        for key, item in node.items():
            problem = SchemaProblem(item, args[1], join_field_path(path, key))
            if problem:
                return problem
        return None
    accepted = {float: (int, float), int: (int,), bool: (bool,), str: (str,),
                type(None): (type(None),)}.get(schema)
    if accepted is None:
        return None  # A type this check does not know: Drake's loader decides.
    if schema is float and isinstance(node, str):
        try:  # PyYAML reads 1e7 as a string; Drake's loader reads it as a number.
            float(node)
            return None
        except ValueError:
            pass
    if isinstance(node, bool) and schema is not bool or not isinstance(node, accepted):
        return f"{where} = {node!r} must be of type {schema.__name__}."
    return None


def join_field_path(path: str, key) -> str:
    """``a.b`` + ``c`` -> ``a.b.c`` (the top level has no prefix)."""
    return f"{path}.{key}" if path else str(key)
