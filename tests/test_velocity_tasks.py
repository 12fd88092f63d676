"""Tasks of skills learned with velocity features (docs/theory.md §6.7, §11, §14): the cascade keeps the
factors' velocity blocks, Task.plan carries the bundle Gaussians, Alg. 2 (and its closed loop) tracks the
velocity targets, files round-trip, mixed tasks are refused, and position-only tasks are tracked exactly
as before.

Two synthetic skills at constant speed: ``approach`` (frames cap and g) moves 0.1 m/s along the cap's x axis
with the tool turned by Q0 in the cap's frame and turning 0.8 rad about its own z axis; ``retreat`` (frame r, the robot at its start) then moves
up and sideways in the tool's own frame, (0.04…0.1, 0, −0.08) m/s. Every oracle is written here: frame actions from scipy rotations, the
bundle objective J of §6.7 and its finite-difference gradient (tests/test_velocity.py), velocity residuals
in the LQT's own metric (§12.5)."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import skillseq as ss
from skillseq import archive
from skillseq.errors import InvalidInput, InvalidModelFile
from skillseq.geometry import frames, manifold
from skillseq.models.learning import LearningOptions
from skillseq.planning import lqt
from skillseq.planning.plan import GoalConditioning, condition_end_on_goal
from tests.kinematic_env import KinematicEnvironment
from tests.test_velocity import bundle_objective, perturbed, wxyz

DT = 0.02
SPEED = 0.1
Q0 = Rotation.from_euler("xz", [np.pi, 0.4])
TURN = 0.8
"""Radians the tool turns about its own z axis during the approach (a constant body angular velocity)."""
SETTLE = 10
"""Steps (0.2 s) a reference needs to reach the demonstrated speed from rest (the LQT starts at v = 0)."""


def cap_pose(m: float) -> np.ndarray:
    return np.concatenate([[0.5, 0.1 * m - 0.15, 0.0], wxyz(Rotation.from_euler("z", 0.7 * m - 1.0))])


def approach_local(n: int = 60) -> np.ndarray:
    local = np.zeros((n, 8))
    local[:, 0] = -0.1 + SPEED * DT * np.arange(n)
    local[:, 2] = 0.05
    local[:, 3:7] = wxyz(Q0 * Rotation.from_rotvec(np.outer(np.linspace(0.0, TURN, n), [0, 0, 1])))
    local[:, 7] = 0.04
    return local


@cache
def skills(velocities: bool) -> tuple[ss.Skill, ss.Skill]:
    approaches, retreats = [], []
    for m in range(4):
        cap = cap_pose(m)
        approach = frames.to_world(cap, approach_local())
        approaches.append(ss.Demonstration(robot=approach, objects={"cap": np.tile(cap, (60, 1))}, dt=DT))
        local = np.zeros((50, 8))
        local[:, 0] = (0.04 + 0.02 * m) * DT * np.arange(50)
        local[:, 2] = -0.08 * DT * np.arange(50)
        local[:, 3] = 1.0
        local[:, 7] = 0.04
        retreats.append(ss.Demonstration(robot=frames.to_world(approach[-1], local),
                                         objects={"cap": np.tile(cap, (50, 1))}, dt=DT))
    options = LearningOptions(velocities=velocities)
    return (ss.Skill.learn("approach", approaches, ["cap", "g"], 3, seed=0, options=options),
            ss.Skill.learn("retreat", retreats, ["r"], 2, seed=0, options=options))


@cache
def task(velocities: bool = True) -> ss.Task:
    return ss.Task.compose(list(skills(velocities)))


def situation() -> ss.State:
    cap = cap_pose(1.5)                    # between the demonstrated caps
    return ss.State(frames.to_world(cap, approach_local()[0]), {"cap": cap})


def rotation_of(quaternion: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.roll(quaternion, -1)).as_matrix()


def frame_jacobian(quaternion: np.ndarray) -> np.ndarray:
    """A_X = blockdiag(R(q), I₃, 1) of eq. (1)."""
    a = np.eye(7)
    a[:3, :3] = rotation_of(quaternion)
    return a


def carried(goal: np.ndarray, predicted: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Alg. 2 moves the goal with the last component (docs/theory.md §13): f_O(f_P⁻¹(goal))."""
    return frames.to_world(observed[:7], frames.to_local(predicted[:7], goal))


def velocity_residuals(reference: ss.Reference, means: np.ndarray, velocity_means: np.ndarray,
                       joint: np.ndarray) -> np.ndarray:
    """‖Γ_{x_t→μ̂_t} v_t − v̂_t‖ in the metric of the velocity block of Σ̃_t, per step (§12.5)."""
    gamma = manifold.transport(reference.states, means)
    residual = (gamma @ reference.velocities[..., None])[..., 0] - velocity_means
    return np.sqrt(np.einsum("ti,tij,tj->t", residual, np.linalg.inv(joint[:, 7:, 7:]), residual))


# ---------------------------------------------------------------- composition
def test_the_composed_model_of_velocity_skills_keeps_their_velocity_factors_moved_by_eq_5():
    """Every factor of the composed model is a skill factor (μ, v̄, C, Σ_v) moved by a frame change Y (eq. (5)):
    μ' = f_Y(μ), so R_Y = R(q' q⁻¹) and t_Y follow from the means; then v̄' = A_Y v̄, C' = A_Y C A_Yᵀ and
    Σ_v' = A_Y Σ_v A_Yᵀ. The retreat's factors in r are moved by a turned Y (the robot's predicted pose after
    the approach, which turned the tool by 0.8 rad)."""
    approach, retreat = skills(True)
    model = task().model
    assert model.has_velocities and model.n_components == 3 + 2 * len(approach.model.final_components)
    turned = 0
    for k, record in enumerate(model.provenance):
        own = (approach, retreat)[record.position].model
        for slot in np.flatnonzero(model.factor_frames[k] >= 0):
            mean, own_mean = model.factor_means[k, slot], own.factor_means[record.component, slot]
            q_y = (Rotation.from_quat(np.roll(mean[3:7], -1)) * Rotation.from_quat(np.roll(own_mean[3:7], -1)).inv())
            a = np.eye(7)
            a[:3, :3] = q_y.as_matrix()
            turned += q_y.magnitude() > TURN / 2
            np.testing.assert_allclose(model.factor_velocity_means[k, slot],
                                       a @ own.factor_velocity_means[record.component, slot], atol=1e-12)
            for name in ("factor_velocity_cross", "factor_velocity_covariances"):
                np.testing.assert_allclose(getattr(model, name)[k, slot],
                                           a @ getattr(own, name)[record.component, slot] @ a.T, atol=1e-15)
            np.testing.assert_allclose(model.factor_covariances[k, slot],
                                       a @ own.factor_covariances[record.component, slot] @ a.T, atol=1e-15)
    assert turned == 2 * len(approach.model.final_components)      # each copy of retreat's two components
    # the first skill's factors are its own, bit for bit
    for name in ("factor_velocity_means", "factor_velocity_cross", "factor_velocity_covariances"):
        np.testing.assert_array_equal(getattr(model, name)[:3, :2], getattr(approach.model, name))


def test_a_task_mixing_velocity_and_position_only_skills_is_refused():
    with pytest.raises(InvalidInput, match=r"skills \[0\] of \['approach', 'retreat'\].*velocit"):
        ss.Task.compose([skills(True)[0], skills(False)[1]])
    with pytest.raises(InvalidInput, match="velocit"):
        ss.planning.cascade.cascade(ss.planning.cascade.as_first_skill(skills(False)[0].model, "approach"),
                                    skills(False)[0].conditions, skills(True)[1].model, skills(True)[1].conditions,
                                    1, "retreat")


# ---------------------------------------------------------------- planning
def test_the_plan_of_a_velocity_task_carries_the_bundle_gaussians_of_the_composed_model():
    """At every component of s*, (μ̂, v̂) is a stationary minimum of J (§6.7) over the component's world
    factors: (f_X(μ), A_X v̄, Ã Σ̃⁻¹ Ãᵀ), Ã = blockdiag(A_X, A_X), built here from the frames' rotations."""
    model = task().model
    state = situation()
    plan = task().plan(state)
    assert plan.velocity_means.shape == (plan.horizon, 7) and plan.joint_covariances.shape == (plan.horizon, 14, 14)
    np.testing.assert_array_equal(plan.covariances, plan.joint_covariances[:, :7, :7])
    assert set(plan.tracking_targets) == {"means", "covariances", "velocity_means"}
    poses = state.frame_poses(model.frames)
    for t in np.unique(plan.path, return_index=True)[1]:
        k = plan.path[t]
        means, velocity_means, precisions = [], [], []
        for slot in np.flatnonzero(model.factor_frames[k] >= 0):
            frame = poses[model.frames[model.factor_frames[k, slot]]]
            a = np.kron(np.eye(2), frame_jacobian(frame[3:]))
            means.append(frames.to_world(frame, model.factor_means[k, slot]))
            velocity_means.append(a[:7, :7] @ model.factor_velocity_means[k, slot])
            precisions.append(a @ np.linalg.inv(model.factor_joint_covariances[k, slot]) @ a.T)
        means, velocity_means, precisions = np.array(means), np.array(velocity_means), np.array(precisions)
        x, v = plan.means[t], plan.velocity_means[t]
        step = 1e-6
        gradient = np.array([(bundle_objective(*perturbed(x, v, step * e), means, velocity_means, precisions)
                              - bundle_objective(*perturbed(x, v, -step * e), means, velocity_means, precisions))
                             / (2 * step) for e in np.eye(14)])
        scale = np.abs(np.linalg.eigvalsh(precisions.sum(axis=0))).max()
        assert np.linalg.norm(gradient) < 1e-6 * scale


# ---------------------------------------------------------------- execution (Alg. 2)
def test_an_executed_velocity_task_tracks_the_velocity_targets_of_the_skills_own_models():
    """Alg. 2 re-evaluates each skill's own bundle Gaussians at the observed frames and tracks them: the
    retreat's (one factor in r) are its factors moved by the observed robot pose, v̂ = A_r v̄; after the start
    from rest the references' velocities stay within 2 standard deviations of v̂ in the LQT's metric, where
    the same task learned position-only departs from them by more than 3 (stop-and-go)."""
    state = situation()
    env = KinematicEnvironment(state)
    result = ss.execute(task(), env)
    plain = ss.execute(task(False), KinematicEnvironment(state))
    retreat = skills(True)[1].model
    for step, position_only in zip(result.steps, plain.steps):
        assert position_only.velocity_means is None and position_only.joint_covariances is None
        assert step.velocity_means.shape == (len(step.reference.states), 7)
        np.testing.assert_array_equal(step.covariances, step.joint_covariances[:, :7, :7])
        moving = velocity_residuals(step.reference, step.means, step.velocity_means, step.joint_covariances)
        assert moving[SETTLE:].max() < 2.0
        n = min(len(position_only.reference.states), len(step.reference.states))
        stopping = velocity_residuals(ss.Reference(position_only.reference.states[:n],
                                                   position_only.reference.velocities[:n], DT, "", 0),
                                      step.means[:n], step.velocity_means[:n], step.joint_covariances[:n])
        assert np.median(stopping[SETTLE:]) > 3.0
    last = result.steps[1]
    a = frame_jacobian(last.state.robot[3:7])
    np.testing.assert_allclose(last.velocity_means, (a @ retreat.factor_velocity_means[last.segment.original, 0, :, None])[..., 0],
                               atol=1e-12)
    np.testing.assert_allclose(last.means, frames.to_world(last.state.robot, retreat.factor_means[last.segment.original, 0]),
                               atol=1e-12)
    # the retreat moves as demonstrated, (0.07 on average, 0, −0.08) m/s in the frame of its start
    local = frames.to_local(last.state.robot, last.reference.states)
    speed = np.median(np.diff(local[:, :3], axis=0) / DT, axis=0)
    np.testing.assert_allclose(speed, [0.07, 0.0, -0.08], atol=0.01)
    # the reference is the LQT through exactly those targets from the observed robot state
    solution = lqt.track(last.means, last.joint_covariances, last.state.robot, dt=DT, velocity_means=last.velocity_means)
    np.testing.assert_array_equal(solution.states, last.reference.states)


def test_a_velocity_task_reaches_a_given_goal_and_blind_execution_tracks_the_plans_bundle_gaussians():
    state = situation()
    goal = task().plan(state).means[-1] + np.r_[0.01, -0.005, 0.0, np.zeros(5)]
    env = KinematicEnvironment(state)
    result = ss.execute(task(), env, goal=goal)
    last = result.steps[1]
    own = frames.to_world(last.state.robot, skills(True)[1].model.factor_means[last.segment.original[-1], 0])
    target = carried(goal, result.plan.means[-1], own)
    assert np.linalg.norm(env.robot[:3] - target[:3]) < 1e-3
    assert manifold.orientation_angle(env.robot[:7], target[:7]) < 0.01
    assert result.steps[1].velocity_means is not None
    # without looking, each skill tracks the plan's own bundle Gaussians of its segment
    blind = ss.execute(task(), KinematicEnvironment(state), reobserve=False)
    for step in blind.steps:
        span = slice(step.segment.start, step.segment.stop)
        np.testing.assert_array_equal(step.velocity_means, blind.plan.velocity_means[span])
        np.testing.assert_array_equal(step.joint_covariances, blind.plan.joint_covariances[span])


def test_the_closed_loop_with_velocity_skills_continues_the_reference_and_keeps_tracking_velocities():
    """Replanning inside a skill (replan_cycle) re-evaluates the bundle Gaussians and starts the LQT at the
    reference's sample and velocity: no jump, velocities still tracked, and in a calm world the same motion
    as Alg. 2 (Bellman's principle)."""
    state = situation()
    env = KinematicEnvironment(state)
    result = ss.execute(task(), env, replan=ss.ReplanOptions(hz=10))
    alg2 = ss.execute(task(), KinematicEnvironment(state))
    for step, reference in zip(result.steps, alg2.steps):
        assert len(step.cycles) >= 2 and all(cycle.jump == 0.0 for cycle in step.cycles)
        assert step.velocity_means.shape == (len(step.reference.states), 7)
        residual = velocity_residuals(step.reference, step.means, step.velocity_means, step.joint_covariances)
        assert residual[SETTLE:].max() < 2.0
        np.testing.assert_allclose(step.reference.states[:, :3], reference.reference.states[:, :3], atol=1e-3)
    last = alg2.steps[1]
    _, tracked, solution = ss.execution.replan_cycle(task().suffix(1), last.state, last.state.robot, None,
                                                     last.segment.n_steps, (int(last.segment.original[0]), 0),
                                                     last.reference, 0)
    np.testing.assert_allclose(tracked.velocity_means, last.velocity_means, atol=1e-12)
    np.testing.assert_allclose(solution.states[:, :3], last.reference.states[:, :3], atol=1e-3)


# ---------------------------------------------------------------- position-only, unchanged
def test_a_position_only_task_is_tracked_through_exactly_the_skills_pose_gaussians():
    """Bit for bit what Alg. 2 tracked before velocity features: the LQT from the observed robot state
    through the skill's own eq. (1) Gaussians of its segment, the last conditioned on the goal."""
    state = situation()
    goal = task(False).plan(state).means[-1] + np.r_[0.01, 0.0, 0.0, np.zeros(5)]
    result = ss.execute(task(False), KinematicEnvironment(state), goal=goal)
    for step, skill in zip(result.steps, skills(False)):
        means, covariances = skill.global_gaussians(step.state)
        means, covariances = means[step.segment.original], covariances[step.segment.original]
        if step.position == 1:
            means, covariances = condition_end_on_goal(means, covariances, step.segment.original,
                                                       carried(goal, result.plan.means[-1], means[-1]),
                                                       GoalConditioning())
        expected = lqt.track(means, covariances, step.state.robot, dt=DT)
        np.testing.assert_array_equal(step.means, means)
        np.testing.assert_array_equal(step.covariances, covariances)
        np.testing.assert_array_equal(step.reference.states, expected.states)
        assert step.velocity_means is None
    assert result.plan.velocity_means is None and set(result.plan.tracking_targets) == {"means", "covariances"}


# ---------------------------------------------------------------- files
def test_velocity_task_files_round_trip_and_older_task_files_load(tmp_path):
    path = task().save(tmp_path / "approach_retreat.task")
    loaded = ss.Task.load(path)
    for name in ("factor_velocity_means", "factor_velocity_cross", "factor_velocity_covariances"):
        np.testing.assert_array_equal(getattr(loaded.model, name), getattr(task().model, name))
    state = situation()
    np.testing.assert_array_equal(loaded.plan(state).velocity_means, task().plan(state).velocity_means)
    header, arrays = archive.read_archive(path, "task", ss.task.FILE_VERSION)
    user = {k: v for k, v in header.items() if k not in archive.RESERVED_KEYS}
    position_only = {k: v for k, v in arrays.items() if not k.startswith("model/factor_velocity")}
    old_header = dict(user, model=dict(user["model"], velocities=False))
    # a version-2 file (written before composition kept velocities) is read as it is: the plan is
    # position-only, each skill still tracks its own velocity targets
    archive.write_archive(tmp_path / "v2.task", "task", 2, old_header, position_only)
    old = ss.Task.load(tmp_path / "v2.task")
    assert not old.model.has_velocities and old.skills[1].model.has_velocities
    assert old.plan(state).velocity_means is None
    assert ss.execute(old, KinematicEnvironment(state)).steps[1].velocity_means is not None
    # in the current version the composed model must agree with its skills
    archive.write_archive(tmp_path / "v3.task", "task", ss.task.FILE_VERSION, old_header, position_only)
    with pytest.raises(InvalidModelFile, match="composed model lacks velocity features"):
        ss.Task.load(tmp_path / "v3.task")
    # skills stripped of their velocities under a composed velocity model: refused in every version
    stripped = {k: v for k, v in arrays.items() if not (k.startswith("skills/") and "factor_velocity" in k)}
    wrong = dict(user, skills=[dict(record, model=dict(record["model"], velocities=False))
                               for record in user["skills"]])
    archive.write_archive(tmp_path / "wrong.task", "task", 2, wrong, stripped)
    with pytest.raises(InvalidModelFile, match="composed model has velocity features"):
        ss.Task.load(tmp_path / "wrong.task")


def test_the_exported_reference_of_a_velocity_task_tracks_its_plans_velocity_targets():
    """`skillseq plan`'s reference (export.plan_reference): the LQT through the plan's bundle Gaussians."""
    from skillseq.export import plan_reference

    plan = task().plan(situation())
    reference = plan_reference(task(), plan)
    expected = lqt.track(plan.means, plan.joint_covariances, plan.state.robot, dt=DT, velocity_means=plan.velocity_means)
    np.testing.assert_array_equal(reference.states, expected.states)
    residual = velocity_residuals(reference, plan.means, plan.velocity_means, plan.joint_covariances)
    assert np.median(residual) < 1.0


def test_alg2_started_far_from_the_first_component_tracks_only_its_pose_over_its_first_run():
    """A velocity task started 15 cm and 1 rad from its first component (squared Mahalanobis distance far
    beyond χ²₇'s 0.99 quantile, computed here with scipy): the first skill's reference is the LQT whose
    first run of s* (read off the segment) weighs the pose by Σ̂_pp⁻¹ and the velocity by zero; the
    retreat, which starts where the approach ended, is tracked with its velocity targets throughout."""
    from scipy.stats import chi2

    state = situation()
    far = state.robot.copy()
    far[:3] += [0.1, -0.1, 0.05]
    far[3:7] = wxyz(Rotation.from_quat(np.roll(far[3:7], -1)) * Rotation.from_rotvec([0.0, 1.0, 0.0]))
    with pytest.warns(UserWarning, match="peak speed"):     # the leap to the first component, as position-only
        result = ss.execute(task(), KinematicEnvironment(ss.State(far, state.objects)))
    first = result.steps[0]
    relative = Rotation.from_quat(np.roll(first.means[0, 3:7], -1)).inv() * Rotation.from_quat(np.roll(far[3:7], -1))
    error = np.concatenate([far[:3] - first.means[0, :3], 0.5 * relative.as_rotvec(), [far[7] - first.means[0, 7]]])
    assert error @ np.linalg.solve(first.covariances[0], error) > chi2.ppf(0.99, 7)
    run = int(np.argmax(first.segment.original != first.segment.original[0]))
    assert run > 0
    expected = lqt.track(first.means, first.joint_covariances, far, dt=DT, velocity_means=first.velocity_means,
                         pose_only_steps=run)
    np.testing.assert_array_equal(first.reference.states, expected.states)
    tracked = lqt.track(first.means, first.joint_covariances, far, dt=DT, velocity_means=first.velocity_means)
    assert np.max(np.abs(tracked.states - expected.states)) > 1e-3
    last = result.steps[1]
    solution = lqt.track(last.means, last.joint_covariances, last.state.robot, dt=DT, velocity_means=last.velocity_means)
    np.testing.assert_array_equal(last.reference.states, solution.states)
