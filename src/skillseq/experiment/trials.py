"""Step 5 of the main job: execution trials of a1, a1', a2, a2' in the cell (Alg. 2), one per
:class:`TrialJob`, and :func:`run_trial` for one more trial from a report folder.

A trial, from its seed:

1. samples the **true** world state first: the cap's state (standing for a1 and a2, flat-left or flat-right
   for a1' and a2') and its defect (good for Task-1, defective for Task-2), its place and yaw, the peg, and
   the robot's start pose; the true sequence is the cell's rule on that state
   (:func:`skillseq.sim.tasks.sequence_for`);
2. **inspects** the cap: its state classified from an observed (noisy) cap pose, the defect flag
   (:meth:`skillseq.sim.perception.Perception.inspect_cap`);
3. **selects** the sequence from the learned skills, the observed state and the inspection's goal
   (:func:`select_task_sequence`); the chosen sequence is the selection's skills with the instances the
   inspected cap calls for. The rule on the inspected state is the check: where the selection's skills
   differ from it the trial is not executed (the cell's skill predicates are indexed by the rule's instances),
   except in a ``quick`` run (``rule_fallback``), whose two demonstrations per instance leave the condition
   models too narrow to select, which executes the rule's sequence;
4. where the chosen sequence is not the true one the trial fails with the cause named and is not executed (a
   wrong sequence cannot do the right task: a good cap dropped, a flat cap grasped from the top): first an
   inspection whose rule is not the true state's ("inspection: …"), then a selection that differs from the
   rule ("selection differs from the rule");
5. otherwise executes the composed sub-sequences with Alg. 2 (:func:`skillseq.execute`), judging every skill
   by its predicate after holding its last sample :data:`skillseq.sim.demonstrator.SETTLE` s, and the task by
   its predicate; the first failed skill names the failure cause.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from skillseq import strictjson, validation
from skillseq.errors import InvalidInput
from skillseq.execution import Reference, TrackResult, execute
from skillseq.experiment.specs import SEQUENCES, SKILL_SPECS, VARIANTS, VIDEO, paper_sequence, skill_names
from skillseq.selection import SkillLibrary
from skillseq.sim.perception import PerceptionNoise
from skillseq.skill import Skill
from skillseq.state import State
from skillseq.task import Task

if TYPE_CHECKING:
    from skillseq.sim.environment import SimEnvironment

TRIAL_INPUTS = "trial_inputs.json"
"""File of the report folder with the task files, goals and branch labels a trial needs."""

PEG_PREPARATION = ("pick", "insert")
"""Task-1's first skills, taken as given (not selected): insert's frames {r, g} give it no effect model of the
peg, so no model predicts the peg in the station (docs/selection.md)."""


@dataclass(frozen=True)
class TrialInputs:
    """What a trial needs from a report folder (``trial_inputs.json``), as plain values.

    Attributes:
        tasks: composed sub-sequence name (``"grasp·attach"``) → task file path.
        goals: skill → instance → the robot's desired final state (8 numbers): Γ_T(k_f) in g.
        labels: skill → final component (as a string) → instance.
        skills: the skill files (for sequence selection).
    """

    tasks: dict[str, str]
    goals: dict[str, dict[str, tuple[float, ...]]]
    labels: dict[str, dict[str, str]]
    skills: tuple[str, ...]

    def to_json(self, report: Path) -> dict:
        """The ``trial_inputs.json`` content, paths relative to the report folder ``report``."""
        return {"tasks": {name: str(Path(path).relative_to(report)) for name, path in self.tasks.items()},
                "goals": {skill: {label: list(goal) for label, goal in by.items()} for skill, by in self.goals.items()},
                "labels": self.labels, "skills": [str(Path(path).relative_to(report)) for path in self.skills]}


@dataclass(frozen=True)
class TrialJob:
    """One execution trial: paper ``sequence`` (a key of :data:`SEQUENCES`) from the world drawn from ``seed``.

    ``keep_trajectory`` keeps planned and executed states for the tracking figure; ``video`` renders the
    trial to that path; ``rule_fallback`` executes the inspection rule's sequence where the selection differs
    (the ``quick`` run, module docstring)."""

    sequence: str
    seed: int
    inputs: TrialInputs
    noise: PerceptionNoise = PerceptionNoise()
    keep_trajectory: bool = False
    video: str | None = None
    rule_fallback: bool = False


@dataclass(frozen=True)
class SkillVerdict:
    """One executed skill of a trial: the instance the sequence calls for, its predicate's verdict, the
    largest TCP tracking error (m) and the branch the planner chose (``"?"`` if unknown)."""

    skill: str
    instance: str
    success: bool
    reason: str
    max_position_error: float
    branch: str = "?"


@dataclass(frozen=True)
class Trajectory:
    """Planned and executed robot states ``(T, 8)`` of a trial, and ``(skill, start, stop)`` per skill."""

    planned: np.ndarray
    executed: np.ndarray
    segments: tuple[tuple[str, int, int], ...]


@dataclass
class TrialRecord:
    """One trial (plain data, as returned by a worker).

    Attributes:
        sequence: the paper sequence the trial's world was drawn for; seed: its seed.
        cap_state, defective: the true cap's state and defect.
        true_sequence: the cell's task sequence for the true state (:func:`skillseq.sim.tasks.sequence_for`).
        inspected_cap_state, inspected_defective: what the inspection reported (cap state None: unrecognized).
        chosen_sequence: the cell's task sequence chosen from the inspection and the selection (None: none).
        selected: the selected skill names; rule: the skills of the rule on the inspected state.
        success, reason, cause: the verdict, its reason, and the failure's cause (None for a success).
        skills: one :class:`SkillVerdict` per executed skill.
        plan_seconds: the plan time of every composed sub-sequence; selection_seconds: CPU s of the selection.
        wall_seconds, sim_seconds: the execution's wall and simulated time.
        peak_speed_ratio, over_speed_seconds: the largest joint speed over the Panda's limit for that joint, and
            the simulated s any joint spent above its limit, since the trial's reset
            (:class:`skillseq.sim.safety.SafetyMonitor`; a joint over its limit fails the skill).
        trajectory: planned and executed states (``keep_trajectory`` only); video: the rendered file.
    """

    sequence: str
    seed: int
    cap_state: str
    defective: bool
    true_sequence: str
    inspected_cap_state: str | None
    inspected_defective: bool
    chosen_sequence: str | None
    selected: list[str]
    rule: list[str]
    success: bool
    reason: str
    cause: str | None
    skills: list[SkillVerdict] = field(default_factory=list)
    plan_seconds: list[float] = field(default_factory=list)
    selection_seconds: float = 0.0
    wall_seconds: float = 0.0
    sim_seconds: float = 0.0
    peak_speed_ratio: float = 0.0
    over_speed_seconds: float = 0.0
    trajectory: Trajectory | None = None
    video: str | None = None


class JudgedEnvironment:
    """An :class:`skillseq.execution.Environment` around a :class:`~skillseq.sim.environment.SimEnvironment`
    that holds every skill's last sample for :data:`skillseq.sim.demonstrator.SETTLE` s and then judges the
    skill by its success predicate (:func:`skillseq.sim.predicates.skill_succeeded`) for the instance the
    sequence calls for.

    ``verdicts`` collects one :class:`SkillVerdict` per tracked skill. A failed predicate does not stop the
    task: the predicates are stricter than what the next skill needs (a peg lifted 3.7 cm instead of 4 is
    still inserted), so the task predicate decides success and the first failed skill names the cause.
    """

    def __init__(self, env: SimEnvironment, instances: Sequence[tuple[str, str]]):
        self.env = env
        self.instances = list(instances)
        self.verdicts: list[SkillVerdict] = []
        self.references: list[np.ndarray] = []
        self.executed: list[np.ndarray] = []

    @property
    def speed_limits(self):
        """The cell's (:attr:`SimEnvironment.speed_limits`): it time-scales references faster than them."""
        return self.env.speed_limits

    def observe(self) -> State:
        """The cell's observation (exact robot, noisy objects)."""
        return self.env.observe()

    def track(self, reference: Reference) -> TrackResult:
        """Track ``reference`` in the cell, hold its last sample, judge the skill, return the cell's result."""
        from skillseq.sim.demonstrator import SETTLE
        from skillseq.sim.predicates import skill_succeeded

        position = len(self.verdicts)
        name, instance = self.instances[position]
        if name != reference.skill:
            raise RuntimeError(f"skill {position} of the sequence is {name}, the reference is for {reference.skill}")
        start = {o: self.env.cell.object_pose(o) for o in self.env.cell.object_names}
        started_at = self.env.cell.time
        result = self.env.track(reference, settle=SETTLE)
        verdict = skill_succeeded(self.env.cell, name, instance, start, started_at)
        self.references.append(reference.states)
        self.executed.append(result.states)
        self.verdicts.append(SkillVerdict(name, instance, bool(verdict), verdict.reason,
                                          float(result.info["max_error"])))
        return result


def trial_seeds(seed: int, count: int, excluded: set[int], salt: int) -> list[int]:
    """``count`` seeds for trials of one sequence, derived from ``(seed, salt)`` and none in ``excluded``
    (the demonstrations' seeds)."""
    candidates = np.random.SeedSequence([seed, 1_000 + salt]).generate_state(count + len(excluded) + 8)
    return [int(s) for s in candidates if int(s) not in excluded][:count]


@lru_cache(maxsize=2)
def _library(skill_files: tuple[str, ...]) -> SkillLibrary:
    """The skill library of a report, loaded once per worker process (its composed prefixes are cached)."""
    return SkillLibrary([Skill.load(path) for path in skill_files])


def select_task_sequence(library: SkillLibrary, state: State, defective: bool) -> tuple[str | None, tuple[str, ...]]:
    """The task logic with sequence selection: the inspection's goal (Task-1 for a good cap: the cap on the
    peg; Task-2 for a defective one: the cap in the container; :func:`skillseq.sim.tasks.task_for` and
    :func:`~skillseq.sim.tasks.task_goal`) → the best candidate of :func:`skillseq.select_sequence` from the
    observed state (Task-1: after :data:`PEG_PREPARATION`).

    Returns the key of :data:`SEQUENCES` whose skills the selection chose (None if none matches) and the
    selected skill names (empty if no sequence reaches the goal)."""
    from skillseq.sim.tasks import task_for, task_goal

    task = task_for(defective)
    selection = library.select(state, task_goal(task))
    if not len(selection):
        return None, ()
    names = selection[0].names
    if task == "task1" and names[:len(PEG_PREPARATION)] != PEG_PREPARATION:
        names = PEG_PREPARATION + names           # the selection may begin with it itself (docs/selection.md)
    return next((key for key in SEQUENCES if skill_names(key) == names), None), names


def failure_category(reason: str) -> str:
    """A failure reason without its numbers, so that equal causes count together."""
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", re.sub(r"\[[^\]]*\]", "[…]", reason))


class _NotExecuted(Exception):
    """The chosen sequence is not executed (module docstring); ``cause`` names why."""

    def __init__(self, reason: str, cause: str):
        super().__init__(reason)
        self.cause = cause


def run_trial_job(job: TrialJob) -> TrialRecord:
    """Run one :class:`TrialJob` (worker; module docstring)."""
    from skillseq.sim import skills as cell_skills
    from skillseq.sim.demonstrator import ScriptedDemonstrator, random_start_pose
    from skillseq.sim import environment
    from skillseq.sim.environment import SimEnvironment
    from skillseq.sim.scene import sample_initial_state
    from skillseq.sim.tasks import sequence_cap_state, sequence_for, task_of

    if job.sequence not in SEQUENCES:
        raise InvalidInput(f"sequence: unknown '{job.sequence}'; known: {', '.join(SEQUENCES)}")
    # 1. the true world
    rng = np.random.default_rng(job.seed)
    variants = VARIANTS[job.sequence]
    drawn = variants[int(rng.integers(len(variants)))]
    initial = sample_initial_state(rng, cap_state=sequence_cap_state(drawn), defective=task_of(drawn) == "task2")
    true_sequence = sequence_for(initial.cap_state, initial.defective)
    env = SimEnvironment(seed=job.seed, initial=initial, noise=job.noise, fusion=environment.TRIAL_FUSION,
                         centring=environment.TRIAL_CENTRING, release_skills=environment.TRIAL_RELEASE)
    recorder = None
    if job.video:
        from skillseq.sim.render import VideoRecorder

        recorder = VideoRecorder(env.cell, **VIDEO)
        env.hook = recorder.callback
    # the robot starts from a random pose above the work area (as the demonstrations of the first skill)
    first_skill = cell_skills.TASK_SEQUENCES[true_sequence][0][0]
    ScriptedDemonstrator(env.cell, env.controller).move_to(random_start_pose(rng, first_skill))

    # 2. inspection, 3. selection
    inspection = env.inspect()
    rule_sequence = None if inspection.cap_state is None else sequence_for(inspection.cap_state,
                                                                           inspection.defective)
    rule = [] if rule_sequence is None else [name for name, _ in cell_skills.TASK_SEQUENCES[rule_sequence]]
    tic = time.process_time()
    selected_key, selected = select_task_sequence(_library(job.inputs.skills), env.observe(), inspection.defective)
    selection_seconds = time.process_time() - tic
    chosen = rule_sequence
    if rule_sequence is not None and selected_key != paper_sequence(rule_sequence) and not job.rule_fallback:
        chosen = None
    instances = cell_skills.TASK_SEQUENCES[chosen] if chosen is not None else ()
    judged = JudgedEnvironment(env, instances)
    start_wall, start_sim = time.perf_counter(), env.cell.time
    plan_seconds, branches, cause = [], [], None
    try:
        if rule_sequence is None:
            raise _NotExecuted("the inspection does not recognize the cap's state", "inspection: cap not recognized")
        if rule_sequence != true_sequence:
            raise _NotExecuted(f"the inspection ({inspection.cap_state.value}, "
                               f"{'defective' if inspection.defective else 'good'}) calls for {rule_sequence}, the "
                               f"true state for {true_sequence}", f"inspection: {rule_sequence} for {true_sequence}")
        if chosen is None:
            raise _NotExecuted(f"selected {'·'.join(selected) or 'no sequence'}, the rule {'·'.join(rule)}",
                               "selection differs from the rule")
        # 5. execution
        offset = 0
        for task_name in SEQUENCES[paper_sequence(chosen)]:
            task = Task.load(job.inputs.tasks[task_name])
            last, instance = instances[offset + len(task.skills) - 1]
            goal = np.asarray(job.inputs.goals[last][instance])
            # The goals are Γ_T means in g, averaged over demonstrations in other scenes: they choose the
            # branch (eq. (3)) but are no target for this scene, so the reference is not conditioned on them.
            result = execute(task, judged, goal=goal, condition_on_goal=False)
            plan_seconds.append(result.timings["plan"])
            for step in result.steps:
                branches.append(job.inputs.labels[step.skill].get(str(int(step.segment.original[-1])), "?"))
            offset += len(task.skills)
        verdict = env.success(task_of(true_sequence))
        success, reason = bool(verdict), verdict.reason
    except _NotExecuted as exc:
        success, reason, cause = False, str(exc), exc.cause
    except Exception as exc:                      # a planner or controller error ends the trial, counted as such
        success, reason = False, f"{type(exc).__name__}: {exc}"
        cause = f"error ({type(exc).__name__})"
    skills = [SkillVerdict(v.skill, v.instance, v.success, v.reason, v.max_position_error, branch)
              for v, branch in zip(judged.verdicts, branches + ["?"] * len(judged.verdicts))]
    if not success and cause is None:
        failed = next((v for v in skills if not v.success), None)
        if failed is None:
            cause = "task predicate: " + failure_category(reason)
        else:
            wrong = failed.branch not in ("?", failed.instance)
            what = f"planned the {failed.branch} branch" if wrong else failure_category(failed.reason)
            cause = f"{failed.skill}: {what}"
            reason = f"{failed.skill}: {failed.reason}; task: {reason}"
    trajectory = None
    if job.keep_trajectory and judged.references:
        bounds, start = [], 0
        for verdict, states in zip(skills, judged.references):
            bounds.append((verdict.skill, start, start + len(states)))
            start += len(states)
        trajectory = Trajectory(np.concatenate(judged.references), np.concatenate(judged.executed), tuple(bounds))
    video = None
    if recorder is not None:
        recorder.hold(1.0)                     # a still second at the end shows the outcome
        video = str(recorder.save(job.video))
    return TrialRecord(
        sequence=job.sequence, seed=job.seed, cap_state=initial.cap_state.value, defective=initial.defective,
        true_sequence=true_sequence,
        inspected_cap_state=None if inspection.cap_state is None else inspection.cap_state.value,
        inspected_defective=inspection.defective, chosen_sequence=chosen, selected=list(selected), rule=rule,
        success=success, reason=reason, cause=cause, skills=skills, plan_seconds=plan_seconds,
        selection_seconds=selection_seconds, wall_seconds=time.perf_counter() - start_wall,
        sim_seconds=env.cell.time - start_sim, peak_speed_ratio=env.cell.safety.peak_speed_ratio,
        over_speed_seconds=env.cell.safety.over_speed_seconds, trajectory=trajectory, video=video)


def run_trial(report: str | Path, sequence: str, seed: int, video: str | Path | None = None,
              noise: PerceptionNoise = PerceptionNoise()) -> TrialRecord:
    """Execute ``sequence`` (a1, a1', a2 or a2') once in the cell with Alg. 2, with the skills and tasks of a
    report folder written by :func:`skillseq.experiment.run_experiment`, from the world drawn from ``seed``
    (module docstring), with the perception model ``noise``.

    Raises :class:`InvalidInput` when the folder is not such a report or the sequence is unknown.
    """
    report = Path(report)
    if sequence not in SEQUENCES:
        raise InvalidInput(f"sequence: unknown '{sequence}'; known: {', '.join(SEQUENCES)}")
    if not isinstance(noise, PerceptionNoise):
        raise InvalidInput(f"noise: expected a PerceptionNoise, got {type(noise).__name__}")
    inputs_path = report / TRIAL_INPUTS
    if not inputs_path.is_file():
        raise InvalidInput(f"{report}: not a report folder of `skillseq demo` (no {TRIAL_INPUTS})")
    job = TrialJob(sequence, validation.seed(seed), read_trial_inputs(report, inputs_path), noise,
                   video=None if video is None else str(video))
    try:
        return run_trial_job(job)
    except KeyError as exc:  # every field's type is checked; a skill or label the trial needs may still be absent
        raise InvalidInput(f"{inputs_path}: corrupt (lacks the entry {exc} this trial needs)") from None


def read_trial_inputs(report: Path, inputs_path: Path) -> TrialInputs:
    """Tasks (every one loaded once, so a corrupt file fails here), goals, labels and skill files of a report,
    each field checked for type; raises :class:`InvalidInput` naming the file and the field."""
    where = str(inputs_path)
    inputs = validation.mapping(strictjson.read(inputs_path), where)
    missing = [name for name in ("tasks", "goals", "labels") if name not in inputs]
    if missing:
        raise InvalidInput(f"{where}: corrupt (lacks the field(s) {missing})")
    tasks = {}
    for name, relative in validation.mapping(inputs["tasks"], f"{where}: tasks").items():
        path = report / validation.text(relative, f"{where}: tasks[{name!r}]", empty=False)
        Task.load(path)
        tasks[name] = str(path)
    absent = sorted({name for names in SEQUENCES.values() for name in names} - set(tasks))
    if absent:
        raise InvalidInput(f"{where}: corrupt (no task file for {absent})")
    goals = {}
    for skill, by_label in validation.mapping(inputs["goals"], f"{where}: goals").items():
        goals[skill] = {label: tuple(validation.robot_states(goal, f"{where}: goals[{skill!r}][{label!r}]",
                                                             ndim=1).tolist())
                        for label, goal in validation.mapping(by_label, f"{where}: goals[{skill!r}]").items()}
    labels = {}
    for skill, by_component in validation.mapping(inputs["labels"], f"{where}: labels").items():
        labels[skill] = {component: validation.text(label, f"{where}: labels[{skill!r}][{component!r}]")
                         for component, label in validation.mapping(by_component, f"{where}: labels[{skill!r}]").items()}
    # reports written before selection existed list no skills: they are in skills/ all the same
    listed = inputs.get("skills", [f"skills/{s.name}.skill" for s in SKILL_SPECS])
    if not isinstance(listed, list):
        raise InvalidInput(f"{where}: skills: expected a list of paths, got {type(listed).__name__}")
    skills = tuple(str(report / validation.text(path, f"{where}: skills[{i}]", empty=False))
                   for i, path in enumerate(listed))
    return TrialInputs(tasks, goals, labels, skills)
