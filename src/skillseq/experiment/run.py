"""The whole main job: :func:`run_experiment` (steps 1–6 of :mod:`skillseq.experiment`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from tqdm import tqdm

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.experiment.learning import (DemonstrationJob, SingleSkillJob, SkillRecord, demonstration_seeds,
                                          demonstrations, learn, record_demonstrations, reproduction_timings,
                                          run_single_skill)
from skillseq.experiment.report import render_markdown, tables as make_tables, write_json, write_report
from skillseq.experiment.specs import COMPOSE_OPTIONS, SEQUENCES, SKILL_SPECS, TASK_SPECS, default_cache_dir
from skillseq.experiment.trials import (TRIAL_INPUTS, TrialInputs, TrialJob, TrialRecord, run_trial_job,
                                        trial_seeds)
from skillseq.sim.perception import PerceptionNoise
from skillseq.task import Task


@dataclass
class ExperimentResult:
    """Everything :func:`run_experiment` measured; ``tables`` as written to ``tables.json``."""

    out_dir: Path
    tables: dict
    markdown: str
    trials: list[TrialRecord]
    timings: dict[str, float]
    files: list[Path] = field(default_factory=list)

    def successes(self, sequence: str) -> tuple[int, int]:
        """(successes, trials) of ``sequence``."""
        runs = [t for t in self.trials if t.sequence == sequence]
        return sum(t.success for t in runs), len(runs)


def _mapped(executor: Executor, function: Callable, jobs: list, desc: str, unit: str, progress: bool) -> Iterable:
    """``executor.map(function, jobs)`` behind a progress bar, results in the jobs' order."""
    return tqdm(executor.map(function, jobs), total=len(jobs), desc=desc, unit=unit, disable=not progress)


def run_experiment(out_dir: str | Path, seed: int = 0, trials: int = 20, quick: bool = False,
                   cache_dir: str | Path | None = None, workers: int = 2, progress: bool = True,
                   log: Callable[[str], None] | None = None, noise: PerceptionNoise = PerceptionNoise(),
                   executor: Executor | None = None) -> ExperimentResult:
    """Run the main job into ``out_dir`` (see :mod:`skillseq.experiment`) and return what it measured.

    Args:
        out_dir: report folder (created): ``tables.md``, ``tables.json``, ``skills/``, ``tasks/``,
            ``figures/``, ``videos/``.
        seed: seeds demonstrations, learning and trials.
        trials: execution trials per sequence (``quick``: at most this many, default 1).
        quick: a smoke run: two demonstrations per skill instance, one trial per sequence, no single-skill
            trials in the cell; a trial whose selection differs from the rule executes the rule's sequence.
        cache_dir: where demonstrations are cached (default :func:`default_cache_dir`).
        workers: processes of the default executor (demonstration recording, cell runs, videos).
        progress: show tqdm progress bars.
        log: called with one line per finished step (default: nothing).
        noise: the cell's perception model during single-skill runs and trials (default
            :class:`~skillseq.sim.perception.PerceptionNoise`: 3 mm, 1° per placement and 1 cm, 3° per observation).
        executor: runs the jobs of the cell (:class:`~skillseq.experiment.learning.DemonstrationJob`,
            :class:`~skillseq.experiment.learning.SingleSkillJob`, :class:`~skillseq.experiment.trials.TrialJob`:
            frozen dataclasses of plain values, as are their results) with ``executor.map``; any
            :class:`concurrent.futures.Executor` whose workers import skillseq and see ``out_dir`` and the
            cache under the same paths (e.g. ``distributed.Client(...).get_executor()``, docs/experiment.md).
            None: a :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` spawned processes, shut down
            at the end; a given executor is left running.
    """
    seed = validation.seed(seed)
    trials = validation.integer(trials, "trials", 1)
    workers = validation.integer(workers, "workers", 1)
    if not isinstance(noise, PerceptionNoise):
        raise InvalidInput(f"noise: expected a PerceptionNoise, got {type(noise).__name__}")
    if executor is not None and not isinstance(executor, Executor):
        raise InvalidInput(f"executor: expected a concurrent.futures.Executor or None, got {type(executor).__name__}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InvalidInput(f"out_dir: {out} exists and is not a directory")
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    for folder in ("skills", "tasks", "figures", "videos"):
        (out / folder).mkdir(parents=True, exist_ok=True)
    say = log or (lambda line: None)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    counts = {s.name: (s.quick_demonstrations if quick else s.demonstrations) for s in SKILL_SPECS}
    if quick:
        trials = min(trials, 1)
    # MuJoCo and GL state are not fork-safe: spawned processes
    owned = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) if executor is None else None
    with owned or nullcontext():
        pool = owned or executor
        # 1. demonstrations (longest first, so that the workers finish together)
        tic = time.perf_counter()
        jobs = [DemonstrationJob(s, counts[s.name], seed, str(cache))
                for s in sorted(SKILL_SPECS, key=lambda s: -counts[s.name])]
        recorded = {r.skill: r for r in _mapped(pool, record_demonstrations, jobs, "demonstrations", "skill", progress)}
        timings["demonstrations"] = time.perf_counter() - tic
        say(f"demonstrations: {sum(counts.values())} in {timings['demonstrations']:.1f} s "
            f"({sum(r.cached for r in recorded.values())} of {len(SKILL_SPECS)} skills from the cache {cache})")

        # 2. learning
        tic = time.perf_counter()
        records: dict[str, SkillRecord] = {}
        for spec in tqdm(SKILL_SPECS, desc="learning", unit="skill", disable=not progress):
            demos, _ = demonstrations(spec, counts[spec.name], seed, cache)
            skill, theta, gamma, final_of_label = learn(spec, demos, seed)
            skill.save(out / "skills" / f"{spec.name}.skill")
            records[spec.name] = SkillRecord(spec, skill, demos, recorded[spec.name].seconds,
                                             recorded[spec.name].cached, theta, gamma, final_of_label)
        timings["learning"] = time.perf_counter() - tic
        say(f"learning: {len(records)} skills in {timings['learning']:.1f} s")

        # 3. composition
        tic = time.perf_counter()
        composed, task_paths = {}, {}
        for spec in tqdm(TASK_SPECS, desc="composition", unit="task", disable=not progress):
            start = time.perf_counter()
            task = Task.compose([records[name].skill for name in spec.skills], COMPOSE_OPTIONS)
            seconds = time.perf_counter() - start
            path = task.save(out / "tasks" / f"{'-'.join(spec.skills)}.task")
            Task.load(path)                        # the workers load it: refuse a bad file here, once
            first, last = records[spec.skills[0]], records[spec.skills[-1]]
            example = next(d for d in first.demonstrations if d.label == spec.example[0]).state_at(0)
            # untimed first: the first plan in a process compiles or loads the numba kernels (29 s once, on a
            # loaded machine), and Table III times the plan, not the compiler
            task.plan(example, goal=last.goal(spec.example[1]))
            start = time.perf_counter()
            task.plan(example, goal=last.goal(spec.example[1]))
            composed[spec.name] = (task, seconds, time.perf_counter() - start)
            task_paths[spec.name] = str(path)
        timings["composition"] = time.perf_counter() - tic

        # 4. single-skill reproduction: timings, and one run per instance in the cell
        tic = time.perf_counter()
        reproduction = {name: reproduction_timings(record)
                        for name, record in tqdm(records.items(), desc="reproduction timings", unit="skill",
                                                 disable=not progress)}
        demo_seeds = demonstration_seeds(seed, counts)
        single = []
        if not quick:
            single_jobs = []
            for salt, (name, record) in enumerate(records.items(), start=100):
                seeds = iter(trial_seeds(seed, len(record.final_of_label), demo_seeds, salt))
                single_jobs += [SingleSkillJob(str(out / "skills" / f"{name}.skill"), name, label, next(seeds),
                                               final, noise)
                                for label, final in record.final_of_label.items()]
            single = list(_mapped(pool, run_single_skill, single_jobs, "single skills in the cell", "run", progress))
        timings["reproduction"] = time.perf_counter() - tic

        # 5. execution trials
        tic = time.perf_counter()
        inputs = TrialInputs(
            tasks=task_paths,
            goals={name: {label: tuple(record.goal(label).tolist()) for label in record.final_of_label}
                   for name, record in records.items()},
            labels={name: {str(k): label for label, k in record.final_of_label.items()}
                    for name, record in records.items()},
            skills=tuple(str(out / "skills" / f"{name}.skill") for name in records))
        write_json(out / TRIAL_INPUTS, inputs.to_json(out))     # what `skillseq run REPORT` needs for one more trial
        trial_jobs = []
        for salt, sequence in enumerate(SEQUENCES):
            for index, trial_seed in enumerate(trial_seeds(seed, trials, demo_seeds, salt)):
                video = None
                if index == 0 and sequence in ("a1", "a2"):
                    video = str(out / "videos" / f"{'task1' if sequence == 'a1' else 'task2'}_{sequence}.mp4")
                trial_jobs.append(TrialJob(sequence, trial_seed, inputs, noise, keep_trajectory=index == 0,
                                           video=video, rule_fallback=quick))
        trial_records = list(_mapped(pool, run_trial_job, trial_jobs, "execution trials", "trial", progress))
        timings["trials"] = time.perf_counter() - tic

    # 6. report
    tic = time.perf_counter()
    tables = make_tables(records, composed, reproduction, single, trial_records, quick, noise)
    markdown = render_markdown(tables)
    files = write_report(out, tables, markdown, records, trial_records, progress)
    timings["report"] = time.perf_counter() - tic
    timings["total"] = time.perf_counter() - clock
    tables["timings"] = timings
    write_json(out / "tables.json", tables)
    return ExperimentResult(out_dir=out, tables=tables, markdown=markdown, trials=trial_records, timings=timings,
                            files=files)
