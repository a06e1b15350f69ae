"""The table and the cubes, and the random placement of the cubes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Box,
    GeometryId,
    GeometryInstance,
    IllustrationProperties,
    PerceptionProperties,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Body, ModelInstanceIndex, SpatialInertia

from mirage_drake.core.errors import PlacementError
from mirage_drake.models.contact import (
    compliant_hydroelastic_properties,
    contact_properties,
    point_contact_properties,
)
from mirage_drake.scenario import CubesConfig, PlacementConfig, TableConfig

_TABLE_GREY = [0.55, 0.55, 0.57, 1.0]
# m, radius of the spheres in a cube's corners ("corners" cube geometry): small, so the cube's
# support on a plane is its box's (each sphere is tangent to the three faces at its corner).
CUBE_CORNER_SPHERE_RADIUS = 0.001
CUBE_GEOMETRIES = ("box", "corners")
_TABLE_TOP_THICKNESS = 0.04  # m
_LEG_SIZE = 0.05  # m
# m, the thickness of a marker label on a cube's top face (cubes.aruco_markers): its top is
# this far above the cube's, a bias below 0.1 mm that perception does not correct.
MARKER_LABEL_THICKNESS = 0.0001


@dataclass(frozen=True)
class CubeModel:
    """One cube in the plant."""

    name: str
    body: Body
    box: GeometryId  # The collision box.
    corners: tuple[GeometryId, ...] = ()  # Corner spheres ("corners" geometry), else none.


def AddTable(plant: MultibodyPlant, config: TableConfig, *, hydroelastic_table: bool = True,
             hydroelastic_floor: bool = True) -> ModelInstanceIndex:
    """Adds the table welded to the world, its top surface at z = 0, and the floor below.

    ``hydroelastic_table``/``hydroelastic_floor`` give them rigid hydroelastic properties;
    otherwise they touch through point contact.
    """
    instance = plant.AddModelInstance("table")
    x0, x1, y0, y1 = config.extent
    size = np.array([x1 - x0, y1 - y0])
    center = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    top = plant.AddRigidBody("table_top", instance, SpatialInertia.SolidBoxWithMass(
        20.0, size[0], size[1], _TABLE_TOP_THICKNESS))
    plant.WeldFrames(plant.world_frame(), top.body_frame(),
                     RigidTransform([center[0], center[1], -_TABLE_TOP_THICKNESS / 2]))
    box = Box(size[0], size[1], _TABLE_TOP_THICKNESS)
    plant.RegisterVisualGeometry(top, RigidTransform(), box, "table_top", _TABLE_GREY)
    plant.RegisterCollisionGeometry(top, RigidTransform(), box, "table_top",
                                    contact_properties(config.friction, hydroelastic_table))
    # The floor, so that whatever falls off the table (or is put aside by the task) rests.
    # A thick box rather than a HalfSpace, which Drake warns about for deformable contact.
    plant.RegisterCollisionGeometry(plant.world_body(),
                                    RigidTransform([0, 0, -config.height - 0.05]),
                                    Box(6.0, 6.0, 0.1), "floor",
                                    contact_properties(0.8, hydroelastic_floor))
    leg_length = config.height - _TABLE_TOP_THICKNESS
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        p = [sx * (size[0] / 2 - _LEG_SIZE), sy * (size[1] / 2 - _LEG_SIZE),
             -_TABLE_TOP_THICKNESS / 2 - leg_length / 2]
        plant.RegisterVisualGeometry(top, RigidTransform(p), Box(_LEG_SIZE, _LEG_SIZE, leg_length),
                                     f"table_leg_{i}", _TABLE_GREY)
    return instance


def AddCubes(plant: MultibodyPlant, config: CubesConfig, *, hydroelastic: bool = True,
             geometry: str = "box",
             marker_textures: Sequence[Path] | None = None) -> list[CubeModel]:
    """Adds one free cube per configured colour, each in its own model instance.

    Args:
        plant: An unfinalized plant.
        config: Size, mass, friction, colours.
        hydroelastic: Makes the collision boxes compliant hydroelastic
            (``config.hydroelastic_modulus``); otherwise they touch through point contact.
        geometry: "box" (the collision box alone) or "corners": also a small sphere in each
            of the 8 corners, for the station to let the table and the floor meet instead of
            the box. Drake's point contact between two boxes is one point at a corner of the
            touching face, which jumps between steps: a cube resting on it rocks and turns
            (seen: 30 degrees of yaw in 3 s). Four corner spheres on a face give four points.
        marker_textures: One PNG per cube (``models.aruco_markers``): a thin visual label on
            its top face carries it (a diffuse map, which Drake's VTK renderer draws on a box).
            None: plain cubes.
    """
    if geometry not in CUBE_GEOMETRIES:
        raise ValueError(f"geometry must be one of {CUBE_GEOMETRIES}, not {geometry!r}.")
    r = CUBE_CORNER_SPHERE_RADIUS
    corner = config.size / 2 - r
    cubes = []
    box = Box(config.size, config.size, config.size)
    for cube in config.cubes:
        instance = plant.AddModelInstance(f"cube_{cube.name}")
        body = plant.AddRigidBody(f"cube_{cube.name}", instance, SpatialInertia.SolidBoxWithMass(
            config.mass, config.size, config.size, config.size))
        plant.RegisterVisualGeometry(body, RigidTransform(), box, f"cube_{cube.name}", cube.rgba)
        if marker_textures is not None:
            _AddMarkerLabel(plant, body, config.size, f"cube_{cube.name}_marker",
                            marker_textures[len(cubes)])
        props = (compliant_hydroelastic_properties(config.friction, config.hydroelastic_modulus)
                 if hydroelastic else point_contact_properties(config.friction))
        box_id = plant.RegisterCollisionGeometry(body, RigidTransform(), box,
                                                 f"cube_{cube.name}", props)
        corners = ()
        if geometry == "corners":
            corners = tuple(
                plant.RegisterCollisionGeometry(
                    body, RigidTransform([sx * corner, sy * corner, sz * corner]), Sphere(r),
                    f"cube_{cube.name}_corner_{i}", point_contact_properties(config.friction))
                for i, (sx, sy, sz) in enumerate(
                    (sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)))
        cubes.append(CubeModel(cube.name, body, box_id, corners))
    return cubes


def _AddMarkerLabel(plant: MultibodyPlant, body: Body, size: float, name: str,
                    texture: Path) -> None:
    """A square label ``size`` wide on the top face, textured with ``texture``."""
    instance = GeometryInstance(
        RigidTransform([0, 0, size / 2 + MARKER_LABEL_THICKNESS / 2]),
        Box(size, size, MARKER_LABEL_THICKNESS), name)
    illustration = IllustrationProperties()  # Meshcat draws no texture on a box: white.
    illustration.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    instance.set_illustration_properties(illustration)
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    perception.AddProperty("phong", "diffuse_map", str(texture))
    instance.set_perception_properties(perception)
    plant.RegisterVisualGeometry(body, instance)


CUBE_CLEARANCE = 0.005  # m, the least gap between two placed cubes' footprints.


def SquaresOverlap(c1, yaw1: float, c2, yaw2: float, half: float, clearance: float = 0.0) -> bool:
    """Whether two squares of half-edge ``half`` (centres ``c1``, ``c2``, turned ``yaw1``,
    ``yaw2`` about z) come closer than ``clearance`` along some axis: the separating-axis test
    over the four edge normals, each square grown by ``clearance / 2``."""
    d = np.asarray(c2, float) - np.asarray(c1, float)
    grown = half + clearance / 2
    for yaw in (yaw1, yaw2):
        for axis in ((np.cos(yaw), np.sin(yaw)), (-np.sin(yaw), np.cos(yaw))):
            reach = sum(grown * (abs(np.cos(other - yaw)) + abs(np.sin(other - yaw)))
                        for other in (yaw1, yaw2))
            if abs(d[0] * axis[0] + d[1] * axis[1]) >= reach:
                return False  # A separating axis: they keep the clearance.
    return True


def sample_cube_poses(
    config: CubesConfig, rng: np.random.Generator, max_tries: int = 10000
) -> list[RigidTransform]:
    """Random resting poses for the cubes: in the region, reachable, apart, clear of the base.

    Rejection sampling: each cube is drawn until it satisfies every constraint against the ones
    already placed.

    Raises:
        PlacementError: The region cannot hold the cubes with the required spacing.
    """
    placement: PlacementConfig = config.placement
    x0, x1, y0, y1 = placement.region
    positions: list[np.ndarray] = []
    yaws: list[float] = []
    poses = []
    half = config.size / 2
    for cube in config.cubes:
        for _ in range(max_tries):
            xy = rng.uniform([x0, y0], [x1, y1])
            radius = np.linalg.norm(xy)
            if not placement.min_radius <= radius <= placement.max_radius:
                continue
            if any(np.linalg.norm(xy - other) < placement.min_separation for other in positions):
                continue
            # The yaw is drawn once the centre is accepted (as it always was: with centres far
            # enough apart that no turn can make two cubes touch, the default's 0.11 m, the
            # random stream and so every layout are what they were).
            yaw = rng.uniform(-np.pi / 4, np.pi / 4) if placement.random_yaw else 0.0
            if any(SquaresOverlap(xy, yaw, other, other_yaw, half, CUBE_CLEARANCE)
                   for other, other_yaw in zip(positions, yaws, strict=True)):
                continue  # Close cubes turned into each other (clutter): draw again.
            break
        else:
            raise PlacementError(
                f"Could not place cube '{cube.name}' after {max_tries} tries: the region "
                f"{placement.region} with radius {placement.min_radius}..{placement.max_radius} m "
                f"is too small for {len(config.cubes)} cubes {placement.min_separation} m apart. "
                "Enlarge cubes.placement.region or lower cubes.placement.min_separation."
            )
        positions.append(xy)
        yaws.append(yaw)
        poses.append(RigidTransform(RotationMatrix.MakeZRotation(yaw),
                                    [xy[0], xy[1], config.size / 2]))
    return poses
