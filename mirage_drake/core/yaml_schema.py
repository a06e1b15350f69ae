"""Checking a YAML document against a dataclass schema, naming the offending field.

Drake's ``yaml_load_typed`` names neither the path of an unknown field nor that of a badly typed
value; the scenario and the operator profiles check a document here first, so a user reads
``unknown field 'cubes.placement.bogus'`` or ``camera.width = 1.5 must be of type int``.
"""

import dataclasses
import types
import typing


def SchemaProblem(node, schema, path: str) -> str | None:
    """Describes the first place where ``node`` does not fit ``schema``, or returns None."""
    where = path or "the top level"
    if dataclasses.is_dataclass(schema):
        if not isinstance(node, dict):
            return f"{where} must be a mapping of fields, not {node!r}."
        hints = typing.get_type_hints(schema)
        for key, value in node.items():
            if key not in hints:
                known = ", ".join(hints)
                return f"unknown field '{join_field_path(path, key)}' (fields here: {known})."
            problem = SchemaProblem(value, hints[key], join_field_path(path, key))
            if problem:
                return problem
        return None
    origin, args = typing.get_origin(schema), typing.get_args(schema)
    if origin in (typing.Union, types.UnionType):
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
