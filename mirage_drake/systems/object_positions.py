"""ObjectPositions: the positions of the cubes, read from the plant (simulation only)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Body
from pydrake.systems.framework import LeafSystem


class ObjectPositions(LeafSystem):
    """Outputs the object positions in the robot base frame, as an (n, 3) numpy array.

    This reads ground truth from the plant: a real robot cannot. The hardware station fills the
    same port from the known placement or from perception.

    Ports:
        input ``body_poses``: the plant's body poses output.
        output ``positions``: (n, 3) array (m), rows in the order of ``bodies``.
    """

    def __init__(self, plant: MultibodyPlant, bodies: list[Body],
                 X_WR: RigidTransform | None = None):
        """X_WR is the robot base in the world; the station's world is the base frame."""
        super().__init__()
        self._indices = [int(b.index()) for b in bodies]
        self._X_RW = X_WR.inverse() if X_WR is not None else RigidTransform()
        self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()] * plant.num_bodies()))
        self.DeclareAbstractOutputPort(
            "positions", lambda: AbstractValue.Make(np.zeros((len(bodies), 3))), self._Calc)

    def _Calc(self, context, output) -> None:
        poses = self.get_input_port(0).Eval(context)
        output.set_value(np.array([self._X_RW.multiply(poses[i].translation())
                                   for i in self._indices]))
