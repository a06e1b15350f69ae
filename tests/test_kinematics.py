"""Tests for the closed-form UR5e kinematics in mirage_drake.core.kinematics."""

import math

import numpy as np
import pytest
import ur_analytic_ik
from pydrake.math import RigidTransform, RollPitchYaw

from mirage_drake.core.kinematics import (
    UR5E_DH,
    closest_ik_solution,
    solve_ur5e_ik,
    ur5e_forward_kinematics,
)

TWO_PI = 2.0 * math.pi


def _wrap(angle):
    """Wraps angles to (-pi, pi]."""
    return math.pi - np.mod(math.pi - np.asarray(angle), TWO_PI)


def _same_modulo_2pi(q_a, q_b, tol):
    """True where joint vectors agree modulo 2*pi (broadcasts over rows)."""
    return np.all(np.abs(_wrap(np.asarray(q_a) - np.asarray(q_b))) < tol, axis=-1)


def _assert_pose_close(X_actual, X_desired, tol=1e-7):
    """Asserts two poses (or batches) agree in position (m) and rotation."""
    X_actual, X_desired = np.broadcast_arrays(X_actual, X_desired)
    np.testing.assert_allclose(X_actual[..., :3, 3], X_desired[..., :3, 3], atol=tol)
    np.testing.assert_allclose(X_actual[..., :3, :3], X_desired[..., :3, :3], atol=tol)


def _random_configurations(seed, n):
    """Uniformly random joint vectors in [-pi, pi]^6."""
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, size=(n, 6))


def test_dh_parameters_are_the_published_ur5e_values():
    """UR5E_DH holds the published UR5e DH table and is immutable."""
    assert UR5E_DH.d == (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
    assert UR5E_DH.a == (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(UR5E_DH.alpha, [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0])
    with pytest.raises(AttributeError):
        UR5E_DH.d1 = 0.0


def test_forward_kinematics_sanity_values():
    """FK gives the known flange poses at zero and at the 'home, tool down' pose."""
    X_zero = ur5e_forward_kinematics(np.zeros(6))
    np.testing.assert_allclose(X_zero[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)
    np.testing.assert_allclose(X_zero[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    q_down = [-math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0]
    X_down = ur5e_forward_kinematics(q_down)
    np.testing.assert_allclose(X_down[:3, 3], [-0.1333, 0.4919, 0.4879], atol=1e-12)
    np.testing.assert_allclose(X_down[:3, :3], np.diag([1, -1, -1]), atol=1e-12)


def test_forward_kinematics_matches_ur_analytic_ik():
    """Batched FK agrees with ur_analytic_ik's FK on 2000 random joint vectors."""
    qs = np.random.default_rng(1).uniform(-TWO_PI, TWO_PI, size=(2000, 6))
    expected = np.array([ur_analytic_ik.ur5e.forward_kinematics(*q) for q in qs])
    actual = ur5e_forward_kinematics(qs)
    assert actual.shape == (2000, 4, 4)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9)
    # The single-configuration call agrees with the batched one.
    np.testing.assert_allclose(ur5e_forward_kinematics(qs[0]), actual[0], atol=1e-15)


def test_ik_solutions_reproduce_pose_and_match_ur_analytic_ik():
    """Every IK solution reproduces the pose, one equals q, and the set matches ur_analytic_ik."""
    qs = _random_configurations(seed=2, n=2000)
    poses = ur5e_forward_kinematics(qs)
    compared = 0
    for q, X in zip(qs, poses, strict=True):
        solutions = solve_ur5e_ik(X)
        assert solutions.ndim == 2 and solutions.shape[1] == 6
        assert 1 <= len(solutions) <= 8
        assert np.all(solutions > -math.pi) and np.all(solutions <= math.pi)
        _assert_pose_close(ur5e_forward_kinematics(solutions), X)
        assert np.any(_same_modulo_2pi(solutions, q, 1e-6))

        # ur_analytic_ik returns a list of (6,) arrays (possibly empty).
        reference = np.array(ur_analytic_ik.ur5e.inverse_kinematics(X)).reshape(-1, 6)
        if len(reference) == 0:
            continue
        compared += 1
        matches = _same_modulo_2pi(reference[:, None, :], solutions[None, :, :], 1e-6)
        assert matches.any(axis=1).all() and matches.any(axis=0).all()
    assert compared > 1900


def test_closest_solution_is_continuous_under_small_perturbations():
    """closest_ik_solution returns q itself for a reference slightly perturbed from q."""
    rng = np.random.default_rng(3)
    qs = _random_configurations(seed=4, n=200)
    for q in qs:
        q_reference = q + rng.normal(scale=1e-3, size=6)
        q_closest = closest_ik_solution(ur5e_forward_kinematics(q), q_reference)
        np.testing.assert_allclose(q_closest, q, atol=1e-9)


def test_closest_solution_is_continuous_across_the_angle_wrap():
    """Joints near +-pi follow the reference across the wrap (3.1 vs -3.1 gives 3.18)."""
    q = np.array([-3.1, -1.2, 1.0, 3.1, 1.3, -3.1])
    q_reference = np.array([3.1, -1.2, 1.0, -3.1, 1.3, 3.1])
    q_closest = closest_ik_solution(ur5e_forward_kinematics(q), q_reference)
    expected = q + TWO_PI * np.array([1, 0, 0, -1, 0, 1])
    np.testing.assert_allclose(q_closest, expected, atol=1e-9)
    assert q_closest[0] == pytest.approx(-3.1 + TWO_PI)  # ~3.183

    # A reference outside (-pi, pi] (multi-turn joints) is followed as well.
    q_reference = q + TWO_PI * np.array([2, -1, 0, 0, 1, -2]) + 1e-3
    q_closest = closest_ik_solution(ur5e_forward_kinematics(q), q_reference)
    np.testing.assert_allclose(q_closest, q_reference - 1e-3, atol=1e-9)


@pytest.mark.parametrize("q5", [0.0, math.pi, 1e-13, -1e-11])
def test_wrist_singularity_is_finite_and_follows_reference(q5):
    """At sin(q5) ~ 0 solutions are finite, reproduce the pose and keep the reference q6."""
    q = np.array([0.4, -1.3, 1.1, -0.9, q5, 0.7])
    X = ur5e_forward_kinematics(q)
    solutions = solve_ur5e_ik(X, q6_reference=2.0)
    assert len(solutions) >= 1 and np.all(np.isfinite(solutions))
    _assert_pose_close(ur5e_forward_kinematics(solutions), X)
    # Only the shoulder branch of q is singular; its solutions take q6 from the
    # reference, the other branch's wrist is regular.
    singular = np.abs(np.sin(solutions[:, 4])) < 1e-9
    assert np.any(singular)
    np.testing.assert_allclose(solutions[singular, 5], 2.0)

    q_reference = q + np.array([1e-3, -1e-3, 1e-3, 0.02, 1e-3, -0.02])
    q_closest = closest_ik_solution(X, q_reference)
    assert np.all(np.isfinite(q_closest))
    _assert_pose_close(ur5e_forward_kinematics(q_closest), X)
    assert q_closest[5] == pytest.approx(q_reference[5], abs=1e-12)
    # q1 and q5 are fixed by the pose; q2-q4 follow the self-motion set by q6.
    np.testing.assert_allclose(q_closest[[0, 4]], q[[0, 4]], atol=1e-6)
    assert np.linalg.norm(q_closest - q_reference) < 0.05


def test_tracking_through_wrist_singularity_does_not_jump():
    """Tracking a path whose q5 crosses zero follows the path without jumps."""
    path = np.tile([0.4, -1.3, 1.1, -0.9, 0.0, 0.7], (201, 1))
    path[:, 4] = np.linspace(-1e-3, 1e-3, 201)
    path[100, 4] = 0.0  # hit the singularity exactly
    q_previous = path[0]
    for q in path:
        q_closest = closest_ik_solution(ur5e_forward_kinematics(q), q_previous)
        np.testing.assert_allclose(q_closest, q, atol=1e-6)
        q_previous = q_closest


def test_unreachable_pose_has_no_solution():
    """Poses out of reach give shape (0, 6) and None, never NaN."""
    far = np.eye(4)
    far[:3, 3] = [2.0, 0.0, 0.3]
    # Wrist centre on the base axis: closer than d4, unreachable too.
    on_axis = np.eye(4)
    on_axis[:3, 3] = [0.0, 0.0, 0.5]
    for X in (far, on_axis):
        assert solve_ur5e_ik(X).shape == (0, 6)
        assert closest_ik_solution(X, np.zeros(6)) is None


def test_boundary_of_workspace_is_handled():
    """A fully stretched arm (q3 = 0) gives finite solutions that reproduce the pose."""
    q = np.array([0.3, -0.8, 0.0, 0.5, 1.0, -0.4])
    X = ur5e_forward_kinematics(q)
    solutions = solve_ur5e_ik(X)
    assert np.all(np.isfinite(solutions))
    _assert_pose_close(ur5e_forward_kinematics(solutions), X)
    assert np.any(_same_modulo_2pi(solutions, q, 1e-6))
    # The two elbow branches coincide and are deduplicated.
    assert len(solutions) < 8


def _bad_pose(kind):
    """Builds an invalid X_BE of the given kind."""
    X = ur5e_forward_kinematics([0.1, -1.0, 1.0, 0.2, 0.3, 0.4])
    if kind == "nan":
        X[0, 3] = np.nan
    elif kind == "inf":
        X[1, 1] = np.inf
    elif kind == "scaled":
        X[:3, :3] *= 1.1
    elif kind == "reflection":
        X[:3, 0] *= -1.0
    elif kind == "bottom_row":
        X[3, 0] = 0.5
    elif kind == "shape":
        X = X[:3]
    elif kind == "list":
        X = X.tolist()
    return X


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("nan", "finite"),
        ("inf", "finite"),
        ("scaled", "orthonormal"),
        ("reflection", "reflection"),
        ("bottom_row", "bottom row"),
        ("shape", "shape"),
        ("list", "numpy array or a pydrake.math.RigidTransform"),
    ],
)
def test_invalid_pose_raises_value_error(kind, message):
    """Non-finite, non-rigid or wrongly typed poses raise a ValueError saying why."""
    X = _bad_pose(kind)
    with pytest.raises(ValueError, match=message):
        solve_ur5e_ik(X)
    with pytest.raises(ValueError, match=message):
        closest_ik_solution(X, np.zeros(6))


def test_rigid_transform_input_matches_matrix_input():
    """A pydrake RigidTransform is accepted and gives the same solutions as its matrix."""
    X = RigidTransform(RollPitchYaw(0.3, -2.5, 1.0), [0.3, -0.4, 0.2])
    solutions = solve_ur5e_ik(X)
    assert len(solutions) > 0
    np.testing.assert_allclose(solutions, solve_ur5e_ik(X.GetAsMatrix4()))
    _assert_pose_close(ur5e_forward_kinematics(solutions), X.GetAsMatrix4())
    q_reference = solutions[0] + 1e-3
    np.testing.assert_allclose(closest_ik_solution(X, q_reference), solutions[0], atol=1e-9)


def test_invalid_reference_or_limits_raise_value_error():
    """Badly shaped references/limits and lower > upper raise ValueError."""
    X = ur5e_forward_kinematics(np.full(6, 0.3))
    with pytest.raises(ValueError, match="q_reference"):
        closest_ik_solution(X, np.zeros(5))
    with pytest.raises(ValueError, match="q_reference"):
        closest_ik_solution(X, np.full(6, np.nan))
    with pytest.raises(ValueError, match="joint_lower"):
        closest_ik_solution(X, np.zeros(6), joint_lower=np.zeros(3))
    with pytest.raises(ValueError, match="must not exceed"):
        closest_ik_solution(X, np.zeros(6), np.ones(6), np.zeros(6))


def test_joint_limits_shift_or_exclude_solutions():
    """Limits pick the in-limit 2*pi copy of a joint, or exclude the pose entirely."""
    q = np.array([0.5, -1.2, 1.0, -0.8, 1.3, 0.2])
    X = ur5e_forward_kinematics(q)
    # Keep joints 2-6 near q so that only q's own solution is admissible.
    lower, upper = q - 0.5, q + 0.5

    # Joint 1 may only be in [1, 7]: q1 = 0.5 must be taken as 0.5 + 2*pi.
    lower[0], upper[0] = 1.0, 7.0
    q_closest = closest_ik_solution(X, q, lower, upper)
    np.testing.assert_allclose(q_closest, q + [TWO_PI, 0, 0, 0, 0, 0], atol=1e-9)

    # Joint 6 confined to a narrow window that no solution's q6 (modulo 2*pi)
    # falls into: nothing is admissible.
    solutions_q6 = solve_ur5e_ik(X)[:, 5]
    candidates = np.linspace(-math.pi, math.pi, 721)
    gaps = [c for c in candidates if np.all(np.abs(_wrap(solutions_q6 - c)) > 0.02)]
    lower[5], upper[5] = gaps[0] - 0.005, gaps[0] + 0.005
    assert closest_ik_solution(X, q, lower, upper) is None


def test_joint_limits_are_respected_and_choice_is_optimal():
    """With random limits the result is within limits and the nearest admissible copy."""
    rng = np.random.default_rng(5)
    qs = _random_configurations(seed=6, n=100)
    found = 0
    for q in qs:
        X = ur5e_forward_kinematics(q)
        q_reference = rng.uniform(-math.pi, math.pi, 6)
        lower = rng.uniform(-1.5 * TWO_PI, 0.0, 6)
        upper = lower + rng.uniform(2.0, 1.5 * TWO_PI, 6)
        q_closest = closest_ik_solution(X, q_reference, lower, upper)

        # Brute force: for each solution and joint try copies k*2*pi.
        copies = solve_ur5e_ik(X)[:, :, None] + TWO_PI * np.arange(-4, 5)
        inside = (copies >= lower[:, None]) & (copies <= upper[:, None])
        cost = np.where(inside, (copies - q_reference[:, None]) ** 2, np.inf)
        best_cost = cost.min(axis=2).sum(axis=1)
        if not np.any(np.isfinite(best_cost)):
            assert q_closest is None
            continue
        found += 1
        assert np.all(q_closest >= lower) and np.all(q_closest <= upper)
        _assert_pose_close(ur5e_forward_kinematics(q_closest), X)
        assert np.linalg.norm(q_closest - q_reference) == pytest.approx(
            math.sqrt(best_cost.min()), abs=1e-9
        )
    assert found > 50


def test_huge_translation_is_unreachable_without_overflow_errors():
    """A finite but huge translation is simply out of reach (no OverflowError)."""
    for translation in ([1e200, 1e200, 1e200], [1e308, -1e308, 1e308]):
        X = np.eye(4)
        X[:3, 3] = translation
        assert solve_ur5e_ik(X).shape == (0, 6)
        assert closest_ik_solution(X, np.zeros(6)) is None


@pytest.mark.parametrize("q6_reference", [math.nan, math.inf, -math.inf])
def test_non_finite_q6_reference_drops_only_the_singular_branches(q6_reference):
    """At the wrist singularity a non-finite q6 reference leaves only the regular branch."""
    q = np.array([0.4, -1.3, 1.1, -0.9, 0.0, 0.7])
    X = ur5e_forward_kinematics(q)
    solutions = solve_ur5e_ik(X, q6_reference=q6_reference)
    assert len(solutions) >= 1 and np.all(np.isfinite(solutions))
    assert np.all(np.abs(np.sin(solutions[:, 4])) > 1e-9)
    _assert_pose_close(ur5e_forward_kinematics(solutions), X)
    # The regular branch is unaffected by the reference.
    regular = solve_ur5e_ik(X, q6_reference=2.0)
    regular = regular[np.abs(np.sin(regular[:, 4])) > 1e-9]
    np.testing.assert_array_equal(solutions, regular)


def test_nearly_orthonormal_pose_is_snapped_onto_so3():
    """A rotation off SO(3) by ~1e-8 is accepted and solved as its SVD projection."""
    q = np.array([0.5, -1.2, 1.0, -0.8, 1.3, 0.2])
    X = ur5e_forward_kinematics(q)
    X[:3, :3] += np.random.default_rng(7).normal(scale=1e-8, size=(3, 3))
    U, _, Vt = np.linalg.svd(X[:3, :3])
    X_snapped = X.copy()
    X_snapped[:3, :3] = U @ Vt
    solutions = solve_ur5e_ik(X)
    _assert_pose_close(ur5e_forward_kinematics(solutions), X_snapped, tol=1e-12)
    np.testing.assert_allclose(closest_ik_solution(X, q), q, atol=1e-7)


@pytest.mark.parametrize("dtype", [np.float32, np.longdouble])
def test_non_float64_pose_array_is_accepted(dtype):
    """Pose arrays of other float dtypes are converted and give the float64 answer."""
    q = np.array([0.5, -1.2, 1.0, -0.8, 1.3, 0.2])
    X = ur5e_forward_kinematics(q)
    solutions = solve_ur5e_ik(X.astype(dtype))
    assert solutions.dtype == np.float64
    expected = solve_ur5e_ik(X.astype(dtype).astype(float))
    np.testing.assert_array_equal(solutions, expected)
    assert np.any(_same_modulo_2pi(solutions, q, 1e-5))


def test_wrist_singularity_near_a_stretched_elbow_still_yields_solutions():
    """Issue 16's reproduction: q5 = 0 with an almost straight elbow, and a q6 reference that
    the pose cannot use (it would need a longer arm). The solver takes the nearest q6 that
    reaches the pose instead of returning nothing."""
    q = np.array([-2.6377, 2.4579, -0.067, -2.1772, 0.0, -1.9595])
    X = ur5e_forward_kinematics(q)
    solutions = solve_ur5e_ik(X, q6_reference=-1.9495)
    assert len(solutions) >= 1
    _assert_pose_close(ur5e_forward_kinematics(solutions), X)
    assert np.all(np.abs(solutions[:, 5] - -1.9495) < 0.01)  # As near the reference as it can.
    assert closest_ik_solution(X, q + [0, 0, 0, 0, 0, 0.01]) is not None


def test_every_reachable_singular_wrist_pose_yields_solutions_for_any_reference():
    """Poses made by FK with q5 = 0 or pi are reachable by construction: whatever the q6
    reference, the solver returns solutions that reproduce them, and keeps the reference
    whenever the pose can use it."""
    rng = np.random.default_rng(16)
    for _ in range(400):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[2] = rng.choice([rng.uniform(-0.15, 0.15), rng.uniform(-np.pi, np.pi)])
        q[4] = rng.choice([0.0, np.pi])
        X = ur5e_forward_kinematics(q)
        reference = rng.uniform(-np.pi, np.pi)
        solutions = solve_ur5e_ik(X, q6_reference=reference)
        assert len(solutions) >= 1, (q, reference)
        _assert_pose_close(ur5e_forward_kinematics(solutions), X)
        own = solve_ur5e_ik(X, q6_reference=q[5])  # q's own q6 is always usable.
        singular = np.abs(np.sin(own[:, 4])) < 1e-9  # The other shoulder's wrist is regular.
        assert np.any(singular)
        np.testing.assert_allclose(own[singular, 5], _wrap(q[5]), atol=1e-9)
