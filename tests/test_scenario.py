"""The scenario schema: defaults, YAML loading and errors that name the field."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.common.yaml import yaml_dump_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from mirage_drake.core.errors import PlacementError, ScenarioError
from mirage_drake.core.yaml_schema import LoadYamlKeepingTags, Tagged
from mirage_drake.models.scene import sample_cube_poses
from mirage_drake.scenario import LoadScenario, PackagedScenarios, Scenario, UpgradeStoredScenario
from mirage_drake.scenario.changes import MigrateScenarioText


def test_default_scenario_is_shipped_and_matches_the_dataclass_defaults():
    """The packaged default.yaml loads and describes the paper's scene."""
    scenario = LoadScenario()
    assert scenario.time_step == 0.002
    assert [c.name for c in scenario.cubes.cubes] == ["red", "green", "blue", "yellow"]
    assert scenario.cubes.size == 0.05
    assert (scenario.camera.sensor.width, scenario.camera.sensor.height) == (160, 160)
    assert scenario.arm.initial_positions == Scenario().arm.initial_positions


def test_data_overrides_only_the_fields_it_names(tmp_path):
    """A file and inline data apply over the defaults, data last."""
    path = tmp_path / "s.yaml"
    path.write_text("seed: 3\ncamera: {sensor: {focal: !FovDegrees {y: 50}}}\n")
    scenario = LoadScenario(filename=path, data="seed: 9\ncubes: {hydroelastic_modulus: 1e6}")
    assert scenario.seed == 9
    assert scenario.camera.sensor.focal.y == 50
    assert scenario.cubes.hydroelastic_modulus == 1e6
    assert scenario.camera.sensor.width == 160


@pytest.mark.parametrize(
    "data, named",
    [
        ("cubes: {placement: {bogus: 3}}", "cubes.placement.bogus"),
        ("cubes: {cubes: [{name: red}, {colour: [1, 0, 0, 1]}]}", "cubes.cubes[1].colour"),
        ("tiem_step: 0.002", "tiem_step"),
    ],
)
def test_unknown_field_is_named_by_its_path(data, named):
    """An unknown key fails with its full dotted path."""
    with pytest.raises(ScenarioError, match=r"unknown field '" + named.replace("[", r"\[")):
        LoadScenario(data=data)


@pytest.mark.parametrize(
    "data, named",
    [
        ("time_step: fast", "time_step"),
        ("camera: {sensor: {width: 1.5}}", "camera.sensor.width"),
        ("plant: {time_step: fast}", "plant.time_step"),
        ("camera: {sensor: {focal: !FovRadians {y: 1}}}", "camera.sensor.focal.*!FovDegrees"),
        ("cubes: {placement: {region: 3}}", "cubes.placement.region"),
        ("seed: true", "seed"),
        ("arm: {initial_positions: [0, 0, a, 0, 0, 0]}", r"arm.initial_positions\[2\]"),
    ],
)
def test_badly_typed_field_is_named(data, named):
    """A value of the wrong type fails with the field's path."""
    with pytest.raises(ScenarioError, match=named):
        LoadScenario(data=data)


@pytest.mark.parametrize(
    "data, named",
    [
        ("time_step: -1", "time_step"),
        ("teleop: {mapping: {headset_to_robot_offset: [0, 1]}}",
         "teleop.mapping.headset_to_robot_offset"),
        ("teleop: {mapping: {headset_to_robot_offset: [0, .nan, 0]}}",
         "teleop.mapping.headset_to_robot_offset"),
        ("arm: {initial_positions: [0, 0]}", "arm.initial_positions"),
        ("cubes: {size: 0.2}", "cubes.size"),
        ("cubes: {placement: {min_separation: 0.01}}", "cubes.placement.min_separation"),
        ("gripper: {initial_opening: 0.2}", "gripper.initial_opening"),
        ("hardware: {gripper: {link: !RobotiqUsbLink {}}}", "hardware.gripper.link.*choices"),
        ("hardware: {gripper: {link: !RobotiqModbusLink {slave_id: 300}}}",
         "hardware.gripper.link.slave_id"),
        ("hardware: {perception: {source: camera}}", "hardware.perception.source"),
        ("hardware: {perception: {source: aruco, dictionary: DICT_9X9_50}}",
         "hardware.perception.dictionary"),
        ("hardware: {perception: {source: aruco, marker_ids: [0, 1, 1, 2]}}",
         r"hardware.perception.marker_ids.*one distinct id per cube \(4\)"),
        ("hardware: {perception: {source: aruco, marker_ids: [0, 1, 2, 50]}}",
         r"hardware.perception.marker_ids.*\[0, 50\) for DICT_4X4_50"),
        ("cubes: {aruco_markers: true}\nhardware: {perception: {marker_size: 0.06}}",
         "hardware.perception.marker_size"),
        ("hardware: {perception: {source: aruco, period: 0}}", "hardware.perception.period"),
        ("hardware: {perception: {source: aruco, hold_s: -1}}", "hardware.perception.hold_s"),
        ("hardware: {perception: {source: aruco, estimate: depth}}",
         "hardware.perception.estimate"),
        ("hardware: {perception: {source: aruco, corner_refinement: fast}}",
         "hardware.perception.corner_refinement"),
        ("hardware: {perception: {source: aruco, camera_matrix: [900, 900, 640]}}",
         "hardware.perception.camera_matrix"),
        ("hardware: {perception: {source: aruco, calibrated_size: [1280]}}",
         "hardware.perception.calibrated_size"),
        ("hardware: {perception: {source: aruco, distortion: [0.1, 0.0]}}",
         "hardware.perception.distortion"),
        ("hardware: {perception: {source: aruco, camera_pose: [0, 0, 1, 1, 1, 0, 0]}}",
         "hardware.perception.camera_pose.*unit quaternion"),
    ],
)
def test_out_of_range_value_is_named(data, named):
    """Values that type-check but make no sense fail with the field's path."""
    with pytest.raises(ScenarioError, match=named):
        LoadScenario(data=data)


def test_missing_file_and_bad_yaml_fail_clearly(tmp_path):
    """A missing file or broken YAML raises ScenarioError saying so."""
    with pytest.raises(ScenarioError, match="does not exist"):
        LoadScenario(filename=tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        LoadScenario(data="seed: [1, 2")


def test_same_seed_gives_same_placement_and_seeds_differ():
    """Placement is a function of the seed alone."""
    config = LoadScenario().cubes

    def positions(seed):
        return np.array([X.translation() for X in
                         sample_cube_poses(config, np.random.default_rng(seed))])

    np.testing.assert_array_equal(positions(7), positions(7))
    assert not np.allclose(positions(7), positions(8))


def test_cubes_never_overlap_and_stay_reachable_over_many_seeds():
    """Over 500 seeds: cubes apart by min_separation (> their diagonal), in region and ring."""
    config = LoadScenario().cubes
    p = config.placement
    for seed in range(500):
        xyz = np.array([X.translation() for X in
                        sample_cube_poses(config, np.random.default_rng(seed))])
        xy = xyz[:, :2]
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2)[np.triu_indices(len(xy), 1)]
        assert gaps.min() >= p.min_separation > config.size * np.sqrt(2)
        radius = np.linalg.norm(xy, axis=1)
        assert np.all((radius >= p.min_radius) & (radius <= p.max_radius))
        assert np.all((xy[:, 0] >= p.region[0]) & (xy[:, 0] <= p.region[1]))
        assert np.all((xy[:, 1] >= p.region[2]) & (xy[:, 1] <= p.region[3]))
        np.testing.assert_allclose(xyz[:, 2], config.size / 2)


def _corners(X, half):
    R = X.rotation().matrix()[:2, :2]
    return X.translation()[:2] + np.array([[sx, sy] for sx in (-half, half)
                                           for sy in (-half, half)]) @ R.T


def _footprint_gap(a, b, half) -> float:
    """The separation (m) of two turned squares along their best separating axis (< 0: they
    overlap), computed from the corners, independently of SquaresOverlap."""
    ca, cb = _corners(a, half), _corners(b, half)
    best = -np.inf
    for X in (a, b):
        R = X.rotation().matrix()[:2, :2]
        for axis in R.T:
            pa, pb = ca @ axis, cb @ axis
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


@pytest.mark.parametrize("name, n, separation", [("clutter6", 6, 0.08), ("clutter8", 8, 0.06)])
def test_clutter_scenarios_ship_close_cubes_that_never_touch(name, n, separation):
    """Loaded by name; n cubes at least `separation` apart and, turned, at least 5 mm apart
    (their diagonal is 7.1 cm: centre distance alone would let them overlap), in 200 seeds."""
    from mirage_drake.scenario import PackagedScenarios

    assert {"default", "clutter6", "clutter8"} <= set(PackagedScenarios())
    scenario = LoadScenario(filename=name)
    config = scenario.cubes
    assert len(config.cubes) == n == len({c.name for c in config.cubes})
    assert config.placement.min_separation == separation
    # MMIPN among close cubes: the packaged network trained there, not the four-cube default.
    assert scenario.teleop.mmipn.checkpoint == "clutter_cues"
    closest_gap = np.inf
    for seed in range(200):
        poses = sample_cube_poses(config, np.random.default_rng(seed))
        xy = np.array([X.translation()[:2] for X in poses])
        for i in range(n):
            for j in range(i + 1, n):
                assert np.linalg.norm(xy[i] - xy[j]) >= separation
                gap = _footprint_gap(poses[i], poses[j], config.size / 2)
                assert gap >= 0.005 - 1e-9, (seed, i, j, gap)
                closest_gap = min(closest_gap, gap)
    assert closest_gap < separation - 0.045  # The sampler does place cubes this close.
    with pytest.raises(ScenarioError, match="clutter8"):  # An unknown name lists the shipped.
        LoadScenario(filename="clutter9")


def test_impossible_placement_raises_with_advice():
    """A region too small for the cubes gives PlacementError, not an endless loop."""
    config = LoadScenario(data="cubes: {placement: {region: [0.0, 0.05, 0.4, 0.45]}}").cubes
    with pytest.raises(PlacementError, match="Enlarge cubes.placement.region"):
        sample_cube_poses(config, np.random.default_rng(0), max_tries=200)


def test_perception_settings_are_checked_only_where_they_are_used():
    """With perception off and plain cubes, a scenario with other cubes need not match the
    default markers (four ids, a 4 cm marker); with either on, it must."""
    LoadScenario(data="cubes: {size: 0.03, cubes: [{name: red}]}")
    for used in ("cubes: {size: 0.03, cubes: [{name: red}], aruco_markers: true}",
                 "cubes: {size: 0.03, cubes: [{name: red}]}\n"
                 "hardware: {perception: {source: aruco}}"):
        with pytest.raises(ScenarioError, match="hardware.perception.marker_ids"):
            LoadScenario(data=used)


def test_overrides_apply_last_and_are_checked_like_a_file():
    scenario = LoadScenario(data="seed: 9", overrides={"seed": 4, "teleop": {"condition": "va"}})
    assert scenario.seed == 4 and scenario.teleop.condition == "va"
    assert scenario.teleop.mmipn.checkpoint == LoadScenario().teleop.mmipn.checkpoint
    with pytest.raises(ScenarioError, match="teleop.condtion"):
        LoadScenario(overrides={"teleop": {"condtion": "va"}})


def test_a_loaded_scenario_is_never_changed_by_the_runners():
    """RunTask with its own seed, the study's run and the command line's flags: each works on
    its own scenario, the caller's stays as it was loaded."""
    import argparse

    from pydrake.common.yaml import yaml_dump_typed

    from mirage_drake.cli.common import load_scenario
    from mirage_drake.task.runner import RunTask

    scenario = LoadScenario(filename="clutter6")
    loaded = yaml_dump_typed(scenario)
    # One block of attempts that time out at 0.3 s: a few seconds of simulation.
    run = RunTask(scenario, blocks=1, seed=scenario.seed + 5, max_trial_seconds=0.3)
    assert run.summary["attempts"] >= 1  # It ran, with its own seed.
    assert yaml_dump_typed(scenario) == loaded

    args = argparse.Namespace(scenario="clutter6", seed=11, contact_forces=True)
    flagged = load_scenario(args, teleop={"condition": "mirage"})
    assert (flagged.seed, flagged.teleop.condition) == (11, "mirage")
    assert flagged.visualization.publish_contacts
    assert yaml_dump_typed(scenario) == loaded


OLD_SCENARIO = Path(__file__).parent / "data" / "scenario_before_drake_configs.yaml"


@pytest.mark.parametrize("name", PackagedScenarios())
def test_every_packaged_scenario_round_trips_through_yaml(name):
    """load -> yaml_dump_typed -> load gives the same scenario (Drake's configs included)."""
    scenario = LoadScenario(filename=name)
    text = yaml_dump_typed(scenario)
    again = LoadScenario(data=text)
    assert yaml_dump_typed(again) == text
    assert isinstance(again.plant, MultibodyPlantConfig)
    assert isinstance(again.simulator, SimulatorConfig)
    assert isinstance(again.visualization, VisualizationConfig)
    assert isinstance(again.camera.sensor, CameraConfig)


def test_the_scenario_holds_drakes_configs_with_the_stations_values():
    scenario = LoadScenario()
    assert (scenario.plant.time_step, scenario.plant.discrete_contact_approximation,
            scenario.plant.sap_near_rigid_threshold) == (0.004, "sap", 0.5)
    assert scenario.simulator.target_realtime_rate == 0.0  # As fast as it can.
    assert scenario.visualization.publish_period == 1 / 32
    assert not scenario.visualization.publish_contacts
    assert (scenario.camera.sensor.width, scenario.camera.sensor.focal.y) == (160, 60.0)


@pytest.mark.parametrize("old, new", [
    ("physics: {plant_time_step: 0.004}", "physics.plant_time_step is now plant.time_step"),
    ("physics: {sampled_output_ports: true}",
     "physics.sampled_output_ports is now plant.use_sampled_output_ports"),
    ("camera: {fov_y_deg: 50}", r"camera.fov_y_deg is now camera.sensor.focal: !FovDegrees"),
    ("camera: {width: 320}", "camera.width is now camera.sensor.width"),
    ("visualization: {show_contact_forces: true}",
     "visualization.show_contact_forces is now visualization.publish_contacts"),
])
def test_an_old_scenario_file_is_refused_naming_the_field_and_what_it_became(old, new):
    with pytest.raises(ScenarioError, match="older version.*" + new.replace(".", r"\.")):
        LoadScenario(data=old)


def test_an_old_scenario_is_rewritten_to_the_same_scenario():
    """The default scenario as stored before the move comes back as today's default."""
    with pytest.raises(ScenarioError, match="physics.plant_time_step is now plant.time_step"):
        LoadScenario(filename=OLD_SCENARIO)
    rewritten = MigrateScenarioText(OLD_SCENARIO.read_text())
    assert yaml_dump_typed(LoadScenario(data=rewritten)) == yaml_dump_typed(LoadScenario())
    # Only what a file sets is rewritten; a file without old fields comes back as it was.
    assert LoadYamlKeepingTags(MigrateScenarioText("camera: {fov_y_deg: 50, near: 0.1}")) == {
        "camera": {"sensor": {"clipping_near": 0.1, "z_near": 0.11,
                              "focal": Tagged("FovDegrees", {"y": 50.0})}}}
    assert yaml.safe_load(MigrateScenarioText("seed: 4\n")) == {"seed": 4}


def test_python_m_mirage_drake_scenario_prints_the_rewritten_file(tmp_path):
    old = tmp_path / "old.yaml"
    old.write_text("seed: 2\nphysics: {plant_time_step: 0.002, collision_filter: none}\n")
    done = subprocess.run([sys.executable, "-m", "mirage_drake.scenario", str(old)],
                          capture_output=True, text=True, check=True)
    assert "RuntimeWarning" not in done.stderr
    scenario = LoadScenario(data=done.stdout)
    assert (scenario.seed, scenario.plant.time_step, scenario.physics.collision_filter) == (
        2, 0.002, "none")


@pytest.mark.parametrize("data, named", [
    ("camera: {sensor: {fps: 30}}", "camera.sensor.*fps"),
    ("camera: {sensor: {X_PB: {translation: [1, 0, 0]}}}", "camera.sensor.*X_PB"),
    ("camera: {sensor: {renderer_class: RenderEngineGl}}", "camera.sensor.renderer_class"),
    ("camera: {sensor: {clipping_near: 1.0, clipping_far: 0.5}}", "camera.sensor.*Drake refused"),
    ("simulator: {target_realtime_rate: -1}", "simulator.target_realtime_rate"),
])
def test_drake_config_values_the_station_cannot_use_are_refused(data, named):
    with pytest.raises(ScenarioError, match=named):
        LoadScenario(data=data)


def test_a_stored_scenario_with_tags_and_old_fields_is_upgraded():
    """A study folder written between the moves (Drake's camera config already, the gripper's
    old interface fields still) reads in today's fields, the same scenario."""
    half = MigrateScenarioText(OLD_SCENARIO.read_text())  # Drake's configs, tags and all.
    half = half.replace("    link: !RobotiqSocketLink {host: '', port: 63352}\n",
                        "    interface: socket\n    host: ''\n    port: 63352\n")
    assert "!FovDegrees" in half and "interface: socket" in half
    upgraded = UpgradeStoredScenario(half)
    assert upgraded == yaml_dump_typed(LoadScenario())
    assert UpgradeStoredScenario(upgraded) == upgraded  # Today's text comes back as it was.
