"""The parsed models: UR5e kinematics and limits, the 2F-85 meshes, the STL conversion."""

import numpy as np
import pytest
import ur_analytic_ik
from pydrake.geometry import Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant

from mirage_drake.core.kinematics import ur5e_forward_kinematics
from mirage_drake.models.mesh_conversion import read_stl, triangles_to_obj
from mirage_drake.models.robotiq_2f85 import AddRobotiq2F85, gripper_obj_meshes
from mirage_drake.models.ur5e import (
    UR5E_EFFORT_LIMIT,
    UR5E_JOINT_NAMES,
    AddUr5e,
)


@pytest.fixture(scope="module")
def arm():
    plant = MultibodyPlant(0.002)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    ur5e = AddUr5e(plant, (np.full(6, 100.0), np.full(6, 10.0)))
    gripper = AddRobotiq2F85(plant, ur5e.flange_frame, pad_friction=1.0,
                             finger_pd_gains=(2000.0, 50.0))
    plant.Finalize()
    return plant, scene_graph, ur5e, gripper


def test_parsed_kinematics_match_the_published_dh_model(arm):
    """Plant FK of the flange equals the UR5e DH model (and ur-analytic-ik) on random poses.

    This fails on an unpatched Menagerie file: Drake's parser then gives four joints axis z.
    """
    plant, _, ur5e, _ = arm
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, (200, 6)):
        plant.SetPositions(context, ur5e.model_instance, q)
        X = ur5e.flange_frame.CalcPoseInWorld(context).GetAsMatrix4()
        np.testing.assert_allclose(X, ur5e_forward_kinematics(q), atol=1e-9)
        np.testing.assert_allclose(X, ur_analytic_ik.ur5e.forward_kinematics(*q), atol=1e-9)


def test_joint_axes_limits_and_actuators(arm):
    """Six revolute joints with the UR5e's limits and six actuators with its torque limits."""
    plant, _, ur5e, _ = arm
    axes = []
    for name, effort in zip(UR5E_JOINT_NAMES, UR5E_EFFORT_LIMIT, strict=True):
        joint = plant.GetJointByName(name, ur5e.model_instance)
        axes.append(joint.revolute_axis())
        limit = np.pi if name == "elbow_joint" else 2 * np.pi
        np.testing.assert_allclose(joint.position_upper_limits(), [limit])
        np.testing.assert_allclose(joint.position_lower_limits(), [-limit])
        np.testing.assert_allclose(joint.velocity_upper_limits(), [np.pi])
        actuator = plant.GetJointActuatorByName(name.replace("_joint", ""), ur5e.model_instance)
        assert actuator.effort_limit() == effort
        assert actuator.default_rotor_inertia() == pytest.approx(0.1)
    np.testing.assert_allclose(axes, [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1],
                                      [0, 1, 0]])
    assert plant.num_actuators(ur5e.model_instance) == 6


def test_gripper_has_two_fingers_with_85_mm_opening_and_pad_collision(arm):
    """The 2F-85 model: two prismatic fingers of 42.5 mm travel, box pads, real meshes."""
    plant, scene_graph, _, gripper = arm
    for side in ("right", "left"):
        joint = plant.GetJointByName(f"{side}_finger_joint", gripper.model_instance)
        assert joint.position_upper_limits()[0] == pytest.approx(0.0425)
        assert joint.position_lower_limits()[0] == 0.0
        body = plant.GetBodyByName(f"{side}_finger", gripper.model_instance)
        assert len(plant.GetCollisionGeometriesForBody(body)) == 1
    inspector = scene_graph.model_inspector()
    names = {inspector.GetName(g) for g in inspector.GetAllGeometryIds(Role.kPerception)}
    assert {"gripper::gripper_base", "gripper::right_pad", "gripper::left_follower"} <= names


def test_tcp_is_at_the_menagerie_pinch_point(arm):
    """The gripper TCP sits 155.8 mm along the flange's z axis (mount 10.8 mm + 145 mm)."""
    plant, _, ur5e, gripper = arm
    context = plant.CreateDefaultContext()
    X_FT = gripper.tcp_frame.CalcPose(context, ur5e.flange_frame)
    np.testing.assert_allclose(X_FT.translation(), [0, 0, 0.1558], atol=1e-12)


def test_stl_meshes_become_obj_files_with_normals():
    """Every 2F-85 STL is converted once into the cache, with a normal for every face."""
    meshes = gripper_obj_meshes()
    assert {"base", "base_mount", "pad", "follower", "driver"} <= set(meshes)
    text = meshes["pad"].read_text()
    faces = [line for line in text.splitlines() if line.startswith("f ")]
    normals = [line for line in text.splitlines() if line.startswith("vn ")]
    assert faces and len(normals) == len(faces)
    assert all("//" in f for f in faces)
    assert gripper_obj_meshes()["pad"].stat().st_mtime == meshes["pad"].stat().st_mtime


def test_triangles_to_obj_shares_vertices_and_orients_normals(tmp_path):
    """Two triangles of a square: 4 shared vertices, normals along +z, ASCII STL read back."""
    square = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]],
                      dtype=float)
    text = triangles_to_obj(square, scale=0.5)
    assert sum(line.startswith("v ") for line in text.splitlines()) == 4
    assert text.count("vn 0.000000 0.000000 1.000000") == 2
    stl = tmp_path / "square.stl"
    stl.write_text("solid s\n" + "".join(
        "facet normal 0 0 1\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in t)
        + "endloop\nendfacet\n" for t in square) + "endsolid s\n")
    np.testing.assert_allclose(read_stl(stl), square)
