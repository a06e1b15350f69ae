"""ArucoObjectPositions: cube centres from ArUco markers, on synthetic and on rendered images."""

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import CameraInfo, ImageRgb8U

from mirage_drake.core.errors import ScenarioError
from mirage_drake.models.aruco_markers import ArucoMarkerTexture
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.camera import CameraPoseFromLookAt
from mirage_drake.station.hardware import AddObjectPositions
from mirage_drake.station.perception import MakeArucoObjectPositions, PerceptionCamera
from mirage_drake.station.simulated import MakeStation
from mirage_drake.systems.aruco_object_positions import (
    ArucoObjectPositions,
    CameraMatrixFromFieldOfView,
    ScaledCameraMatrix,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_aruco import OccludingJoints  # noqa: E402 (the benchmark's occluding arm pose)

CUBE = 0.05  # m
MARKER = 0.04  # m
# The synthetic camera: 640 x 480, looking straight down on the workspace from 0.8 m.
WIDTH, HEIGHT, FOV_Y = 640, 480, np.deg2rad(45.0)
K_SYNTHETIC = CameraMatrixFromFieldOfView(WIDTH, HEIGHT, FOV_Y)
X_RC_SYNTHETIC = CameraPoseFromLookAt([0.05, 0.45, 0.85], [0.0, 0.5, 0.0])


def _Synthetic(cubes: dict[int, RigidTransform], size=(WIDTH, HEIGHT)) -> ImageRgb8U:
    """A grey image with the top face of each cube (marker id -> pose X_RB of its centre) drawn
    through the synthetic camera, by a homography from its texture."""
    image = np.full((size[1], size[0], 3), 110, np.uint8)
    K = ScaledCameraMatrix(K_SYNTHETIC, (WIDTH, HEIGHT), size)
    X_CR = X_RC_SYNTHETIC.inverse()
    for marker_id, X_RB in cubes.items():
        face = cv2.imread(str(ArucoMarkerTexture("DICT_4X4_50", marker_id, CUBE, MARKER)))
        n = face.shape[0]
        # Texture (u right, v down) seen from above: u along +x, v along -y of the cube.
        corners = [(-1, 1), (1, 1), (1, -1), (-1, -1)]
        pixels = []
        for sx, sy in corners:
            p_C = X_CR.multiply(X_RB.multiply([sx * CUBE / 2, sy * CUBE / 2, CUBE / 2]))
            uvw = K @ p_C
            pixels.append(uvw[:2] / uvw[2])
        H = cv2.getPerspectiveTransform(
            np.float32([[0, 0], [n, 0], [n, n], [0, n]]) - 0.5, np.float32(pixels))
        warped = cv2.warpPerspective(face, H, size, flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.full((n, n), 255, np.uint8), H, size) > 127
        image[mask] = warped[mask]
    drake_image = ImageRgb8U(*size)
    drake_image.mutable_data[:] = image
    return drake_image


def _Dut(**kwargs) -> ArucoObjectPositions:
    return ArucoObjectPositions(**{
        "marker_ids": [0, 1, 2], "marker_size": MARKER, "cube_size": CUBE,
        "camera_matrix": K_SYNTHETIC, "calibrated_size": (WIDTH, HEIGHT),
        "X_RC": X_RC_SYNTHETIC, "period": 0.1, "hold_s": 1.0, **kwargs})


def _Resting(x, y, yaw=0.0) -> RigidTransform:
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, CUBE / 2])


LAYOUT = {0: _Resting(0.0, 0.5, 0.3), 1: _Resting(0.15, 0.4, -0.5), 2: _Resting(-0.12, 0.6, 1.2)}


def _Detect(dut, context, image, time):
    """Runs the periodic detection on ``image`` at ``time``; the outputs after it."""
    context.SetTime(time)
    dut.get_rgb_image_input_port().FixValue(context, image)
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    return (dut.get_positions_output_port().Eval(context).copy(),
            dut.get_seen_output_port().Eval(context).copy(),
            dut.get_age_output_port().Eval(context).copy())


def test_camera_matrix_is_drakes_and_scales_with_the_image():
    """The pinhole matrix equals Drake's CameraInfo's; a resized image scales it per axis."""
    np.testing.assert_allclose(CameraMatrixFromFieldOfView(WIDTH, HEIGHT, FOV_Y),
                               CameraInfo(WIDTH, HEIGHT, FOV_Y).intrinsic_matrix(), atol=1e-9)
    np.testing.assert_allclose(ScaledCameraMatrix(K_SYNTHETIC, (WIDTH, HEIGHT), (320, 240)),
                               CameraInfo(320, 240, FOV_Y).intrinsic_matrix(), atol=1e-9)


@pytest.mark.parametrize("estimate, tolerance", [("table", 0.001), ("pose", 0.004)])
def test_centres_of_synthetic_markers(estimate, tolerance):
    """Markers drawn through a known camera give their cubes' centres (both estimates), also
    from an image resized from the calibrated size."""
    dut = _Dut(estimate=estimate, corner_refinement="apriltag")
    truth = np.array([LAYOUT[i].translation() for i in range(3)])
    for size in ((WIDTH, HEIGHT), (960, 720)):
        centres, detections = dut.DetectInImage(_Synthetic(LAYOUT, size).data)
        assert sorted(d.marker_id for d in detections) == [0, 1, 2]
        np.testing.assert_allclose(centres, truth, atol=tolerance)


def test_an_unseen_cube_keeps_its_place_for_hold_s_then_is_missing():
    """Seen: its centre, seen 1, age 0. Unseen: the last centre while age <= hold_s, then NaN;
    a cube never seen is NaN with age inf."""
    dut = _Dut()
    context = dut.CreateDefaultContext()
    positions, seen, age = (dut.get_positions_output_port().Eval(context),
                            dut.get_seen_output_port().Eval(context),
                            dut.get_age_output_port().Eval(context))
    assert np.isnan(positions).all() and not seen.any() and np.isinf(age).all()
    two = {0: LAYOUT[0], 1: LAYOUT[1]}
    positions, seen, age = _Detect(dut, context, _Synthetic(two), 2.0)
    np.testing.assert_array_equal(seen, [1, 1, 0])
    np.testing.assert_array_equal(age, [0, 0, np.inf])
    first = positions[:2].copy()
    np.testing.assert_allclose(first, [LAYOUT[0].translation(), LAYOUT[1].translation()],
                               atol=0.003)
    assert np.isnan(positions[2]).all()
    # Cube 1 goes out of view: held for hold_s.
    positions, seen, age = _Detect(dut, context, _Synthetic({0: LAYOUT[0]}), 2.6)
    np.testing.assert_array_equal(seen, [1, 0, 0])
    np.testing.assert_allclose(age[:2], [0, 0.6])
    np.testing.assert_array_equal(positions[1], first[1])
    # Between detections the outputs follow the time alone: past hold_s, missing.
    context.SetTime(3.5)
    positions = dut.get_positions_output_port().Eval(context)
    np.testing.assert_allclose(dut.get_age_output_port().Eval(context)[:2], [0.9, 1.5])
    assert np.isfinite(positions[0]).all() and np.isnan(positions[1:]).all()
    # Back in view, at a new place.
    moved = _Resting(0.2, 0.55)
    positions, seen, _ = _Detect(dut, context, _Synthetic({0: LAYOUT[0], 1: moved}), 3.8)
    np.testing.assert_array_equal(seen, [1, 1, 0])
    np.testing.assert_allclose(positions[1], moved.translation(), atol=0.003)


def test_outputs_come_from_state_and_detection_from_the_periodic_event():
    """No output depends on the image directly; evaluating outputs never detects; the System
    declares one periodic update at ``period``."""
    dut = _Dut(period=0.25)
    for i in range(dut.num_output_ports()):
        assert not dut.HasDirectFeedthrough(0, i)
    context = dut.CreateDefaultContext()
    dut.get_rgb_image_input_port().FixValue(context, _Synthetic(LAYOUT))
    for _ in range(3):
        dut.get_positions_output_port().Eval(context)
    assert dut.detection_seconds == []
    assert dut.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 0.25
    dut.EvalUniquePeriodicDiscreteUpdate(context)  # The update: it detects once.
    assert len(dut.detection_seconds) == 1


def test_marker_ids_must_be_distinct_and_settings_known():
    with pytest.raises(ValueError, match="distinct"):
        _Dut(marker_ids=[0, 0])
    with pytest.raises(ValueError, match="estimate"):
        _Dut(estimate="depth")


def test_hardware_station_objects_from_configuration_or_perception():
    """source config: the known placement, one port; aruco: ArucoObjectPositions on the camera
    image, with objects.seen and objects.age; aruco without a camera: an error saying what
    to set."""
    scenario = LoadScenario()
    builder = DiagramBuilder()
    known = AddObjectPositions(builder, scenario, None)
    diagram = builder.Build()
    assert [diagram.get_output_port(i).get_name()
            for i in range(diagram.num_output_ports())] == ["objects.positions"]
    np.testing.assert_array_equal(
        diagram.GetOutputPort("objects.positions").Eval(diagram.CreateDefaultContext()), known)

    scenario = LoadScenario(data="hardware: {perception: {source: aruco}}")
    with pytest.raises(ScenarioError, match="hardware.camera is empty"):
        AddObjectPositions(DiagramBuilder(), scenario, None)
    builder = DiagramBuilder()
    image = builder.AddSystem(ConstantValueSource(
        AbstractValue.Make(ImageRgb8U(scenario.camera.sensor.width,
                                      scenario.camera.sensor.height))))
    assert AddObjectPositions(builder, scenario, image.get_output_port()) is None
    diagram = builder.Build()
    names = {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())}
    assert names == {"objects.positions", "objects.seen", "objects.age"}
    perception = diagram.GetSubsystemByName("aruco_object_positions")
    K, size, X_RC = PerceptionCamera(scenario)
    assert size == (160, 160) and perception._K.tolist() == K.tolist()


def test_perception_camera_from_configuration():
    """Configured intrinsics and pose are used as given (quaternion w, x, y, z)."""
    scenario = LoadScenario(data="""
hardware:
  perception:
    source: aruco
    camera_matrix: [900, 910, 640, 360]
    calibrated_size: [1280, 720]
    camera_pose: [0.1, 0.2, 1.0, 0.0, 1.0, 0.0, 0.0]
""")
    K, size, X_RC = PerceptionCamera(scenario)
    np.testing.assert_array_equal(K, [[900, 0, 640], [0, 910, 360], [0, 0, 1]])
    assert size == (1280, 720)
    np.testing.assert_allclose(X_RC.translation(), [0.1, 0.2, 1.0])
    np.testing.assert_allclose(X_RC.rotation().matrix(), np.diag([1.0, -1.0, -1.0]), atol=1e-12)


# The rendered test: the station's own camera (the operator's view), larger than its default
# 160 x 160 so the 4 cm markers span 25-45 pixels (a 720p camera at the same place sees them
# about as large).
RENDERED = "cubes: {aruco_markers: true}\ncamera: {sensor: {width: 960, height: 960}}"


@pytest.fixture(scope="module")
def rendered():
    scenario = LoadScenario(data=RENDERED)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    perception = builder.AddNamedSystem("perception", MakeArucoObjectPositions(scenario))
    builder.Connect(station.GetOutputPort("camera.rgb_image"),
                    perception.get_rgb_image_input_port())
    diagram = builder.Build()
    return scenario, diagram, station, perception


def _Place(rendered, seed: int, context) -> np.ndarray:
    """Puts the cubes of ``seed``'s layout in ``context``; returns their true centres."""
    scenario, _, station, _ = rendered
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    poses = sample_cube_poses(scenario.cubes, np.random.default_rng(seed))
    for cube, X in zip(scenario.cubes.cubes, poses, strict=True):
        plant.SetFreeBodyPose(plant_context, plant.GetBodyByName(f"cube_{cube.name}"), X)
    return station.GetOutputPort("objects.positions").Eval(
        station.GetMyContextFromRoot(context)).copy()


def _Perceive(rendered, context, time):
    _, _, _, perception = rendered
    own = perception.GetMyMutableContextFromRoot(context)
    context.SetTime(time)
    own.SetDiscreteState(perception.EvalUniquePeriodicDiscreteUpdate(own))
    return (perception.get_positions_output_port().Eval(own).copy(),
            perception.get_seen_output_port().Eval(own).copy())


def test_rendered_cubes_are_found_within_millimetres(rendered):
    """On Drake's rendered operator view (VTK), every cube of 3 seeded layouts is found, each
    centre within 4 mm of the plant's (benchmarks/bench_aruco.py: 20 layouts)."""
    _, diagram, _, _ = rendered
    context = diagram.CreateDefaultContext()
    errors = []
    for seed in range(3):
        truth = _Place(rendered, seed, context)
        positions, seen = _Perceive(rendered, context, 0.1 * seed)
        np.testing.assert_array_equal(seen, 1)
        errors.append(np.linalg.norm(positions - truth, axis=1))
    assert np.max(errors) < 0.004, np.round(1000 * np.array(errors), 2)


def test_a_cube_hidden_by_the_gripper_is_held_then_missing(rendered):
    """The gripper moved over a cube hides its marker: seen 0, its last centre held for hold_s
    (1 s), then a NaN row; the other cubes stay found."""
    scenario, diagram, station, _ = rendered
    context = diagram.CreateDefaultContext()
    truth = _Place(rendered, 0, context)
    positions, seen = _Perceive(rendered, context, 0.0)
    np.testing.assert_array_equal(seen, 1)
    plant = station.GetSubsystemByName("plant")  # Not simulated: the arm is only posed.
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context),
                       plant.GetModelInstanceByName("ur5e"),
                       OccludingJoints(scenario, truth[0] + [0, 0, CUBE / 2]))
    held, seen = _Perceive(rendered, context, 0.5)
    assert seen[0] == 0
    np.testing.assert_array_equal(held[0], positions[0])
    later, seen = _Perceive(rendered, context, 1.6)
    assert seen[0] == 0 and np.isnan(later[0]).all()
    visible = seen > 0
    assert visible.sum() >= 2  # The arm may hide another one too.
    np.testing.assert_allclose(later[visible], truth[visible], atol=0.004)


def test_missing_cube_rows_downstream():
    """NaN rows (cubes perception has lost): the admittance pulls toward the known cubes only;
    MMIPN estimates from the known cubes (finite, as with those rows alone) and, with none
    known, grasps straight below the gripper."""
    from mirage_drake.core.grasp_planning import GraspRequest
    from mirage_drake.systems.mmipn_grasp_planner import MmipnGraspPlanner
    from mirage_drake.systems.virtual_admittance import attraction_force

    known = np.array([[0.1, 0.4, 0.025], [0.3, 0.5, 0.025], [-0.3, 0.55, 0.025]])
    lost = np.insert(known, 2, np.nan, axis=0)
    finite = lost[np.all(np.isfinite(lost), axis=1)]  # What VirtualAdmittance keeps.
    np.testing.assert_array_equal(finite, known)
    assert np.isfinite(attraction_force(np.array([0.0, 0.45, 0.2]), finite, 0.1, 0.05)).all()

    planner = MmipnGraspPlanner()

    def Request(objects):
        return GraspRequest(time=0.0, X_RT=RigidTransform([0.1, 0.4, 0.2]),
                            objects_positions=objects,
                            robot_positions=np.tile([0.1, 0.4, 0.2], (3, 1)),
                            gaze=np.tile([0, 0, 0, 0, 0, 1.0] * 2, (3, 1)),
                            camera_image=lambda: np.zeros((160, 160, 3), np.uint8))

    np.testing.assert_allclose(planner.Plan(Request(lost)), planner.Plan(Request(known)))
    assert len(planner.estimates) == 2 and np.isfinite(planner.estimates).all()
    np.testing.assert_allclose(planner.Plan(Request(np.full((4, 3), np.nan))), [0.1, 0.4, 0.013])
    assert len(planner.estimates) == 2 and planner.fallbacks >= 1


def test_hardware_path_from_a_video_of_the_rendered_view(rendered, tmp_path):
    """The hardware station's path: a video of the rendered view (MJPG, as a capture would give
    it) read by OpenCvCamera and resized to another size than the calibration's, then
    ArucoObjectPositions through AddObjectPositions: every cube within 5 mm."""
    import time

    from pydrake.systems.analysis import Simulator

    from mirage_drake.systems.opencv_camera import OpenCvCamera

    scenario, diagram, station, _ = rendered
    context = diagram.CreateDefaultContext()
    truth = _Place(rendered, 4, context)
    frame = station.GetOutputPort("camera.rgb_image").Eval(
        station.GetMyContextFromRoot(context)).data
    size = scenario.camera.sensor.width
    video = tmp_path / "view.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (size, size))
    for _ in range(5):
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    K, _, _ = PerceptionCamera(scenario)  # The simulated camera's, at its 960 x 960.
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    hardware = LoadScenario(data=f"""
camera: {{sensor: {{width: 800, height: 800}}}}
hardware:
  camera: '{video}'
  perception: {{source: aruco, camera_matrix: [{fx}, {fy}, {cx}, {cy}],
                calibrated_size: [{size}, {size}], camera_pose: [], hold_s: 60}}
""")
    # camera_pose empty: the look-at of camera.eye_position/target_position, as rendered.
    # hold_s 60: the worker thread stamps a detection with its image's time, and a loaded
    # machine can finish it more than the default 1 s (of simulated time) later; staleness has
    # its own test (test_worker_thread_detects_off_the_update_and_stamps_the_image_time).
    builder = DiagramBuilder()
    camera = builder.AddNamedSystem("camera", OpenCvCamera(str(video), width=800, height=800))
    AddObjectPositions(builder, hardware, camera.GetOutputPort("rgb_image"))
    rig = builder.Build()
    try:
        simulator = Simulator(rig)
        deadline = time.monotonic() + 20
        simulator.set_target_realtime_rate(1.0)  # As the hardware loop runs.
        seen, positions = np.zeros(4), np.full((4, 3), np.nan)
        while not (seen.all() and np.isfinite(positions).all()) and time.monotonic() < deadline:
            simulator.AdvanceTo(simulator.get_context().get_time() + 0.1)
            seen = rig.GetOutputPort("objects.seen").Eval(simulator.get_context())
            positions = rig.GetOutputPort("objects.positions").Eval(simulator.get_context())
        np.testing.assert_array_equal(seen, 1)
        np.testing.assert_allclose(positions, truth, atol=0.005)
    finally:
        rig.GetSubsystemByName("aruco_object_positions").Close()
        camera.Close()


def test_worker_thread_detects_off_the_update_and_stamps_the_image_time():
    """With worker_thread the update hands the image to a thread and stores the detection it
    finished: the centres as without it, the age counted from the image's time."""
    import time

    dut = _Dut(worker_thread=True)
    try:
        context = dut.CreateDefaultContext()
        dut.get_rgb_image_input_port().FixValue(context, _Synthetic(LAYOUT))
        context.SetTime(1.0)
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
        assert not dut.get_seen_output_port().Eval(context).any()  # Handed over, not done.
        deadline, step = time.monotonic() + 10, 1
        while not dut.get_seen_output_port().Eval(context).all() \
                and time.monotonic() < deadline:
            time.sleep(0.01)
            context.SetTime(1.0 + 0.1 * step)
            context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
            step += 1
        np.testing.assert_array_equal(dut.get_seen_output_port().Eval(context), 1)
        np.testing.assert_allclose(dut.get_age_output_port().Eval(context),
                                   context.get_time() - 1.0)
        np.testing.assert_allclose(dut.get_positions_output_port().Eval(context),
                                   _Dut().DetectInImage(_Synthetic(LAYOUT).data)[0])
    finally:
        dut.Close()


def test_a_marker_sheet_prints_at_its_size():
    """The marker PNG carries its print resolution: at 100 % the face is its 50 mm."""
    from PIL import Image

    from mirage_drake.models.aruco_markers import ArucoMarkerTexture

    with Image.open(ArucoMarkerTexture("DICT_4X4_50", 0, 0.05, 0.04)) as image:
        dpi_x, dpi_y = image.info["dpi"]
        assert abs(image.width / dpi_x * 25.4 - 50.0) < 0.1
        assert abs(image.height / dpi_y * 25.4 - 50.0) < 0.1
