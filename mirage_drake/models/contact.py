"""Contact properties shared by the scene's models.

The combination below held a 5 cm, 0.1 kg cube through contact alone (lift 100 mm, creep under
0.01 mm over 2 s) with SAP at a 2 ms step: rigid hydroelastic pads and table, a compliant
hydroelastic cube, Hunt-Crossley dissipation 10 s/m.
"""

from __future__ import annotations

from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    ProximityProperties,
)
from pydrake.multibody.plant import CoulombFriction

HUNT_CROSSLEY_DISSIPATION = 10.0  # s/m
RESOLUTION_HINT = 0.01  # m, mesh resolution of hydroelastic shapes.


def rigid_hydroelastic_properties(friction: float) -> ProximityProperties:
    """Properties of a rigid hydroelastic shape (pads, table, gripper housing)."""
    props = ProximityProperties()
    AddContactMaterial(HUNT_CROSSLEY_DISSIPATION, None, CoulombFriction(friction, friction), props)
    AddRigidHydroelasticProperties(RESOLUTION_HINT, props)
    return props


def compliant_hydroelastic_properties(
    friction: float, hydroelastic_modulus: float
) -> ProximityProperties:
    """Properties of a compliant hydroelastic shape (the cubes); modulus in Pa."""
    props = ProximityProperties()
    AddContactMaterial(HUNT_CROSSLEY_DISSIPATION, None, CoulombFriction(friction, friction), props)
    AddCompliantHydroelasticProperties(RESOLUTION_HINT, hydroelastic_modulus, props)
    return props
