"""Calibration (mirage_drake.calibration.fit, mirage calibrate): each calibration recovers the truth
of images rendered by the station's own camera (RenderEngineVtk, CameraInfo from the field of
view), or of synthetic point pairs; bad inputs give errors that say what to do."""

import math

import cv2
import numpy as np
import pytest
import yaml
from pydrake.geometry import Box, GeometryInstance, PerceptionProperties, Rgba
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from mirage_drake.calibration.fit import (
    CalibrateCamera,
    CameraPoseFromBoard,
    CameraPoseFromHandEye,
    CharucoBoardConfig,
    CharucoBoardImage,
    PoseVector,
    ReadTcpPoses,
    WriteCharucoBoardImage,
    WriteScenarioFragment,
)
from mirage_drake.calibration.headset import FitHeadsetToRobot
from mirage_drake.cli import main as cli
from mirage_drake.core.errors import CalibrationError
from mirage_drake.core.frames import OPERATOR_FACING_ROBOT_Y
from mirage_drake.core.kinematics import closest_ik_solution
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.camera import CameraPoseFromLookAt
from mirage_drake.station.perception import PerceptionCamera
from mirage_drake.station.simulated import MakeStation, SetArmPositions
from mirage_drake.systems.aruco_object_positions import CameraMatrixFromFieldOfView

# The station's camera at its default pose (the operator's eyes), rendering 1280 x 960; the
# renderer in the plant's SceneGraph so that a board can be added to its context.
WIDTH, HEIGHT = 1280, 960
SCENARIO = f"camera: {{sensor: {{width: {WIDTH}, height: {HEIGHT}}}, own_scene_graph: false}}"
# An A3 board (350 x 250 mm): 7 x 5 squares of 5 cm.
BOARD = CharucoBoardConfig(square_length=0.05, marker_length=0.037)
THICKNESS = 0.002  # m, the board's plate.
PIXELS_PER_SQUARE = 64  # of its texture.
# The board frame B in the textured box's frame G: Drake maps the texture's right onto +x and
# its down onto -y of the box's +z face; B has x right, y down, z into the board.
X_GB = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])),
                      [-BOARD.squares_x * BOARD.square_length / 2,
                       BOARD.squares_y * BOARD.square_length / 2, THICKNESS / 2])
BOARD_CENTRE_B = np.array([BOARD.squares_x, BOARD.squares_y, 0.0]) * BOARD.square_length / 2
# On the flange: the printed face 22 cm out along the flange's z, past the fingertips.
X_FB = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.0, 0.0, 0.22]).multiply(
    RigidTransform(-BOARD_CENTRE_B))


class BoardScene:
    """The station with a ChArUco board added to its SceneGraph's context, rendered by its
    camera (``camera.rgb_image``)."""

    def __init__(self, texture_folder):
        self.scenario = LoadScenario(data=SCENARIO)
        self.station = MakeStation(self.scenario)
        self.context = self.station.CreateDefaultContext()
        self.plant = self.station.GetSubsystemByName("plant")
        self.scene_graph = self.station.GetSubsystemByName("scene_graph")
        self.q0 = np.asarray(self.scenario.arm.initial_positions)
        self.station.GetInputPort("ur5e.position").FixValue(self.context, self.q0)
        self.station.GetInputPort("gripper.command").FixValue(self.context, [0.085])
        SetArmPositions(self.station, self.context, self.q0)
        self.texture = texture_folder / "board.png"
        L = BOARD.square_length
        cv2.imwrite(str(self.texture),
                    CharucoBoardImage(BOARD, PIXELS_PER_SQUARE, PIXELS_PER_SQUARE // 2))
        self.box = Box((BOARD.squares_x + 1) * L, (BOARD.squares_y + 1) * L, THICKNESS)
        self.flange = self.plant.GetFrameByName("flange")
        self.geometry = None
        self.K = CameraMatrixFromFieldOfView(WIDTH, HEIGHT,
                                             np.deg2rad(self.scenario.camera.sensor.focal.y))
        self.X_RC = CameraPoseFromLookAt(self.scenario.camera.eye_position,
                                         self.scenario.camera.target_position)

    def _Place(self, frame_id, X_PB: RigidTransform) -> None:
        scene_graph_context = self.scene_graph.GetMyMutableContextFromRoot(self.context)
        source = self.plant.get_source_id()
        if self.geometry is not None:
            self.scene_graph.RemoveGeometry(scene_graph_context, source, self.geometry)
        instance = GeometryInstance(X_PB.multiply(X_GB.inverse()), self.box, "charuco_board")
        properties = PerceptionProperties()
        properties.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
        properties.AddProperty("phong", "diffuse_map", str(self.texture))
        instance.set_perception_properties(properties)
        self.geometry = self.scene_graph.RegisterGeometry(scene_graph_context, source,
                                                          frame_id, instance)

    def Render(self) -> np.ndarray:
        return self.station.GetOutputPort("camera.rgb_image").Eval(self.context).data.copy()

    def RenderBoardAt(self, X_RB: RigidTransform) -> np.ndarray:
        """The camera's image with the board still at X_RB (robot base = world)."""
        world = self.plant.GetBodyFrameIdOrThrow(self.plant.world_body().index())
        self._Place(world, X_RB)
        return self.Render()

    def RenderBoardOnFlange(self, q: np.ndarray) -> tuple[np.ndarray, RigidTransform]:
        """The image with the arm at ``q`` carrying the board at X_FB; the flange's pose X_RF
        (what RTDE's getActualTCPPose gives with no TCP offset)."""
        SetArmPositions(self.station, self.context, q)
        body = self.flange.body()
        self._Place(self.plant.GetBodyFrameIdOrThrow(body.index()),
                    self.flange.GetFixedPoseInBodyFrame().multiply(X_FB))
        plant_context = self.plant.GetMyContextFromRoot(self.context)
        return self.Render(), self.flange.CalcPoseInWorld(plant_context)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return BoardScene(tmp_path_factory.mktemp("board"))


def _FacingCamera(X_RC: RigidTransform, centre_C, roll_pitch_yaw_deg) -> RigidTransform:
    """X_CB of a board centred at ``centre_C`` (camera frame), facing the camera, tilted."""
    R = RotationMatrix(RollPitchYaw(np.deg2rad(roll_pitch_yaw_deg)))
    return RigidTransform(R, centre_C).multiply(RigidTransform(-BOARD_CENTRE_B))


# Intrinsics: 8 views 0.8-1.0 m from the camera, tilted 40 degrees four ways at the centre,
# 30 degrees about two axes towards the image's corners (weaker tilts leave f 0.5% off).
INTRINSIC_VIEWS = [
    ([0.0, 0.0, 0.8], [40, 0, 0]), ([0.0, 0.0, 0.8], [-40, 0, 0]), ([0.0, 0.0, 0.8], [0, 40, 0]),
    ([0.0, 0.0, 0.8], [0, -40, 0]), ([0.22, 0.15, 1.0], [30, -30, 0]),
    ([-0.22, -0.15, 1.0], [-30, 30, 0]), ([0.22, -0.15, 1.0], [-30, -30, 20]),
    ([-0.22, 0.15, 1.0], [30, 30, -20]),
]


def _RenderedCameraMatrix(scene) -> np.ndarray:
    """The camera matrix of the rendered images: CameraInfo's, with the principal point half
    a pixel further up and left (test_rendered_principal_point_is_half_a_pixel_off)."""
    K = scene.K.copy()
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    return K


def test_rendered_principal_point_is_half_a_pixel_off(scene):
    """Board corners rendered face on at a known pose land 0.5 px up and left of where
    CameraInfo's matrix (cx = w/2 - 0.5) projects them, at any distance and roll: a
    principal point offset of the renderer, which the intrinsics' truth here includes."""
    from mirage_drake.calibration.fit import DetectCharucoBoard, MakeCharucoBoard

    board = MakeCharucoBoard(BOARD)
    offsets = []
    for centre, rpy in [([0.0, 0.0, 0.6], [0, 0, 0]), ([0.0, 0.0, 1.2], [0, 0, 180])]:
        X_CB = _FacingCamera(scene.X_RC, centre, rpy)
        view = DetectCharucoBoard(board, scene.RenderBoardAt(scene.X_RC.multiply(X_CB)))
        p = X_CB.multiply(view.object_points.T).T @ scene.K.T
        offsets.append(np.mean(view.image_points - p[:, :2] / p[:, 2:], axis=0))
    print(f"mean offsets from CameraInfo's projection: {np.round(offsets, 3).tolist()} px")
    np.testing.assert_allclose(offsets, -0.5, atol=0.15)


@pytest.fixture(scope="module")
def intrinsic_images(scene):
    return [(f"view {i}", scene.RenderBoardAt(scene.X_RC.multiply(_FacingCamera(
        scene.X_RC, centre, rpy)))) for i, (centre, rpy) in enumerate(INTRINSIC_VIEWS)]


@pytest.fixture(scope="module")
def intrinsics(intrinsic_images):
    return CalibrateCamera(intrinsic_images, BOARD)


def test_camera_intrinsics_from_rendered_board(scene, intrinsics):
    """8 rendered views give fx, fy within 0.5% and cx, cy within 3 px of the station
    camera's (from its field of view), and a reprojection error under 0.3 px."""
    K = intrinsics.camera_matrix
    truth = _RenderedCameraMatrix(scene)
    print(f"fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} vs "
          f"{truth[0, 0]:.2f} {truth[1, 1]:.2f} {truth[0, 2]:.2f} {truth[1, 2]:.2f}; "
          f"rms {intrinsics.rms:.3f} px; distortion {intrinsics.distortion}")
    assert intrinsics.views_used == [f"view {i}" for i in range(len(INTRINSIC_VIEWS))]
    assert intrinsics.image_size == (WIDTH, HEIGHT)
    np.testing.assert_allclose([K[0, 0], K[1, 1]], [truth[0, 0], truth[1, 1]], rtol=0.005)
    np.testing.assert_allclose([K[0, 2], K[1, 2]], [truth[0, 2], truth[1, 2]], atol=3.0)
    assert intrinsics.rms < 0.3
    # The lens model (k1, k2; the rendered camera has none) moves points of the middle 60% of
    # the image, where the boards were, by under 6 px from the truth's projection: 8 views
    # with 0.2 px of corner noise hardly determine k2 (take 20-40 on a real camera).
    x, y = np.meshgrid(np.linspace(-0.3, 0.3, 7) * WIDTH, np.linspace(-0.3, 0.3, 7) * HEIGHT)
    rays = np.column_stack([x.ravel() / truth[0, 0], y.ravel() / truth[1, 1],
                            np.ones(x.size)])
    projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, intrinsics.distortion)
    expected = rays @ truth.T
    moved = np.linalg.norm(projected.reshape(-1, 2) - expected[:, :2], axis=1)
    print(f"the lens model moves points by up to {moved.max():.2f} px")
    assert moved.max() < 6.0


def _PoseError(X_a: RigidTransform, X_b: RigidTransform) -> tuple[float, float]:
    """(mm, deg) between two poses."""
    angle = X_a.rotation().inverse().multiply(X_b.rotation()).ToAngleAxis().angle()
    return 1000 * np.linalg.norm(X_a.translation() - X_b.translation()), math.degrees(angle)


# The board lying face up on the table, its x along robot +x, its top-left corner here.
X_RB_TABLE = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [-0.25, 0.3, THICKNESS])


def test_camera_pose_from_board_on_the_table(scene, intrinsics):
    """With the calibrated intrinsics, a board at a known pose on the table (about 1.2 m away)
    gives the camera's pose within 8 mm (the focal length's 0.3% error times the distance)
    and 0.3 degrees."""
    image = scene.RenderBoardAt(X_RB_TABLE)
    found = CameraPoseFromBoard([("table", image)], BOARD, X_RB_TABLE,
                                intrinsics.camera_matrix, intrinsics.distortion)
    mm, deg = _PoseError(found.X_RC, scene.X_RC)
    print(f"X_RC {np.round(PoseVector(found.X_RC), 4)}: {mm:.2f} mm, {deg:.3f} deg from the "
          f"truth; rms {found.rms:.3f} px")
    assert mm < 8.0 and deg < 0.3
    assert found.rms < 0.5


def _HandEyeJoints(scene) -> list[np.ndarray]:
    """Arm positions that hold the board on the flange facing the camera, tilted 15-30
    degrees in different directions, at different places (closest to the start pose)."""
    targets = [([0.05, 0.0, 1.0], [0, 0, 0]), ([0.15, 0.05, 1.0], [20, 15, 10]),
               ([-0.05, -0.05, 0.95], [-20, 20, -15]), ([0.1, -0.08, 1.05], [15, -25, 30]),
               ([0.0, 0.08, 0.9], [-25, -15, -30]), ([0.2, 0.0, 1.1], [0, 25, 45]),
               ([-0.08, 0.0, 1.0], [25, 0, -45]), ([0.05, 0.05, 0.95], [-15, -25, 20])]
    joints = []
    for centre, rpy in targets:
        X_RB = scene.X_RC.multiply(_FacingCamera(scene.X_RC, centre, rpy))
        q = closest_ik_solution(X_RB.multiply(X_FB.inverse()).GetAsMatrix4(), scene.q0)
        assert q is not None, f"no IK for {centre}, {rpy}"
        joints.append(np.asarray(q))
    return joints


@pytest.fixture(scope="module")
def hand_eye_views(scene):
    views = [scene.RenderBoardOnFlange(q) for q in _HandEyeJoints(scene)]
    SetArmPositions(scene.station, scene.context, scene.q0)
    return [(f"pose {i}", image) for i, (image, _) in enumerate(views)], [X for _, X in views]


def test_camera_pose_from_hand_eye_with_the_board_on_the_flange(scene, intrinsics,
                                                                hand_eye_views):
    """The board carried by the rendered arm at 8 flange poses (the arm's wrist hides part of
    it in some) gives the camera's pose within 5 mm and 0.5 degrees with the calibrated
    intrinsics, and the board's pose on the flange within 5 mm and 0.5 degrees."""
    images, poses = hand_eye_views
    found = CameraPoseFromHandEye(images, poses, BOARD, intrinsics.camera_matrix,
                                  intrinsics.distortion)
    mm, deg = _PoseError(found.X_RC, scene.X_RC)
    board_mm, board_deg = _PoseError(found.X_TB, X_FB)
    print(f"X_RC {np.round(PoseVector(found.X_RC), 4)}: {mm:.2f} mm, {deg:.3f} deg; X_FB "
          f"{board_mm:.2f} mm, {board_deg:.3f} deg; rms {found.rms:.3f} px; views "
          f"{len(found.views_used)}, worst {1000 * max(found.view_errors_m):.2f} mm")
    assert len(found.views_used) == len(images)
    assert mm < 5.0 and deg < 0.5
    assert board_mm < 5.0 and board_deg < 0.5
    assert found.rms < 0.5


def test_hand_eye_refuses_poses_that_barely_turn(scene, intrinsics, hand_eye_views):
    """Views whose TCP poses only translate cannot give a hand-eye calibration: the error
    says to tilt the board about different axes."""
    images, poses = hand_eye_views
    shifted = [RigidTransform(poses[0].rotation(), X.translation()) for X in poses]
    with pytest.raises(CalibrationError, match="turn by at least 10 degrees about at least "
                                               "two different axes"):
        CameraPoseFromHandEye(images, shifted, BOARD, intrinsics.camera_matrix)
    with pytest.raises(CalibrationError, match="one TCP pose per image"):
        CameraPoseFromHandEye(images, poses[:-1], BOARD, intrinsics.camera_matrix)


def test_too_few_views_and_no_board_say_what_to_do(intrinsic_images):
    """Two views are too few (take more, tilted); a blank image or the wrong dictionary finds
    no board (check the flags against the print)."""
    with pytest.raises(CalibrationError, match="Too few views.*found in 2 of 2.*at least 4"):
        CalibrateCamera(intrinsic_images[:2], BOARD)
    blank = np.full((HEIGHT, WIDTH, 3), 200, np.uint8)
    with pytest.raises(CalibrationError, match="No ChArUco board found.*--dictionary"):
        CalibrateCamera([("blank", blank)] * 4, BOARD)
    wrong = CharucoBoardConfig(square_length=0.05, marker_length=0.037,
                               dictionary="DICT_4X4_50")
    with pytest.raises(CalibrationError, match="No ChArUco board found"):
        CameraPoseFromBoard(intrinsic_images[:1], wrong, X_RB_TABLE, np.eye(3))
    with pytest.raises(CalibrationError, match="smaller than the square length"):
        CalibrateCamera([], CharucoBoardConfig(square_length=0.02, marker_length=0.03))


# The headset mapping: the operator stands turned 12 degrees from facing robot +y.
A_TRUE = RotationMatrix.MakeZRotation(np.deg2rad(12.0)).matrix() @ OPERATOR_FACING_ROBOT_Y
T_TRUE = np.array([0.35, -0.9, -1.05])  # m, the headset origin in the robot frame.
TOUCHED = np.array([[-0.3, 0.3, 0.0], [0.3, 0.3, 0.0], [0.3, 0.7, 0.0], [-0.3, 0.7, 0.0],
                    [0.0, 0.5, 0.3], [0.2, 0.4, 0.15]])  # m, robot frame.


def _HeadsetPoints(p_R, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    return (p_R - T_TRUE) @ A_TRUE + rng.normal(0.0, noise, p_R.shape)  # A^T (p_R - t).


def test_headset_mapping_from_touched_points():
    """Six touched points with 2 mm of noise give the mirror within 1 degree, the offset within
    15 mm (the headset origin is 1.4 m from the points: the angle's error times that lever),
    a residual of a few mm, and a rotation fits far worse (the handedness is checked)."""
    fit = FitHeadsetToRobot(_HeadsetPoints(TOUCHED), TOUCHED)
    angle = math.degrees(math.acos(np.clip((np.trace(fit.A.T @ A_TRUE) - 1) / 2, -1, 1)))
    print(f"A {np.round(fit.A, 4).tolist()}: {angle:.3f} deg from the truth; offset "
          f"{1000 * np.linalg.norm(fit.translation - T_TRUE):.2f} mm; rms "
          f"{1000 * fit.rms:.2f} mm; rotation rms {1000 * fit.rotation_rms:.0f} mm")
    assert np.linalg.det(fit.A) == pytest.approx(-1.0)
    assert angle < 1.0
    np.testing.assert_allclose(fit.translation, T_TRUE, atol=0.015)
    assert fit.rms < 0.004
    assert fit.rotation_rms > 10 * fit.rms
    np.testing.assert_array_equal(fit.axis_aligned, OPERATOR_FACING_ROBOT_Y)
    assert fit.axis_aligned_deg == pytest.approx(12.0, abs=1.0)
    assert not fit.coplanar


def test_headset_mapping_refuses_degenerate_points():
    """Two pairs, or points on one line, are refused with what to touch instead; points on one
    plane are accepted (the mirror's handedness is assumed) and flagged."""
    with pytest.raises(CalibrationError, match="at least 3 points that are not on one line"):
        FitHeadsetToRobot(_HeadsetPoints(TOUCHED[:2]), TOUCHED[:2])
    line = np.array([[0.0, 0.3, 0.0], [0.1, 0.4, 0.0], [0.2, 0.5, 0.0], [0.3, 0.6, 0.0]])
    with pytest.raises(CalibrationError, match="on one line.*spread over the table in two"):
        FitHeadsetToRobot(_HeadsetPoints(line, noise=0.001), line)
    flat = TOUCHED[:4]
    fit = FitHeadsetToRobot(_HeadsetPoints(flat, noise=0.0), flat)
    assert fit.coplanar and math.isnan(fit.rotation_rms)
    np.testing.assert_allclose(fit.A, A_TRUE, atol=1e-9)


def test_fragments_load_as_scenarios_and_merge(tmp_path, intrinsics):
    """Each fragment is a valid scenario file; writing a second into it merges the keys; a
    file that mirage calibrate did not write is refused."""
    from mirage_drake.calibration.fit import CameraPoseFragment, HeadsetFragment, IntrinsicsFragment
    from mirage_drake.station.headset import HeadsetCalibration

    path = tmp_path / "cell.yaml"
    WriteScenarioFragment(path, IntrinsicsFragment(intrinsics), ["camera: rms 0.1 px"])
    WriteScenarioFragment(path, CameraPoseFragment(CameraPoseFromLookAt([0.1, 0.2, 1.0],
                                                                        [0.0, 0.5, 0.0])))
    WriteScenarioFragment(path, HeadsetFragment(A_TRUE, [0.25, 1.4, 0.1]))
    scenario = LoadScenario(filename=path)
    K, size, X_RC = PerceptionCamera(scenario)
    np.testing.assert_allclose(K, intrinsics.camera_matrix, atol=0.01)
    assert size == (WIDTH, HEIGHT)
    np.testing.assert_allclose(X_RC.translation(), [0.1, 0.2, 1.0], atol=1e-5)
    np.testing.assert_allclose(scenario.teleop.mapping.headset_to_robot, A_TRUE.reshape(-1),
                               atol=1e-6)
    np.testing.assert_allclose(HeadsetCalibration(scenario).offset, [0.25, 1.4, 0.1])
    assert "# camera: rms 0.1 px" in path.read_text()
    other = tmp_path / "mine.yaml"
    other.write_text("seed: 3\n")
    with pytest.raises(CalibrationError, match="not written by mirage calibrate"):
        WriteScenarioFragment(other, HeadsetFragment(A_TRUE))


def test_printable_board_is_found_at_its_size(tmp_path):
    """The printable PNG (300 dpi) holds the board at its square length, and is detected."""
    path = tmp_path / "board.png"
    width_mm, height_mm = WriteCharucoBoardImage(CharucoBoardConfig(), path)
    assert (width_mm, height_mm) == pytest.approx((280.0, 210.0), abs=0.5)  # With margins.
    from mirage_drake.calibration.fit import DetectCharucoBoard, MakeCharucoBoard

    view = DetectCharucoBoard(MakeCharucoBoard(CharucoBoardConfig()), cv2.imread(str(path)))
    assert view is not None and len(view.ids) == 24


def test_cli_calibrate_commands(tmp_path, scene, intrinsic_images, hand_eye_views, capsys):
    """mirage calibrate camera, camera-pose (board and hand-eye) and headset write one merged
    fragment from files, and print their errors."""
    views = tmp_path / "views"
    views.mkdir()
    for name, image in intrinsic_images:
        cv2.imwrite(str(views / f"{name.replace(' ', '_')}.png"),
                    cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    out = tmp_path / "cell.yaml"
    board = ["--square-length", "0.05", "--marker-length", "0.037"]
    assert cli.main(["calibrate", "camera", "--images", str(views), "--out", str(out),
                     *board]) == 0
    printed = capsys.readouterr().out
    assert "RMS reprojection error" in printed
    table = tmp_path / "table.png"
    cv2.imwrite(str(table), cv2.cvtColor(scene.RenderBoardAt(X_RB_TABLE), cv2.COLOR_RGB2BGR))
    pose = [str(v) for v in PoseVector(X_RB_TABLE)]
    assert cli.main(["calibrate", "camera-pose", "--images", str(table), "--board-pose", *pose,
                     "--scenario", str(out), "--out", str(out), *board]) == 0
    scenario = LoadScenario(filename=out)
    mm, deg = _PoseError(PerceptionCamera(scenario)[2], scene.X_RC)
    assert mm < 5.0 and deg < 0.3
    # Hand-eye: the images and a CSV of UR poses (m, rotation vector).
    rows = ["image,x,y,z,rx,ry,rz"]
    for (name, image), X in zip(*hand_eye_views, strict=True):
        file = f"{name.replace(' ', '_')}.png"
        cv2.imwrite(str(tmp_path / file), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        rvec, _ = cv2.Rodrigues(X.rotation().matrix())
        rows.append(",".join([file, *(f"{v:.6f}" for v in X.translation()),
                              *(f"{v:.6f}" for v in rvec.reshape(3))]))
    poses = tmp_path / "poses.csv"
    poses.write_text("\n".join(rows) + "\n")
    assert len(ReadTcpPoses(poses)[1]) == len(hand_eye_views[1])
    hand_eye_out = tmp_path / "hand_eye.yaml"
    assert cli.main(["calibrate", "camera-pose", "--hand-eye", str(poses), "--scenario",
                     str(out), "--out", str(hand_eye_out), *board]) == 0
    mm, deg = _PoseError(PerceptionCamera(LoadScenario(filename=hand_eye_out))[2], scene.X_RC)
    assert mm < 5.0 and deg < 0.3
    pairs = tmp_path / "pairs.csv"
    p_H = _HeadsetPoints(TOUCHED)
    pairs.write_text("hx,hy,hz,rx,ry,rz\n" + "\n".join(
        ",".join(f"{v:.5f}" for v in [*h, *r]) for h, r in zip(p_H, TOUCHED, strict=True)))
    assert cli.main(["calibrate", "headset", str(pairs), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "residual" in printed
    document = yaml.safe_load(out.read_text())
    assert set(document["hardware"]["perception"]) == {
        "camera_matrix", "calibrated_size", "distortion", "camera_pose"}
    np.testing.assert_allclose(document["teleop"]["mapping"]["headset_to_robot"],
                               A_TRUE.reshape(-1), atol=0.02)
    assert cli.main(["calibrate", "board", "--out", str(tmp_path / "print.png")]) == 0
    assert (tmp_path / "print.png").is_file()


# --- mirage calibrate capture: camera frames and the (emulated) robot's TCP over RTDE ---------

Q0 = [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]  # The scenario's start pose.


@pytest.fixture
def emulated_robot(loopback_host):
    """An emulated UR5e on the standard ports of a loopback address of its own; ur-rtde blocks
    without a timeout in this process, so a hang fails the run loudly."""
    import faulthandler

    from mirage_drake.hardware.emulator import UrEmulatorProcess

    faulthandler.dump_traceback_later(120, exit=True)
    emulator = UrEmulatorProcess(host=loopback_host, initial_q=Q0, gripper_port=None).start()
    try:
        yield emulator
    finally:
        emulator.stop()
        faulthandler.cancel_dump_traceback_later()


def _PoseRows(path):
    import csv

    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_capture_writes_frames_and_the_emulators_tcp(tmp_path, emulated_robot, capsys):
    """mirage calibrate capture --video --interval: each kept view is a PNG and a poses.csv row
    holding the emulator's TCP (its q through ur5e_forward_kinematics) and q; a frame without
    the board is skipped and said so; views that do not turn are warned about."""
    from mirage_drake.core.kinematics import ur5e_forward_kinematics

    board = CharucoBoardImage(CharucoBoardConfig(), 80, 40)
    frame = cv2.cvtColor(cv2.resize(board, (640, 480)), cv2.COLOR_GRAY2BGR)
    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for image in (frame, np.full_like(frame, 200), frame):
        writer.write(image)
    writer.release()
    out = tmp_path / "views"
    assert cli.main(["calibrate", "capture", "--robot-ip", emulated_robot.host, "--video",
                     str(video), "--interval", "0.01", "--frames", "3", "--out",
                     str(out)]) == 0
    captured = capsys.readouterr()
    assert "frame 1): no board found in the frame: not captured" in captured.err
    assert "capture 2 is turned only 0.0 deg from capture 1" in captured.err
    assert "do not turn enough for a hand-eye calibration" in captured.err
    assert f"camera-pose --hand-eye {out / 'poses.csv'}" in captured.out
    rows = _PoseRows(out / "poses.csv")
    assert [r["image"] for r in rows] == ["capture_01.png", "capture_02.png"]
    X = ur5e_forward_kinematics(emulated_robot.actual_q)
    served = emulated_robot.get("actual_tcp_pose")  # At a half turn: the rotation vector's
    np.testing.assert_allclose([float(rows[0][k]) for k in ("x", "y", "z", "rx", "ry", "rz")],
                               served, atol=1e-6)  # sign is the controller's: kept as served.
    images, poses = ReadTcpPoses(out / "poses.csv")  # What camera-pose --hand-eye reads.
    assert [p.name for p in images] == ["capture_01.png", "capture_02.png"]
    for row, image, pose in zip(rows, images, poses, strict=True):
        np.testing.assert_allclose(pose.GetAsMatrix4(), X, atol=1e-6)
        np.testing.assert_allclose([float(row[f"q{i}"]) for i in range(6)], Q0, atol=1e-6)
        assert cv2.imread(str(image)).shape == (480, 640, 3)
    # A second session into the same folder is refused rather than mixed in.
    assert cli.main(["calibrate", "capture", "--robot-ip", emulated_robot.host, "--video",
                     str(video), "--interval", "0.01", "--out", str(out)]) == 2
    assert "poses.csv exists" in capsys.readouterr().err


def test_capture_from_an_unreachable_or_silent_robot_is_a_clear_error(tmp_path, silent_listener,
                                                                      loopback_host, capsys):
    """No controller at --robot-ip (nothing listens) is refused at once; one that accepts and
    never answers is named within the connect timeout; neither hangs or leaves a poses.csv."""
    import time

    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a.png"), CharucoBoardImage(CharucoBoardConfig(), 40, 20))
    command = ["calibrate", "capture", "--images", str(frames), "--interval", "0.01", "--out",
               str(tmp_path / "views"), "--connect-timeout", "0.5", "--robot-ip"]
    start = time.monotonic()
    assert cli.main([*command, loopback_host]) == 2
    error = capsys.readouterr().err
    assert f"UR5e RTDE handshake at {loopback_host}:30004: cannot connect" in error
    assert "ping it" in error and time.monotonic() - start < 2.0
    host, _ = silent_listener(30004)
    start = time.monotonic()
    assert cli.main([*command, host]) == 2
    error = capsys.readouterr().err
    assert (f"UR5e RTDE handshake at {host}:30004: no reply to the protocol-version request "
            "within 0.5 s") in error
    assert time.monotonic() - start < 2.0
    assert not (tmp_path / "views" / "poses.csv").exists()


def test_capture_then_hand_eye_recovers_the_camera_pose(tmp_path, scene, intrinsics,
                                                        hand_eye_views, emulated_robot,
                                                        monkeypatch, capsys):
    """End to end: at each Enter the emulated arm is at the next of 8 poses and the camera
    frame is the station's rendering of the board it carries there; capture writes the
    emulator's TCP (the plant's flange pose, to 1e-6 m) and camera-pose --hand-eye on that
    folder recovers the camera within 5 mm and 0.5 degrees."""
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, (_, image) in enumerate(hand_eye_views[0]):
        cv2.imwrite(str(frames / f"view_{i:02d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    joints = iter(_HandEyeJoints(scene))

    def enter(prompt=""):
        emulated_robot.set_actual_q(next(joints))  # The operator moves the arm, lets go.
        return ""

    monkeypatch.setattr("builtins.input", enter)
    out = tmp_path / "views"
    board = ["--square-length", "0.05", "--marker-length", "0.037"]
    assert cli.main(["calibrate", "capture", "--robot-ip", emulated_robot.host, "--images",
                     str(frames), "--on-enter", "--frames", "8", "--out", str(out),
                     *board]) == 0
    captured = capsys.readouterr()
    assert "wrote 8 views" in captured.out and "warning" not in captured.err
    images, poses = ReadTcpPoses(out / "poses.csv")
    assert len(images) == 8
    for X, X_RF in zip(poses, hand_eye_views[1], strict=True):
        np.testing.assert_allclose(X.GetAsMatrix4(), X_RF.GetAsMatrix4(), atol=1e-6)
    from mirage_drake.calibration.fit import IntrinsicsFragment

    cell = tmp_path / "cell.yaml"
    WriteScenarioFragment(cell, IntrinsicsFragment(intrinsics))
    assert cli.main(["calibrate", "camera-pose", "--hand-eye", str(out / "poses.csv"),
                     "--scenario", str(cell), "--out", str(cell), *board]) == 0
    mm, deg = _PoseError(PerceptionCamera(LoadScenario(filename=cell))[2], scene.X_RC)
    print(f"capture + hand-eye: the camera {mm:.2f} mm, {deg:.3f} deg from the truth")
    assert mm < 5.0 and deg < 0.5
