"""Checks of a loaded scenario's values that YAML types cannot express, naming the field."""

import math

from pydrake.systems.sensors import CameraConfig

from mirage_drake.core.errors import ScenarioError
from mirage_drake.scenario.types import (
    ARUCO_DICTIONARY_SIZES,
    COLLISION_FILTERS,
    CONDITIONS,
    CONTACT_MODELS,
    CUBE_GEOMETRIES,
    DISCRETE_CONTACT_APPROXIMATIONS,
    HYDROELASTIC_PARTS,
    PAD_GEOMETRIES,
    PERCEPTION_SOURCES,
    NetworkHeadsetSource,
    RobotiqModbusLink,
    Scenario,
)


def ValidateScenario(scenario: Scenario) -> None:
    """Checks values that YAML types cannot; raises ScenarioError naming the field."""

    def check(ok: bool, field_path: str, requirement: str, value) -> None:
        if not ok:
            raise ScenarioError(f"Invalid scenario: {field_path} = {value!r}: {requirement}.")

    check(0 < scenario.time_step <= 0.01, "time_step", "must be in (0, 0.01] s", scenario.time_step)
    phys = scenario.physics
    plant = scenario.plant
    check(plant.contact_model in CONTACT_MODELS, "plant.contact_model",
          f"must be one of {CONTACT_MODELS}", plant.contact_model)
    check(plant.discrete_contact_approximation in DISCRETE_CONTACT_APPROXIMATIONS,
          "plant.discrete_contact_approximation",
          f"must be one of {DISCRETE_CONTACT_APPROXIMATIONS}", plant.discrete_contact_approximation)
    check(plant.sap_near_rigid_threshold >= 0, "plant.sap_near_rigid_threshold", "must be >= 0",
          plant.sap_near_rigid_threshold)
    ratio = plant.time_step / scenario.time_step
    check(math.isfinite(ratio) and round(ratio) in range(1, 6) and abs(ratio - round(ratio)) < 1e-6,
          "plant.time_step", f"must be 1 to 5 times time_step = {scenario.time_step} s "
          "(so that each plant step starts on a control tick)", plant.time_step)
    phys = scenario.physics
    check(phys.collision_filter in COLLISION_FILTERS, "physics.collision_filter",
          f"must be one of {COLLISION_FILTERS}", phys.collision_filter)
    check(phys.pad_geometry in PAD_GEOMETRIES, "physics.pad_geometry",
          f"must be one of {PAD_GEOMETRIES}", phys.pad_geometry)
    check(phys.cube_geometry in CUBE_GEOMETRIES, "physics.cube_geometry",
          f"must be one of {CUBE_GEOMETRIES}", phys.cube_geometry)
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
    check(cam.sensor.width > 0 and cam.sensor.height > 0, "camera.sensor.width/height",
          "must be > 0 pixels", (cam.sensor.width, cam.sensor.height))
    _ValidateCameraSensor(cam.sensor, check)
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
    source = scenario.operator
    if isinstance(source, NetworkHeadsetSource):
        check(source.control_lease_s > 0, "operator.control_lease_s", "must be > 0 s",
              source.control_lease_s)
        for name in ("headset_port", "page_port", "https_port"):
            check(0 <= getattr(source, name) <= 65535, f"operator.{name}",
                  "must be a TCP port, 0-65535 (0: a free one)", getattr(source, name))
        https = (source.https_cert, source.https_key, source.https_address)
        check(all(https) or not any(https), "operator.https_cert/https_key/https_address",
              "go together: the page over HTTPS needs all three", https)
    check(scenario.simulator.target_realtime_rate >= 0, "simulator.target_realtime_rate",
          "must be >= 0 (0: as fast as it can)", scenario.simulator.target_realtime_rate)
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
    link = hw.gripper.link
    if isinstance(link, RobotiqModbusLink):
        check(1 <= link.slave_id <= 247, "hardware.gripper.link.slave_id",
              "must be a Modbus slave id, 1-247 (the 2F-85's default is 9)", link.slave_id)
    for name in ("speed", "force"):
        check(0 <= getattr(hw.gripper, name) <= 255, f"hardware.gripper.{name}",
              "must be in [0, 255]", getattr(hw.gripper, name))
    check(not hw.objects_positions or (len(hw.objects_positions) == len(c.cubes) and all(
        len(p) == 3 for p in hw.objects_positions)), "hardware.objects_positions",
          f"needs one [x, y, z] per cube ({len(c.cubes)}) or nothing", hw.objects_positions)
    _ValidatePerception(scenario, check)


# The fields of Drake's CameraConfig that a camera rendering on demand does not use.
_UNUSED_CAMERA_FIELDS = ("X_PB", "X_BC", "X_BD", "fps", "capture_offset", "output_delay", "rgb",
                         "depth", "label", "show_rgb", "do_compress", "lcm_bus")


def _ValidateCameraSensor(sensor: CameraConfig, check) -> None:
    """camera.sensor: Drake's own checks (CameraConfig.MakeCameras), a VTK renderer, and
    Drake's defaults in the fields that do not apply here."""
    try:
        sensor.MakeCameras()
    except RuntimeError as e:
        check(False, "camera.sensor", f"Drake refused it: {e}", "")
    check(sensor.renderer_class in ("", "RenderEngineVtk")
          or type(sensor.renderer_class).__name__ == "RenderEngineVtkParams",
          "camera.sensor.renderer_class", "must be RenderEngineVtk (or empty, the same): the "
          "operator's camera renders with VTK", sensor.renderer_class)
    drake_default = CameraConfig()
    changed = [name for name in _UNUSED_CAMERA_FIELDS
               if repr(getattr(sensor, name)) != repr(getattr(drake_default, name))]
    check(not changed, "camera.sensor", f"sets {', '.join(changed)}, which the operator's camera "
          "does not use (its pose is camera.eye_position and camera.target_position; it "
          "renders when its image is asked for, and publishes nothing): leave them out",
          changed)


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
          "needs [width, height] in pixels, or nothing for camera.sensor's width and height",
          per.calibrated_size)
    check(len(per.distortion) in (0, 4, 5, 8, 12, 14), "hardware.perception.distortion",
          "needs OpenCV's 4, 5, 8, 12 or 14 coefficients (k1, k2, p1, p2[, k3 ...]) or nothing",
          per.distortion)
    pose = per.camera_pose
    check(len(pose) == 0 or (len(pose) == 7 and abs(sum(q * q for q in pose[3:]) - 1) < 1e-3),
          "hardware.perception.camera_pose", "needs [x, y, z, qw, qx, qy, qz] with a unit "
          "quaternion (the camera in the robot base frame), or nothing for the simulated "
          "camera's pose", pose)
