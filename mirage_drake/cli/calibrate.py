"""``mirage calibrate``: the board to print, the camera's intrinsics, its pose in the robot base
frame, and the headset-to-robot mapping, each written as a scenario fragment (the logic is in
``mirage_drake.calibration.fit`` and ``mirage_drake.calibration.headset``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from mirage_drake.calibration import fit as calibration
from mirage_drake.calibration.headset import FitHeadsetToRobot, ReadHeadsetPairs
from mirage_drake.core.errors import CalibrationError


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``mirage calibrate JOB`` (board, camera, capture, camera-pose, headset)."""
    parser = subparsers.add_parser(
        "calibrate", help="the camera, its pose and the headset mapping, as scenario fragments",
        description="Each calibration writes a scenario fragment (--out FRAGMENT.yaml): pass it "
        "with --scenario, or paste its keys into your scenario. The same --out for several "
        "calibrations merges them into one file. README: 'Running a real cell'.")
    jobs = parser.add_subparsers(dest="job", required=True, metavar="JOB", title="calibrations",
                                 help="mirage calibrate JOB --help gives its flags",
                                 parser_class=type(parser))

    board = jobs.add_parser("board", help="write the ChArUco board as a PNG to print")
    _add_board_arguments(board)
    board.add_argument("--out", type=Path, required=True, metavar="BOARD.png",
                       help="the PNG to write")
    board.add_argument("--dpi", type=int, default=300,
                       help="the printer's dots per inch (stored in the PNG; print at 100%%)")
    board.set_defaults(run=_RunBoard)

    camera = jobs.add_parser("camera", help="the camera's intrinsics from views of the board")
    _add_image_arguments(camera, required=True)
    _add_board_arguments(camera)
    camera.add_argument("--distortion-terms", type=int, choices=calibration.DISTORTION_TERMS,
                        default=2, help="lens distortion terms to fit: 0 none, 2 k1 k2, 4 and "
                        "p1 p2, 5 and k3 (wide lenses, 30+ views)")
    camera.add_argument("--min-views", type=int, default=4,
                        help="the fewest views with the board accepted (take 20-40)")
    camera.add_argument("--max-views", type=int, default=40,
                        help="at most this many views are used, evenly spread over those found")
    _add_out_argument(camera)
    camera.set_defaults(run=_RunCamera)

    capture = jobs.add_parser(
        "capture", help="hand-eye views: camera frames and the robot's TCP pose over RTDE, "
        "written for camera-pose --hand-eye",
        description="The board on the flange, the camera still: for each capture move the arm "
        "(freedrive or jog) so that the board is tilted 20-40 degrees differently, let go; the "
        "capture waits until the TCP holds still, takes a fresh frame, reads RTDE's "
        "actual_TCP_pose (ur-rtde getActualTCPPose) and keeps the view if the board is found. "
        "It writes DIR/capture_NN.png and DIR/poses.csv (image,x,y,z,rx,ry,rz and the joints): "
        "then mirage calibrate camera-pose --hand-eye DIR/poses.csv with the same board flags. "
        "The TCP: the pose is the controller's active TCP; any TCP offset set on the pendant "
        "gives the same camera pose as long as it stays the same for every capture (a change "
        "is refused). TCP 0 (the flange) makes the board pose camera-pose prints the board on "
        "the flange; with the gripper's TCP set it is in that TCP's frame.")
    capture.add_argument("--robot-ip", required=True, metavar="HOST",
                         help="the UR controller (127.0.0.1: mirage emulate-ur)")
    capture.add_argument("--connect-timeout", type=float, default=3.0, metavar="S",
                         help="each connection step's timeout, s")
    group = capture.add_argument_group("where the frames come from (one of)")
    source = group.add_mutually_exclusive_group(required=True)
    source.add_argument("--device", type=int, metavar="N", help="an OpenCV capture device")
    source.add_argument("--video", metavar="FILE|URL",
                        help="a stream URL (rtsp://, http://: live like --device), or a video "
                        "file: each capture takes its next --every-th frame (dry runs)")
    source.add_argument("--images", type=Path, nargs="+", metavar="PATH",
                        help="image files or folders: each capture takes the next (dry runs)")
    group.add_argument("--every", type=int, default=1, help="--video FILE: every N-th frame")
    when = capture.add_argument_group("when to capture (one of)").add_mutually_exclusive_group()
    when.add_argument("--on-enter", action="store_true",
                      help="at each Enter (the default); q + Enter or Ctrl-D finishes")
    when.add_argument("--interval", type=float, metavar="S",
                      help="every S seconds (move the arm and hold it still in between)")
    capture.add_argument("--frames", type=int, default=15, metavar="K",
                         help="views to keep (the board found, the arm still; take 10-20)")
    _add_board_arguments(capture)
    capture.add_argument("--out", type=Path, required=True, metavar="DIR",
                         help="the folder to write (a new one, or one without poses.csv)")
    capture.set_defaults(run=_RunCapture)

    pose = jobs.add_parser(
        "camera-pose", help="the camera in the robot base frame: a board at a known pose, or "
        "hand-eye with the board on the flange")
    how = pose.add_mutually_exclusive_group(required=True)
    how.add_argument("--board-pose", type=float, nargs=7,
                     metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                     help="the board's pose X_RB in the robot base frame (m, quaternion): its "
                     "frame's origin at the outer corner of the top-left square, x right, y "
                     "down, z into the board; face up on the table, x along robot +x: X Y Z 0 1 "
                     "0 0")
    how.add_argument("--hand-eye", type=Path, metavar="POSES.csv",
                     help="the board on the flange: a CSV of image,x,y,z,rx,ry,rz (the TCP pose "
                     "of each image as UR gives it: m, rotation vector; or qw,qx,qy,qz), image "
                     "paths relative to the CSV; mirage calibrate capture writes one. Any TCP "
                     "offset, the same in every row")
    _add_image_arguments(pose, required=False)
    _add_board_arguments(pose)
    pose.add_argument("--scenario", type=Path,
                      help="the scenario with the camera's intrinsics (hardware.perception: "
                      "mirage calibrate camera's fragment)")
    pose.add_argument("--min-views", type=int, default=5,
                      help="--hand-eye: the fewest views with the board accepted (take 10-20)")
    _add_out_argument(pose)
    pose.set_defaults(run=_RunCameraPose)

    headset = jobs.add_parser(
        "headset", help="the headset-to-robot mirror from controller positions touched to "
        "known points")
    headset.add_argument("pairs", type=Path, metavar="PAIRS.csv|.yaml",
                         help="one row per touched point: hx,hy,hz (the controller in the "
                         "headset frame, m) and rx,ry,rz (the point in the robot base frame, "
                         "m); or YAML 'pairs: [{headset: [..], robot: [..]}, ...]'")
    headset.add_argument("--axis-aligned", action="store_true",
                         help="write the nearest axis-aligned mirror instead of the fit")
    _add_out_argument(headset)
    headset.set_defaults(run=_RunHeadset)
    return parser


def _add_board_arguments(parser: argparse.ArgumentParser) -> None:
    default = calibration.CharucoBoardConfig()
    group = parser.add_argument_group("the board (as printed: measure it)")
    group.add_argument("--squares-x", type=int, default=default.squares_x,
                       help="squares along the board's width")
    group.add_argument("--squares-y", type=int, default=default.squares_y,
                       help="squares along its height")
    group.add_argument("--square-length", type=float, default=default.square_length,
                       metavar="M", help="a square's side, m")
    group.add_argument("--marker-length", type=float, default=default.marker_length,
                       metavar="M", help="a marker's black square, m")
    group.add_argument("--dictionary", default=default.dictionary,
                       help="OpenCV's ArUco dictionary of the markers")


def _add_image_arguments(parser: argparse.ArgumentParser, required: bool) -> None:
    group = parser.add_argument_group("where the images come from (one of)")
    source = group.add_mutually_exclusive_group(required=required)
    source.add_argument("--images", type=Path, nargs="+", metavar="PATH",
                        help="image files, or folders of them")
    source.add_argument("--video", type=Path, metavar="FILE", help="a video file")
    source.add_argument("--device", type=int, metavar="N",
                        help="an OpenCV capture device: --frames frames, --interval s apart "
                        "(move the board between them)")
    group.add_argument("--every", type=int, default=10, help="--video: every N-th frame")
    group.add_argument("--frames", type=int, default=30, help="--device: frames to take")
    group.add_argument("--interval", type=float, default=1.0, metavar="S",
                       help="--device: seconds between frames")


def _add_out_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, metavar="FRAGMENT.yaml",
                        help="the scenario fragment to write (one mirage calibrate wrote "
                        "before is merged into); without it, printed")


def _Board(args) -> calibration.CharucoBoardConfig:
    return calibration.CharucoBoardConfig(
        squares_x=args.squares_x, squares_y=args.squares_y, square_length=args.square_length,
        marker_length=args.marker_length, dictionary=args.dictionary)


def _Progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _Images(args):
    if args.video is not None:
        return calibration.ImagesFromVideo(args.video, every=args.every)
    if args.device is not None:
        return calibration.ImagesFromDevice(args.device, args.frames, args.interval,
                                            progress=_Progress)
    return _ImagesFromPaths(args.images)


def _ImagesFromPaths(paths):
    import cv2

    for path in paths:
        if path.is_dir():
            yield from calibration.ImagesFromFolder(path)
            continue
        image = cv2.imread(str(path))
        if image is None:
            raise CalibrationError(f"OpenCV cannot read the image {path}.")
        yield path.name, image


def _Write(args, fragment: dict, comments: list[str]) -> None:
    import yaml

    stamp = time.strftime("%Y-%m-%d %H:%M")
    comments = [f"{stamp} mirage calibrate {args.job}: {line}" for line in comments]
    if args.out is None:
        print("\n".join(f"# {c}" for c in comments))
        print(yaml.safe_dump(fragment, sort_keys=False, default_flow_style=None), end="")
        return
    calibration.WriteScenarioFragment(args.out, fragment, comments)
    print(f"wrote {args.out}")


def _RunBoard(args) -> int:
    width, height = calibration.WriteCharucoBoardImage(_Board(args), args.out, dpi=args.dpi)
    print(f"wrote {args.out}: {args.squares_x} x {args.squares_y} squares of "
          f"{1000 * args.square_length:g} mm, markers {1000 * args.marker_length:g} mm "
          f"({args.dictionary}); {width:.0f} x {height:.0f} mm with its margin at {args.dpi} "
          "dpi. Print at 100% (no fit to page), glue it flat, measure a square and pass the "
          "measured --square-length and --marker-length to the calibrations.")
    return 0


def _RunCamera(args) -> int:
    result = calibration.CalibrateCamera(
        _Images(args), _Board(args), distortion_terms=args.distortion_terms,
        min_views=args.min_views, max_views=args.max_views, progress=_Progress)
    K = result.camera_matrix
    print(f"camera: {result.image_size[0]} x {result.image_size[1]} px, fx {K[0, 0]:.2f} fy "
          f"{K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} px, distortion "
          f"{np.round(result.distortion, 5).tolist()}")
    print(f"RMS reprojection error {result.rms:.3f} px over {len(result.views_used)} views "
          f"(worst view {max(result.view_errors):.3f} px); {len(result.views_without_board)} "
          "images without the board")
    if result.rms > 1.0:
        print("warning: over 1 px is poor: blurred or moving views, or the board's flags are "
              "not the print's (measure --square-length)", file=sys.stderr)
    _Write(args, calibration.IntrinsicsFragment(result),
           [f"{len(result.views_used)} views, RMS reprojection error {result.rms:.3f} px"])
    return 0


def _Intrinsics(args, image_size: tuple[int, int]):
    """The scenario's camera matrix at ``image_size`` and its distortion."""
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.perception import PerceptionCamera
    from mirage_drake.systems.aruco_object_positions import ScaledCameraMatrix

    scenario = LoadScenario(filename=args.scenario) if args.scenario else LoadScenario()
    perception = scenario.hardware.perception
    if not perception.camera_matrix:
        print("warning: the scenario has no hardware.perception.camera_matrix: using the "
              "simulated camera's (run mirage calibrate camera first and pass its fragment "
              "with --scenario)", file=sys.stderr)
    K, size, _ = PerceptionCamera(scenario)
    if tuple(size) != tuple(image_size):
        K = ScaledCameraMatrix(K, size, image_size)
    return K, perception.distortion


def _BoardFlags(args) -> str:
    """The board flags that differ from the default, as they are typed."""
    default = calibration.CharucoBoardConfig()
    flags = []
    for name in ("squares_x", "squares_y", "square_length", "marker_length", "dictionary"):
        if getattr(args, name) != getattr(default, name):
            flags.append(f"--{name.replace('_', '-')} {getattr(args, name)}")
    return "".join(f" {f}" for f in flags)


def _RunCapture(args) -> int:
    from mirage_drake.calibration import capture

    if args.frames < 1 or (args.interval is not None and args.interval <= 0):
        raise CalibrationError("--frames must be at least 1 and --interval positive.")
    board = _Board(args)
    calibration.MakeCharucoBoard(board)  # A wrong board flag is told before anything opens.
    if args.device is not None:
        frames = capture.LiveCamera(args.device)
    elif args.video is not None and "://" in args.video:
        frames = capture.LiveCamera(args.video)
    elif args.video is not None:
        if not Path(args.video).is_file():
            raise CalibrationError(f"No video file {args.video} (a stream needs its URL).")
        frames = calibration.ImagesFromVideo(args.video, every=args.every)
    else:
        frames = _ImagesFromPaths(args.images)
    count = args.frames

    def on_enter(number: int) -> bool:
        try:
            line = input(f"capture {number}/{count}: move the arm, let go, press Enter "
                         "(q + Enter: finish) ")
        except (EOFError, KeyboardInterrupt):
            print()
            return False
        return line.strip().lower() not in ("q", "quit")

    def on_interval(number: int) -> bool:
        _Progress(f"capture {number}/{count} in {args.interval:g} s: move the arm, let go")
        try:
            time.sleep(args.interval)
        except KeyboardInterrupt:
            return False
        return True

    try:
        robot = capture.RobotTcpReader(args.robot_ip, args.connect_timeout)
        try:
            first = robot.Read()
            _Progress(f"connected to {args.robot_ip}: TCP "
                      f"[{', '.join(f'{v:.4f}' for v in first.tcp)}] (m, rotation vector)")
            result = capture.CaptureHandEyeViews(
                frames, robot, args.out, board, count=count,
                wait=on_interval if args.interval is not None else on_enter,
                progress=_Progress)
        finally:
            robot.Close()
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()
    skipped = f", {len(result.skipped)} attempt(s) not kept" if result.skipped else ""
    if not result.images:
        raise CalibrationError(f"No view was captured{skipped}: the board must be found in the "
                               "frame (whole, sharp, the board flags as printed) and the arm "
                               "still.")
    print(f"wrote {len(result.images)} views to {args.out} ({capture.POSES_FILE} and the "
          f"images){skipped}")
    if not result.rotations_suffice:
        print(f"warning: these views do not turn enough for a hand-eye calibration (at least "
              f"{calibration.MIN_HAND_EYE_TURN_DEG:.0f} degrees about two different axes, 3 "
              "views or more): capture more into another --out, tilting the board 20-40 "
              "degrees about the tool's x and y", file=sys.stderr)
    print(f"next: mirage calibrate camera-pose --hand-eye {result.poses_file} --scenario "
          f"cell.yaml --out cell.yaml{_BoardFlags(args)}")
    return 0


def _RunCameraPose(args) -> int:
    board = _Board(args)
    if args.hand_eye is not None:
        paths, poses = calibration.ReadTcpPoses(args.hand_eye)
        images = list(_ImagesFromPaths(paths))
        K, distortion = _Intrinsics(args, (images[0][1].shape[1], images[0][1].shape[0]))
        result = calibration.CameraPoseFromHandEye(images, poses, board, K, distortion,
                                                   min_views=args.min_views)
        X_RC = result.X_RC
        print("the board in the TCP frame (X_TB): "
              f"{[round(v, 5) for v in calibration.PoseVector(result.X_TB)]}")
        summary = (f"hand-eye, {len(result.views_used)} views, RMS reprojection error "
                   f"{result.rms:.3f} px, the worst view {1000 * max(result.view_errors_m):.1f}"
                   f" mm / {max(result.view_errors_deg):.2f} deg off")
    else:
        if args.images is None and args.video is None and args.device is None:
            raise CalibrationError("--board-pose needs the images of the board: --images, "
                                   "--video or --device.")
        images = list(_Images(args))
        if not images:
            raise CalibrationError("No images were read.")
        K, distortion = _Intrinsics(args, (images[0][1].shape[1], images[0][1].shape[0]))
        result = calibration.CameraPoseFromBoard(
            images, board, calibration.PoseFromVector(args.board_pose), K, distortion)
        X_RC = result.X_RC
        summary = (f"board at a known pose, {len(result.views_used)} view(s), RMS reprojection "
                   f"error {result.rms:.3f} px, views {1000 * result.spread_m:.1f} mm / "
                   f"{result.spread_deg:.2f} deg apart")
    print(f"camera pose X_RC [x, y, z, qw, qx, qy, qz]: "
          f"{[round(v, 5) for v in calibration.PoseVector(X_RC)]}")
    print(summary)
    _Write(args, calibration.CameraPoseFragment(X_RC), [summary])
    return 0


def _RunHeadset(args) -> int:
    p_H, p_R = ReadHeadsetPairs(args.pairs)
    fit = FitHeadsetToRobot(p_H, p_R)
    A = fit.axis_aligned if args.axis_aligned else fit.A
    print(f"headset_to_robot (row-major, det {np.linalg.det(A):.0f}): "
          f"{np.round(A, 4).reshape(-1).tolist()}")
    print(f"the nearest axis-aligned mirror, {fit.axis_aligned_deg:.1f} deg away: "
          f"{fit.axis_aligned.astype(int).reshape(-1).tolist()}")
    print(f"offset (the headset origin in the robot frame; the mapping does not use it, "
          f"MMIPN's gaze cues do): "
          f"{np.round(fit.translation, 4).tolist()} m")
    print(f"residual: RMS {1000 * fit.rms:.1f} mm, per point "
          f"{np.round(1000 * fit.residuals, 1).tolist()} mm")
    if fit.coplanar:
        print("note: the points lie in one plane: Unity's left-handedness is assumed, not "
              "checked (touch one point higher to check it)", file=sys.stderr)
    elif fit.rotation_rms < fit.rms / 3:
        print(f"warning: a rotation fits the points better ({1000 * fit.rotation_rms:.1f} mm) "
              "than a mirror: are the headset positions in Unity's left-handed frame, and the "
              "pairs in order?", file=sys.stderr)
    _Write(args, calibration.HeadsetFragment(A, fit.translation),
           [f"{len(p_H)} points, residual RMS {1000 * fit.rms:.1f} mm"
            + (" (axis-aligned)" if args.axis_aligned else "")])
    return 0
