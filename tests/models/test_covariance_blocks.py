"""Block-diagonal factor covariances (``LearningOptions(covariance_structure="blocks")``, docs/theory.md §6.8).

The oracles are written here from the formulas: the weighted scatter of ``Log_μ(ξ)`` (scipy rotations for
S³), the Euclidean information-form product of the position marginals in the world, and, for the via-point
skills, the via point itself, known by construction."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

import skillseq as ss
from skillseq.datasets import baxter_valve
from skillseq.errors import InvalidInput
from skillseq.models.learning import LearningOptions, learn_tphsmm
from skillseq.models.tphsmm import TPHSMM
from tests.conftest import dtw_pairs, random_poses, random_spd

POSITION, ORIENTATION, GRIPPER = np.r_[0:3], np.r_[3:6], np.r_[6:7]


def wxyz(rotation: Rotation) -> np.ndarray:
    xyzw = rotation.as_quat()
    return np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)


def xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def body_log(mean: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``Log_μ(ξ)`` on R³ × S³ × R¹ in body coordinates: position and gripper differences, and half the
    rotation vector of ``R(μ)ᵀ R(ξ)`` (S³-radians)."""
    relative = Rotation.from_quat(xyzw(mean[3:7])).inv() * Rotation.from_quat(xyzw(points[:, 3:7]))
    return np.column_stack([points[:, :3] - mean[:3], 0.5 * relative.as_rotvec(), points[:, 7] - mean[7]])


def block_mask(groups) -> np.ndarray:
    """True within each group of coordinates."""
    size = sum(len(g) for g in groups)
    mask = np.zeros((size, size), bool)
    for rows in groups:
        mask[np.ix_(rows, rows)] = True
    return mask


POSE_MASK = block_mask([POSITION, ORIENTATION, GRIPPER])
BUNDLE_MASK = block_mask([np.r_[g, g + 7] for g in (POSITION, ORIENTATION, GRIPPER)])


def scattered_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """Robot states whose position, orientation and gripper are strongly correlated (so that the blocks
    differ from the full covariance)."""
    s = rng.normal(size=(n, 1))
    positions = np.array([0.3, 0.1, 0.2]) + 0.05 * s * np.array([1.0, -0.5, 0.2]) + 0.01 * rng.normal(size=(n, 3))
    rotations = Rotation.from_rotvec(0.4 * s * np.array([0.2, 0.1, 1.0]) + 0.05 * rng.normal(size=(n, 3)))
    gripper = 0.04 + 0.01 * s[:, 0] + 0.001 * rng.normal(size=n)
    return np.column_stack([positions, wxyz(rotations), gripper])


def test_one_component_covariance_is_the_weighted_scatter_and_blocks_keep_its_blocks():
    rng = np.random.default_rng(4)
    points = scattered_points(rng, 60)
    velocities = rng.normal(size=(60, 7)) * 0.1 + 0.3 * (points[:, :7] - points[:, :7].mean(axis=0))
    options = {structure: LearningOptions(covariance_structure=structure) for structure in ("full", "blocks")}
    learned = {s: learn_tphsmm([points[:, None]], ["a"], 1, options=o).model for s, o in options.items()}
    mean = learned["full"].factor_means[0, 0]
    np.testing.assert_allclose(learned["blocks"].factor_means[0, 0], mean, atol=1e-12)
    errors = body_log(mean, points)
    scatter = errors.T @ errors / len(points) + np.diag(LearningOptions().regularization)
    assert np.abs(scatter[np.ix_(POSITION, ORIENTATION)]).max() > 1e-4     # the data are correlated
    np.testing.assert_allclose(learned["full"].factor_covariances[0, 0], scatter, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(learned["blocks"].factor_covariances[0, 0], np.where(POSE_MASK, scatter, 0.0),
                               rtol=1e-7, atol=1e-12)
    # with velocities: the joint scatter of [Log_μ(ξ); ξ̇ − v̄], each quantity kept with its own velocity
    bundle = {s: learn_tphsmm([points[:, None]], ["a"], 1, local_velocities=[velocities[:, None]],
                              options=LearningOptions(velocities=True, covariance_structure=s)).model
              for s in ("full", "blocks")}
    residual = np.column_stack([body_log(bundle["full"].factor_means[0, 0], points), velocities - velocities.mean(axis=0)])
    joint = residual.T @ residual / len(points) + np.diag(np.concatenate([LearningOptions().regularization,
                                                                          LearningOptions().velocity_regularization]))
    for structure, expected in (("full", joint), ("blocks", np.where(BUNDLE_MASK, joint, 0.0))):
        np.testing.assert_allclose(bundle[structure].factor_joint_covariances[0, 0], expected, rtol=1e-7, atol=1e-12)


def test_auto_is_blocks_with_velocities_and_full_without():
    assert LearningOptions().covariance_structure == "auto" and not LearningOptions().blocks
    assert LearningOptions(velocities=True).blocks
    assert not LearningOptions(velocities=True, covariance_structure="full").blocks
    assert LearningOptions(covariance_structure="blocks").blocks
    for bad in ("diagonal", 1, None):
        with pytest.raises(InvalidInput, match="covariance_structure"):
            LearningOptions(covariance_structure=bad)


def block_factor(rng: np.random.Generator, size: int, scale: float) -> np.ndarray:
    """A random SPD ``(size, size)`` covariance, block diagonal over the quantities (size 7 or 14)."""
    mask = POSE_MASK if size == 7 else BUNDLE_MASK
    covariance = np.zeros((size, size))
    for group in (POSITION, ORIENTATION, GRIPPER):
        rows = group if size == 7 else np.concatenate([group, group + 7])
        covariance[np.ix_(rows, rows)] = random_spd(rng, len(rows), scale)
    assert np.all(covariance[~mask] == 0)
    return covariance


def two_frame_model(rng: np.random.Generator, velocities: bool) -> TPHSMM:
    means = np.concatenate([rng.normal(size=(1, 2, 3)) * 0.3, wxyz(Rotation.random(2, random_state=rng))[None],
                            np.full((1, 2, 1), 0.04)], axis=2)
    fields = {}
    if velocities:
        joint = np.stack([block_factor(rng, 14, 1e-2) for _ in range(2)])[None]
        fields = {"factor_velocity_means": rng.normal(size=(1, 2, 7)) * 0.1,
                  "factor_velocity_cross": joint[..., 7:, :7], "factor_velocity_covariances": joint[..., 7:, 7:]}
        covariances = joint[..., :7, :7]
    else:
        covariances = np.stack([block_factor(rng, 7, 1e-2) for _ in range(2)])[None]
    return TPHSMM(frames=("a", "b"), factor_frames=np.array([[0, 1]]), factor_means=means,
                  factor_covariances=covariances, init=np.ones(1), trans=np.zeros((1, 1)), exit=np.ones(1),
                  duration_mean=np.full(1, 10.0), duration_std=np.full(1, 2.0), mean_length=10, **fields)


def world_position_product(model: TPHSMM, poses: np.ndarray, velocities: bool) -> np.ndarray:
    """The Euclidean information-form product of the factors' world position marginals (with velocities:
    of the marginals of ``[p; ṗ]``, the linear velocity rotating with the frame)."""
    rows = np.concatenate([POSITION, POSITION + 7]) if velocities else POSITION
    information, weighted = 0.0, 0.0
    for j in range(2):
        rotation = Rotation.from_quat(xyzw(poses[j, 3:7])).as_matrix()
        doubled = np.kron(np.eye(len(rows) // 3), rotation)
        mean = rotation @ model.factor_means[0, j, :3] + poses[j, :3]
        if velocities:
            mean = np.concatenate([mean, rotation @ model.factor_velocity_means[0, j, :3]])
            covariance = model.factor_joint_covariances[0, j][np.ix_(rows, rows)]
        else:
            covariance = model.factor_covariances[0, j][np.ix_(rows, rows)]
        precision = np.linalg.inv(doubled @ covariance @ doubled.T)
        information = information + precision
        weighted = weighted + precision @ mean
    return np.linalg.solve(information, weighted)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), velocities=st.booleans())
def test_with_block_factors_the_product_position_is_the_product_of_the_position_marginals(seed, velocities):
    """Whatever the factors' orientations (and their disagreement), block-diagonal factors leave the
    position of the product (eq. (1)) to the position marginals alone."""
    rng = np.random.default_rng(seed)
    model = two_frame_model(rng, velocities)
    poses = random_poses(rng, 2)
    expected = world_position_product(model, poses, velocities)
    if velocities:
        mean, velocity, _ = model.global_bundle_gaussians_of(poses)
        np.testing.assert_allclose(velocity[0, :3], expected[3:], atol=1e-8)
    else:
        mean, _ = model.global_gaussians_of(poses)
    np.testing.assert_allclose(mean[0, :3], expected[:3], atol=1e-8)


# ------------------------------------------------------------ a via point whose frame co-varies with its pose
DT = 0.1
TABLE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
START = (np.array([0.3, -0.3, 0.4]), Rotation.from_euler("x", np.pi))
END = (np.array([0.8, 0.3, 0.3]), Rotation.from_euler("xz", [np.pi, 0.6]))
GRASP = Rotation.from_euler("x", np.pi)          # the gripper's orientation at the via point, in the valve frame
POSITION_NOISE = 5e-4


def valve(offset: float, angle: float) -> np.ndarray:
    """The via object's pose: it slides along a line and turns about z by ``angle``."""
    return np.concatenate([[0.55 + offset, 0.0, 0.2 + 0.5 * offset], wxyz(Rotation.from_euler("z", angle))])


def leg(a, b, n: int):
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a[0] + np.outer(s, b[0] - a[0]), Slerp([0, 1], Rotation.concatenate([a[1], b[1]]))(s)


def via_demonstration(pose: np.ndarray, rng: np.random.Generator) -> ss.Demonstration:
    """From a fixed start to the valve's origin (orientation GRASP in the valve frame), a pause there,
    then to a fixed end; millimetre noise on the positions."""
    via = (pose[:3], Rotation.from_quat(xyzw(pose[3:7])) * GRASP)
    legs = [leg(START, via, 25), leg(via, via, 12), leg(via, END, 25)]
    positions = np.concatenate([legs[0][0], legs[1][0][1:], legs[2][0][1:]]) + rng.normal(0, POSITION_NOISE, (1, 3))
    rotations = Rotation.concatenate([legs[0][1], legs[1][1][1:], legs[2][1][1:]])
    robot = np.column_stack([positions, wxyz(rotations), np.full(len(positions), 0.04)])
    return ss.Demonstration(robot=robot, objects={"valve": pose, "table": TABLE}, dt=DT)


@pytest.fixture(scope="module")
def via_skills():
    """Six demonstrations in which the valve's angle follows its position (angle = 4 × offset ± 0.01 rad):
    in the fixed table frame the via component's position and orientation are almost perfectly correlated."""
    rng = np.random.default_rng(3)
    train = [via_demonstration(valve(offset, 4 * offset + rng.normal(0, 0.01)), rng)
             for offset in np.linspace(-0.1, 0.1, 6)]
    return {(velocities, structure): ss.Skill.learn("via", train, ["valve", "table"], 5, seed=0,
                                                    options=LearningOptions(velocities=velocities,
                                                                            covariance_structure=structure))
            for velocities in (False, True) for structure in ("full", "blocks")}


def via_distance(skill: ss.Skill, pose: np.ndarray) -> float:
    test = via_demonstration(pose, np.random.default_rng(0))
    state = ss.State(test.robot[0], {"valve": pose, "table": TABLE})
    states = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples).states
    return float(np.linalg.norm(states[:, :3] - pose[:3], axis=1).min())


VIA_BOUND = 2e-3
"""The demonstrations pass the via point within their 0.5 mm position noise; 2 mm leaves the LQT room."""


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(offset=st.floats(-0.1, 0.1), angle=st.floats(-0.6, 0.6), velocities=st.booleans())
def test_blocks_pass_the_via_point_for_any_valve_pose(via_skills, offset, angle, velocities):
    """The valve anywhere on its line and turned by any angle, off the demonstrations' trend included."""
    assert via_distance(via_skills[velocities, "blocks"], valve(offset, angle)) <= VIA_BOUND


@pytest.mark.parametrize("velocities", [False, True])
def test_full_covariances_miss_the_via_point_off_the_demonstrated_trend(via_skills, velocities):
    """The mechanism that blocks remove: on the trend the full model passes the via point too, but turned
    0.5 rad off it, the table frame's position–orientation correlation drags the product's position."""
    on_trend, off_trend = valve(0.05, 0.2), valve(0.0, 0.5)
    assert via_distance(via_skills[velocities, "full"], on_trend) <= VIA_BOUND
    assert via_distance(via_skills[velocities, "full"], off_trend) > 5e-3
    assert via_distance(via_skills[velocities, "blocks"], off_trend) <= VIA_BOUND
    if velocities:      # "auto" is "blocks" with velocity features
        auto = via_skills[True, "blocks"].model.factor_covariances
        assert np.all(auto[..., POSITION[:, None], ORIENTATION] == 0.0)


@pytest.mark.parametrize("n_components", [8, 12])
def test_baxter_leave_one_out_with_velocities_passes_the_valve(n_components):
    """Issue 11's targets on the Baxter folds with velocity features (their default covariances): the valve
    passed at ≤ 8 mm on average, DTW ≤ 4.5 cm and ≤ 0.15 rad on average, the goal reached (docs/reproduction.md)."""
    demos = baxter_valve()
    figures = []
    for held in range(len(demos)):
        skill = ss.Skill.learn("valve", [d for i, d in enumerate(demos) if i != held], ["valve", "target"],
                               n_components, seed=0, options=LearningOptions(velocities=True))
        test = demos[held]
        state = ss.State(test.robot[0], {name: test.objects[name][0] for name in ("valve", "target")})
        states = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples).states
        pairs = dtw_pairs(states[:, :3], test.robot[:, :3])
        a, b = states[pairs[:, 0]], test.robot[pairs[:, 1]]
        angle = 2 * np.arccos(np.clip(np.abs(np.sum(a[:, 3:7] * b[:, 3:7], axis=1)), 0, 1))
        figures.append((1e3 * np.linalg.norm(states[:, :3] - test.objects["valve"][0, :3], axis=1).min(),
                        100 * np.linalg.norm(a[:, :3] - b[:, :3], axis=1).mean(), angle.mean(),
                        1e3 * np.linalg.norm(states[-1, :3] - test.robot[-1, :3])))
    valve_mm, position_cm, rotation, end_mm = np.array(figures).T
    assert valve_mm.mean() <= 8.0
    assert position_cm.mean() <= 4.5 and rotation.mean() <= 0.15
    assert end_mm.max() < 1.0


def test_the_command_line_learns_block_covariances(tmp_path):
    from skillseq.cli import main
    from skillseq.demonstration import save_demonstrations

    rng = np.random.default_rng(1)
    demos = save_demonstrations(tmp_path / "via.demos", [via_demonstration(valve(o, 4 * o), rng)
                                                         for o in np.linspace(-0.1, 0.1, 4)])
    for structure, zero in (("blocks", True), ("full", False)):
        path = tmp_path / f"{structure}.skill"
        assert main(["learn", str(demos), "--name", "via", "--frames", "valve", "table", "--components", "3",
                     "--covariance-structure", structure, "-o", str(path)]) == 0
        cross = ss.Skill.load(path).model.factor_covariances[..., POSITION[:, None], ORIENTATION]
        assert np.all(cross == 0.0) == zero


def test_bic_counts_20_parameters_per_block_factor():
    """Skill.n_parameters: 7 mean + 6 position + 6 orientation + 1 gripper covariance entries per factor with
    blocks, 7 + 28 with full covariances; durations, initial and transition probabilities as before."""
    rng = np.random.default_rng(2)
    demos = [via_demonstration(valve(o, 4 * o), rng) for o in np.linspace(-0.1, 0.1, 4)]
    for structure, per_factor in (("blocks", 20), ("full", 35)):
        skill = ss.Skill.learn("via", demos, ["valve", "table"], 3, options=LearningOptions(covariance_structure=structure))
        model = skill.model
        rows = [np.count_nonzero(model.trans[k]) + (model.exit[k] > 0) for k in range(model.n_components)]
        expected = (per_factor * 2 * model.n_components + 2 * model.n_components + np.count_nonzero(model.init) - 1
                    + sum(r - 1 for r in rows if r > 0))
        assert skill.n_parameters == expected
        n = sum(demo.n_samples for demo in demos)
        assert skill.bic(demos) == pytest.approx(-2 * skill.score(demos) * n + expected * np.log(n))
