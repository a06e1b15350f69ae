"""ScriptedOperatorSource: operator input from a function of time (tests, demos, scripts)."""

from __future__ import annotations

from collections.abc import Callable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.operator_input import OperatorInput


class ScriptedOperatorSource(LeafSystem):
    """Samples ``script(t) -> OperatorInput`` at the headset rate and holds it in between.

    Sampling in an event (not in the output) makes it behave like a headset stream: the
    downstream systems see frames at ``rate`` Hz, each time-stamped.

    Ports:
        output ``operator_input`` (OperatorInput).
    """

    def __init__(self, script: Callable[[float], OperatorInput], rate: float = 90.0):
        super().__init__()
        self._script = script
        self._state = self.DeclareAbstractState(AbstractValue.Make(OperatorInput()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate, 0.0, self._Sample)
        self.DeclareStateOutputPort("operator_input", self._state)

    def _Sample(self, context, state) -> None:
        message = self._script(context.get_time()).evolve(time=context.get_time())
        state.get_mutable_abstract_state(int(self._state)).set_value(message)
