"""Steps 1, 2 and 4 of the main job: demonstrations (cached), learning, and single-skill reproduction
(Table II's timings; one reproduction of every instance in the cell).

The jobs that run in the cell (:class:`DemonstrationJob`, :class:`SingleSkillJob`) and their results are
frozen dataclasses of plain values, so that any :class:`concurrent.futures.Executor` can carry them.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skillseq.demonstration import Demonstration, load_demonstrations, save_demonstrations
from skillseq.execution import execute
from skillseq.experiment.specs import LEARNING_OPTIONS, SkillSpec
from skillseq.planning import lqt
from skillseq.sim.perception import PerceptionNoise
from skillseq.skill import Skill
from skillseq.state import GLOBAL_FRAME
from skillseq.task import Task

# ------------------------------------------------------------------------------------------------
# 1. demonstrations


def demonstrations(spec: SkillSpec, count: int, seed: int, cache_dir: Path) -> tuple[list[Demonstration], bool]:
    """``count`` demonstrations of ``spec.name`` from ``seed``, read from the cache or generated and cached as
    ``<cache_dir>/<skill>-<count>-seed<seed>-v<DEMONSTRATOR_VERSION>.demos``.

    Returns the demonstrations and whether they came from the cache."""
    from skillseq.sim.demonstrator import DEMONSTRATOR_VERSION, generate_demonstrations

    path = Path(cache_dir) / f"{spec.name}-{count}-seed{seed}-v{DEMONSTRATOR_VERSION}.demos"
    if path.exists():
        return load_demonstrations(path), True
    demos = generate_demonstrations(spec.name, count, seed, progress=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_demonstrations(path, demos)
    return demos, False


@dataclass(frozen=True)
class DemonstrationJob:
    """Record (or find in the cache) ``count`` demonstrations of a skill from ``seed``."""

    spec: SkillSpec
    count: int
    seed: int
    cache_dir: str


@dataclass(frozen=True)
class DemonstrationResult:
    """What a :class:`DemonstrationJob` did: its wall time and whether the cache had the demonstrations."""

    skill: str
    seconds: float
    cached: bool


def record_demonstrations(job: DemonstrationJob) -> DemonstrationResult:
    """Run a :class:`DemonstrationJob` (in a worker: the demonstrations go to the cache, which the caller reads)."""
    start = time.perf_counter()
    _, cached = demonstrations(job.spec, job.count, job.seed, Path(job.cache_dir))
    return DemonstrationResult(job.spec.name, time.perf_counter() - start, cached)


def demonstration_seeds(seed: int, counts: dict[str, int]) -> set[int]:
    """Every seed a demonstration of this run may have used (generate_demonstrations draws up to 3× count)."""
    from skillseq.sim.demonstrator import demonstration_seeds as seeds

    return {s for count in counts.values() for s in seeds(seed, 3 * count)}


# ------------------------------------------------------------------------------------------------
# 2. learning


@dataclass
class SkillRecord:
    """A learned skill and what the report says about it (``final_of_label``: instance → final component)."""

    spec: SkillSpec
    skill: Skill
    demonstrations: list[Demonstration]
    demo_seconds: float
    cached: bool
    theta_seconds: float
    gamma_seconds: float
    final_of_label: dict[str, int]

    def label_of_final(self, component: int) -> str:
        """The instance whose demonstrations mostly end in ``component`` (else the component index)."""
        for label, final in self.final_of_label.items():
            if final == component:
                return label
        return f"component {component}"

    def goal(self, instance: str) -> np.ndarray:
        """The robot's desired final state ``(8,)`` after this skill as ``instance``: Γ_T(k_f) in g."""
        return self.skill.conditions.final[self.final_of_label[instance]][GLOBAL_FRAME].mean.copy()


def learn(spec: SkillSpec, demos: Sequence[Demonstration], seed: int) -> tuple[Skill, float, float, dict[str, int]]:
    """Learn Θ and Γ of a skill; returns it, t(Θ), t(Γ) in seconds (as :meth:`Skill.learn` timed them) and
    ``{instance: final component}`` (the component most demonstrations of the instance end in)."""
    skill = Skill.learn(spec.name, demos, spec.frames, spec.components, seed=seed, options=LEARNING_OPTIONS)
    ends: dict[str, Counter] = {}
    for demo, sequence in zip(demos, skill.training.sequences):
        ends.setdefault(demo.label, Counter())[int(sequence[-1])] += 1
    final_of_label = {label: counts.most_common(1)[0][0] for label, counts in ends.items()}
    theta, gamma = skill.learning_seconds
    return skill, theta, gamma, final_of_label


# ------------------------------------------------------------------------------------------------
# 4. single-skill reproduction


def reproduction_timings(record: SkillRecord) -> dict:
    """Table II for one skill: reproduce it from the first sample of one demonstration of every instance to
    the predicted mean of the instance's final component; T (steps) and the median t(s*), t(u*) in seconds."""
    rows = []
    for label, final in record.final_of_label.items():
        demo = next(d for d in record.demonstrations if d.label == label)
        state = demo.state_at(0)
        means, _ = record.skill.global_gaussians(state)
        # t(s*) and t(u*) timed apart (their difference from one reproduce() call could come out below 0 on a
        # loaded machine)
        start = time.perf_counter()
        plan = record.skill.plan(state, goal=means[final])
        planning = time.perf_counter() - start
        start = time.perf_counter()
        tracked = lqt.track(start=state.robot, dt=record.skill.dt, **plan.tracking_targets)
        control = time.perf_counter() - start
        rows.append((len(tracked.states), planning, control,
                     record.label_of_final(int(plan.path[-1])) == label))
    rows_array = np.array(rows, dtype=float)
    return {"T": int(record.skill.model.mean_length), "s_star": float(np.median(rows_array[:, 1])),
            "u_star": float(np.median(rows_array[:, 2])), "branch_right": int(rows_array[:, 3].sum()),
            "instances": len(rows)}


@dataclass(frozen=True)
class SingleSkillJob:
    """Reproduce one skill instance in the cell from the fresh precondition state drawn from ``seed``, to the
    mean of its final component ``final`` (a component index of the skill file at ``skill_path``)."""

    skill_path: str
    skill: str
    instance: str
    seed: int
    final: int
    noise: PerceptionNoise


@dataclass(frozen=True)
class SingleSkillResult:
    """The verdict of a :class:`SingleSkillJob` (the skill's success predicate)."""

    skill: str
    instance: str
    seed: int
    success: bool
    reason: str
    max_position_error: float | None = None


def run_single_skill(job: SingleSkillJob) -> SingleSkillResult:
    """Run a :class:`SingleSkillJob` (worker)."""
    from skillseq.sim.demonstrator import SETTLE, ScriptedDemonstrator
    from skillseq.sim import environment
    from skillseq.sim.environment import SimEnvironment
    from skillseq.sim.predicates import skill_succeeded

    skill = Skill.load(job.skill_path)
    demonstrator = ScriptedDemonstrator()
    ready = demonstrator.prepare(job.skill, job.instance, np.random.default_rng(job.seed))
    if not ready:
        return SingleSkillResult(job.skill, job.instance, job.seed, False, ready.reason)
    start_objects = {o: demonstrator.cell.object_pose(o) for o in demonstrator.cell.object_names}
    started_at = demonstrator.cell.time
    env = SimEnvironment.wrap(demonstrator.cell, demonstrator.controller, seed=job.seed, noise=job.noise,
                              fusion=environment.TRIAL_FUSION, centring=environment.TRIAL_CENTRING,
                              release_skills=environment.TRIAL_RELEASE)
    means, _ = skill.global_gaussians(env.observe())
    result = execute(Task.compose([skill]), env, goal=means[job.final])
    env.track(np.repeat(env.cell.robot_state()[None], 2, axis=0), settle=SETTLE)
    verdict = skill_succeeded(env.cell, job.skill, job.instance, start_objects, started_at)
    return SingleSkillResult(job.skill, job.instance, job.seed, bool(verdict), verdict.reason,
                             float(result.max_position_error))
