"""The one planning path of a TP-HSMM: frames → global Gaussians → emission table → modified Viterbi.

    plan = plan_components(model, frame_poses, start, goal, horizon)
    plan.path              # (T,) s*, the component at every step
    plan.means             # (T, 8) μ̂ of s*_t at every step: what the LQT tracks

A skill (:meth:`skillseq.Skill.plan`), a composed task (:meth:`skillseq.Task.plan`) and Alg. 2
(:func:`skillseq.execute`) all plan through :func:`plan_components`; :func:`decode_components` is the same
path with every observation seen (decoding a demonstration).

1. The global Gaussians ``(μ̂_k, Σ̂_k)`` of every component for the observed frames (eq. (1),
   :meth:`TPHSMM.global_gaussians`).
2. The emission table of eq. (3) with missing observations: only ``ξ_1`` (the start) and, with a goal,
   ``ξ_T`` are observed (docs/theory.md, "Planning with missing observations").
3. The HSMM Viterbi recursion over ``T`` steps on the observed rows only
   (:func:`skillseq.planning.viterbi.viterbi_observed`, a compiled kernel).

What does not depend on the observation is prepared once per model and kept while the model lives: the
edge lists, the duration tables per horizon, the factors' precisions; the global Gaussians of the last
frame poses are kept too, and only components with a factor in a frame that moved are recomputed. Before the
recursion only the components that can emit an observed row are evaluated (initial ones for ξ_1, final ones
for ξ_T), after it those on s*.
Replanning from inside a segment (``current=(k, e)``: the robot has spent e steps in component k) starts
s* in k with the remaining duration ``p_k(e + d) / P(d_k > e)`` (docs/realtime.md).

The Gaussians a plan hands to the LQT, and Alg. 2 re-evaluates per skill, are :class:`TrackedGaussians`
(:func:`tracked_gaussians`: eq. (1), or the tangent-bundle product for a model with velocity features,
docs/theory.md §6.7), conditioned on a goal by :func:`condition_on_goal_gaussians`.

Why one file of about 470 lines: it is the one planning path (frames, emissions, Viterbi, the Gaussians
tracked, goal conditioning) that Skill, Task and execute share; its caches and its options read best beside
the steps they serve.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.geometry import manifold
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.viterbi import HSMMGraph, Segment, hsmm_graph, hsmm_viterbi, viterbi_observed
from skillseq.stats import gaussian

MAX_PLAN_WORK = 2.5e9
"""Largest T·K·D_max (steps × components × longest duration) one plan may take: about 10 s of Viterbi on
one core (docs/file-formats.md, "Limits"). The paper's largest task (K = 492, T = 521, D ≤ T) needs at most
1.4e8; a hostile file with durations of thousands of steps is refused instead of planned for minutes."""
# χ²₇'s 0.99 quantile: a start whose squared Mahalanobis distance to the first pose Gaussian exceeds it
# has not reached that component, so the component's velocity targets (motion inside it) do not apply yet.
OUTSIDE_START = 18.475


@dataclass(frozen=True, eq=False)
class TrackedGaussians:
    """The Gaussians an LQT tracks over n consecutive steps (docs/theory.md §12; §12.5 with velocities).

    Attributes:
        means, covariances: ``(n, 8)``, ``(n, 7, 7)`` the pose Gaussians (for a velocity model, the bundle
            product's mode and the pose block of its covariance).
        velocity_means, joint_covariances: for a model with velocity features (docs/theory.md §6.7), ``(n, 7)``
            velocity targets and ``(n, 14, 14)`` joint covariances; None otherwise.
    """

    means: np.ndarray
    covariances: np.ndarray
    velocity_means: np.ndarray | None = None
    joint_covariances: np.ndarray | None = None

    @property
    def tracking_targets(self) -> dict:
        """The keyword arguments of :func:`skillseq.planning.lqt.track` after the start: the means, the
        covariances and, with velocity features, the velocity targets with the joint covariances."""
        if self.velocity_means is None:
            return {"means": self.means, "covariances": self.covariances}
        return {"means": self.means, "covariances": self.joint_covariances, "velocity_means": self.velocity_means}

    def tracking_targets_from(self, start: np.ndarray) -> dict:
        """:attr:`tracking_targets` for an LQT starting at ``start (8,)``. With velocity targets, when
        ``d² = Log_{μ̂_1}(x_1)ᵀ Σ̂_1⁻¹ Log_{μ̂_1}(x_1)`` exceeds :data:`OUTSIDE_START`, the first run of the first
        component (the steps with its Gaussian) tracks the pose only (``pose_only_steps``): its velocity
        targets describe motion from inside it, and pulling towards them while still far away holds the
        robot on the demonstrations' slow start instead of reaching the component."""
        targets = self.tracking_targets
        if self.velocity_means is None:
            return targets
        error = manifold.log(self.means[0], np.asarray(start, dtype=float))
        if error @ np.linalg.solve(self.covariances[0], error) <= OUTSIDE_START:
            return targets
        same = np.all(self.means == self.means[0], axis=1) & np.all(self.covariances == self.covariances[0], axis=(1, 2))
        run = len(same) if same.all() else int(np.argmin(same))
        return {**targets, "pose_only_steps": run}

    def rows(self, index: slice | np.ndarray) -> TrackedGaussians:
        """The Gaussians of the steps ``index``."""
        return TrackedGaussians(*(None if a is None else a[index] for a in self._arrays))

    @classmethod
    def concatenate(cls, parts: list[TrackedGaussians]) -> TrackedGaussians:
        """The steps of ``parts`` one after the other (all of one kind)."""
        return cls(*(None if column[0] is None else np.concatenate(column)
                     for column in zip(*(part._arrays for part in parts))))

    @property
    def _arrays(self) -> tuple[np.ndarray | None, ...]:
        return self.means, self.covariances, self.velocity_means, self.joint_covariances


def tracked_gaussians(model: TPHSMM, frame_poses: Mapping[str, np.ndarray], components: np.ndarray) -> TrackedGaussians:
    """The global Gaussians of ``components (n,)`` at ``frame_poses``, one per step: eq. (1)
    (:func:`model_gaussians`, cached) or, for a velocity model, the tangent-bundle product
    (:meth:`TPHSMM.global_bundle_gaussians_of`, docs/theory.md §6.7) of each distinct component once."""
    components = np.asarray(components, dtype=np.int64)
    if not model.has_velocities:
        means, covariances = model_gaussians(model, frame_poses, np.unique(components))
        return TrackedGaussians(means[components], covariances[components])
    used, inverse = np.unique(components, return_inverse=True)
    means, velocity_means, joint = model.global_bundle_gaussians_of(model.frame_pose_array(frame_poses), used)
    return TrackedGaussians(means[inverse], joint[inverse][:, :7, :7], velocity_means[inverse], joint[inverse])


def condition_on_goal_gaussians(gaussians: TrackedGaussians, components: np.ndarray, goal: np.ndarray,
                                conditioning: GoalConditioning) -> TrackedGaussians:
    """``gaussians`` of consecutive steps with their components ``(n,)``, the last run of one component
    conditioned on ``goal (8,)`` (:class:`GoalConditioning`; on the bundle for velocity targets,
    :func:`condition_bundle_end_on_goal`); copies. What Skill, Task and Alg. 2 all condition with."""
    means, covariances = condition_end_on_goal(gaussians.means, gaussians.covariances, components, goal, conditioning)
    if gaussians.velocity_means is None:
        return TrackedGaussians(means, covariances)
    means, velocity_means, joint = condition_bundle_end_on_goal(gaussians.means, gaussians.velocity_means,
                                                                gaussians.joint_covariances, components, goal,
                                                                conditioning, means[-1])
    covariances = np.array(covariances)
    covariances[-1] = joint[-1, :7, :7]
    return TrackedGaussians(means, covariances, velocity_means, joint)


class PlannedGaussians:
    """What a plan of a skill (:class:`ComponentPlan`) or a task (:class:`skillseq.task.Plan`) gives the LQT, from
    its fields ``means``, ``covariances``, ``velocity_means`` and ``joint_covariances``."""

    means: np.ndarray
    covariances: np.ndarray
    velocity_means: np.ndarray | None
    joint_covariances: np.ndarray | None

    @property
    def gaussians(self) -> TrackedGaussians:
        """The planned Gaussians of every step."""
        return TrackedGaussians(self.means, self.covariances, self.velocity_means, self.joint_covariances)

    @property
    def tracking_targets(self) -> dict:
        """The keyword arguments of :func:`skillseq.planning.lqt.track` after the start
        (:attr:`TrackedGaussians.tracking_targets`)."""
        return self.gaussians.tracking_targets


@dataclass(frozen=True, eq=False)
class ComponentPlan(PlannedGaussians):
    """The most likely component sequence s* of a TP-HSMM and the Gaussians it selects.

    Attributes:
        path: ``(T,)`` s*_t, the component active at step t.
        segments: s* run-length encoded: ``(component, start, stop)`` with ``stop`` exclusive.
        log_likelihood: log-probability of s* and the observed emissions (eq. (3)).
        means, covariances: ``(T, 8)``, ``(T, 7, 7)`` the global Gaussians of s*_t at every step.
        velocity_means, joint_covariances: for a model with velocity features (docs/theory.md §6.7), the
            global tangent-bundle Gaussians of s*_t: ``(T, 8)`` means in ``means`` (the bundle product's
            mode), ``(T, 7)`` velocity targets and ``(T, 14, 14)`` joint covariances; None otherwise.
    """

    path: np.ndarray
    segments: list[Segment]
    log_likelihood: float
    means: np.ndarray
    covariances: np.ndarray
    velocity_means: np.ndarray | None = None
    joint_covariances: np.ndarray | None = None

    @property
    def horizon(self) -> int:
        """T, the number of planned steps."""
        return len(self.path)


@dataclass(frozen=True)
class GoalConditioning:
    """How a given goal shapes the end of a plan (docs/theory.md §13, "Reaching the given goal").

    The paper uses the goal only to choose s* (the last observation of eq. (3)); the reference then ends
    near the final component's mean, which can be centimetres from the goal. Conditioned on the goal,
    every step of the last segment of s* tracks the mean of the product of its Gaussian with
    ``N(goal, Σ_g)``, ``Σ_g = diag(position_std² ×3, orientation_std² ×3, gripper_std²)`` (eq. (1)); the
    steps before the last keep the component's covariance, so that the reference turns to the goal with
    the stiffness of any segment (no jump), and the last step takes the product's covariance, a terminal
    target.

    Attributes:
        enabled: False keeps the paper's behaviour.
        position_std: metres; orientation_std: S³-rad; gripper_std: metres (the goal's standard deviations).
    """

    enabled: bool = True
    position_std: float = 5e-5
    orientation_std: float = 2e-4
    gripper_std: float = 5e-5

    def __post_init__(self) -> None:
        object.__setattr__(self, "enabled", validation.flag(self.enabled, "GoalConditioning.enabled"))
        for name in ("position_std", "orientation_std", "gripper_std"):
            object.__setattr__(self, name, validation.real(getattr(self, name), f"GoalConditioning.{name}", 0.0,
                                                           open_low=True))

    @property
    def covariance(self) -> np.ndarray:
        """``Σ_g`` ``(7, 7)``."""
        return np.diag([self.position_std**2] * 3 + [self.orientation_std**2] * 3 + [self.gripper_std**2])


def goal_conditioning(value: bool | GoalConditioning) -> GoalConditioning:
    """``condition_on_goal`` as given to the planners: True (the defaults), False (off) or the options."""
    if isinstance(value, GoalConditioning):
        return value
    return GoalConditioning(enabled=validation.flag(value, "condition_on_goal"))


def conditioned_on_goal(plan: ComponentPlan, goal: np.ndarray, conditioning: GoalConditioning) -> ComponentPlan:
    """``plan`` with its last segment conditioned on ``goal (8,)`` (see :class:`GoalConditioning`)."""
    conditioned = condition_on_goal_gaussians(plan.gaussians, plan.path, goal, conditioning)
    return ComponentPlan(path=plan.path, segments=plan.segments, log_likelihood=plan.log_likelihood,
                         means=conditioned.means, covariances=conditioned.covariances,
                         velocity_means=conditioned.velocity_means, joint_covariances=conditioned.joint_covariances)


def condition_bundle_end_on_goal(means: np.ndarray, velocity_means: np.ndarray, joint: np.ndarray,
                                 components: np.ndarray, goal: np.ndarray, conditioning: GoalConditioning,
                                 start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`condition_end_on_goal` for tangent-bundle Gaussians ``(n, 8)``, ``(n, 7)``, ``(n, 14, 14)``: the
    goal is a factor on the pose only (precision ``blockdiag(Σ_g⁻¹, 0)``), multiplied on the bundle from
    ``start`` (the conditioned pose mean); copies."""
    from skillseq.stats.bundle_product import bundle_product

    goal = validation.robot_states(goal, "goal", ndim=1)
    components = np.asarray(components)
    first = len(components) - 1
    while first > 0 and components[first - 1] == components[-1]:
        first -= 1
    goal_precision = np.zeros((14, 14))
    goal_precision[:7, :7] = np.linalg.inv(conditioning.covariance)
    precisions = np.stack([gaussian.precision(joint[first]), goal_precision])[None]
    mean, velocity, covariance, _ = bundle_product(np.stack([means[first], goal])[None],
                                                   np.stack([velocity_means[first], np.zeros(7)])[None], precisions,
                                                   np.ones((1, 2), bool), np.asarray(start)[None])
    means, velocity_means, joint = (np.array(means, dtype=float), np.array(velocity_means, dtype=float),
                                    np.array(joint, dtype=float))
    means[first:], velocity_means[first:] = mean[0], velocity[0]
    joint[-1] = covariance[0]
    return means, velocity_means, joint


def condition_end_on_goal(means: np.ndarray, covariances: np.ndarray, components: np.ndarray, goal: np.ndarray,
                          conditioning: GoalConditioning) -> tuple[np.ndarray, np.ndarray]:
    """Planned Gaussians ``(n, 8)``, ``(n, 7, 7)`` of consecutive steps with their components ``(n,)``, the last
    run of one component conditioned on ``goal (8,)`` (see :class:`GoalConditioning`); copies."""
    from skillseq.stats.product import gaussian_product

    goal = validation.robot_states(goal, "goal", ndim=1)
    components = np.asarray(components)
    first = len(components) - 1
    while first > 0 and components[first - 1] == components[-1]:
        first -= 1
    mean, covariance = gaussian_product(np.stack([means[first], goal]),
                                        np.stack([covariances[first], conditioning.covariance]))
    means, covariances = np.array(means, dtype=float), np.array(covariances, dtype=float)
    means[first:] = mean
    covariances[-1] = covariance
    return means, covariances


def observed_log_emission(means: np.ndarray, covariances: np.ndarray, start: np.ndarray, goal: np.ndarray | None,
                          horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The observed rows of eq. (3)'s emission table with missing observations: ``rows (R,)`` and
    ``values (R, K)``: ``log N(ξ_1 | μ̂_k, Σ̂_k)`` at step 0 and, with a goal, ``log N(ξ_T | μ̂_k, Σ̂_k)`` at
    step T − 1 (one row holding both when T = 1). Every other row is zero."""
    horizon = validation.horizon(horizon)
    points = [validation.robot_states(start, "start", ndim=1)]
    if goal is not None:
        points.append(validation.robot_states(goal, "goal", ndim=1))
    values = gaussian.log_density_table(np.array(points), means, covariances)
    if goal is None:
        return np.array([0]), values
    if horizon == 1:
        return np.array([0]), values.sum(axis=0, keepdims=True)
    return np.array([0, horizon - 1]), values


def observation_log_emission(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
                             goal: np.ndarray | None, horizon: int) -> np.ndarray:
    """Emission table of eq. (3) with missing observations: ``(T, K)``, zero except the first row
    (``log N(ξ_1 | μ̂_k, Σ̂_k)``) and, with a goal, the last row (``log N(ξ_T | μ̂_k, Σ̂_k)``)."""
    rows, values = observed_log_emission(means, covariances, start, goal, horizon)
    table = np.zeros((horizon, len(means)))
    table[rows] += values
    return table


@dataclass(eq=False)
class _Prepared:
    """What planning with one model reuses between calls (see the module docstring)."""

    graph: HSMMGraph
    durations: dict[int, np.ndarray] = field(default_factory=dict)
    poses: np.ndarray | None = None
    means: np.ndarray | None = None
    covariances: np.ndarray | None = None
    valid: np.ndarray | None = None


_PREPARED: weakref.WeakKeyDictionary[TPHSMM, _Prepared] = weakref.WeakKeyDictionary()

#: duration tables kept per model (one per horizon; replanning shortens the horizon every cycle)
_MAX_DURATION_TABLES = 64


def _prepared(model: TPHSMM) -> _Prepared:
    prepared = _PREPARED.get(model)
    if prepared is None:
        prepared = _Prepared(hsmm_graph(*model.log_parameters()))
        _PREPARED[model] = prepared
    return prepared


def _duration_table(model: TPHSMM, prepared: _Prepared, horizon: int) -> np.ndarray:
    table = prepared.durations.get(horizon)
    if table is None:
        if len(prepared.durations) >= _MAX_DURATION_TABLES:
            prepared.durations.clear()
        table = prepared.durations[horizon] = model.duration_log_pmf(horizon)
    return table


def model_gaussians(model: TPHSMM, frame_poses: Mapping[str, np.ndarray],
                    components: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`TPHSMM.global_gaussians` of ``components`` (default all), kept between calls: a component is
    recomputed only when a frame of one of its factors moved since it was computed.

    Returns read-only ``(K, 8)``, ``(K, 7, 7)`` arrays whose rows ``components`` hold the Gaussians at
    ``frame_poses`` (other rows may be stale or unset).
    """
    prepared = _prepared(model)
    poses = model.frame_pose_array(frame_poses)
    n_components = model.n_components
    means, covariances, valid = prepared.means, prepared.covariances, prepared.valid
    if prepared.poses is None:
        means, covariances = np.zeros((n_components, 8)), np.zeros((n_components, 7, 7))
        valid = np.zeros(n_components, dtype=bool)
    else:
        moved = np.flatnonzero(np.any(poses != prepared.poses, axis=1))
        if moved.size:
            valid = valid & ~np.any(np.isin(model.factor_frames, moved), axis=1)
    wanted = np.ones(n_components, dtype=bool)
    if components is not None:
        wanted = np.zeros(n_components, dtype=bool)
        wanted[np.asarray(components, dtype=np.int64)] = True
    missing = np.flatnonzero(wanted & ~valid)
    if missing.size:            # new arrays: those returned before keep their values
        means, covariances, valid = means.copy(), covariances.copy(), valid.copy()
        means[missing], covariances[missing] = model.global_gaussians_of(poses, missing)
        valid[missing] = True
        means.flags.writeable = covariances.flags.writeable = False
    prepared.poses, prepared.means, prepared.covariances, prepared.valid = poses, means, covariances, valid
    return means, covariances


def plan_components(model: TPHSMM, frame_poses: Mapping[str, np.ndarray], start: np.ndarray,
                    goal: np.ndarray | None = None, horizon: int | None = None,
                    restrict_final: bool = True, current: tuple[int, int] | None = None,
                    condition_on_goal: bool | GoalConditioning = True) -> ComponentPlan:
    """s* of ``model`` from the robot state ``start`` to ``goal`` with the frames at ``frame_poses``.

    Args:
        model: Θ (of a skill or a composed task).
        frame_poses: ``{frame: (7,) pose}`` for every frame of ``model.frames``.
        start: ``(8,)`` the observed robot state ξ_1.
        goal: ``(8,)`` the desired final robot state ξ_T; None observes ξ_1 only.
        horizon: T (default: ``model.mean_length``).
        restrict_final: end s* in a final component (eq. (3) with the exit probabilities ε).
        current: ``(k, e)``: replan from inside a segment of component k that has lasted e ≥ 0 steps; s*
            then starts in k with its remaining duration (default: start afresh, s*_1 drawn from π).
        condition_on_goal: with a goal, end the planned Gaussians at it (:class:`GoalConditioning`; True:
            the defaults; False: the paper's plan, whose Gaussians end at the final component).
    Raises:
        UnknownFrame: a frame of the model is missing from ``frame_poses``.
        InfeasibleHorizon: no path of T steps exists.
        InvalidInput: a bad ``current``, a horizon above ``validation.MAX_HORIZON``, or a plan whose work
            T·K·D_max exceeds :data:`MAX_PLAN_WORK`.
    """
    horizon = model.mean_length if horizon is None else validation.horizon(horizon)
    restrict_final = validation.flag(restrict_final, "restrict_final")
    conditioning = goal_conditioning(condition_on_goal)
    # Only the components an observation can select need their Gaussians before the recursion: ξ_1 is
    # emitted by the first segment (an initial component, or the entry one), ξ_T by the last (a final
    # component when restricted); an emission left 0 elsewhere cannot be on any path's observed rows.
    first = model.initial_components if current is None else np.array([_entry_component(current, model.n_components)])
    last = np.zeros(0, dtype=np.int64) if goal is None else \
        model.final_components if restrict_final else np.arange(model.n_components)
    observed = np.union1d(first, last)
    means, covariances = model_gaussians(model, frame_poses, observed)
    rows, selected = observed_log_emission(means[observed], covariances[observed], start, goal, horizon)
    values = np.zeros((len(rows), model.n_components))
    values[:, observed] = selected
    prepared = _prepared(model)
    if current is None:
        graph, durations = prepared.graph, _duration_table(model, prepared, horizon)
        _check_work(horizon, model.n_components, durations.shape[1])
    else:
        component = _entry_component(current, model.n_components)
        # the table must reach e + T so that the remaining duration can fill the horizon
        durations = _duration_table(model, prepared, horizon + int(current[1]))
        _check_work(horizon, model.n_components + 1, durations.shape[1])
        graph, durations = _entered(prepared.graph, durations, component, int(current[1]))
        values = np.concatenate([values, values[:, component:component + 1]], axis=1)
    result = viterbi_observed(graph, durations, horizon, rows, values, restrict_final)
    path = result.path
    segments = result.segments
    if current is not None:     # the entry copy is component k itself
        path = np.where(path == model.n_components, current[0], path)
        path.flags.writeable = False
        segments = [Segment(current[0] if s.component == model.n_components else s.component, s.start, s.stop)
                    for s in segments]
    planned = tracked_gaussians(model, frame_poses, path)
    plan = ComponentPlan(path=path, segments=segments, log_likelihood=result.log_likelihood, means=planned.means,
                         covariances=planned.covariances, velocity_means=planned.velocity_means,
                         joint_covariances=planned.joint_covariances)
    if goal is not None and conditioning.enabled:
        plan = conditioned_on_goal(plan, goal, conditioning)
    return plan


def _check_work(horizon: int, n_components: int, longest: int) -> None:
    work = horizon * n_components * longest
    if work > MAX_PLAN_WORK:
        raise InvalidInput(f"horizon: planning T={horizon} steps over K={n_components} components with durations "
                           f"up to D={longest} steps takes T·K·D = {work:.3g} steps, above the limit MAX_PLAN_WORK = "
                           f"{MAX_PLAN_WORK:.3g} (about 10 s); shorten the horizon or the durations")


def _entry_component(current: object, n_components: int) -> int:
    try:
        component, elapsed = (int(v) for v in current)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise InvalidInput(f"current: expected (component, elapsed steps), got {current!r}") from None
    if not 0 <= component < n_components or elapsed < 0:
        raise InvalidInput(f"current: component must be in 0..{n_components - 1} and elapsed steps >= 0, "
                           f"got {current!r}")
    return component


def _entered(graph: HSMMGraph, durations: np.ndarray, component: int, elapsed: int) -> tuple[HSMMGraph, np.ndarray]:
    """The graph and durations with one extra component K, the only initial one: a copy of ``component``
    (same successors, exit and emission) whose duration is the remaining one after ``elapsed`` steps,
    ``p(e + d) / Σ_{d' > e} p(d')``; past the support's end it leaves after one more step."""
    n_components = graph.n_components
    residual = np.full(durations.shape[1], -np.inf)
    remaining = durations[component, elapsed:]
    finite = np.isfinite(remaining)
    if finite.any():
        peak = remaining[finite].max()
        residual[:remaining.size] = remaining - (peak + np.log(np.exp(remaining[finite] - peak).sum()))
    else:
        residual[0] = 0.0
    out = np.flatnonzero(graph.source == component)
    source = np.concatenate([graph.source, np.full(out.size, n_components)])
    target = np.concatenate([graph.target, graph.target[out]])
    weight = np.concatenate([graph.in_weight, graph.in_weight[out]])
    order = np.lexsort((source, target))
    source, target, weight = source[order], target[order], weight[order]
    log_init = np.full(n_components + 1, -np.inf)
    log_init[-1] = 0.0
    log_trans = np.vstack([graph.log_trans, graph.log_trans[component]])
    log_trans = np.hstack([log_trans, np.full((n_components + 1, 1), -np.inf)])
    entered = HSMMGraph(log_init=log_init, log_trans=log_trans, log_exit=np.append(graph.log_exit,
                                                                                    graph.log_exit[component]),
                        source=source, target=target,
                        in_start=np.searchsorted(target, np.arange(n_components + 2)).astype(np.int64),
                        in_weight=weight)
    return entered, np.vstack([durations, residual])


def decode_components(model: TPHSMM, frame_poses: Mapping[str, np.ndarray], observations: np.ndarray) -> ComponentPlan:
    """s* of a fully observed robot trajectory ``observations`` ``(T, 8)`` (eq. (3) with every observation,
    not restricted to end in a final component)."""
    observations = validation.robot_states(observations, "observations", ndim=2)
    means, covariances = model_gaussians(model, frame_poses)
    log_emission = gaussian.log_density_table(observations, means, covariances)
    log_init, log_trans, log_exit = model.log_parameters()
    result = hsmm_viterbi(log_emission, log_init, log_trans, log_exit, model.duration_log_pmf(len(log_emission)),
                          restrict_final=False)
    return ComponentPlan(path=result.path, segments=result.segments, log_likelihood=result.log_likelihood,
                         means=means[result.path], covariances=covariances[result.path])
