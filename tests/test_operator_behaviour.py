"""The simulated operator's eyes and hand against the published figures they model.

Measured over many seeded attempts in a loop closed through the real IncrementalMapping with a
robot that tracks exactly (``mirage_drake.task.approach_loop``): the operator alone,
without the plant's lag. Each attempt has its own participant drawn from the population and its
own layout from the scenario's sampler.
"""

import dataclasses
import functools

import pytest

from mirage_drake.operator_model import LoadOperatorProfile
from mirage_drake.scenario import LoadScenario
from mirage_drake.task.approach_loop import (
    ApproachFigures,
    LeadTime,
    RunApproaches,
)

ATTEMPTS = 16


@functools.cache
def _figures(population: str, scenario_name: str = "default", attempts: int = ATTEMPTS):
    scenario = (LoadScenario(data="{}") if scenario_name == "default"
                else LoadScenario(filename=scenario_name))
    runs = RunApproaches(scenario, population, attempts)
    assert all(run.pressed for run in runs), "every attempt ends in a grasp decision"
    return runs, ApproachFigures(runs, scenario)


def test_the_eyes_reach_the_prompted_cube_before_the_hand_moves():
    """Gaze leads the hand by a few hundred milliseconds (Johansson et al., J Neurosci 2001;
    vision leads action by about 0.5 s in natural tasks, Land & Hayhoe, Vision Res 2001): in
    every attempt the eyes are on the cube before the hand's first stroke, the median lead is
    0.15-0.8 s, and the novice, slower to start under an unfamiliar mapping, leads by more
    (the saccade waits less than the hand; Armstrong et al., Front Hum Neurosci 2013)."""
    novice_runs, novice = _figures("novice_eyehand")
    expert_runs, expert = _figures("expert_eyehand")
    for runs, figures in ((novice_runs, novice), (expert_runs, expert)):
        assert all(LeadTime(run) > 0.05 for run in runs)
        assert 0.15 <= figures["lead_median_s"] <= 0.8
    assert novice["lead_median_s"] > expert["lead_median_s"]


def test_the_eyes_stay_on_the_cube_while_the_hand_travels_and_check_the_gripper_while_aligning():
    """During the transport the eyes fixate the cube (an expert almost all the time, Johansson
    et al. 2001; a novice glances at the gripper, Sailer et al., J Neurosci 2005); once the hand
    has stopped near the cube they move between gripper and cube more often. The profiles of
    the committed studies (no alignment probability) keep one rate throughout."""
    expert = _figures("expert_eyehand")[1]
    novice = _figures("novice_eyehand")[1]
    assert expert["transport_on_target"] >= 0.9
    assert 0.6 <= novice["transport_on_target"] < expert["transport_on_target"]
    for figures in (expert, novice):
        assert figures["aligning_on_target"] < figures["transport_on_target"] - 0.05
    assert 0.2 <= novice["aligning_on_target"] <= 0.8  # Both gripper and cube are looked at.
    assert LoadOperatorProfile("novice").gaze.alignment_glance_probability is None


def test_the_hand_stops_off_target_along_the_viewing_ray_and_short_of_the_cube():
    """In VR depth is misjudged and compressed (distances judged at about 74 %, Renner et al.,
    ACM Comput Surv 2013): the stop error lies mostly along the viewing ray, biased toward the
    operator (short), and is a few centimetres for a novice, less for an expert; across the ray
    (judged from the image) it stays within millimetres."""
    novice = _figures("novice_eyehand")[1]
    expert = _figures("expert_eyehand")[1]
    assert novice["along_sd_mm"] > 3 * novice["across_sd_mm"]
    assert novice["along_mean_mm"] < 0 and expert["along_mean_mm"] < 0
    assert novice["across_sd_mm"] < 10
    assert 8 <= novice["error_median_mm"] <= 50
    assert expert["error_median_mm"] < novice["error_median_mm"]


def test_among_close_cubes_the_gripper_sometimes_stops_nearer_a_neighbour():
    """With eight cubes 6 cm apart (the clutter8 scenario) the same depth errors leave the
    gripper nearer another cube in some attempts: the ambiguity intention recognition is for.
    Most stops are still nearest the target."""
    clutter = _figures("novice_eyehand", "clutter8", 2 * ATTEMPTS)[1]
    assert 0 < clutter["nearer_neighbour"] <= 0.5


@pytest.mark.parametrize("population", ["novice_eyehand", "expert_eyehand"])
def test_the_eyehand_profiles_are_the_committed_ones_plus_the_alignment_glances(population):
    """The *_eyehand populations differ from the committed novice and expert only in the new
    gaze field and their names, so the populations stay comparable."""
    base = LoadOperatorProfile(population.removesuffix("_eyehand"))
    new = LoadOperatorProfile(population)
    assert new.gaze.alignment_glance_probability is not None
    reverted = dataclasses.replace(
        new, name=base.name,
        gaze=dataclasses.replace(new.gaze, alignment_glance_probability=None))
    assert reverted == base


def test_a_population_with_poor_depth_judgement_stops_nearer_a_neighbour_even_among_four_cubes():
    """``novice_poor_depth`` (distances judged at 60 %, the low end of what VR depth studies
    report, Renner et al. 2013; one correction at most) stops further short along the viewing
    ray than the novice, still within millimetres across it, and in the paper's four-cube
    layout sometimes nearer another cube, where nearest-to-gripper then picks the wrong one."""
    poor = _figures("novice_poor_depth", "default", 2 * ATTEMPTS)[1]
    novice = _figures("novice_eyehand")[1]
    assert poor["along_mean_mm"] < novice["along_mean_mm"] < 0
    assert poor["across_sd_mm"] < 10
    assert poor["nearer_neighbour"] > 0


def test_the_poor_depth_population_is_the_eyehand_novice_with_four_fields_changed():
    base = LoadOperatorProfile("novice_eyehand")
    poor = LoadOperatorProfile("novice_poor_depth")
    assert poor.perception.depth_bias < base.perception.depth_bias
    assert poor.reach.max_corrections < base.reach.max_corrections
    reverted = dataclasses.replace(
        poor, name=base.name,
        perception=dataclasses.replace(poor.perception, depth_bias=base.perception.depth_bias,
                                       depth_noise=base.perception.depth_noise),
        reach=dataclasses.replace(poor.reach, max_corrections=base.reach.max_corrections,
                                  correction_threshold=base.reach.correction_threshold))
    assert reverted == base


def test_the_poor_tracking_population_is_the_eyehand_novice_with_three_gaze_fields_changed():
    base = LoadOperatorProfile("novice_eyehand")
    poor = LoadOperatorProfile("novice_poor_tracking")
    assert poor.gaze.fixation_offset_deg == pytest.approx(2 * base.gaze.fixation_offset_deg, 0.01)
    reverted = dataclasses.replace(poor, name=base.name, gaze=base.gaze)
    assert reverted == base


def test_with_poor_eye_tracking_the_gaze_rule_names_the_wrong_cube_more_often():
    """``novice_poor_tracking`` (twice the tracker's fixation offset, more looks at the gripper)
    among eight close cubes: the cube nearest the gaze rays is wrong more often and further off
    than for ``novice_eyehand``, over the same participants and layouts, while the hand is the
    same (the gripper rule does exactly as well)."""
    from mirage_drake.mmipn.evaluate import metrics, nearest_gaze_baseline, nearest_gripper_baseline
    from mirage_drake.task.approach_loop import ApproachDataset

    scenario = LoadScenario(filename="clutter8")
    figures = {}
    for population in ("novice_eyehand", "novice_poor_tracking"):
        runs = _figures(population, "clutter8", 2 * ATTEMPTS)[0]  # Every attempt decided.
        data = ApproachDataset(runs, scenario)
        figures[population] = (metrics(nearest_gaze_baseline(data), data),
                               metrics(nearest_gripper_baseline(data), data))
    (gaze_good, hand_good), (gaze_poor, hand_poor) = figures.values()
    assert gaze_poor["mae_mm"] > gaze_good["mae_mm"]
    assert gaze_poor["selection_accuracy"] < gaze_good["selection_accuracy"]
    assert hand_poor["selection_accuracy"] == hand_good["selection_accuracy"]
