"""Intention recognition where the hand alone is ambiguous: close cubes, a hand that stops
between them (issue 13), in a CI-sized configuration.

The samples come from the real simulated operator (``novice_poor_depth``: depth misjudged,
one correction at most) approaching cubes of the ``clutter8`` scenario (eight cubes, 6 cm
apart) through the real ``IncrementalMapping``, with a robot that tracks exactly
(``mirage_drake.task.approach_loop``): what it leaves out of ``mirage dataset`` is the
arm's lag and the rendered view, so the models here are trained without the image. Four
participants, each held out whole in turn.
"""

import functools

import numpy as np

from mirage_drake.mmipn.dataset import SubsetArrays
from mirage_drake.mmipn.evaluate import metrics, nearest_gaze_baseline, nearest_gripper_baseline
from mirage_drake.mmipn.train import predict, train
from mirage_drake.scenario import LoadScenario
from mirage_drake.task.approach_loop import ApproachDataset, RunApproaches

PARTICIPANTS = 4
ATTEMPTS = 60 * PARTICIPANTS


@functools.cache
def _data() -> dict:
    scenario = LoadScenario(filename="clutter8")
    runs = RunApproaches(scenario, "novice_poor_depth", ATTEMPTS, participants=PARTICIPANTS)
    return ApproachDataset(runs, scenario)


def test_the_samples_are_the_operators_decisions_one_subject_per_participant():
    data = _data()
    n = len(data["subject"])
    assert n == ATTEMPTS  # Every attempt ended in a grasp decision.
    assert data["objects_positions"].shape == (n, 8, 3)
    assert data["robot_positions"].shape == (n, 3, 3) and data["gaze"].shape == (n, 3, 12)
    assert np.isfinite(data["gaze"]).all()
    np.testing.assert_array_equal(np.bincount(data["subject"]), [ATTEMPTS // PARTICIPANTS] * 4)
    np.testing.assert_array_equal(
        data["target_position"], data["objects_positions"][np.arange(n), data["target_index"]])


def test_there_the_gripper_alone_often_names_the_wrong_cube():
    accuracy = metrics(nearest_gripper_baseline(_data()), _data())["selection_accuracy"]
    assert accuracy < 0.85


def _held_out_estimates(data: dict, **options) -> np.ndarray:
    """Each participant's decisions estimated by MMIPN-select (without the image, trained with
    its selection loss and ``options``) trained on the other three."""
    subjects = data["subject"]
    estimates = np.zeros_like(data["target_position"])
    for subject in np.unique(subjects):
        train_idx = np.flatnonzero(subjects != subject)
        test_idx = np.flatnonzero(subjects == subject)
        model, _ = train(data, drop="image", epochs=60, seed=0, indices=(train_idx, test_idx),
                         progress=False, variant="select", selection_loss_weight=1.0, **options)
        estimates[test_idx] = predict(model, SubsetArrays(data, test_idx))
    return estimates


def test_with_object_cues_a_trained_model_beats_both_rules_on_held_out_participants():
    """MMIPN-select given each object's distances to the gripper and to the gaze rays (the
    packaged ``clutter_cues`` design), each participant held out in turn: over the four
    held-out sets it beats the cube nearest the gripper and the cube nearest the gaze, in MAE
    and in selection. (Measured: 1.3-2.3 mm and 95.8-97.5 % over training seeds 0-3, against
    the gaze rule's 5.6 mm / 91.2 % and the gripper's 14.3 mm / 79.2 %. Without the cues the
    same network's result depends on the draw and on the CPU's float kernels, 8.4 to 26 mm,
    often worse than the gripper's: it is not tested as if it were a property; see the
    README.)"""
    data = _data()
    model_metrics = metrics(_held_out_estimates(data, object_cues=True), data)
    for rule in (nearest_gripper_baseline, nearest_gaze_baseline):
        figures = metrics(rule(data), data)
        assert model_metrics["mae_mm"] < figures["mae_mm"], rule.__name__
        assert model_metrics["selection_accuracy"] > figures["selection_accuracy"], rule.__name__
