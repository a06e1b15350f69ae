"""TcpPoseFromJoints: the gripper TCP pose from joint positions, by the UR5e's kinematics."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP


class TcpPoseFromJoints(LeafSystem):
    """Forward kinematics of the measured joints, as the UR controller computes it.

    It uses the DH model, not the plant, so the same system serves the hardware station.

    Ports:
        input ``position_measured`` (6, rad).
        output ``X_RT_measured`` (RigidTransform): the TCP in the robot base frame.
    """

    def __init__(self, X_FT: RigidTransform = X_FLANGE_TCP):
        super().__init__()
        self._X_FT = X_FT
        self.DeclareVectorInputPort("position_measured", 6)
        self.DeclareAbstractOutputPort(
            "X_RT_measured", lambda: AbstractValue.Make(RigidTransform()), self._Calc)

    def _Calc(self, context, output) -> None:
        q = self.get_input_port(0).Eval(context)
        X_RF = RigidTransform(ur5e_forward_kinematics(np.asarray(q)))
        output.set_value(X_RF @ self._X_FT)
