"""A base for the frozen dataclasses kept in Drake abstract state.

Drake copies abstract state values (with ``copy.deepcopy`` for Python objects) whenever it
clones state, every control tick. The state classes here are frozen and their fields are never
mutated (updates build a new value with ``dataclasses.replace``), so a copy can be the value
itself: deep-copying RigidTransforms and arrays was the largest cost of a control tick.
"""

from __future__ import annotations


class Immutable:
    """Makes ``copy.copy``/``copy.deepcopy`` return the object itself (it is never mutated)."""

    __slots__ = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self
