"""Scenario fields that moved: what an older scenario file says, and what it says now.

The scenario holds Drake's own configs where Drake has one (``plant``: MultibodyPlantConfig,
``simulator``: SimulatorConfig, ``camera.sensor``: CameraConfig, ``visualization``:
VisualizationConfig), and a choice between kinds as a YAML tag (``hardware.gripper.link``).
A file written before that names the fields these replaced;
``LoadScenario`` refuses it with a message that names each such field and where its value goes
now (``OldFieldProblem``), and ``MigrateScenarioDocument`` rewrites one, for a stored study's
settings or a user's file:

    python -m mirage_drake.scenario OLD.yaml > NEW.yaml

Plain YAML data: nothing here needs the scenario's types.
"""

from __future__ import annotations

import copy

from mirage_drake.core.yaml_schema import DumpYamlKeepingTags, LoadYamlKeepingTags, Tagged

# (old path, new path): the value moves as it is.
MOVED_FIELDS = (
    ("physics.plant_time_step", "plant.time_step"),
    ("physics.contact_model", "plant.contact_model"),
    ("physics.discrete_contact_approximation", "plant.discrete_contact_approximation"),
    ("physics.sap_near_rigid_threshold", "plant.sap_near_rigid_threshold"),
    ("physics.sampled_output_ports", "plant.use_sampled_output_ports"),
    ("camera.width", "camera.sensor.width"),
    ("camera.height", "camera.sensor.height"),
    ("visualization.show_collision_geometry", "visualization.publish_proximity"),
    ("visualization.show_contact_forces", "visualization.publish_contacts"),
)
# Old fields whose value changes form as it moves: (old path, what it became).
CHANGED_FIELDS = {
    "camera.fov_y_deg": "camera.sensor.focal: !FovDegrees {y: <degrees>}",
    "camera.near": "camera.sensor.clipping_near (and the depth range camera.sensor.z_near, "
                   "which was near + 0.01)",
    "camera.far": "camera.sensor.clipping_far (and camera.sensor.z_far, which was far - 0.01)",
    "hardware.gripper.interface": "hardware.gripper.link: !RobotiqSocketLink {host, port}, "
                                  "!RobotiqModbusLink {modbus_device, host, rs485_port, "
                                  "slave_id, baudrate} or !NoGripper {}",
    **{f"hardware.gripper.{name}": f"hardware.gripper.link.{name} (in the link's tag)"
       for name in ("host", "port", "modbus_device", "rs485_port", "slave_id", "baudrate")},
}
# The old gripper interface -> the link's tag and the fields it keeps.
GRIPPER_LINKS = {
    "socket": ("RobotiqSocketLink", ("host", "port")),
    "modbus": ("RobotiqModbusLink", ("modbus_device", "host", "rs485_port", "slave_id",
                                     "baudrate")),
    "none": ("NoGripper", ()),
}
_OLD_GRIPPER_FIELDS = ("interface", "host", "port", "modbus_device", "rs485_port", "slave_id",
                       "baudrate")
# What the old camera derived from near and far: the depth range, 1 cm inside the clipping
# (rounded to 1 nm here; only the colour image is used, which the depth range does not touch).
DEPTH_MARGIN = 0.01


def _Get(document: dict, path: str):
    node = document
    for key in path.split("."):
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def OldFields(document) -> list[tuple[str, str]]:
    """(old field, what it became) for each old field that ``document`` (a YAML mapping) sets."""
    if not isinstance(document, dict):
        return []
    moved = [(old, new) for old, new in MOVED_FIELDS if _Get(document, old) is not None]
    changed = [(old, new) for old, new in CHANGED_FIELDS.items()
               if _Get(document, old) is not None]
    return moved + changed


def OldFieldProblem(document) -> str | None:
    """A message naming every old field ``document`` sets and what it became, or None."""
    found = OldFields(document)
    if not found:
        return None
    lines = "; ".join(f"{old} is now {new}" for old, new in found)
    return (f"it uses fields that moved (into Drake's own configs, or into a tagged choice): "
            f"{lines}. Rewrite the file "
            "with `python -m mirage_drake.scenario FILE` (docs/scenario.md).")


def _Pop(document: dict, path: str):
    *parents, last = path.split(".")
    node = document
    for key in parents:
        node = node.get(key)
        if not isinstance(node, dict):
            return None
    value = node.pop(last, None)
    return value


def _Put(document: dict, path: str, value) -> None:
    *parents, last = path.split(".")
    node = document
    for key in parents:
        node = node.setdefault(key, {})
    node[last] = value


def MigrateScenarioDocument(document: dict) -> dict:
    """The old-schema mapping ``document`` rewritten to today's fields (only those it sets).

    Empty sections left behind are removed; a mapping that uses no old field comes back equal.
    """
    new = copy.deepcopy(document) or {}  # Plain YAML data, tags kept (``Tagged``).
    for old, path in MOVED_FIELDS:
        value = _Pop(new, old)
        if value is not None:
            _Put(new, path, value)
    near, far = _Pop(new, "camera.near"), _Pop(new, "camera.far")
    if near is not None:
        _Put(new, "camera.sensor.clipping_near", near)
        _Put(new, "camera.sensor.z_near", round(near + DEPTH_MARGIN, 9))
    if far is not None:
        _Put(new, "camera.sensor.clipping_far", far)
        _Put(new, "camera.sensor.z_far", round(far - DEPTH_MARGIN, 9))
    fov = _Pop(new, "camera.fov_y_deg")
    if fov is not None:
        _Put(new, "camera.sensor.focal", Tagged("FovDegrees", {"y": float(fov)}))
    gripper = _Get(new, "hardware.gripper")
    if isinstance(gripper, dict) and any(name in gripper for name in _OLD_GRIPPER_FIELDS):
        tag, kept = GRIPPER_LINKS.get(gripper.pop("interface", "socket"), GRIPPER_LINKS["socket"])
        old = {name: gripper.pop(name) for name in _OLD_GRIPPER_FIELDS[1:] if name in gripper}
        gripper["link"] = Tagged(tag, {k: v for k, v in old.items() if k in kept})
    for section in ("physics", "camera", "visualization"):
        if new.get(section) == {}:
            del new[section]
    return new


def MigrateScenarioText(text: str) -> str:
    """An old-schema scenario (YAML text) rewritten to today's fields, as YAML text."""
    return DumpYamlKeepingTags(MigrateScenarioDocument(LoadYamlKeepingTags(text) or {}))
