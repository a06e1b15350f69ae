"""Intention recognition where the hand alone is ambiguous: close cubes, a hand that stops
between them (issue 13), in a CI-sized configuration.

The samples come from the real simulated operator (``novice_poor_depth``: depth misjudged,
one correction at most) approaching cubes of the ``clutter8`` scenario (eight cubes, 6 cm
apart) through the real ``IncrementalMapping``, with a robot that tracks exactly
(``mirage_drake.operator_model.approach_loop``): what it leaves out of ``mirage dataset`` is the
arm's lag and the rendered view, so the models here are trained without the image. Four
participants, each held out whole in turn.
"""

import functools

import numpy as np

from mirage_drake.mmipn.dataset import SubsetArrays
from mirage_drake.mmipn.evaluate import metrics, nearest_gripper_baseline
from mirage_drake.mmipn.train import predict, train
from mirage_drake.operator_model.approach_loop import ApproachDataset, RunApproaches
from mirage_drake.scenario import LoadScenario

PARTICIPANTS = 4
ATTEMPTS = 30 * PARTICIPANTS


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


def test_a_trained_model_beats_nearest_to_gripper_on_every_held_out_subject():
    """Each participant held out in turn (trained on the other three): MMIPN-select, trained
    with its selection loss, has a lower MAE than the cube nearest the gripper on every held-out
    participant, and over all of them picks the intended cube more often. (The regression
    network does not, here: see the README.)"""
    data = _data()
    subjects = data["subject"]
    estimates = np.zeros_like(data["target_position"])
    for subject in np.unique(subjects):
        train_idx = np.flatnonzero(subjects != subject)
        test_idx = np.flatnonzero(subjects == subject)
        model, _ = train(data, drop="image", epochs=60, seed=0, indices=(train_idx, test_idx),
                         progress=False, variant="select", selection_loss_weight=1.0)
        test = SubsetArrays(data, test_idx)
        estimates[test_idx] = predict(model, test)
        assert (metrics(estimates[test_idx], test)["mae_mm"]
                < metrics(nearest_gripper_baseline(test), test)["mae_mm"])
    model_selection = metrics(estimates, data)["selection_accuracy"]
    gripper_selection = metrics(nearest_gripper_baseline(data), data)["selection_accuracy"]
    assert model_selection > gripper_selection
