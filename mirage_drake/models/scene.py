"""The table and the cubes, and the random placement of the cubes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Body, ModelInstanceIndex, SpatialInertia

from mirage_drake.errors import PlacementError
from mirage_drake.models.contact import (
    compliant_hydroelastic_properties,
    rigid_hydroelastic_properties,
)
from mirage_drake.scenario import CubesConfig, PlacementConfig, TableConfig

_TABLE_GREY = [0.55, 0.55, 0.57, 1.0]
_TABLE_TOP_THICKNESS = 0.04  # m
_LEG_SIZE = 0.05  # m


@dataclass(frozen=True)
class CubeModel:
    """One cube in the plant."""

    name: str
    body: Body


def AddTable(plant: MultibodyPlant, config: TableConfig) -> ModelInstanceIndex:
    """Adds the table welded to the world, its top surface at z = 0, and the floor below."""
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
                                    rigid_hydroelastic_properties(config.friction))
    # The floor, so that whatever falls off the table (or is put aside by the task) rests.
    # A thick box rather than a HalfSpace, which Drake warns about for deformable contact.
    plant.RegisterCollisionGeometry(plant.world_body(),
                                    RigidTransform([0, 0, -config.height - 0.05]),
                                    Box(6.0, 6.0, 0.1), "floor", rigid_hydroelastic_properties(0.8))
    leg_length = config.height - _TABLE_TOP_THICKNESS
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        p = [sx * (size[0] / 2 - _LEG_SIZE), sy * (size[1] / 2 - _LEG_SIZE),
             -_TABLE_TOP_THICKNESS / 2 - leg_length / 2]
        plant.RegisterVisualGeometry(top, RigidTransform(p), Box(_LEG_SIZE, _LEG_SIZE, leg_length),
                                     f"table_leg_{i}", _TABLE_GREY)
    return instance


def AddCubes(plant: MultibodyPlant, config: CubesConfig) -> list[CubeModel]:
    """Adds one free cube per configured colour, each in its own model instance."""
    cubes = []
    box = Box(config.size, config.size, config.size)
    for cube in config.cubes:
        instance = plant.AddModelInstance(f"cube_{cube.name}")
        body = plant.AddRigidBody(f"cube_{cube.name}", instance, SpatialInertia.SolidBoxWithMass(
            config.mass, config.size, config.size, config.size))
        plant.RegisterVisualGeometry(body, RigidTransform(), box, f"cube_{cube.name}", cube.rgba)
        plant.RegisterCollisionGeometry(
            body, RigidTransform(), box, f"cube_{cube.name}",
            compliant_hydroelastic_properties(config.friction, config.hydroelastic_modulus))
        cubes.append(CubeModel(cube.name, body))
    return cubes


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
    poses = []
    for cube in config.cubes:
        for _ in range(max_tries):
            xy = rng.uniform([x0, y0], [x1, y1])
            radius = np.linalg.norm(xy)
            if not placement.min_radius <= radius <= placement.max_radius:
                continue
            if any(np.linalg.norm(xy - other) < placement.min_separation for other in positions):
                continue
            break
        else:
            raise PlacementError(
                f"Could not place cube '{cube.name}' after {max_tries} tries: the region "
                f"{placement.region} with radius {placement.min_radius}..{placement.max_radius} m "
                f"is too small for {len(config.cubes)} cubes {placement.min_separation} m apart. "
                "Enlarge cubes.placement.region or lower cubes.placement.min_separation."
            )
        positions.append(xy)
        yaw = rng.uniform(-np.pi / 4, np.pi / 4) if placement.random_yaw else 0.0
        poses.append(RigidTransform(RotationMatrix.MakeZRotation(yaw),
                                    [xy[0], xy[1], config.size / 2]))
    return poses
