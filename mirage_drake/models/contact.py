"""Contact properties shared by the scene's models.

Every collision geometry gets a Coulomb friction and Hunt-Crossley dissipation 10 s/m; which
ones also get hydroelastic properties is the scenario's choice (``physics.hydroelastic``).
Under ``contact_model: hydroelastic_with_fallback`` a pair of geometries that both have them
touches through a pressure patch (compliant cube against rigid pads or table); any other pair
through one point. The old configuration (rigid hydroelastic pads, table and housing, compliant
cubes of modulus 1e7 Pa, SAP at 2 ms) held a 5 cm, 0.1 kg cube with a creep under 0.01 mm over
2 s; point contact holds it as well at mu = 1 (see README, "Models and what was corrected").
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
# N/m, point contact stiffness of each shape; a pair combines its two in series (1e5 N/m). The
# fingers squeeze with up to 40 N each: 0.4 mm of penetration; a resting 0.1 kg cube sinks
# 0.01 mm. Left to Drake, the stiffness comes from the plant's penetration allowance and the
# bodies' weights (about 1e3 N/m for a 0.1 kg cube): the pads then sank 7 mm into the cube.
POINT_CONTACT_STIFFNESS = 2.0e5


def point_contact_properties(friction: float) -> ProximityProperties:
    """Properties of a shape that touches through point contact only."""
    props = ProximityProperties()
    AddContactMaterial(HUNT_CROSSLEY_DISSIPATION, POINT_CONTACT_STIFFNESS,
                       CoulombFriction(friction, friction), props)
    return props


def _hydroelastic_base_properties(friction: float) -> ProximityProperties:
    # As before issue 12: no point stiffness (hydroelastic pairs do not use it).
    props = ProximityProperties()
    AddContactMaterial(HUNT_CROSSLEY_DISSIPATION, None, CoulombFriction(friction, friction), props)
    return props


def rigid_hydroelastic_properties(friction: float) -> ProximityProperties:
    """Properties of a rigid hydroelastic shape (pads, table, gripper housing)."""
    props = _hydroelastic_base_properties(friction)
    AddRigidHydroelasticProperties(RESOLUTION_HINT, props)
    return props


def compliant_hydroelastic_properties(
    friction: float, hydroelastic_modulus: float
) -> ProximityProperties:
    """Properties of a compliant hydroelastic shape (the cubes); modulus in Pa."""
    props = _hydroelastic_base_properties(friction)
    AddCompliantHydroelasticProperties(RESOLUTION_HINT, hydroelastic_modulus, props)
    return props


def contact_properties(friction: float, hydroelastic: bool) -> ProximityProperties:
    """A rigid shape's properties: rigid hydroelastic if ``hydroelastic``, else point only."""
    if hydroelastic:
        return rigid_hydroelastic_properties(friction)
    return point_contact_properties(friction)
