"""Immutable.evolve: dataclasses.replace for the frozen states, without its cost."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform

from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.systems.command_guard import _GuardState


def test_evolve_equals_replace_and_leaves_the_original_as_it_was():
    message = OperatorInput(time=1.0, controller_position=np.array([0.1, 1.2, 0.3]), grip=True)
    evolved = message.evolve(time=2.0, button_a=True)
    assert evolved == dataclasses.replace(message, time=2.0, button_a=True)
    assert type(evolved) is OperatorInput
    assert (message.time, message.button_a) == (1.0, False)  # The original is untouched.
    assert evolved.controller_position is message.controller_position  # Shared, never copied.


def test_evolve_drops_what_the_object_cached_about_itself():
    # OperatorInput keeps its finiteness once computed; a new frame must compute its own.
    finite = OperatorInput()
    assert finite.is_finite()
    assert not finite.evolve(controller_position=np.array([np.nan, 0.0, 0.0])).is_finite()
    assert finite.evolve(time=3.0).is_finite()


def test_evolve_refuses_a_field_the_class_does_not_have():
    state = _GuardState(RigidTransform())
    with pytest.raises(TypeError, match="no field.*rejectd"):
        state.evolve(rejectd=1)
    assert state.evolve(rejected=2).rejected == 2
