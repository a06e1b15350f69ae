"""A base for the frozen dataclasses kept in Drake abstract state.

Drake copies abstract state values (with ``copy.deepcopy`` for Python objects) whenever it
clones state, every control tick. The state classes here are frozen and their fields are never
mutated (updates build a new value with ``evolve``), so a copy can be the value itself:
deep-copying RigidTransforms and arrays was the largest cost of a control tick.
"""

from __future__ import annotations

import dataclasses

_FIELD_NAMES: dict[type, frozenset[str]] = {}


class Immutable:
    """Makes ``copy.copy``/``copy.deepcopy`` return the object itself (it is never mutated)."""

    __slots__ = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def evolve(self, **changes):
        """``dataclasses.replace(self, **changes)`` at a third of its cost (the 500 Hz path
        builds several a tick): the fields are copied, not passed through ``__init__`` (the
        classes here have no ``__post_init__``), and anything cached on the object that is
        not a field (``OperatorInput``'s finiteness) is left behind."""
        cls = type(self)
        names = _FIELD_NAMES.get(cls)
        if names is None:
            names = _FIELD_NAMES[cls] = frozenset(f.name for f in dataclasses.fields(cls))
        if not names.issuperset(changes):
            raise TypeError(f"{cls.__name__} has no field(s) {sorted(set(changes) - names)}")
        new = object.__new__(cls)
        copied, own = new.__dict__, self.__dict__
        if len(own) == len(names):
            copied.update(own)
        else:  # Leave the cached values behind.
            for name in names:
                copied[name] = own[name]
        copied.update(changes)
        return new
