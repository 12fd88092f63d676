"""A task: a sequence of skills cascaded into one TP-HSMM (Alg. 1) and planned over (paper §V-B).

    task = Task.compose([grasp, place])                 # K = K₁ + n_F·K₂ components
    plan = task.plan(State(robot, {"cap": c, "plate": p}), goal=goal_robot_state)
    plan.segments                                       # one contiguous segment of s* per skill
    task.save("pick_place.task"); Task.load("pick_place.task")

Composition (math.md §11): the first skill's model is extended by one copy of the next skill per
final component so far, joined by eq. (4) and with its frames moved to the task's initial state by
eq. (5) (:mod:`skillseq.planning.cascade`). The result is an ordinary :class:`TPHSMM` whose frames are
entity poses at the start of the task.

Planning (math.md §14 step 2): frames from the observed state → global Gaussians of the composed model
(eq. (1)) → modified Viterbi with the first and last observation only (eq. (3)) over the horizon
T = Σ_n T̄_{a_n} (the paper's "accumulative average length"); s* is split by the provenance of its
components into one contiguous segment per skill, each mapped back to the skill's own component indices
(what execution, Alg. 2, tracks after re-observing).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skillseq import archive
from skillseq.errors import InfeasibleHorizon, InvalidInput, InvalidModelFile
from skillseq.models.conditions import ConditionModels, conditions_from_record, conditions_to_record
from skillseq.models.tphsmm import TPHSMM, Provenance, model_from_record, model_to_record
from skillseq.planning.cascade import CascadeOptions, Junction, cascade
from skillseq.planning.plan import plan_components
from skillseq.planning.viterbi import Segment
from skillseq.skill import Skill
from skillseq.state import State

FILE_KIND = "task"
FILE_VERSION = 1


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
class Plan:
    """A planned state sequence s* over a composed model (math.md §14 step 2).

    Attributes:
        path: ``(T,)`` s*, composed-model component at every step.
        segments: one :class:`SkillSegment` per skill, in task order, covering ``0..T`` (with
            ``restrict_final=False`` the path may end inside an earlier skill; then later skills have none).
        component_segments: s* run-length encoded per component ``(component, start, stop)``.
        log_likelihood: log-probability of s* with the first and last observation (eq. (3)).
        means, covariances: ``(T, 8)``, ``(T, 7, 7)`` the composed model's global Gaussians along s* at the
            planning state — the plan's prediction of every skill before any re-observation.
        state: the system state planned from; goal: the desired final robot state ``(8,)`` or None.
    """

    path: np.ndarray
    segments: tuple[SkillSegment, ...]
    component_segments: list[Segment]
    log_likelihood: float
    means: np.ndarray
    covariances: np.ndarray
    state: State
    goal: np.ndarray | None

    @property
    def horizon(self) -> int:
        """Number of time steps T."""
        return len(self.path)


@dataclass(frozen=True, eq=False)
class Task:
    """A skill sequence and its composed model (see the module docstring).

    Attributes:
        skills: the skills in task order (their own models are what execution re-evaluates).
        model: the composed TP-HSMM Θ̂ (a single skill's model for a one-skill task).
        conditions: Γ̂ of the composed model (preconditions of the first skill, final conditions and
            effects of the last, re-expressed in the task's initial frames).
        junctions: eq. (4) at each of the ``len(skills) − 1`` cascade steps.
        options: how the skills were joined.
    """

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
        skills = tuple(skills)
        _check_skills(skills)
        first = skills[0]
        first.conditions.check(first.model.initial_components, first.model.final_components,
                               f"Task.compose: condition models of '{first.name}'")
        model = _relabelled(first.model, first.name)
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

    def suffix(self, position: int) -> Task:
        """The task made of skills ``position..N−1`` with the same options (for replanning mid-task)."""
        if not 0 <= position < len(self.skills):
            raise InvalidInput(f"position: must be in 0..{len(self.skills) - 1}, got {position}")
        return Task.compose(self.skills[position:], self.options)

    def plan(self, state: State, goal: np.ndarray | None = None, horizon: int | None = None,
             restrict_final: bool = True) -> Plan:
        """Most likely state sequence s* of the composed model from ``state`` to ``goal`` (math.md §14 step 2).

        Args:
            state: the observed initial system state; it must hold every entity of ``model.frames``.
            goal: desired final robot state ``(8,)`` ξ_T; None plans with ξ_1 only.
            horizon: T (default: ``model.mean_length``, the sum of the skills' mean lengths).
            restrict_final: end s* in a final component of the last skill (math.md §9).
        Returns:
            :class:`Plan` with s* split into one segment per skill.
        Raises:
            UnknownFrame: the state lacks an entity the composed model uses.
            InfeasibleHorizon: no path of T steps reaches a final component; the message says whether
                eq. (4) left no way into a later skill or the horizon does not fit the durations.
        """
        horizon = self.model.mean_length if horizon is None else horizon
        try:
            result = plan_components(self.model, state.frame_poses(self.model.frames), state.robot, goal, horizon,
                                     restrict_final)
        except InfeasibleHorizon as exc:
            raise InfeasibleHorizon(self._infeasibility(horizon, str(exc))) from None
        return Plan(path=result.path, segments=self._split(result.path), component_segments=result.segments,
                    log_likelihood=result.log_likelihood, means=result.means, covariances=result.covariances,
                    state=state, goal=None if goal is None else np.array(goal, dtype=float))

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

    def _infeasibility(self, horizon: int, viterbi_message: str) -> str:
        """Explain an infeasible plan: unreachable final components (eq. (4)) or a horizon that does not fit."""
        reachable = np.zeros(self.model.n_components, bool)
        frontier = list(self.model.initial_components)
        reachable[frontier] = True
        while frontier:
            successors = np.flatnonzero(self.model.trans[frontier].sum(axis=0) > 0)
            frontier = [k for k in successors if not reachable[k]]
            reachable[frontier] = True
        head = f"Task.plan ('{'·'.join(self.names)}', T={horizon}): "
        positions = np.array([p.position for p in self.model.provenance])
        blocked = [h for h in range(1, len(self.skills)) if not reachable[positions == h].any()]
        if reachable[self.model.final_components].any() or not blocked:
            return (head + f"{viterbi_message} The default horizon is the sum of the skills' mean lengths, "
                    f"{self.model.mean_length} steps.")
        blocked = blocked[0]
        junction = self.junctions[blocked - 1]
        largest = float(np.exp(junction.log_weights.max()))
        return (head + f"no final component of the last skill can be reached: no transition from skill "
                f"'{self.skills[blocked - 1].name}' into skill '{self.skills[blocked].name}' survives eq. (4) "
                f"(transition_weighting={self.options.transition_weighting!r}, prune_below={self.options.prune_below:g}; "
                f"largest weight {largest:.3g}, smallest KL cost {junction.costs.min():.4g} nats at "
                f"temperature {self.options.temperature:g}): none of its end states matches a precondition of the "
                f"next skill. Raise the temperature, lower prune_below, or use transition_weighting='paper'.")

    def save(self, path: str | Path) -> Path:
        """Write the task file (skillseq archive of kind ``"task"``, docs/file-formats.md; atomic, no pickle).

        The composed model and its conditions are stored under the same names and layout as in a skill file
        (``model/…``, ``conditions/…``); each skill under ``skills/<n>/…``; eq. (4) under ``junctions/<n>/…``.
        """
        header = {"name": "·".join(self.names), "dt": self.dt, "options": self.options.to_record(), "skills": []}
        header["model"], arrays = model_to_record(self.model)
        header["conditions"], condition_arrays = conditions_to_record(self.conditions)
        arrays.update(condition_arrays)
        for n, skill in enumerate(self.skills):
            record, skill_arrays = _skill_to_record(skill, f"skills/{n}/")
            header["skills"].append(record)
            arrays.update(skill_arrays)
        for n, junction in enumerate(self.junctions):
            arrays.update({f"junctions/{n}/{name}": getattr(junction, name)
                           for name in ("final", "initial", "costs", "log_weights")})
        path = Path(path)
        archive.write_archive(path, FILE_KIND, FILE_VERSION, header, arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Task:
        """Read a task file; corrupt, truncated, foreign, newer or inconsistent files raise :class:`InvalidModelFile`."""
        header, arrays = archive.read_archive(path, FILE_KIND, FILE_VERSION)
        where = f"{path}"
        try:
            skills = tuple(_skill_from_record(record, arrays, f"{where}: skill {n}", f"skills/{n}/")
                           for n, record in enumerate(header["skills"]))
            model = model_from_record(header["model"], arrays, where)
            conditions = conditions_from_record(header["conditions"], arrays, where)
            conditions.check(model.initial_components, model.final_components, where)
            junctions = tuple(Junction(*(np.asarray(arrays[f"junctions/{n}/{name}"])
                                         for name in ("final", "initial", "costs", "log_weights")))
                              for n in range(len(skills) - 1))
            options = CascadeOptions(**header["options"])
        except KeyError as exc:
            raise InvalidModelFile(f"{where}: task file lacks the field {exc}") from None
        except (InvalidInput, TypeError) as exc:
            raise InvalidModelFile(f"{exc}" if isinstance(exc, InvalidInput) else f"{where}: {exc}") from None
        _check_provenance(model, skills, where)
        return cls(skills=skills, model=model, conditions=conditions, junctions=junctions, options=options)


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


def _relabelled(model: TPHSMM, name: str) -> TPHSMM:
    """The first skill's model with provenance (position 0, its name, k, ()) — the root of every parent path."""
    provenance = tuple(Provenance(0, name, k) for k in range(model.n_components))
    return TPHSMM(frames=model.frames, factor_frames=model.factor_frames, factor_means=model.factor_means,
                  factor_covariances=model.factor_covariances, init=model.init, trans=model.trans, exit=model.exit,
                  duration_mean=model.duration_mean, duration_std=model.duration_std,
                  mean_length=model.mean_length, provenance=provenance)


def _skill_to_record(skill: Skill, prefix: str) -> tuple[dict, dict[str, np.ndarray]]:
    """A skill's header fields and arrays as in a skill file, with ``prefix`` before every array name."""
    model_header, arrays = model_to_record(skill.model, prefix + "model/")
    condition_header, condition_arrays = conditions_to_record(skill.conditions, prefix + "conditions/")
    arrays.update(condition_arrays)
    return {"name": skill.name, "dt": skill.dt, "info": skill.info, "model": model_header,
            "conditions": condition_header}, arrays


def _skill_from_record(record: Mapping, arrays: Mapping[str, np.ndarray], where: str, prefix: str) -> Skill:
    model = model_from_record(record["model"], arrays, where, prefix + "model/")
    conditions = conditions_from_record(record["conditions"], arrays, where, prefix + "conditions/")
    conditions.check(model.initial_components, model.final_components, where)
    return Skill(name=str(record["name"]), model=model, dt=float(record["dt"]), info=dict(record["info"]),
                 conditions=conditions)


def _check_provenance(model: TPHSMM, skills: tuple[Skill, ...], where: str) -> None:
    """Every composed component must name a skill position, that skill's name and one of its components."""
    for k, record in enumerate(model.provenance):
        if not 0 <= record.position < len(skills) or record.skill != skills[record.position].name \
                or not 0 <= record.component < skills[record.position].model.n_components:
            raise InvalidModelFile(f"{where}: provenance of component {k} ({record}) does not match the task's "
                                   f"skills {[skill.name for skill in skills]}")
