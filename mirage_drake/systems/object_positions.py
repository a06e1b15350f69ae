"""ObjectPositions: the positions of the cubes, read from the plant (simulation only)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Body
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.errors import MirageError


class ObjectPositions(LeafSystem):
    """Outputs the object positions in the robot base frame, as an (n, 3) numpy array.

    This reads ground truth from the plant: a real robot cannot. The hardware station fills the
    same port from the known placement or from perception.

    Each object is a free body (a floating joint to the world), so its position in the world
    is the translation part of its floating joint's coordinates, [qw qx qy qz x y z]: read from
    the plant's state, not from its body poses, whose conversion to Python objects every tick
    cost more than everything else here (the admittance reads this port every tick).

    Ports:
        input ``plant_state``: the plant's state output (all positions, then velocities).
        output ``positions``: (n, 3) array (m), rows in the order of ``bodies``.
    """

    def __init__(self, plant: MultibodyPlant, bodies: list[Body],
                 X_WR: RigidTransform | None = None):
        """X_WR is the robot base in the world; the station's world is the base frame."""
        super().__init__()
        fixed = [b.name() for b in bodies if not b.is_floating_base_body()]
        if fixed:
            raise MirageError(f"ObjectPositions reads free bodies only; {', '.join(fixed)} "
                              "is welded or jointed to something (give it a floating joint).")
        # The x, y, z of each body's floating coordinates, rows in the order of `bodies`.
        self._rows = np.array([[b.floating_positions_start() + 4 + k for k in range(3)]
                               for b in bodies], dtype=int).reshape(-1, 3)
        self._X_RW = None if X_WR is None else X_WR.inverse()
        self.DeclareVectorInputPort("plant_state",
                                    plant.num_positions() + plant.num_velocities())
        self.DeclareAbstractOutputPort(
            "positions", lambda: AbstractValue.Make(np.zeros((len(bodies), 3))), self._Calc)

    def _Calc(self, context, output) -> None:
        positions = self.get_input_port(0).Eval(context)[self._rows]  # A copy.
        if self._X_RW is not None:
            positions = np.array([self._X_RW.multiply(p) for p in positions])
        output.set_value(positions)
