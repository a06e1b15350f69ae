"""The scenario's types: every setting of a station, as dataclasses and Drake's own configs.

Each field's comment gives its unit and range; ``docs/scenario.md``'s reference is written from
them (``scripts/scenario_reference.py``).
"""

# No "from __future__ import annotations": yaml_load_typed reads the real field types.

from dataclasses import dataclass, field

from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from mirage_drake.core.conditions import CONDITIONS
from mirage_drake.core.operator_input import DEFAULT_CONTROL_LEASE_S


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


def _DefaultPlant() -> MultibodyPlantConfig:
    """Drake's MultibodyPlantConfig with the station's values (Drake's defaults elsewhere).

    - ``time_step`` 0.004 s: the plant's discrete step, 1 to 5 times the control period
      ``Scenario.time_step`` so that every plant step starts on a control tick. The control
      chain and the servos still run at 500 Hz; the plant applies the servos' latest desired
      state through its step (its PD actuators are implicit in SAP) and its measured state
      holds between steps, as a 250 Hz sensor's would. 4 ms halves the contact solves of a
      block (``benchmarks/bench_station.py``); a study's stored scenario keeps the step it ran at.
    - ``contact_model`` hydroelastic_with_fallback: a pressure patch where both geometries are
      in ``physics.hydroelastic``, one point elsewhere (or point everywhere). Drake's pure
      "hydroelastic" is not offered: the arm's capsules have no hydroelastic representation.
    - ``discrete_contact_approximation`` sap: the plant's PD actuators (arm servo, fingers)
      need sap, similar or lagged; TAMSI ignores their gains.
    - ``sap_near_rigid_threshold`` 0.5: above it SAP softens stiff contact, to a time scale
      proportional to the threshold times the step. 0.5 at 4 ms allows the stiffness that
      Drake's default 1.0 allowed at 2 ms (there a 0.1 kg cube sank 3 mm into the table under
      point contact; at 4 ms with 1.0 the fingers, driven down, sank 14 mm into the table top,
      with 0.5 they stop on it); lower values are stiffer.
    - ``use_sampled_output_ports`` false: the plant's outputs are computed from the state when
      asked (about 10% faster here: nothing in the station reads contact results but Meshcat's
      contact arrows, which then recompute them at their own rate).
    """
    return MultibodyPlantConfig(time_step=0.004, contact_model="hydroelastic_with_fallback",
                                discrete_contact_approximation="sap",
                                sap_near_rigid_threshold=0.5, use_sampled_output_ports=False)


@dataclass(kw_only=True)
class PhysicsConfig:
    """Which geometries can touch, and with which shapes: what Drake has no config for.

    The default: a hydroelastic pressure patch where the pads grip a cube (its torsional
    friction holds an off-centre grasp as the real silicone pads do; point contact there,
    with spheres or a box per pad, dropped a third to all of the grasps 15-30 mm off the
    cube's centre, ``benchmarks/bench_grasp_offsets.py``) and point contact for every other
    pair (the cubes on the table by their corners, the arm). The first configuration, which the
    station benchmark compares with, is ``{collision_filter: none, pad_geometry: box,
    cube_geometry: box}`` with every part hydroelastic (``OLD_SETTINGS`` in
    ``benchmarks/bench_station.py``). The contact model and the solver are Drake's, in
    ``plant``.
    """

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
    # housing, table, floor, cubes; used only by plant.contact_model hydroelastic_with_fallback.
    hydroelastic: list[str] = field(default_factory=lambda: ["pads", "cubes"])


OPERATOR_CAMERA_RENDERER = "mirage_vtk"


def _DefaultCameraSensor() -> CameraConfig:
    """Drake's CameraConfig of the operator's view: 160 x 160 pixels, 60 degrees vertically,
    clipped at 5 cm and 5 m, rendered by VTK (Drake's defaults elsewhere)."""
    return CameraConfig(width=160, height=160, focal=CameraConfig.FovDegrees(y=60.0),
                        clipping_near=0.05, clipping_far=5.0, z_near=0.06, z_far=4.99,
                        renderer_name=OPERATOR_CAMERA_RENDERER, name="operator_camera")


@dataclass(kw_only=True)
class OperatorCameraConfig:
    """The operator's view: a perspective camera where a standing operator's eyes are."""

    # Drake's CameraConfig: its image size, focal (!FovDegrees or !FocalLength), clipping,
    # depth range, renderer_name, background and renderer_class (RenderEngineVtk only) are
    # used. Its pose X_PB is `eye_position` looking at `target_position`; the camera renders
    # only when its image is asked for (at grasp decisions), so its fps, capture_offset,
    # output_delay and LCM publishing fields do not apply and must keep Drake's defaults.
    sensor: CameraConfig = field(default_factory=_DefaultCameraSensor)
    # Eye position (m, base frame): standing beside the table, the table on the right, eyes
    # about 1.6 m above the floor.
    eye_position: list[float] = field(default_factory=lambda: [-0.75, -0.15, 0.85])
    # The point the view is centred on (m, base frame): the middle of the workspace.
    target_position: list[float] = field(default_factory=lambda: [0.0, 0.45, 0.0])
    # true: the camera renders from a SceneGraph of its own, posed from the plant only when an
    # image is asked for; false: the plant's SceneGraph holds the renderer, which it then
    # re-poses at every plant step (about 30% slower).
    own_scene_graph: bool = True


def _DefaultVisualization() -> VisualizationConfig:
    """Drake's VisualizationConfig as the station draws by default: the illustration layer
    at 32 Hz; no collision layer, contact arrows or inertia (each costs speed; contact arrows
    about 12%: the contact results are computed again for them at each publish)."""
    return VisualizationConfig(publish_period=1.0 / 32, publish_proximity=False,
                               publish_contacts=False, publish_inertia=False)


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
class RobotiqSocketLink:
    """The Robotiq URCap's socket on the controller (its ACT, GTO, POS, ... variables)."""

    host: str = ""  # Default: the robot's address (the URCap runs on the controller).
    port: int = 63352  # The URCap socket's port.


@dataclass(kw_only=True)
class RobotiqModbusLink:
    """Modbus RTU: over a serial device, or the tool's RS-485 forwarded over TCP."""

    # A serial device (a USB-RS485 adapter, e.g. /dev/ttyUSB0); empty: the tool's RS-485 over
    # TCP at host:rs485_port (the RS485 URCap; stop the Robotiq URCap's own gripper service
    # first: both would drive the same line).
    modbus_device: str = ""
    host: str = ""  # Default: the robot's address (the RS485 URCap runs on the controller).
    rs485_port: int = 54321  # Over TCP: the RS485 URCap's port.
    slave_id: int = 9  # The gripper's Modbus id (Robotiq's default), 1-247.
    baudrate: int = 115200  # Serial only (on the tool connector, set it in PolyScope's Tool I/O).


@dataclass(kw_only=True)
class NoGripper:
    """No gripper: the command goes nowhere, the opening stays at gripper.initial_opening."""


@dataclass(kw_only=True)
class RobotiqConfig:
    """The Robotiq 2F-85 on the real station, and how it is reached."""

    # How the gripper is reached, a YAML tag: !RobotiqSocketLink (the URCap socket, the
    # default), !RobotiqModbusLink (Modbus RTU) or !NoGripper.
    link: RobotiqSocketLink | RobotiqModbusLink | NoGripper = field(
        default_factory=RobotiqSocketLink)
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
    # simulated camera's, from camera.sensor (focal, width, height).
    camera_matrix: list[float] = field(default_factory=list)
    # [width, height] (pixels) of the images camera_matrix was measured on; images of another
    # size (hardware.camera is resized to camera.sensor.width x height) scale it. Empty:
    # [camera.sensor.width, camera.sensor.height].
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
class MeshcatKeyboardSource:
    """The keyboard or a gamepad on the Meshcat page (MeshcatTeleopSource)."""


@dataclass(kw_only=True)
class NetworkHeadsetSource:
    """A headset over the network protocol (NetworkOperatorSource), with the WebXR page that
    shows it the scene (docs/headset_protocol.md)."""

    token: str = ""  # The shared secret the headset sends in its hello (needed to start).
    host: str = "127.0.0.1"  # The interface to listen on (127.0.0.1: this machine only).
    headset_port: int = 0  # The WebSocket's port (0: a free one).
    # The headset page's HTTP port (0: a free one; fix it, headset_port and Meshcat's port to
    # run adb reverse once).
    page_port: int = 0
    # s, > 0: a headset that sends no valid frame for this long loses control and is closed.
    control_lease_s: float = DEFAULT_CONTROL_LEASE_S
    # With https_key and https_address: the page over HTTPS too, for a headset on the LAN
    # without adb (a certificate naming https_address, e.g. from mkcert).
    https_cert: str = ""
    https_key: str = ""  # The certificate's private key.
    https_address: str = ""  # This machine's address as the headset reaches it.
    https_port: int = 8443  # The HTTPS port, on every interface.


@dataclass(kw_only=True)
class ReplaySource:
    """The operator input of a recorded session, played again (ReplayOperatorSource)."""

    recording: str = ""  # The MCAP file (mirage sim --record, mirage teleop --html's run).


@dataclass(kw_only=True)
class SimulatedOperatorSource:
    """The simulated operator (SimulatedOperator): a participant of a profile, seeded from the
    scenario's seed."""

    profile: str = "expert"  # novice, expert, a variant (docs/simulated_operator.md) or a file.


# The operator sources by the name `--source` gives them.
OPERATOR_SOURCES = {"meshcat": MeshcatKeyboardSource, "network": NetworkHeadsetSource,
                    "replay": ReplaySource, "simulated": SimulatedOperatorSource}


@dataclass(kw_only=True)
class Scenario:
    """Everything a station is built from."""

    seed: int = 0  # One seed for all randomness (cube placement).
    # s, the control period: the UR e-Series' 500 Hz. The Systems and the servos tick at it;
    # the plant steps at plant.time_step, 1 to 5 times it.
    time_step: float = 0.002
    # Drake's MultibodyPlantConfig (applied by Drake's AddMultibodyPlant): the plant's step,
    # contact model and solver. The station's values and why: its own section.
    plant: MultibodyPlantConfig = field(default_factory=_DefaultPlant)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    # Drake's SimulatorConfig (applied by Drake's ApplySimulatorConfig to every simulator a
    # command runs): target_realtime_rate 0 runs as fast as it can (sim, studies); the live
    # commands (teleop, hardware) run at 1, real time.
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    table: TableConfig = field(default_factory=TableConfig)
    cubes: CubesConfig = field(default_factory=CubesConfig)
    camera: OperatorCameraConfig = field(default_factory=OperatorCameraConfig)
    # Drake's VisualizationConfig (applied by Drake's ApplyVisualizationConfig where a Meshcat
    # is given): the default draws the illustration layer at 32 Hz. publish_proximity adds the
    # collision shapes (hidden at first), publish_contacts arrows for contact forces (drawn by
    # the station at 400 N per metre, so a grasp's 40 N squeeze is 10 cm).
    visualization: VisualizationConfig = field(default_factory=_DefaultVisualization)
    # Who drives, a YAML tag: !MeshcatKeyboardSource (the default), !NetworkHeadsetSource,
    # !ReplaySource or !SimulatedOperatorSource; MakeOperatorSource builds it. The live
    # commands and the diagrams take it; `mirage sim` and the studies drive with the simulated
    # operator of their --operator.
    operator: (MeshcatKeyboardSource | NetworkHeadsetSource | ReplaySource
               | SimulatedOperatorSource) = field(default_factory=MeshcatKeyboardSource)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)


__all__ = [
    "ARUCO_DICTIONARY_SIZES", "COLLISION_FILTERS", "CONDITIONS", "CONTACT_MODELS",
    "CUBE_GEOMETRIES", "DISCRETE_CONTACT_APPROXIMATIONS", "HYDROELASTIC_PARTS",
    "OPERATOR_CAMERA_RENDERER", "OPERATOR_SOURCES", "PAD_GEOMETRIES", "PERCEPTION_SOURCES",
    "AdmittanceConfig", "ArmConfig", "CubeConfig", "CubesConfig", "GripperConfig", "GuardConfig",
    "HardwareConfig", "MappingConfig", "MeshcatKeyboardSource", "MmipnConfig",
    "NetworkHeadsetSource", "NoGripper", "OperatorCameraConfig", "PerceptionConfig",
    "PhysicsConfig", "PlacementConfig", "ReplaySource", "RobotiqConfig", "RobotiqModbusLink",
    "RobotiqSocketLink", "Scenario", "SimulatedOperatorSource", "SupervisedGraspConfig",
    "TableConfig", "TeleopConfig", "UrRtdeConfig",
]
