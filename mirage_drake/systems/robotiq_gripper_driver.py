"""RobotiqGripperDriver: the station's ``gripper.command`` to a real Robotiq 2F-85.

The gripper link (``RobotiqSocketGripper`` or ``RobotiqModbusGripper``) owns its socket or serial
line in a background thread, so this
system's periodic update only hands it the latest target and copies the latest polled opening
into the Context: the 500 Hz loop never waits on the gripper.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from mirage_drake.models.robotiq_2f85 import GRIPPER_MAX_OPENING

__all__ = ["RobotiqGripperDriver"]


class RobotiqGripperDriver(LeafSystem):
    """Opening commands in metres, as the simulated gripper takes them.

    Ports:
        input ``command`` (1, m): the target opening; non-finite values are ignored.
        output ``position_measured`` (1, m): the last opening the gripper reported.
        output ``link_ok`` (1): 1 while the gripper link works.
    """

    def __init__(self, gripper, *, speed: int, force: int, period: float = 0.01,
                 initial_opening: float = GRIPPER_MAX_OPENING):
        """``gripper``: a connected, activated ``RobotiqSocketGripper`` or
        ``RobotiqModbusGripper``."""
        super().__init__()
        self._gripper, self._speed, self._force = gripper, int(speed), int(force)
        self.DeclareVectorInputPort("command", 1)
        # State: [measured opening, link ok].
        self._state = self.DeclareDiscreteState([float(initial_opening), 0.0])
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Update)
        tickets = {self.xd_ticket()}
        self.DeclareVectorOutputPort(
            "position_measured", 1, lambda c, o: o.SetAtIndex(0, self._Values(c)[0]),
            prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort(
            "link_ok", 1, lambda c, o: o.SetAtIndex(0, self._Values(c)[1]),
            prerequisites_of_calc=tickets)

    def Close(self) -> None:
        """Closes the gripper link (end of a session)."""
        self._gripper.close()

    def _Values(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()

    def _Update(self, context, state) -> None:
        opening, _ = self._Values(context)
        link = self._gripper.state()
        port = self.GetInputPort("command")
        if link.error is None and port.HasValue(context):
            command = float(port.Eval(context)[0])
            if np.isfinite(command):  # The link sends nothing when the target is unchanged.
                self._gripper.move(opening_m=float(np.clip(command, 0.0, GRIPPER_MAX_OPENING)),
                                   speed=self._speed, force=self._force)
        if link.error is None and np.isfinite(link.opening_m) and link.age_s < 1.0:
            opening = link.opening_m
        state.get_mutable_discrete_state(self._state).set_value(
            [opening, float(link.error is None)])
