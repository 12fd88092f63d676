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

This module only uses the library's lower layers; simulators (``skillseq.sim``) and real robots
implement :class:`Environment`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from skillseq import validation
from skillseq.errors import InfeasibleHorizon, InvalidInput
from skillseq.geometry import manifold
from skillseq.planning import lqt
from skillseq.planning.lqt import TrackingOptions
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
    """A robot (or simulator) that Alg. 2 drives: it can be observed and can track references."""

    def observe(self) -> State:
        """The current system state: robot state and the world poses of the objects."""
        ...

    def track(self, reference: Reference) -> TrackResult:
        """Track ``reference`` until its end and report the robot states reached."""
        ...


@dataclass(frozen=True, eq=False)
class SkillExecution:
    """One skill of an executed task.

    Attributes:
        position, skill: the skill's index in the task and its name.
        state: the system state the skill was computed from (observed, or the plan's start for
            ``reobserve=False``).
        segment: the part of s* executed (composed and original component indices, time range).
        means, covariances: ``(n, 8)``, ``(n, 7, 7)`` the Gaussians tracked, one per step.
        deviation: metres, max over the segment's steps of the distance between the component means the plan
            predicted and those recomputed from the observation (None without re-observation).
        replanned: whether the remaining skills were planned again before this one.
        reference: what was sent to the environment; tracking: the LQT solution it came from.
        result: what the environment reported.
        position_error, orientation_error: ``(n,)`` metres and radians between reference and reached states.
        timings: seconds spent in ``observe``, ``replan``, ``gaussians``, ``lqt`` and ``track``.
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
            tracking: TrackingOptions = TrackingOptions()) -> ExecutionResult:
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
    Returns:
        :class:`ExecutionResult`.
    Raises:
        InvalidInput: bad options, or an environment that reports the wrong number of states.
        InfeasibleHorizon, UnknownFrame: from planning (see :meth:`Task.plan`).
    """
    if replan_threshold is not None and (not reobserve or not replan_threshold > 0):
        raise InvalidInput(f"replan_threshold: needs reobserve=True and a positive distance in metres, got "
                           f"{replan_threshold!r} with reobserve={reobserve}")
    clock = time.perf_counter()
    state = env.observe()
    observed_at = time.perf_counter()
    plan = task.plan(state, goal, horizon, restrict_final)
    if len(plan.segments) < len(task.skills):
        raise InfeasibleHorizon(f"execute: the plan ends inside skill '{plan.segments[-1].skill}' (position "
                                f"{len(plan.segments) - 1} of {len(task.skills)}) because restrict_final=False let s* "
                                f"end in a component that is not final; plan with restrict_final=True")
    timings = {"observe": observed_at - clock, "plan": time.perf_counter() - observed_at}

    current, offset = plan, 0                 # the plan in force covers skills offset..N−1
    replans, steps = [], []
    believed = state.robot                    # where the robot should be: the end of the last reference
    for position, skill in enumerate(task.skills):
        step_timings = {}
        tic = time.perf_counter()
        if reobserve and position > 0:
            state = env.observe()
        step_timings["observe"] = time.perf_counter() - tic
        segment = _segment(current, offset, position)
        replanned, deviation = False, None
        tic = time.perf_counter()
        if reobserve:
            means, covariances = _own_gaussians(skill, state, segment)
            deviation = _deviation(means, current, segment)
            if replan_threshold is not None and position > 0 and deviation > replan_threshold:
                remaining = sum(s.n_steps for s in current.segments[position - offset:])
                current = task.suffix(position).plan(state, goal, remaining, restrict_final)
                offset, replanned = position, True
                replans.append(current)
                segment = _segment(current, offset, position)
                means, covariances = _own_gaussians(skill, state, segment)
            start = state.robot
        else:
            means = current.means[segment.start:segment.stop]
            covariances = current.covariances[segment.start:segment.stop]
            start = believed
        step_timings["gaussians"] = time.perf_counter() - tic

        tic = time.perf_counter()
        solution = lqt.track(means, covariances, start, dt=skill.dt, options=tracking)
        step_timings["lqt"] = time.perf_counter() - tic
        reference = Reference(states=solution.states, velocities=solution.velocities, dt=skill.dt, skill=skill.name,
                              position=position)
        tic = time.perf_counter()
        result = env.track(reference)
        step_timings["track"] = time.perf_counter() - tic
        reached = validation.robot_states(result.states, f"{type(env).__name__}.track(...).states", ndim=2)
        if reached.shape != reference.states.shape:
            raise InvalidInput(f"{type(env).__name__}.track: reported {reached.shape[0]} robot states for a reference "
                               f"of {reference.states.shape[0]} samples (skill '{skill.name}')")
        believed = reference.states[-1]
        steps.append(SkillExecution(
            position=position, skill=skill.name, state=state, segment=segment, means=means, covariances=covariances,
            deviation=deviation, replanned=replanned, reference=reference, tracking=solution, result=result,
            position_error=np.linalg.norm(reached[:, :3] - reference.states[:, :3], axis=1),
            orientation_error=manifold.orientation_angle(reached[:, :7], reference.states[:, :7]),
            timings=step_timings))
    final_state = env.observe()
    timings["total"] = time.perf_counter() - clock
    return ExecutionResult(plan=plan, steps=tuple(steps), replans=tuple(replans), final_state=final_state,
                           timings=timings)


def _own_gaussians(skill: Skill, state: State, segment: SkillSegment) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 2 line 5: the segment's components, in the skill's own model, at the frames observed in ``state``."""
    means, covariances = skill.global_gaussians(state)
    return means[segment.original], covariances[segment.original]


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
