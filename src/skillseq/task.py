"""A task: a sequence of skills cascaded into one TP-HSMM (Alg. 1) and planned over (paper §V-B).

    task = Task.compose([grasp, place])                 # K = K₁ + n_F·K₂ components
    plan = task.plan(State(robot, {"cap": c, "plate": p}), goal=goal_robot_state)
    plan.segments                                       # one contiguous segment of s* per skill
    task.save("pick_place.task"); Task.load("pick_place.task")

Composition (docs/theory.md §11): the first skill's model is extended by one copy of the next skill per
final component so far, joined by eq. (4) and with its frames moved to the task's initial state by
eq. (5) (:mod:`skillseq.planning.cascade`). The result is an ordinary :class:`TPHSMM` whose frames are
entity poses at the start of the task.

Planning (docs/theory.md §14 step 2): frames from the observed state → global Gaussians of the composed model
(eq. (1)) → modified Viterbi with the first and last observation only (eq. (3)) over the horizon
T = Σ_n T̄_{a_n} (the paper's "accumulative average length"); s* is split by the provenance of its
components into one contiguous segment per skill, each mapped back to the skill's own component indices
(what execution, Alg. 2, tracks after re-observing).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from skillseq import archive, validation
from skillseq.errors import InfeasibleHorizon, InvalidInput, InvalidModelFile
from skillseq.models.conditions import ConditionModels
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.cascade import CascadeOptions, Junction, as_first_skill, cascade, check_provenance
from skillseq.planning.diagnosis import infeasibility_message
from skillseq.planning.plan import GoalConditioning, PlannedGaussians, plan_components
from skillseq.planning.viterbi import Segment
from skillseq.skill import Skill
from skillseq.state import State, as_state

FILE_KIND = "task"
FILE_VERSION = 3
"""Version 3: the composed model of velocity skills holds their velocity arrays; version 2: its skills are skill
records of version 2 (docs/file-formats.md). Older files are read as they are (a version-2 task of velocity
skills has a position-only composed model)."""
JUNCTION_ARRAYS = ("final", "initial", "costs", "log_weights")
"""The arrays of a :class:`Junction` in a task file (``junctions/<n>/<name>``)."""


@dataclass(frozen=True, eq=False)
class SkillSegment:
    """The part of s* that belongs to one skill of the task.

    Attributes:
        position: index of the skill in the task sequence.
        skill: its name.
        components: ``(n,)`` composed-model component at each of the segment's steps.
        original: ``(n,)`` the same components as indices of the skill's own model (provenance).
        start, stop: time steps ``start .. stop − 1`` of s*.
    """

    position: int
    skill: str
    components: np.ndarray
    original: np.ndarray
    start: int
    stop: int

    @property
    def n_steps(self) -> int:
        """Number of time steps ``stop − start``."""
        return self.stop - self.start


@dataclass(frozen=True, eq=False)
class Plan(PlannedGaussians):
    """A planned state sequence s* over a composed model (docs/theory.md §14 step 2).

    Attributes:
        path: ``(T,)`` s*, composed-model component at every step.
        segments: one :class:`SkillSegment` per skill, in task order, covering ``0..T`` (with
            ``restrict_final=False`` the path may end inside an earlier skill; then later skills have none).
        component_segments: s* run-length encoded per component ``(component, start, stop)``.
        log_likelihood: log-probability of s* with the first and last observation (eq. (3)).
        means, covariances: ``(T, 8)``, ``(T, 7, 7)`` the composed model's global Gaussians along s* at the
            planning state — the plan's prediction of every skill before any re-observation.
        state: the system state planned from; goal: the desired final robot state ``(8,)`` or None.
        velocity_means, joint_covariances: for a task of velocity skills, ``(T, 7)`` velocity targets and
            ``(T, 14, 14)`` joint covariances of the bundle Gaussians along s* (docs/theory.md §6.7); None otherwise.
    """

    path: np.ndarray
    segments: tuple[SkillSegment, ...]
    component_segments: list[Segment]
    log_likelihood: float
    means: np.ndarray
    covariances: np.ndarray
    state: State
    goal: np.ndarray | None
    velocity_means: np.ndarray | None = None
    joint_covariances: np.ndarray | None = None

    @property
    def horizon(self) -> int:
        """Number of time steps T."""
        return len(self.path)

    def __repr__(self) -> str:
        parts = ", ".join(f"{segment.skill} {segment.start}–{segment.stop}" for segment in self.segments)
        return (f"Plan({self.horizon} steps: {parts or 'no segments'}; log_likelihood={self.log_likelihood:.2f}, "
                f"goal {'given' if self.goal is not None else 'none'})")


@dataclass(frozen=True, eq=False)
class Task(archive.Archived):
    """A skill sequence and its composed model (see the module docstring).

    Attributes:
        skills: the skills in task order (their own models are what execution re-evaluates).
        model: the composed TP-HSMM Θ̂ (a single skill's model for a one-skill task).
        conditions: Γ̂ of the composed model (preconditions of the first skill, final conditions and
            effects of the last, re-expressed in the task's initial frames).
        junctions: eq. (4) at each of the ``len(skills) − 1`` cascade steps.
        options: how the skills were joined.

    ``save(path)`` and ``Task.load(path)`` write and read task files (:class:`skillseq.archive.Archived` over
    :meth:`to_record` and :meth:`from_record`).
    """

    FILE_KIND = FILE_KIND
    FILE_VERSION = FILE_VERSION

    skills: tuple[Skill, ...]
    model: TPHSMM
    conditions: ConditionModels
    junctions: tuple[Junction, ...]
    options: CascadeOptions

    @classmethod
    def compose(cls, skills: Sequence[Skill], options: CascadeOptions = CascadeOptions()) -> Task:
        """Cascade the skills' models left to right (Alg. 1): ``Θ̂ ← a_1; Θ̂ ← cascade(Θ̂, a_n)``.

        Args:
            skills: at least one :class:`Skill` with condition models (as learned by :meth:`Skill.learn`), all
                with the same ``dt``. A skill may appear several times.
            options: how consecutive skills are joined (:class:`skillseq.planning.cascade.CascadeOptions`:
                the temperature and transition weighting of eq. (4), the KL between condition GMMs, pruning
                and anchor frames of eq. (5)).
        Returns:
            The task; ``task.model`` has ``K_1 + n_F,1·K_2 + …`` components and is an ordinary TPHSMM.
        Raises:
            InvalidInput: no skills, a skill without condition models, different ``dt``, options that are
                not a CascadeOptions.
            UnknownFrame: a frame of a later skill cannot be expressed in the task's initial frames.
        """
        if not isinstance(options, CascadeOptions):
            raise InvalidInput(f"Task.compose: options must be a skillseq.planning.cascade.CascadeOptions, got "
                               f"{type(options).__name__}")
        if not isinstance(skills, (list, tuple)):
            raise InvalidInput(f"Task.compose: skills must be a list of skillseq.Skill, got {type(skills).__name__}")
        skills = tuple(skills)
        _check_skills(skills)
        first = skills[0]
        first.conditions.check(first.model.initial_components, first.model.final_components,
                               f"Task.compose: condition models of '{first.name}'")
        model = as_first_skill(first.model, first.name)
        conditions, junctions = first.conditions, []
        for position, skill in enumerate(skills[1:], start=1):
            result = cascade(model, conditions, skill.model, skill.conditions, position, skill.name, options)
            model, conditions = result.model, result.conditions
            junctions.append(result.junction)
        return cls(skills=skills, model=model, conditions=conditions, junctions=tuple(junctions), options=options)

    @property
    def names(self) -> tuple[str, ...]:
        """The skills' names in task order."""
        return tuple(skill.name for skill in self.skills)

    @property
    def dt(self) -> float:
        """Sampling period of the skills (seconds)."""
        return self.skills[0].dt

    def __repr__(self) -> str:
        model = self.model
        return (f"Task({' · '.join(self.names)}: K={model.n_components}, frames={list(model.frames)}, "
                f"{model.n_edges} edges, mean length {model.mean_length} steps = {model.mean_length * self.dt:.2f} s)")

    def suffix(self, position: int) -> Task:
        """The task made of skills ``position..N−1`` with the same options (for replanning mid-task)."""
        position = validation.integer(position, "position", 0, len(self.skills) - 1)
        return Task.compose(self.skills[position:], self.options)

    def plan(self, state: State, goal: np.ndarray | None = None, horizon: int | None = None,
             restrict_final: bool = True, condition_on_goal: bool | GoalConditioning = True) -> Plan:
        """Most likely state sequence s* of the composed model from ``state`` to ``goal`` (docs/theory.md §14 step 2).

        Args:
            state: the observed initial system state; it must hold every entity of ``model.frames``.
            goal: desired final robot state ``(8,)`` ξ_T; None plans with ξ_1 only.
            horizon: T (default: ``model.mean_length``, the sum of the skills' mean lengths).
            restrict_final: end s* in a final component of the last skill (docs/theory.md §9).
            condition_on_goal: with a goal, end the planned Gaussians at it (see :meth:`Skill.plan`).
        Returns:
            :class:`Plan` with s* split into one segment per skill.
        Raises:
            UnknownFrame: the state lacks an entity the composed model uses.
            InfeasibleHorizon: no path of T steps reaches a final component; the message says whether
                eq. (4) left no way into a later skill or the horizon does not fit the durations.
        """
        state = as_state(state)
        horizon = self.model.mean_length if horizon is None else validation.horizon(horizon)
        return self._planned(state, state.robot, goal, horizon, restrict_final, None, condition_on_goal)

    def replan(self, frames: State, robot: np.ndarray, goal: np.ndarray | None, horizon: int,
               current: tuple[int, int], restrict_final: bool = True,
               condition_on_goal: bool | GoalConditioning = True) -> Plan:
        """s* from inside the first skill: the robot has spent ``current[1]`` steps in its component
        ``current[0]`` (docs/realtime.md). The frames are the entities of ``frames`` (the robot frame
        ``"r"`` of ``frames.robot``, the skill's start), ``robot`` the observed state ξ_1 now.

        Returns:
            :class:`Plan` over the ``horizon`` remaining steps, ``state`` = ``frames.with_robot(robot)``.
        """
        return self._planned(frames, robot, goal, horizon, restrict_final, current, condition_on_goal)

    def _planned(self, frames: State, robot: np.ndarray, goal: np.ndarray | None, horizon: int, restrict_final: bool,
                 current: tuple[int, int] | None, condition_on_goal: bool | GoalConditioning) -> Plan:
        """The plan of :meth:`plan` and :meth:`replan`: frames from ``frames``, ξ_1 = ``robot``."""
        try:
            result = plan_components(self.model, frames.frame_poses(self.model.frames), robot, goal, horizon,
                                     restrict_final, current=current, condition_on_goal=condition_on_goal)
        except InfeasibleHorizon as exc:
            raise InfeasibleHorizon(infeasibility_message(self.model, self.junctions, self.names, self.options, horizon,
                                                          str(exc))) from None
        return Plan(path=result.path, segments=self._split(result.path), component_segments=result.segments,
                    log_likelihood=result.log_likelihood, means=result.means, covariances=result.covariances,
                    state=frames if current is None else frames.with_robot(robot),
                    goal=None if goal is None else np.array(goal, dtype=float),
                    velocity_means=result.velocity_means, joint_covariances=result.joint_covariances)

    def _split(self, path: np.ndarray) -> tuple[SkillSegment, ...]:
        """Cut s* where the provenance position changes; skills must own contiguous pieces, in task order
        (all of them unless the path was allowed to end early, ``restrict_final=False``)."""
        positions = np.array([self.model.provenance[k].position for k in path])
        cuts = np.flatnonzero(np.diff(positions)) + 1
        starts, stops = np.r_[0, cuts], np.r_[cuts, len(path)]
        if not np.array_equal(positions[starts], np.arange(len(starts))):
            raise InvalidInput(f"task '{'·'.join(self.names)}': s* visits the skill positions "
                               f"{positions[starts].tolist()}, not 0, 1, … once each in order; the composed "
                               f"model's transitions do not follow the skill sequence")
        original = np.array([self.model.provenance[k].component for k in path])
        return tuple(SkillSegment(position=h, skill=self.skills[h].name, components=path[start:stop].copy(),
                                  original=original[start:stop], start=int(start), stop=int(stop))
                     for h, (start, stop) in enumerate(zip(starts, stops)))

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The task file's header and arrays (docs/file-formats.md): the composed model and its conditions
        under the same names and layout as a skill file (``model/…``, ``conditions/…``, with the name
        ``a·b·…`` and no info), each skill's record under ``skills/<n>/…``, eq. (4) under ``junctions/<n>/…``."""
        composed = Skill(name="·".join(self.names), model=self.model, dt=self.dt, conditions=self.conditions)
        header, arrays = composed.to_record()
        del header["info"]
        header["options"], header["skills"] = self.options.to_record(), []
        for n, skill in enumerate(self.skills):
            record, skill_arrays = skill.to_record(f"skills/{n}/")
            header["skills"].append(record)
            arrays.update(skill_arrays)
        for n, junction in enumerate(self.junctions):
            arrays.update({f"junctions/{n}/{name}": getattr(junction, name) for name in JUNCTION_ARRAYS})
        return header, arrays

    @classmethod
    def from_record(cls, header: Mapping, arrays: Mapping[str, np.ndarray], where: str) -> Task:
        """Rebuild and check a task written by :meth:`to_record`; raises :class:`InvalidModelFile` naming
        ``where`` and what is missing or inconsistent."""
        try:
            header = validation.mapping(header, f"{where}: task record")
            missing = [name for name in ("name", "dt", "options", "skills", "model") if name not in header]
            if missing:
                raise InvalidInput(f"{where}: task file lacks the field {missing[0]!r}")
            records = header["skills"]
            if not isinstance(records, list) or not records:
                raise InvalidInput(f"{where}: task field 'skills' must be a non-empty list of skill records")
            skills = tuple(Skill.from_record(record, arrays, f"{where}: skill {n}", f"skills/{n}/")
                           for n, record in enumerate(records))
            composed = Skill.from_record({**header, "info": {}}, arrays, where)
            if any(abs(skill.dt - composed.dt) > 1e-12 for skill in skills):
                raise InvalidInput(f"{where}: the skills' dt {[skill.dt for skill in skills]} differ from the task's "
                                   f"dt = {composed.dt}")
            junctions = tuple(_junction_from_arrays(arrays, n, skills, composed.model, where)
                              for n in range(len(skills) - 1))
            options = CascadeOptions.from_record(header["options"], f"{where}: options")
            missing = [n for n, skill in enumerate(skills) if skill.conditions is None]
            if composed.conditions is None or missing:
                raise InvalidModelFile(f"{where}: task file lacks the condition models of "
                                       f"{'the composed model' if composed.conditions is None else f'skill {missing[0]}'}")
            check_provenance(composed.model, [(skill.name, skill.model.n_components) for skill in skills], where)
            for n in range(len(skills)):
                _check_velocities(skills, n, where)
            version = header.get("version", FILE_VERSION)
            velocities = skills[0].model.has_velocities
            if composed.model.has_velocities != velocities and (composed.model.has_velocities or version >= 3):
                raise InvalidInput(f"{where}: the composed model {'has' if composed.model.has_velocities else 'lacks'} "
                                   f"velocity features but its skills {'do' if velocities else 'do not'} "
                                   f"(model.velocities)")
        except InvalidInput as exc:
            raise InvalidModelFile(str(exc)) from None
        return cls(skills=skills, model=composed.model, conditions=composed.conditions, junctions=junctions,
                   options=options)



def _check_skills(skills: tuple[Skill, ...]) -> None:
    if not skills:
        raise InvalidInput("Task.compose: the skill sequence is empty")
    for n, skill in enumerate(skills):
        if not isinstance(skill, Skill):
            raise InvalidInput(f"Task.compose: item {n} is a {type(skill).__name__}, not a skillseq.Skill")
        if skill.conditions is None:
            raise InvalidInput(f"Task.compose: skill {n} ('{skill.name}') has no condition models; learn it with "
                               f"Skill.learn (or load a skill file that holds them)")
        if abs(skill.dt - skills[0].dt) > 1e-12:
            raise InvalidInput(f"Task.compose: skill {n} ('{skill.name}') has dt = {skill.dt}, skill 0 "
                               f"('{skills[0].name}') dt = {skills[0].dt}; horizons would mix time scales")
        _check_velocities(skills, n, "Task.compose")


def _check_velocities(skills: tuple[Skill, ...], n: int, where: str) -> None:
    """A task's skills all have velocity features or none has (docs/theory.md §6.7: a position-only skill has
    no velocity information to give a composed velocity model)."""
    if skills[n].model.has_velocities != skills[0].model.has_velocities:
        with_velocities = [m for m, skill in enumerate(skills) if skill.model.has_velocities]
        raise InvalidInput(f"{where}: skills {with_velocities} of {[skill.name for skill in skills]} were learned "
                           f"with velocity features and the others without; a task needs one kind (learn them "
                           f"all with the same LearningOptions.velocities)")


def _junction_from_arrays(arrays: Mapping[str, np.ndarray], n: int, skills: tuple[Skill, ...], model: TPHSMM,
                          where: str) -> Junction:
    """Eq. (4) of cascade step n: final components (indices of the composed model, ascending), the next
    skill's initial components, finite costs and log-weights ≤ 0 (−inf where pruned), of one shape."""
    prefix = f"junctions/{n}/"
    missing = [prefix + name for name in JUNCTION_ARRAYS if prefix + name not in arrays]
    if missing:
        raise InvalidInput(f"{where}: task file lacks the arrays {missing}")
    final = validation.real_array(arrays[prefix + "final"], f"{where}: {prefix}final", (None,), kinds="iu")
    initial = validation.real_array(arrays[prefix + "initial"], f"{where}: {prefix}initial", (None,), kinds="iu")
    shape = (len(final), len(initial))
    costs = validation.real_array(arrays[prefix + "costs"], f"{where}: {prefix}costs", shape)
    log_weights = validation.real_array(arrays[prefix + "log_weights"], f"{where}: {prefix}log_weights", shape)
    if len(final) == 0 or np.any(np.diff(final) <= 0) or final[0] < 0 or final[-1] >= model.n_components:
        raise InvalidInput(f"{where}: {prefix}final must be ascending component indices in 0..{model.n_components - 1}")
    if not np.array_equal(initial, skills[n + 1].model.initial_components):
        raise InvalidInput(f"{where}: {prefix}initial {initial.tolist()} are not the initial components "
                           f"{skills[n + 1].model.initial_components.tolist()} of skill {n + 1}")
    if not np.all(np.isfinite(costs)):
        raise InvalidInput(f"{where}: {prefix}costs hold non-finite values")
    if np.any(np.isnan(log_weights)) or np.any(log_weights > 1e-9):
        raise InvalidInput(f"{where}: {prefix}log_weights must be log-probabilities (<= 0, -inf where pruned)")
    return Junction(final=final, initial=initial, costs=costs, log_weights=log_weights)
