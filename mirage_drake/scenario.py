"""The scenario: every setting of a station, as dataclasses loaded from YAML.

A scenario file holds one mapping whose keys are the fields of ``Scenario``; every field has a
default, so a file only names what it changes. ``LoadScenario()`` with no argument gives the
default scenario shipped in the package (``mirage_drake/scenarios/default.yaml``).
"""

# No "from __future__ import annotations": yaml_load_typed reads the real field types.

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import yaml  # PyYAML, a dependency of Drake's Python package.
from pydrake.common.yaml import yaml_load_typed

from mirage_drake.core.errors import ScenarioError
from mirage_drake.core.yaml_schema import SchemaProblem

DEFAULT_SCENARIO_FILE = "default.yaml"


@dataclass(kw_only=True)
class ArmConfig:
    """The simulated UR5e and its servo loop."""

    # Start joint positions (rad), 6 values: the paper's folded pose facing the table.
    initial_positions: list[float] = field(
        default_factory=lambda: [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
    )
    # Joint PD gains of the simulated servo loop: kp (N m/rad) and kd (N m s/rad), 6 each.
    # With gravity feedforward these track a command to under 1 mm at the TCP.
    kp: list[float] = field(default_factory=lambda: [4000.0] * 3 + [1000.0] * 3)
    kd: list[float] = field(default_factory=lambda: [400.0] * 3 + [100.0] * 3)  # N m s/rad.


@dataclass(kw_only=True)
class GripperConfig:
    """The simulated Robotiq 2F-85."""

    initial_opening: float = 0.085  # m, 0 to 0.085.
    pad_friction: float = 1.0  # Coulomb coefficient of the finger pads, > 0.
    kp: float = 2000.0  # N/m, each finger's PD position gain.
    kd: float = 50.0  # N s/m, each finger's PD damping.
    # s, how often the simulated gripper samples gripper.command, >= time_step. The default is
    # the control step (the hardware driver polls the real gripper every 10 ms; at 10 ms a
    # study participant's task grasps failed more often in an A/B, see the README's Models).
    command_period: float = 0.002


@dataclass(kw_only=True)
class TableConfig:
    """The grey table the robot stands on; its top is the plane z = 0 of the base frame."""

    # Table top extent (m) in the robot base frame: [x_min, x_max, y_min, y_max].
    extent: list[float] = field(default_factory=lambda: [-0.55, 0.55, -0.25, 0.95])
    height: float = 0.75  # m, floor to table top.
    friction: float = 0.5  # Coulomb coefficient of the table top.


@dataclass(kw_only=True)
class CubeConfig:
    """One cube: its name (used in prompts and logs) and colour."""

    name: str = "red"  # Unique; the prompts and the logs call the cube by it.
    rgba: list[float] = field(default_factory=lambda: [0.85, 0.1, 0.1, 1.0])  # 0..1 each.


def _default_cubes() -> list[CubeConfig]:
    return [
        CubeConfig(name="red", rgba=[0.85, 0.10, 0.10, 1.0]),
        CubeConfig(name="green", rgba=[0.10, 0.70, 0.20, 1.0]),
        CubeConfig(name="blue", rgba=[0.10, 0.25, 0.90, 1.0]),
        CubeConfig(name="yellow", rgba=[0.95, 0.85, 0.10, 1.0]),
    ]


@dataclass(kw_only=True)
class PlacementConfig:
    """Where cubes are placed at random: a rectangle cut to a ring around the base."""

    # Region (m) in the base frame: [x_min, x_max, y_min, y_max].
    region: list[float] = field(default_factory=lambda: [-0.40, 0.40, 0.30, 0.65])
    min_radius: float = 0.30  # m, horizontal distance from the base axis (clear of the base).
    max_radius: float = 0.70  # m, horizontal reach for a grasp from above.
    min_separation: float = 0.11  # m, between cube centres (room for the open fingers).
    random_yaw: bool = True  # Turn each cube about z at random.


@dataclass(kw_only=True)
class CubesConfig:
    """The cubes on the table: free bodies."""

    size: float = 0.05  # m, edge length.
    mass: float = 0.1  # kg.
    friction: float = 1.0  # Coulomb coefficient.
    hydroelastic_modulus: float = 1.0e7  # Pa: compliant, so contact patches form.
    cubes: list[CubeConfig] = field(default_factory=_default_cubes)  # Their number: the task's.
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    # true: each simulated cube carries its ArUco marker (hardware.perception's dictionary,
    # marker_ids and marker_size) on its top face, so ArucoObjectPositions can run on the
    # rendered camera images; false (default): plain coloured cubes.
    aruco_markers: bool = False


CONTACT_MODELS = ("point", "hydroelastic_with_fallback")
DISCRETE_CONTACT_APPROXIMATIONS = ("sap", "similar", "lagged", "tamsi")
COLLISION_FILTERS = ("none", "arm_self", "task")
PAD_GEOMETRIES = ("box", "spheres", "sphere_grid")  # See models/robotiq_2f85.py.
CUBE_GEOMETRIES = ("box", "corners")
HYDROELASTIC_PARTS = ("pads", "housing", "table", "floor", "cubes")


@dataclass(kw_only=True)
class PhysicsConfig:
    """The plant's contact physics: which geometries can touch and how contact is computed.

    The default: a hydroelastic pressure patch where the pads grip a cube (its torsional
    friction holds an off-centre grasp as the real silicone pads do; point contact there,
    with spheres or a box per pad, dropped a third to all of the grasps 15-30 mm off the
    cube's centre, ``benchmarks/bench_grasp_offsets.py``) and point contact for every other
    pair (the cubes on the table by their corners, the arm). The first configuration, which the
    station benchmark compares with, is ``{contact_model: hydroelastic_with_fallback,
    collision_filter: none, pad_geometry: box, cube_geometry: box}`` with every part
    hydroelastic (``OLD_SETTINGS`` in
    ``benchmarks/bench_station.py``).
    """

    # Drake's contact model: point (one contact point per touching pair) or
    # hydroelastic_with_fallback (a pressure patch where both geometries are in `hydroelastic`
    # below, one point elsewhere). Drake's pure "hydroelastic" is not offered: the arm's
    # capsules have no hydroelastic representation.
    contact_model: str = "hydroelastic_with_fallback"
    # Drake's discrete solver: sap, similar, lagged or tamsi. The plant's PD actuators (arm
    # servo, fingers) need sap, similar or lagged; TAMSI ignores their gains.
    discrete_contact_approximation: str = "sap"
    # SAP's near-rigid threshold (Drake's sap_near_rigid_threshold), >= 0: above it SAP softens
    # stiff contact so that it stays well conditioned, to a time scale proportional to the
    # threshold times the plant's step. 0.5 at the 4 ms step allows the stiffness that Drake's
    # default 1.0 allowed at 2 ms (there a 0.1 kg cube sank 3 mm into the table under point
    # contact; at 4 ms with 1.0 the fingers, driven down, sank 14 mm into the table top, with
    # 0.5 they stop on it); lower values are stiffer.
    sap_near_rigid_threshold: float = 0.5
    # Drake's use_sampled_output_ports: true stores the plant's outputs (contact results,
    # poses) after every step, false computes them from the state when asked (about 10%
    # faster here: nothing in the station reads contact results but Meshcat's contact arrows,
    # which then recompute them at their own 32 Hz).
    sampled_output_ports: bool = False
    # Which geometry pairs are checked for contact, beyond the pairs Drake filters itself
    # (bodies joined by a joint, the finger pads against each other):
    #   none: every other pair (the arm's links against each other and everything);
    #   arm_self: not the arm's links against each other or the gripper;
    #   task: also not the links that never reach the table or the cubes (shoulder, upper arm)
    #     against anything; the forearm and wrists still meet the table, floor and cubes.
    collision_filter: str = "task"
    # The finger pads' collision shape: box (one 22 x 8 x 37.5 mm box per pad: one contact
    # point under point contact, so nothing resists the cube turning about the grip axis) or
    # spheres (a 2 x 3 grid of 4 mm spheres on each pad face: up to six points per pad; it
    # covers less than half the pad's face, see benchmarks/bench_grasp_offsets.py) or
    # sphere_grid (3 x 3 spheres of 2 mm reaching the pad's edges: the whole face).
    pad_geometry: str = "box"
    # The cubes' collision shape: box (one box against everything) or corners (the box for the
    # gripper and the other cubes; against the table and the floor, a 1 mm sphere in each
    # corner instead). Drake's point contact between boxes is one point at a corner of the
    # touching face that jumps from step to step: a cube resting on it rocks and turns.
    cube_geometry: str = "corners"
    # The parts with hydroelastic properties (cubes compliant, the rest rigid), among pads,
    # housing, table, floor, cubes; used only by hydroelastic_with_fallback.
    hydroelastic: list[str] = field(default_factory=lambda: ["pads", "cubes"])
    # s, the simulated plant's discrete step: 1 to 5 times the control period `time_step`, so
    # that every plant step starts on a control tick. The control chain and the servos still
    # run at `time_step` (500 Hz); the plant applies the servos' latest desired state through
    # its step (its PD actuators are implicit in SAP) and its measured state holds between
    # steps, as a 250 Hz sensor's would. 4 ms halves the contact solves of a block
    # (`benchmarks/bench_station.py`); a study's stored scenario keeps the step it ran at.
    plant_time_step: float = 0.004


@dataclass(kw_only=True)
class CameraConfig:
    """The operator's view: a perspective camera where a standing operator's eyes are."""

    width: int = 160  # pixels
    height: int = 160  # pixels
    fov_y_deg: float = 60.0  # vertical field of view (degrees).
    # Eye position (m, base frame): standing beside the table, the table on the right, eyes
    # about 1.6 m above the floor.
    eye_position: list[float] = field(default_factory=lambda: [-0.75, -0.15, 0.85])
    # The point the view is centred on (m, base frame): the middle of the workspace.
    target_position: list[float] = field(default_factory=lambda: [0.0, 0.45, 0.0])
    near: float = 0.05  # m, clipping.
    far: float = 5.0  # m, clipping.
    # true: the camera renders from a SceneGraph of its own, posed from the plant only when an
    # image is asked for; false: the plant's SceneGraph holds the renderer, which it then
    # re-poses at every plant step (about 30% slower).
    own_scene_graph: bool = True


@dataclass(kw_only=True)
class VisualizationConfig:
    """Meshcat drawing (used only when a Meshcat is given to the station)."""

    publish_period: float = 1.0 / 32  # s, between Meshcat updates.
    show_collision_geometry: bool = False  # Adds the proximity layer (hidden by default).
    # Arrows for contact forces: off by default, they cost about 12% of the station's speed
    # with Meshcat (the contact results are computed again for them at each publish).
    show_contact_forces: bool = False


@dataclass(kw_only=True)
class MappingConfig:
    """The paper's incremental mapping (eq. 1): x_r = x_r(t0) + clutch * k_m * A * dp_hand."""

    k_m: float = 0.3  # Motion scale, robot metres per hand metre (paper: 0.3), > 0.
    # Headset {H} (Unity, left-handed) to robot base {R}: a mirror, row-major 3x3 (det -1).
    # Default: the operator faces robot +y (frames.OPERATOR_FACING_ROBOT_Y): hand forward ->
    # robot +y, hand right -> robot +x, hand up -> robot +z. The Unity -> ROS convention
    # (x, y, z) -> (z, -x, y) is [0, 0, 1, -1, 0, 0, 0, 1, 0].
    headset_to_robot: list[float] = field(
        default_factory=lambda: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    # m, the headset origin in the robot base frame (p_R = A p_H + offset), as `mirage
    # calibrate headset` measures it. The mapping moves by increments and does not use it; an
    # MMIPN checkpoint with object cues does (it measures the cubes against the gaze rays in
    # the robot frame). The simulated operator's headset is at the robot's origin: zero.
    headset_to_robot_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # false (the paper's three degrees of freedom): the gripper keeps its starting, vertical
    # orientation and only moves; true: it also turns with the hand's rotation increments.
    follow_orientation: bool = False


@dataclass(kw_only=True)
class AdmittanceConfig:
    """Virtual admittance M e'' + C e' + K e = F_APF (per axis, on the TCP position)."""

    mass: float = 1.0  # kg, M > 0.
    damping: float = 16.0  # N s/m, C >= 0 (about critical for M and K below).
    stiffness: float = 60.0  # N/m, K > 0: how far the attraction can pull (F / K).
    attraction_gain: float = 0.1  # N m, k_i of every object (paper: 0.1).
    # m: below this distance the attraction stops growing (the paper's 1/r is unbounded).
    min_distance: float = 0.05
    max_offset: float = 0.05  # m, the largest pull |e| allowed, whatever the forces.


@dataclass(kw_only=True)
class GuardConfig:
    """Limits every command passes before the robot (see CommandGuard)."""

    # Workspace box of the TCP target (m, base frame): [x_min, x_max, y_min, y_max, z_min, z_max].
    workspace: list[float] = field(
        default_factory=lambda: [-0.55, 0.55, 0.15, 0.85, 0.005, 0.65])
    max_tcp_speed: float = 0.5  # m/s, per-tick translation limit of the TCP target.
    max_tcp_angular_speed: float = 1.5  # rad/s, per-tick rotation limit of the TCP target.
    # rad/s, the joint speed limit of teleoperation commands (stricter than the UR5e's pi).
    max_joint_speed: float = 1.5


@dataclass(kw_only=True)
class SupervisedGraspConfig:
    """The supervised grasp the grasp button starts (the executor's motion)."""

    speed: float = 0.12  # m/s, TCP speed of the planned motions.
    open_seconds: float = 0.4  # s, to open the gripper before descending.
    close_seconds: float = 1.0  # s, to close on the object.
    lift_height: float = 0.10  # m, lifted above the grasp pose before control returns.
    # m, the pinch point's height above the table at the grasp: the pads' middles meet the
    # middle of a 5 cm cube.
    grasp_height: float = 0.013


@dataclass(kw_only=True)
class MmipnConfig:
    """The MMIPN grasp planner of conditions mmipn and mirage."""

    # A `mirage train` checkpoint (.pt), or a packaged one by name: clutter_cues (the default;
    # empty means it too), the one that beats every rule pooled in both layouts, or
    # clutter_mmipn, the paper's regression network (the docs' MMIPN page, "The packaged
    # checkpoints").
    checkpoint: str = "clutter_cues"
    # m: an estimate within this distance (x, y) of a known object's centre grasps that
    # object's centre instead (the network picks the object, the known position places the
    # grasp); 0: the grasp goes to the estimate as it is, as in the paper.
    snap_radius: float = 0.0


@dataclass(kw_only=True)
class TeleopConfig:
    """The teleoperation pipeline and the paper's condition."""

    # One of the paper's four conditions: baseline, va (virtual admittance), mmipn, mirage
    # (both). It switches VA on or off and picks the grasp planner.
    condition: str = "baseline"
    headset_rate: float = 90.0  # Hz, how often the operator input is sampled (72-90 on a Quest).
    mapping: MappingConfig = field(default_factory=MappingConfig)
    admittance: AdmittanceConfig = field(default_factory=AdmittanceConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    grasp: SupervisedGraspConfig = field(default_factory=SupervisedGraspConfig)
    mmipn: MmipnConfig = field(default_factory=MmipnConfig)
    # SCHED_FIFO priority (1-99; 0: normal priority) of the live loop's thread (`mirage teleop`,
    # `mirage hardware`) and of ur-rtde's child process, where the system allows it (root,
    # CAP_SYS_NICE or an rtprio limit; otherwise the command says how to allow it and runs on):
    # a browser or other work on the same machine then cannot hold up the 500 Hz loop
    # (mirage_drake/core/realtime.py). Simulations run ahead of real time (`mirage sim`, studies)
    # do not use it.
    realtime_priority: int = 80


CONDITIONS = ("baseline", "va", "mmipn", "mirage")
GRIPPER_INTERFACES = ("socket", "modbus", "none")


@dataclass(kw_only=True)
class UrRtdeConfig:
    """The UR5e over RTDE (ur-rtde's RTDEControlInterface and RTDEReceiveInterface)."""

    robot_ip: str = "127.0.0.1"  # The controller (127.0.0.1: `mirage emulate-ur`).
    # servoJ's lookahead time (s, 0.03-0.2): it smooths the trajectory by looking ahead; a
    # longer one is smoother but lags the operator more.
    servo_lookahead_time: float = 0.1
    # servoJ's proportional gain (100-2000): higher follows the target more closely but can
    # oscillate or trip the robot's safety on jerky input; lower is softer and lags.
    servo_gain: float = 300.0
    # Hz: the controller stops the program if the driver goes quiet for longer than 1 / this.
    watchdog_min_frequency: float = 10.0
    # s of wall time the robot's clock may stand still before the stream counts as lost.
    max_state_age: float = 0.25  # (ur-rtde itself gives up only after 2.5 s.)
    # s (0.1-60): how long each connection step may wait for the controller (the RTDE
    # handshake, the dashboard's greeting, the script port, ur-rtde's sessions) before
    # `mirage hardware` gives up, naming the step. ur-rtde's own 5 s wait for the uploaded
    # control program to start comes on top.
    connect_timeout: float = 3.0
    # Where ur-rtde runs: child (a child process: a crash of ur-rtde, seen when the link
    # drops, is a fault and this process goes on) or in_process (no pipe round trips).
    rtde_process: str = "child"


@dataclass(kw_only=True)
class RobotiqConfig:
    """The Robotiq 2F-85: through its URCap socket on the controller, or over Modbus RTU."""

    # socket (the Robotiq URCap's socket, port 63352), modbus (Modbus RTU: a serial device, or
    # the tool's RS-485 forwarded over TCP by the RS485 URCap) or none (no gripper).
    interface: str = "socket"
    host: str = ""  # Default: the robot's address (the URCaps run on the controller).
    port: int = 63352  # socket: the URCap socket's port.
    # modbus: a serial device (a USB-RS485 adapter, e.g. /dev/ttyUSB0); empty: the tool's
    # RS-485 over TCP at host:rs485_port (the RS485 URCap; stop the Robotiq URCap's own gripper
    # service first: both would drive the same line).
    modbus_device: str = ""
    rs485_port: int = 54321  # modbus over TCP: the RS485 URCap's port.
    slave_id: int = 9  # The gripper's Modbus id (Robotiq's default).
    baudrate: int = 115200  # Serial only (on the tool connector, set it in PolyScope's Tool I/O).
    speed: int = 255  # 0-255 (20-150 mm/s).
    force: int = 100  # 0-255 (20-235 N).
    # s (0.05-30): connecting, and every reply of the gripper (URCap socket or Modbus); a
    # gripper silent for longer fails the link, naming it.
    reply_timeout: float = 1.0


PERCEPTION_SOURCES = ("config", "aruco")
# OpenCV's predefined ArUco dictionaries (cv2.aruco.DICT_*) and how many ids each holds.
ARUCO_DICTIONARY_SIZES = {
    **{f"DICT_{b}X{b}_{n}": n for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)},
    "DICT_ARUCO_ORIGINAL": 1024, "DICT_APRILTAG_16h5": 30, "DICT_APRILTAG_25h9": 35,
    "DICT_APRILTAG_36h10": 2320, "DICT_APRILTAG_36h11": 587,
}


@dataclass(kw_only=True)
class PerceptionConfig:
    """Where the hardware station's ``objects.positions`` come from (see ArucoObjectPositions)."""

    # config: the known placement (hardware.objects_positions, else the seeded one); aruco:
    # found in hardware.camera's images from an ArUco marker on each cube.
    source: str = "config"
    dictionary: str = "DICT_4X4_50"  # OpenCV's ArUco dictionary of the printed markers.
    # The marker id on each cube, one per cube of `cubes.cubes`, distinct, in the dictionary.
    marker_ids: list[int] = field(default_factory=lambda: [0, 1, 2, 3])
    # m, the edge of a marker's black square as printed, in (0, cubes.size]; leave a white
    # margin around it on the face (the simulated markers: 4 cm on 5 cm cubes).
    marker_size: float = 0.04
    period: float = 0.1  # s between detections, in [time_step, 10]: images cost milliseconds.
    # s, in [0, 60]: a cube not seen keeps its last position this long, then is reported
    # missing (a NaN row in objects.positions).
    hold_s: float = 1.0
    # How a marker gives its cube's centre: table (where the ray through the marker's centre
    # meets the top face of a cube resting on the table, z = cubes.size: millimetres from
    # markers a few tens of pixels wide) or pose (the marker's full pose: any height, but its
    # depth is only as good as the marker's apparent size).
    estimate: str = "table"
    # OpenCV's corner refinement: subpix (fast; on small markers the corners sit a little
    # inside the square), apriltag (the corners within 0.3%, 4 times slower, found fewer small
    # markers in the benchmark) or none. See benchmarks/bench_aruco.py.
    corner_refinement: str = "subpix"
    # The camera's intrinsics [fx, fy, cx, cy] (pixels) at `calibrated_size`. Empty: the
    # simulated camera's, from camera.fov_y_deg, camera.width and camera.height.
    camera_matrix: list[float] = field(default_factory=list)
    # [width, height] (pixels) of the images camera_matrix was measured on; images of another
    # size (hardware.camera is resized to camera.width x camera.height) scale it. Empty:
    # [camera.width, camera.height].
    calibrated_size: list[int] = field(default_factory=list)
    distortion: list[float] = field(default_factory=list)  # OpenCV's k1, k2, p1, p2[, k3].
    # X_RC, the camera in the robot base frame: [x, y, z (m), qw, qx, qy, qz], in OpenCV's
    # camera frame (= Drake's: +z along the view, +x right, +y down in the image). Empty: the
    # simulated camera's pose, from camera.eye_position looking at camera.target_position.
    camera_pose: list[float] = field(default_factory=list)


@dataclass(kw_only=True)
class HardwareConfig:
    """The real station (``MakeHardwareStation``)."""

    ur5e: UrRtdeConfig = field(default_factory=UrRtdeConfig)
    gripper: RobotiqConfig = field(default_factory=RobotiqConfig)
    # An OpenCV capture for camera.rgb_image: a device index ("0"), a file or a stream URL.
    # Empty: no camera, and the station has no camera.rgb_image port (MMIPN needs one).
    camera: str = ""
    # Where the cubes are (m, base frame), one [x, y, z] per cube of `cubes.cubes`. Empty:
    # the placement the seed gives, as in the simulation (lay them out to match).
    objects_positions: list[list[float]] = field(default_factory=list)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)


@dataclass(kw_only=True)
class Scenario:
    """Everything a station is built from."""

    seed: int = 0  # One seed for all randomness (cube placement).
    time_step: float = 0.002  # s, the plant step: the UR e-Series 500 Hz control period.
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    table: TableConfig = field(default_factory=TableConfig)
    cubes: CubesConfig = field(default_factory=CubesConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)


def PackagedScenarios() -> list[str]:
    """The names of the scenarios shipped in ``mirage_drake/scenarios`` (``default``, the
    clutter ones), each loadable by name: ``LoadScenario(filename="clutter8")``."""
    folder = resources.files("mirage_drake.scenarios")
    return sorted(entry.name.removesuffix(".yaml") for entry in folder.iterdir()
                  if entry.name.endswith(".yaml"))


def PackagedScenarioFile(name: str) -> Path:
    """The file of the packaged scenario ``name`` (see ``PackagedScenarios``)."""
    return Path(str(resources.files("mirage_drake.scenarios") / f"{name}.yaml"))


def LoadScenario(*, filename: str | Path | None = None, data: str | None = None,
                 overrides: dict | None = None) -> Scenario:
    """Loads a scenario from a YAML file or a YAML string, over the defaults.

    A loaded scenario is not changed afterwards by anything in this package: a command's flags,
    a study's condition and a run's seed are ``overrides`` given here, and a runner that needs
    another value works on its own copy.

    Args:
        filename: A YAML file, or the name of one shipped in the package (``clutter6``,
            ``clutter8``; see ``PackagedScenarios``) where no such file exists. With neither
            argument (nor ``data``), the default scenario of the package.
        data: YAML text (for tests and ``--scenario-text``). Applied after ``filename``.
        overrides: Nested fields, e.g. ``{"seed": 3, "teleop": {"condition": "va"}}``,
            applied last and checked like the file's.

    Raises:
        ScenarioError: The file is missing or not YAML, a field is unknown or has the wrong
            type, or a value is out of range. The message names the field by its full path.
    """
    if filename is None and data is None:
        filename = PackagedScenarioFile(DEFAULT_SCENARIO_FILE.removesuffix(".yaml"))
    scenario = Scenario()
    sources = []
    if filename is not None:
        if not Path(filename).is_file() and str(filename) in PackagedScenarios():
            filename = PackagedScenarioFile(str(filename))
        if not Path(filename).is_file():
            raise ScenarioError(f"Scenario file {filename} does not exist (the scenarios "
                                f"shipped in the package, by name: "
                                f"{', '.join(PackagedScenarios())}).")
        sources.append((str(filename), Path(filename).read_text()))
    if data is not None:
        sources.append(("<data>", data))
    if overrides:
        sources.append(("<overrides>", yaml.safe_dump(overrides)))
    for name, text in sources:
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ScenarioError(f"Scenario {name} is not valid YAML: {e}") from e
        if document is None:
            continue
        # Drake's loader names neither the path of an unknown field nor that of a badly typed
        # one, so the document is checked against the schema first.
        problem = SchemaProblem(document, Scenario, "")
        if problem:
            raise ScenarioError(f"Invalid scenario {name}: {problem}")
        scenario = yaml_load_typed(schema=Scenario, data=text, defaults=scenario)
    ValidateScenario(scenario)
    return scenario


def ValidateScenario(scenario: Scenario) -> None:
    """Checks values that YAML types cannot; raises ScenarioError naming the field."""

    def check(ok: bool, field_path: str, requirement: str, value) -> None:
        if not ok:
            raise ScenarioError(f"Invalid scenario: {field_path} = {value!r}: {requirement}.")

    check(0 < scenario.time_step <= 0.01, "time_step", "must be in (0, 0.01] s", scenario.time_step)
    phys = scenario.physics
    check(phys.contact_model in CONTACT_MODELS, "physics.contact_model",
          f"must be one of {CONTACT_MODELS}", phys.contact_model)
    check(phys.discrete_contact_approximation in DISCRETE_CONTACT_APPROXIMATIONS,
          "physics.discrete_contact_approximation",
          f"must be one of {DISCRETE_CONTACT_APPROXIMATIONS}", phys.discrete_contact_approximation)
    check(phys.collision_filter in COLLISION_FILTERS, "physics.collision_filter",
          f"must be one of {COLLISION_FILTERS}", phys.collision_filter)
    check(phys.pad_geometry in PAD_GEOMETRIES, "physics.pad_geometry",
          f"must be one of {PAD_GEOMETRIES}", phys.pad_geometry)
    check(phys.cube_geometry in CUBE_GEOMETRIES, "physics.cube_geometry",
          f"must be one of {CUBE_GEOMETRIES}", phys.cube_geometry)
    check(phys.sap_near_rigid_threshold >= 0, "physics.sap_near_rigid_threshold", "must be >= 0",
          phys.sap_near_rigid_threshold)
    ratio = phys.plant_time_step / scenario.time_step
    check(math.isfinite(ratio) and round(ratio) in range(1, 6) and abs(ratio - round(ratio)) < 1e-6,
          "physics.plant_time_step", f"must be 1 to 5 times time_step = {scenario.time_step} s "
          "(so that each plant step starts on a control tick)", phys.plant_time_step)
    check(set(phys.hydroelastic) <= set(HYDROELASTIC_PARTS)
          and len(set(phys.hydroelastic)) == len(phys.hydroelastic), "physics.hydroelastic",
          f"must list distinct parts among {HYDROELASTIC_PARTS}", phys.hydroelastic)
    check(len(scenario.arm.initial_positions) == 6, "arm.initial_positions", "needs 6 values",
          scenario.arm.initial_positions)
    for name in ("kp", "kd"):
        values = getattr(scenario.arm, name)
        check(len(values) == 6 and all(v >= 0 for v in values), f"arm.{name}",
              "needs 6 non-negative values", values)
    g = scenario.gripper
    check(0 <= g.initial_opening <= 0.085, "gripper.initial_opening", "must be in [0, 0.085] m",
          g.initial_opening)
    check(g.pad_friction > 0, "gripper.pad_friction", "must be > 0", g.pad_friction)
    check(scenario.time_step <= g.command_period <= 0.1, "gripper.command_period",
          f"must be in [time_step = {scenario.time_step}, 0.1] s", g.command_period)
    t = scenario.table
    check(len(t.extent) == 4 and t.extent[0] < t.extent[1] and t.extent[2] < t.extent[3],
          "table.extent", "needs [x_min, x_max, y_min, y_max] with min < max", t.extent)
    check(t.height > 0, "table.height", "must be > 0 m", t.height)
    c = scenario.cubes
    check(0.01 <= c.size <= 0.08, "cubes.size", "must be in [0.01, 0.08] m (the gripper opens "
          "to 0.085 m)", c.size)
    check(c.mass > 0, "cubes.mass", "must be > 0 kg", c.mass)
    check(len(c.cubes) >= 1, "cubes.cubes", "needs at least one cube", c.cubes)
    names = [cube.name for cube in c.cubes]
    check(len(set(names)) == len(names), "cubes.cubes", "names must be unique", names)
    for i, cube in enumerate(c.cubes):
        check(len(cube.rgba) == 4 and all(0 <= v <= 1 for v in cube.rgba),
              f"cubes.cubes[{i}].rgba", "needs 4 values in [0, 1]", cube.rgba)
    p = c.placement
    check(len(p.region) == 4 and p.region[0] < p.region[1] and p.region[2] < p.region[3],
          "cubes.placement.region", "needs [x_min, x_max, y_min, y_max] with min < max", p.region)
    check(0 <= p.min_radius < p.max_radius, "cubes.placement.min_radius",
          "must be >= 0 and below max_radius", p.min_radius)
    # Below the diagonal, turned cubes could overlap: the sampler then redraws a cube until
    # its footprint is 5 mm clear of the others (models/scene.py, CUBE_CLEARANCE).
    check(p.min_separation >= c.size + 0.005, "cubes.placement.min_separation",
          f"must be at least the cube size + 5 mm ({c.size + 0.005:.3f} m) so cubes never touch",
          p.min_separation)
    cam = scenario.camera
    check(cam.width > 0 and cam.height > 0, "camera.width/height", "must be > 0 pixels",
          (cam.width, cam.height))
    check(0 < cam.fov_y_deg < 180, "camera.fov_y_deg", "must be in (0, 180)", cam.fov_y_deg)
    check(len(cam.eye_position) == 3 and len(cam.target_position) == 3
          and cam.eye_position != cam.target_position, "camera.eye_position/target_position",
          "need 3 values each and must differ", (cam.eye_position, cam.target_position))
    tele = scenario.teleop
    check(tele.condition in CONDITIONS, "teleop.condition", f"must be one of {CONDITIONS}",
          tele.condition)
    check(0 <= tele.realtime_priority <= 99, "teleop.realtime_priority",
          "must be 0 (normal priority) or a SCHED_FIFO priority in 1-99",
          tele.realtime_priority)
    check(tele.headset_rate > 0, "teleop.headset_rate", "must be > 0 Hz", tele.headset_rate)
    check(tele.mapping.k_m > 0, "teleop.mapping.k_m", "must be > 0", tele.mapping.k_m)
    check(len(tele.mapping.headset_to_robot) == 9, "teleop.mapping.headset_to_robot",
          "needs 9 values (a row-major 3x3 mirror)", tele.mapping.headset_to_robot)
    check(len(tele.mapping.headset_to_robot_offset) == 3
          and all(math.isfinite(v) for v in tele.mapping.headset_to_robot_offset),
          "teleop.mapping.headset_to_robot_offset", "needs 3 finite values (m)",
          tele.mapping.headset_to_robot_offset)
    adm = tele.admittance
    check(adm.mass > 0 and adm.damping >= 0 and adm.stiffness > 0, "teleop.admittance",
          "needs mass > 0, damping >= 0, stiffness > 0", (adm.mass, adm.damping, adm.stiffness))
    check(adm.min_distance > 0, "teleop.admittance.min_distance", "must be > 0 m",
          adm.min_distance)
    box = tele.guard.workspace
    check(len(box) == 6 and box[0] < box[1] and box[2] < box[3] and box[4] < box[5],
          "teleop.guard.workspace", "needs [x_min, x_max, y_min, y_max, z_min, z_max]", box)
    for name in ("max_tcp_speed", "max_tcp_angular_speed", "max_joint_speed"):
        check(getattr(tele.guard, name) > 0, f"teleop.guard.{name}", "must be > 0",
              getattr(tele.guard, name))
    check(tele.guard.max_joint_speed <= 3.1416, "teleop.guard.max_joint_speed",
          "must not exceed the UR5e's 180 deg/s (3.1416 rad/s)", tele.guard.max_joint_speed)
    check(tele.grasp.speed > 0, "teleop.grasp.speed", "must be > 0 m/s", tele.grasp.speed)
    check(0 <= tele.mmipn.snap_radius <= 0.2, "teleop.mmipn.snap_radius",
          "must be in [0, 0.2] m (0: grasp at the estimate as it is)", tele.mmipn.snap_radius)
    check(scenario.visualization.publish_period > 0, "visualization.publish_period",
          "must be > 0 s", scenario.visualization.publish_period)
    hw = scenario.hardware
    check(0.03 <= hw.ur5e.servo_lookahead_time <= 0.2, "hardware.ur5e.servo_lookahead_time",
          "must be in [0.03, 0.2] s (servoJ's range)", hw.ur5e.servo_lookahead_time)
    check(100 <= hw.ur5e.servo_gain <= 2000, "hardware.ur5e.servo_gain",
          "must be in [100, 2000] (servoJ's range)", hw.ur5e.servo_gain)
    check(hw.ur5e.watchdog_min_frequency > 0, "hardware.ur5e.watchdog_min_frequency",
          "must be > 0 Hz", hw.ur5e.watchdog_min_frequency)
    check(hw.ur5e.max_state_age >= 0.01, "hardware.ur5e.max_state_age", "must be >= 0.01 s",
          hw.ur5e.max_state_age)
    check(0.1 <= hw.ur5e.connect_timeout <= 60, "hardware.ur5e.connect_timeout",
          "must be in [0.1, 60] s", hw.ur5e.connect_timeout)
    check(hw.ur5e.rtde_process in ("child", "in_process"), "hardware.ur5e.rtde_process",
          "must be child or in_process", hw.ur5e.rtde_process)
    check(0.05 <= hw.gripper.reply_timeout <= 30, "hardware.gripper.reply_timeout",
          "must be in [0.05, 30] s", hw.gripper.reply_timeout)
    check(hw.gripper.interface in GRIPPER_INTERFACES, "hardware.gripper.interface",
          f"must be one of {GRIPPER_INTERFACES}", hw.gripper.interface)
    check(1 <= hw.gripper.slave_id <= 247, "hardware.gripper.slave_id",
          "must be a Modbus slave id, 1-247 (the 2F-85's default is 9)", hw.gripper.slave_id)
    for name in ("speed", "force"):
        check(0 <= getattr(hw.gripper, name) <= 255, f"hardware.gripper.{name}",
              "must be in [0, 255]", getattr(hw.gripper, name))
    check(not hw.objects_positions or (len(hw.objects_positions) == len(c.cubes) and all(
        len(p) == 3 for p in hw.objects_positions)), "hardware.objects_positions",
          f"needs one [x, y, z] per cube ({len(c.cubes)}) or nothing", hw.objects_positions)
    _ValidatePerception(scenario, check)


def _ValidatePerception(scenario: Scenario, check) -> None:
    """hardware.perception, where it is used: by the hardware station (source: aruco) or by
    the simulated cubes' markers (cubes.aruco_markers)."""
    per, n = scenario.hardware.perception, len(scenario.cubes.cubes)
    check(per.source in PERCEPTION_SOURCES, "hardware.perception.source",
          f"must be one of {PERCEPTION_SOURCES}", per.source)
    if per.source != "aruco" and not scenario.cubes.aruco_markers:
        return  # Unused: a scenario with other cubes need not match the default markers.
    check(per.dictionary in ARUCO_DICTIONARY_SIZES, "hardware.perception.dictionary",
          "must be one of OpenCV's ArUco dictionaries, e.g. DICT_4X4_50 (the printed markers')",
          per.dictionary)
    size = ARUCO_DICTIONARY_SIZES.get(per.dictionary, 0)
    check(len(per.marker_ids) == n and len(set(per.marker_ids)) == n
          and all(0 <= i < size for i in per.marker_ids), "hardware.perception.marker_ids",
          f"needs one distinct id per cube ({n}), each in [0, {size}) for {per.dictionary}",
          per.marker_ids)
    check(0 < per.marker_size <= scenario.cubes.size, "hardware.perception.marker_size",
          f"must be in (0, cubes.size = {scenario.cubes.size}] m: the black square, as printed "
          "and measured, on a cube face", per.marker_size)
    check(scenario.time_step <= per.period <= 10, "hardware.perception.period",
          f"must be in [time_step = {scenario.time_step}, 10] s", per.period)
    check(per.estimate in ("table", "pose"), "hardware.perception.estimate",
          "must be table (cubes resting on the table) or pose (the marker's full pose)",
          per.estimate)
    check(per.corner_refinement in ("subpix", "apriltag", "none"),
          "hardware.perception.corner_refinement", "must be subpix, apriltag or none",
          per.corner_refinement)
    check(0 <= per.hold_s <= 60, "hardware.perception.hold_s", "must be in [0, 60] s",
          per.hold_s)
    check(len(per.camera_matrix) in (0, 4) and all(v > 0 for v in per.camera_matrix[:2]),
          "hardware.perception.camera_matrix",
          "needs [fx, fy, cx, cy] in pixels (fx, fy > 0), or nothing for the simulated camera's",
          per.camera_matrix)
    check(len(per.calibrated_size) in (0, 2) and all(v > 0 for v in per.calibrated_size),
          "hardware.perception.calibrated_size",
          "needs [width, height] in pixels, or nothing for [camera.width, camera.height]",
          per.calibrated_size)
    check(len(per.distortion) in (0, 4, 5, 8, 12, 14), "hardware.perception.distortion",
          "needs OpenCV's 4, 5, 8, 12 or 14 coefficients (k1, k2, p1, p2[, k3 ...]) or nothing",
          per.distortion)
    pose = per.camera_pose
    check(len(pose) == 0 or (len(pose) == 7 and abs(sum(q * q for q in pose[3:]) - 1) < 1e-3),
          "hardware.perception.camera_pose", "needs [x, y, z, qw, qx, qy, qz] with a unit "
          "quaternion (the camera in the robot base frame), or nothing for the simulated "
          "camera's pose", pose)
