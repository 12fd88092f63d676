"""Executing a task (the paper's Alg. 2, docs/theory.md §14) on any robot or simulator through :class:`Environment`.

    result = execute(task, env, goal=goal_robot_state)
    result.steps[h].reference.states      # (n_h, 8) what skill h asked the robot to follow
    result.steps[h].position_error       # (n_h,) how well it did, metres

1. Observe the initial system state x_1 and plan once over the composed model (:meth:`Task.plan`): s*
   and its split into one segment s*_h per skill.
2. For each skill a_h: observe x_{h,1} (the initial observation serves the first skill); evaluate the
   planned components of s*_h — mapped to a_h's own component indices by provenance — in a_h's *own*
   model with the frames observed now (eq. (1)); run the Riemannian LQT (§12) from the observed robot
   state over len(s*_h) steps; hand the reference to ``env.track`` and wait for it to finish.

Re-observation is what makes the sequence robust to perception error, motion noise and objects moved
by someone else (paper §V-B.2); ``reobserve=False`` follows the plan's own predictions blindly, for
comparison. Optionally (not in the paper, off by default), when an observation moves the planned
components of the next skill by more than ``replan_threshold`` metres from where the plan predicted
them, the remaining skills are composed and planned again from that observation.

Closed loop (not in the paper, whose framework re-observes between skills only; ``replan=ReplanOptions(hz)``):
while a skill runs, the environment tracks the reference only up to the next re-observation
(``env.track(reference, until=n)``); then the world is observed, the frames of objects that moved follow
their observation (others average their observations; in the task's last skill the goal moves with the final
component), and the rest of the task is planned again from inside the current component
(:meth:`Task.replan`, with the observed robot state as ξ_1), the current skill's remainder re-evaluated in its
own model and tracked by an LQT that starts at the reference's current sample and velocity, warm-started with
the old remainder, so the new reference continues the old one without a jump (docs/realtime.md).

With skills learned with velocity features (docs/theory.md §6.7), every Gaussian above is the skill's tangent-bundle
Gaussian and the LQT also tracks its velocity targets (§12.5), except over the first run of s* of a skill that
starts outside its first component (``TrackedGaussians.tracking_targets_from``: pose only there, as those targets
describe motion from inside the component); position-only skills are tracked as in the paper.

This module only uses the library's lower layers; simulators (``skillseq.sim``) and real robots
implement :class:`Environment`.

Why one file of more than 400 lines: Alg. 2, the results it returns and its closed-loop variant share one
per-skill step (observe, evaluate the segment in the skill's own model, LQT, track), and the closed loop only
interleaves re-observation and replanning into that step.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from skillseq import plausibility, validation
from skillseq.errors import InfeasibleHorizon, InvalidInput
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold, quaternion
from skillseq.planning import lqt
from skillseq.planning.lqt import TrackingOptions
from skillseq.planning.plan import (GoalConditioning, TrackedGaussians, condition_on_goal_gaussians, goal_conditioning,
                                    model_gaussians, tracked_gaussians)
from skillseq.skill import Skill
from skillseq.state import State
from skillseq.task import Plan, SkillSegment, Task


@dataclass(frozen=True, eq=False)
class Reference:
    """A reference trajectory for the robot's controller.

    Attributes:
        states: ``(T, 8)`` robot states ``[x, y, z, qw, qx, qy, qz, g]`` to reach at ``t·dt`` (``states[0]`` is
            the state the skill starts from); ``g`` is the desired finger opening in metres.
        velocities: ``(T, 7)`` tangent velocities of the reference (m/s, S³-rad/s, m/s), left-trivialized.
        dt: sampling period in seconds.
        skill: name of the skill; position: its index in the task.
    """

    states: np.ndarray
    velocities: np.ndarray
    dt: float
    skill: str
    position: int


@dataclass(frozen=True, eq=False)
class TrackResult:
    """What an environment reports after tracking a :class:`Reference` to its end.

    Attributes:
        states: ``(T, 8)`` robot states measured at the reference's sample instants.
        info: anything else the environment wants to report (contacts, controller diagnostics, ...).
    """

    states: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Environment(Protocol):
    """A robot (or simulator) that Alg. 2 drives: it can be observed and can track references.

    An environment may have an attribute ``speed_limits`` (a :class:`skillseq.planning.timing.SpeedLimits`,
    e.g. :class:`skillseq.sim.environment.SimEnvironment`): it then follows a reference faster than those limits
    more slowly along the same path, and :func:`execute` does not warn about such references."""

    def observe(self) -> State:
        """The current system state: robot state and the world poses of the objects."""
        ...

    def track(self, reference: Reference, until: int | None = None) -> TrackResult:
        """Track ``reference`` and report the robot states reached at its sample instants.

        ``until=None``: to its end (``T`` states). ``until=n < T`` (closed-loop execution only): follow the
        first ``n`` intervals and return ``n`` states (instants ``0 … n−1``) with the robot on its way to
        sample ``n``, where the next reference, which starts with that sample, takes over.
        """
        ...


@dataclass(frozen=True)
class ReplanOptions:
    """Closed-loop execution: re-observe and re-plan while a skill runs (see the module docstring).

    Attributes:
        hz: re-observations per second while a skill runs (> 0); every ``max(1, round(1 / (hz·dt)))``
            samples.
        threshold: metres; an object moved when its observation is farther than this from the mean of its
            observations since it last moved (its frame then follows the observation); closer observations
            are averaged into the frame (perception noise does not move the plan).
        near: metres; an object whose frame the measured tool position is this close to while the gripper
            closes, or at the skill's start, may be in the hand: its frame stays put until the skill ends; so
            does the frame of an object that moved with the tool since the previous observation (carried).
            Until the gripper closes, an object near the open hand is still observed (averaged, or followed
            when pushed), so that the grasp uses the estimate of many observations.
        closing: metres; the gripper closes once its measured opening is this much below the widest opening
            measured during the skill.
        turn: radians; an object also moved when its observed orientation is this far from the mean of its
            observations since it last moved (it was turned or toppled; noise is a few degrees).
    """

    hz: float
    threshold: float = 0.025
    near: float = 0.05
    closing: float = 0.005
    turn: float = 0.35

    def __post_init__(self) -> None:
        object.__setattr__(self, "hz", validation.positive_number(self.hz, "hz"))
        object.__setattr__(self, "threshold", validation.positive_number(self.threshold, "threshold", allow_zero=True))
        object.__setattr__(self, "near", validation.positive_number(self.near, "near", allow_zero=True))
        object.__setattr__(self, "closing", validation.positive_number(self.closing, "closing"))
        object.__setattr__(self, "turn", validation.positive_number(self.turn, "turn"))

    def period(self, dt: float) -> int:
        """Samples between two re-observations for a sampling period ``dt``."""
        return max(1, int(round(1.0 / (self.hz * dt))))


@dataclass(frozen=True)
class ReplanCycle:
    """One re-observation inside a skill.

    Attributes:
        sample: the skill's sample at which the world was observed (the new reference starts there).
        latency: seconds from the observation to the new reference (planning, Gaussians, LQT).
        moved: objects whose frames followed their observation in this cycle.
        horizon: the steps planned (rest of the current skill and the later ones).
        jump: metres between the old reference at ``sample`` and the new one's start (0 by construction).
    """

    sample: int
    latency: float
    moved: tuple[str, ...]
    horizon: int
    jump: float


@dataclass(frozen=True, eq=False)
class SkillExecution:
    """One skill of an executed task.

    Attributes:
        position, skill: the skill's index in the task and its name.
        state: the system state the skill was computed from (observed, or the plan's start for
            ``reobserve=False``).
        segment: the part of s* executed (composed and original component indices, time range).
        means, covariances: ``(n, 8)``, ``(n, 7, 7)`` the Gaussians tracked, one per step.
        velocity_means, joint_covariances: ``(n, 7)``, ``(n, 14, 14)`` the velocity targets and joint covariances
            tracked with them, for a skill with velocity features (docs/theory.md §12.5); None otherwise.
        deviation: metres, max over the segment's steps of the distance between the component means the plan
            predicted and those recomputed from the observation (None without re-observation).
        replanned: whether the remaining skills were planned again before this one.
        reference: what was sent to the environment; tracking: the LQT solution it came from.
        result: what the environment reported.
        position_error, orientation_error: ``(n,)`` metres and radians between reference and reached states.
        timings: seconds spent in ``observe``, ``replan``, ``gaussians``, ``lqt`` and ``track``.
        cycles: the re-observations inside the skill (closed loop only); then ``reference`` and ``result``
            are the samples actually followed and reached, the Gaussians those tracked, and
            ``segment``, ``tracking`` those of the skill's first reference.
    """

    position: int
    skill: str
    state: State
    segment: SkillSegment
    means: np.ndarray
    covariances: np.ndarray
    deviation: float | None
    replanned: bool
    reference: Reference
    tracking: lqt.LQTResult
    result: TrackResult
    position_error: np.ndarray
    orientation_error: np.ndarray
    timings: Mapping[str, float]
    cycles: tuple[ReplanCycle, ...] = ()
    velocity_means: np.ndarray | None = None
    joint_covariances: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class ExecutionResult:
    """An executed task: the plan, one :class:`SkillExecution` per skill, replans and the final state.

    Attributes:
        plan: the plan made from the initial observation.
        steps: per skill, in task order.
        replans: plans of the remaining skills made during execution (empty unless replanning triggered).
        final_state: the system state observed after the last skill.
        timings: seconds for the initial ``observe`` and ``plan``, and ``total``.
    """

    plan: Plan
    steps: tuple[SkillExecution, ...]
    replans: tuple[Plan, ...]
    final_state: State
    timings: Mapping[str, float]

    @property
    def max_position_error(self) -> float:
        """Largest tracking position error of any skill, metres."""
        return max(float(step.position_error.max()) for step in self.steps)


def execute(task: Task, env: Environment, goal: np.ndarray | None = None, *, horizon: int | None = None,
            reobserve: bool = True, replan_threshold: float | None = None, restrict_final: bool = True,
            tracking: TrackingOptions = TrackingOptions(), replan: ReplanOptions | None = None,
            condition_on_goal: bool | GoalConditioning = True) -> ExecutionResult:
    """Run Alg. 2: plan once over the composed model, then per skill re-observe, re-evaluate, track (docs/theory.md §14).

    Args:
        task: the composed task (:meth:`Task.compose` or :meth:`Task.load`).
        env: anything with ``observe() -> State`` and ``track(Reference) -> TrackResult``.
        goal: desired final robot state ``(8,)`` (ξ_T of the plan); None plans from ξ_1 only.
        horizon: T of the plan (default: the sum of the skills' mean lengths).
        reobserve: observe before every skill and use the skill's own model at the observed frames
            (Alg. 2). False: track the plan's predicted Gaussians from the end of the previous reference,
            without looking — the open-loop baseline the paper argues against.
        replan_threshold: metres; when re-observation moves the next skill's planned component means
            further than this from the plan's prediction, compose and plan the remaining skills again from
            the observation (same goal; horizon = the remaining planned steps). None (default): never.
        restrict_final: passed to the planner (end in a final component).
        tracking: the LQT's weights and limits (:class:`skillseq.planning.lqt.TrackingOptions`); ``dt`` is
            the skill's.
        replan: :class:`ReplanOptions` for closed-loop execution (re-observe and re-plan while a skill
            runs; ``env.track`` must accept ``until``). None (default): re-observe between skills only, the
            paper's Alg. 2.
        condition_on_goal: with a goal, the last skill's reference ends at it (True, default, or the
            :class:`~skillseq.planning.plan.GoalConditioning` options; applied to the Gaussians the last skill
            tracks, also when re-observed); False keeps the paper's behaviour.
    Returns:
        :class:`ExecutionResult`.
    Raises:
        InvalidInput: bad options, or an environment that reports the wrong number of states.
        InfeasibleHorizon, UnknownFrame: from planning (see :meth:`Task.plan`).
    """
    if replan_threshold is not None and (not reobserve or not replan_threshold > 0):
        raise InvalidInput(f"replan_threshold: needs reobserve=True and a positive distance in metres, got "
                           f"{replan_threshold!r} with reobserve={reobserve}")
    if replan is not None and (not isinstance(replan, ReplanOptions) or not reobserve):
        raise InvalidInput(f"replan: expected a skillseq.execution.ReplanOptions with reobserve=True, got "
                           f"{type(replan).__name__} with reobserve={reobserve}")
    conditioning = goal_conditioning(condition_on_goal)
    clock = time.perf_counter()
    state = env.observe()
    observed_at = time.perf_counter()
    # The plans stay the paper's; the last skill's Gaussians are conditioned on the goal below, after the
    # goal has been carried along with what re-observation moved.
    plan = task.plan(state, goal, horizon, restrict_final, condition_on_goal=False)
    if len(plan.segments) < len(task.skills):
        raise InfeasibleHorizon(f"execute: the plan ends inside skill '{plan.segments[-1].skill}' (position "
                                f"{len(plan.segments) - 1} of {len(task.skills)}) because restrict_final=False let s* "
                                f"end in a component that is not final; plan with restrict_final=True")
    timings = {"observe": observed_at - clock, "plan": time.perf_counter() - observed_at}

    current, offset = plan, 0                 # the plan in force covers skills offset..N−1
    replans, steps = [], []
    suffixes: dict[int, Task] = {0: task}     # composed suffixes for replanning inside a skill
    believed = state.robot                    # where the robot should be: the end of the last reference
    for position, skill in enumerate(task.skills):
        step_timings = {}
        tic = time.perf_counter()
        if reobserve and position > 0:
            state = env.observe()
        step_timings["observe"] = time.perf_counter() - tic
        segment = _segment(current, offset, position)
        replanned, deviation = False, None
        last = position == len(task.skills) - 1
        conditioned = goal is not None and conditioning.enabled and last
        target = goal
        tic = time.perf_counter()
        if reobserve:
            tracked = _own_gaussians(skill, state, segment)
            deviation = _deviation(tracked.means, current, segment)
            if replan_threshold is not None and position > 0 and deviation > replan_threshold:
                remaining = sum(s.n_steps for s in current.segments[position - offset:])
                current = task.suffix(position).plan(state, goal, remaining, restrict_final, condition_on_goal=False)
                offset, replanned = position, True
                replans.append(current)
                segment = _segment(current, offset, position)
                tracked = _own_gaussians(skill, state, segment)
            if conditioned:
                target = carried_goal(goal, plan.means[-1], tracked.means[-1])
                tracked = condition_on_goal_gaussians(tracked, segment.original, target, conditioning)
            start = state.robot
        else:
            tracked = current.gaussians.rows(slice(segment.start, segment.stop))
            if conditioned:
                tracked = condition_on_goal_gaussians(tracked, current.path[segment.start:segment.stop], goal,
                                                      conditioning)
            start = believed
        step_timings["gaussians"] = time.perf_counter() - tic

        tic = time.perf_counter()
        solution = lqt.track(start=start, dt=skill.dt, options=tracking, **tracked.tracking_targets_from(start))
        step_timings["lqt"] = time.perf_counter() - tic
        reference = Reference(states=solution.states, velocities=solution.velocities, dt=skill.dt, skill=skill.name,
                              position=position)
        if getattr(env, "speed_limits", None) is None:    # an environment with limits time-scales the reference
            plausibility.check_speeds(reference.states, skill.dt, f"skill {position} '{skill.name}': reference",
                                      stacklevel=2)
        tic = time.perf_counter()
        cycles: tuple[ReplanCycle, ...] = ()
        if replan is None:
            result = env.track(reference)
            reached = _reached(env, result, reference.states.shape[0], skill.name)
            followed = reference
        else:
            # the last skill's goal moves with its final component when an object moves
            final = int(segment.original[-1]) if target is not None and last else None
            loop = _ClosedLoop(task, env, position, skill, state, target, restrict_final, tracking, replan, suffixes,
                               conditioning, final)
            followed, result, tracked, cycles, replanned_plan = loop.run(
                reference, segment, tracked, _later_steps(current, offset, position))
            reached = result.states
            if replanned_plan is not None:
                current, offset = replanned_plan, position
        step_timings["track"] = time.perf_counter() - tic
        believed = followed.states[-1]
        steps.append(SkillExecution(
            position=position, skill=skill.name, state=state, segment=segment, means=tracked.means,
            covariances=tracked.covariances, deviation=deviation, replanned=replanned, reference=followed,
            tracking=solution, result=result,
            position_error=np.linalg.norm(reached[:, :3] - followed.states[:, :3], axis=1),
            orientation_error=manifold.orientation_angle(reached[:, :7], followed.states[:, :7]),
            timings=step_timings, cycles=cycles, velocity_means=tracked.velocity_means,
            joint_covariances=tracked.joint_covariances))
    final_state = env.observe()
    timings["total"] = time.perf_counter() - clock
    return ExecutionResult(plan=plan, steps=tuple(steps), replans=tuple(replans), final_state=final_state,
                           timings=timings)


def _reached(env: Environment, result: TrackResult, n_samples: int, skill: str) -> np.ndarray:
    """The states an environment reports, checked: ``(n_samples, 8)``."""
    reached = validation.robot_states(result.states, f"{type(env).__name__}.track(...).states", ndim=2)
    if reached.shape[0] != n_samples:
        raise InvalidInput(f"{type(env).__name__}.track: reported {reached.shape[0]} robot states for a reference "
                           f"of {n_samples} samples (skill '{skill}')")
    return reached


def _later_steps(plan: Plan, offset: int, position: int) -> int:
    """Steps the plan in force gives the skills after ``position``."""
    return sum(s.n_steps for s in plan.segments[position - offset + 1:])


def carried_goal(goal: np.ndarray, predicted: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The goal ``(8,)`` moved with the last component: ``f_O(f_P⁻¹(goal))`` for the planned ``predicted`` and the
    re-observed ``observed`` means ``(8,)`` of the last skill's final component (poses, docs/theory.md §4).

    A goal is given for the scene that was planned; when re-observation finds the objects of the last skill
    elsewhere (the plate was moved), the goal keeps its pose relative to that component, so that the skill
    adapts as Alg. 2 intends instead of returning to where the object was. Unchanged if nothing moved."""
    local = frame_ops.to_local(predicted[:7], goal)
    return frame_ops.to_world(observed[:7], local)


def replan_cycle(suffix: Task, frames: State, robot: np.ndarray, goal: np.ndarray | None, horizon: int,
                 current: tuple[int, int], reference: Reference, sample: int, restrict_final: bool = True,
                 tracking: TrackingOptions = TrackingOptions(), condition_on_goal: bool | GoalConditioning = True
                 ) -> tuple[Plan, TrackedGaussians, lqt.LQTResult]:
    """One replanning cycle inside the first skill of ``suffix`` (what closed-loop execution does at every
    re-observation; ``bench/realtime.py`` times it).

    1. s* of the remaining ``horizon`` steps from inside component ``current`` (:meth:`Task.replan`), with the
       frames of ``frames`` and the observed robot state ``robot`` as ξ_1.
    2. The skill's own Gaussians of the rest of its segment at those frames (Alg. 2 line 5; cached, only
       components with a factor in a frame that moved are recomputed; for a velocity skill its bundle
       Gaussians, :func:`skillseq.planning.plan.tracked_gaussians`).
    3. The LQT from ``reference``'s sample ``sample`` with its velocity, warm-started with the old
       reference's remainder (resampled to the new length): the new reference continues the old one without a
       jump in position or velocity. (Starting from the measured robot state instead would drop the
       controller's tracking lag at every cycle, and the lags add up: the robot falls behind the plan.)

    With a goal and ``condition_on_goal``, the last skill's Gaussians end at the goal (as in :func:`execute`).

    Returns:
        the plan, the Gaussians tracked (``n`` steps) and the LQT solution.
    """
    conditioning = goal_conditioning(condition_on_goal)
    plan = suffix.replan(frames, robot, goal, horizon, current, restrict_final, conditioning)
    rest = plan.segments[0]
    skill = suffix.skills[0]
    tracked = tracked_gaussians(skill.model, frames.frame_poses(skill.frames), rest.original)
    if goal is not None and conditioning.enabled and len(suffix.skills) == 1:
        tracked = condition_on_goal_gaussians(tracked, rest.original, goal, conditioning)
    warm = reference.states[sample:]
    warm = warm[np.minimum(np.arange(rest.n_steps), len(warm) - 1)]
    solution = lqt.track(start=reference.states[sample], start_velocity=reference.velocities[sample], dt=reference.dt,
                         options=tracking, warm_start=warm, **tracked.tracking_targets)
    return plan, tracked, solution


class _ClosedLoop:
    """One skill executed in closed loop (see the module docstring and :class:`ReplanOptions`)."""

    def __init__(self, task: Task, env: Environment, position: int, skill: Skill, state: State,
                 goal: np.ndarray | None, restrict_final: bool, tracking: TrackingOptions, options: ReplanOptions,
                 suffixes: dict[int, Task], conditioning: GoalConditioning,
                 final: int | None = None) -> None:
        self.task, self.env, self.position, self.skill = task, env, position, skill
        self.conditioning = conditioning
        self.final = final                          # the component the goal is carried with (last skill only)
        self.anchor: tuple[np.ndarray, np.ndarray] | None = None   # goal and means before the latest move
        self.goal, self.restrict_final, self.tracking, self.options = goal, restrict_final, tracking, options
        if position not in suffixes:
            suffixes[position] = task.suffix(position)
        self.suffix = suffixes[position]
        self.skill_start = state.robot              # the robot frame "r" of the skill stays its start
        self.frames = dict(state.objects)           # object frames in use
        self.frozen: set[str] = set()
        self.widest: float | None = None            # the widest measured gripper opening in the skill so far
        self.last = state                           # the previous observation
        self.sums: dict[str, tuple[np.ndarray, int]] = {}   # positions observed since a frame last moved

    def run(self, reference: Reference, segment: SkillSegment, tracked: TrackedGaussians,
            later: int) -> tuple[Reference, TrackResult, TrackedGaussians, tuple[ReplanCycle, ...], Plan | None]:
        """Track ``reference`` chunk by chunk, replanning at every re-observation; returns the followed
        reference, the reached states, the Gaussians tracked, the cycles and the last plan made (or None)."""
        period = self.options.period(reference.dt)
        planned = segment.original                  # components of the samples still to come
        history: list[int] = []                     # components of the samples followed
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        followed_gaussians: list[TrackedGaussians] = []
        infos, cycles, plan = [], [], None
        while True:
            n_samples = reference.states.shape[0]
            until = None if n_samples <= period else period
            result = self.env.track(reference) if until is None else self.env.track(reference, until=until)
            count = n_samples if until is None else until
            reached = _reached(self.env, result, count, self.skill.name)
            parts.append((reference.states[:count], reference.velocities[:count], reached))
            followed_gaussians.append(tracked.rows(slice(None, count)))
            infos.append(result.info)
            history.extend(int(k) for k in planned[:count])
            if until is None:
                break
            self._freeze_near(reached)
            observed = self.env.observe()
            tic = time.perf_counter()
            before = State(robot=self.skill_start, objects=dict(self.frames))
            moved = self._follow(observed)
            frames = State(robot=self.skill_start, objects=self.frames)
            self._carry_goal(before, frames, bool(moved))
            component = int(planned[count])
            elapsed = 0
            while elapsed < len(history) and history[-1 - elapsed] == component:
                elapsed += 1
            horizon = (n_samples - count) + later
            plan, tracked, solution = replan_cycle(
                self.suffix, frames, observed.robot, self.goal, horizon, (component, elapsed), reference, count,
                self.restrict_final, self.tracking, self.conditioning)
            rest = plan.segments[0]
            new = Reference(states=solution.states, velocities=solution.velocities, dt=reference.dt,
                            skill=reference.skill, position=reference.position)
            cycles.append(ReplanCycle(sample=len(history), latency=time.perf_counter() - tic, moved=moved,
                                      horizon=horizon,
                                      jump=float(np.linalg.norm(new.states[0, :3] - reference.states[count, :3]))))
            reference, planned, later = new, rest.original, horizon - rest.n_steps
        states, velocities, reached = (np.concatenate(column) for column in zip(*parts))
        followed = Reference(states=states, velocities=velocities, dt=reference.dt, skill=reference.skill,
                             position=reference.position)
        info = dict(infos[-1])
        info["chunks"] = infos
        return (followed, TrackResult(states=reached, info=info), TrackedGaussians.concatenate(followed_gaussians),
                tuple(cycles), plan)

    def _carry_goal(self, before: State, after: State, moved: bool) -> None:
        """In the task's last skill, move the goal with its final component (:func:`carried_goal`, as between
        skills): from the frames just ``before`` the latest move to the frames in use ``after`` it. Both are
        averages of observations, so the goal follows the object's displacement as its estimate improves;
        without a move the goal stays (averaging refines the frames, perception noise does not shift where
        the skill ends)."""
        if self.final is None:
            return
        if moved:
            self.anchor = (self.goal, model_gaussians(self.skill.model, before.frame_poses(self.skill.frames))[0])
        if self.anchor is None:
            return
        goal, means = self.anchor
        now, _ = model_gaussians(self.skill.model, after.frame_poses(self.skill.frames))
        self.goal = carried_goal(goal, means[self.final], now[self.final])

    def _freeze_near(self, reached: np.ndarray) -> None:
        """Objects the tool is near at the skill's start or while the gripper closes may be in the hand: their
        frames stop following observations. ``reached`` ``(n, 8)``: the states of the chunk just tracked."""
        first = self.widest is None
        openings = np.maximum.accumulate(np.r_[reached[0, 7] if first else self.widest, reached[:, 7]])[1:]
        closing = reached[:, 7] < openings - self.options.closing
        self.widest = float(openings[-1])
        for name, pose in self.frames.items():
            near = np.linalg.norm(reached[:, :3] - pose[:3], axis=1) < self.options.near
            if np.any(near & closing) or (first and near[0]):
                self.frozen.add(name)

    def _follow(self, observed: State) -> tuple[str, ...]:
        """Update the object frames from an observation; returns the names of those that moved.

        An object moved when its observed position is farther than ``threshold`` from the mean of its
        observations since it last moved, or its orientation farther than ``turn``: its frame jumps to the
        observation. Otherwise the frame becomes that mean — positions averaged, sign-aligned quaternions
        summed and normalized (the chordal mean) — so that perception noise averages out instead of moving
        the plan. An object that moved
        mostly with the tool since the previous observation is carried: its frame is frozen for the skill.
        """
        moved = []
        for name, pose in observed.objects.items():
            if name not in self.frames or name in self.frozen:
                continue
            pose = np.array(pose, dtype=float)
            total, count = self.sums.get(name, (self.frames[name].copy(), 1))
            if np.dot(pose[3:7], total[3:7]) < 0:       # q and −q: add the one on the mean's side
                pose[3:7] = -pose[3:7]
            mean = np.r_[total[:3] / count, quaternion.normalize(total[3:7])]
            if (np.linalg.norm(pose[:3] - mean[:3]) <= self.options.threshold
                    and manifold.orientation_angle(pose, mean) <= self.options.turn):
                total, count = total + pose, count + 1
                self.frames[name] = np.r_[total[:3] / count, quaternion.normalize(total[3:7])]
                self.sums[name] = (total, count)
                continue
            last = self.last.objects.get(name, pose)
            step = np.linalg.norm(pose[:3] - last[:3])
            relative = np.linalg.norm(frame_ops.to_local(observed.robot[:7], pose)[:3]
                                      - frame_ops.to_local(self.last.robot[:7], last)[:3])
            if step > self.options.threshold and relative < 0.5 * step:
                self.frozen.add(name)
            else:
                self.frames[name] = pose
                self.sums[name] = (pose.copy(), 1)
                moved.append(name)
        self.last = observed
        return tuple(moved)


def _own_gaussians(skill: Skill, state: State, segment: SkillSegment) -> TrackedGaussians:
    """Alg. 2 line 5: the segment's components, in the skill's own model, at the frames observed in ``state``."""
    return tracked_gaussians(skill.model, state.frame_poses(skill.frames), segment.original)


def _deviation(means: np.ndarray, plan: Plan, segment: SkillSegment) -> float:
    """Largest distance (m) between the re-evaluated component means and the plan's prediction of them."""
    predicted = plan.means[segment.start:segment.stop]
    return float(np.max(np.linalg.norm(means[:, :3] - predicted[:, :3], axis=1)))


def _segment(plan: Plan, offset: int, position: int) -> SkillSegment:
    """The segment of skill ``position`` in a plan of the skills ``offset..N−1``, labelled with its position in
    the whole task (its component indices and time range stay those of that plan)."""
    segment = plan.segments[position - offset]
    if offset == 0:
        return segment
    return SkillSegment(position=position, skill=segment.skill, components=segment.components,
                        original=segment.original, start=segment.start, stop=segment.stop)
