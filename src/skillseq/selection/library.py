"""The search: a :class:`SkillLibrary` grows prefixes best first, prunes them by preconditions and eq. (4),
and scores the goal-reaching ones by a plan (:mod:`skillseq.selection`); :func:`select_sequence` is its
one-call form."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from skillseq.errors import InfeasibleHorizon, InvalidInput, UnknownFrame
from skillseq.geometry import manifold
from skillseq.goal import Goal
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.cascade import cascade
from skillseq.planning.plan import observation_log_emission
from skillseq.planning.viterbi import hsmm_viterbi
from skillseq.selection.graph import closure, path_bound, reachability
from skillseq.selection.prediction import Prediction, Preconditions, frame_distances, mahalanobis, predict
from skillseq.selection.results import Candidate, SearchCounts, Selection, SelectionOptions
from skillseq.skill import Skill
from skillseq.state import ROBOT_FRAME, State
from skillseq.stats import gaussian
from skillseq.task import Task


@dataclass(frozen=True, eq=False)
class _Node:
    """A surviving prefix in one selection: its task, the live final components with their predictions, the
    first skill's admitted initial components, the transitions the pruning removed (``(row, kept columns,
    first column of the next copies)`` per final component of every junction) and ``bound``, an upper bound
    of the path log-probability through its skills (:func:`~skillseq.selection.graph.path_bound`)."""

    names: tuple[str, ...]
    task: Task | None
    live: dict[int, Prediction]
    admitted_initial: np.ndarray | None = None
    blocked: tuple[tuple[int, np.ndarray, int], ...] = ()
    bound: float = 0.0


class SkillLibrary:
    """The skills to choose from and a cache of composed prefixes (state-independent) for repeated selections.

    Args:
        skills: at least one :class:`Skill` with condition models, distinct names, one ``dt``.
        options: :class:`SelectionOptions`.
    Raises:
        InvalidInput: an empty library, a non-skill, duplicate names, a skill without condition models.
    """

    def __init__(self, skills: Sequence[Skill], options: SelectionOptions | None = None):
        skills = tuple(skills)
        if not skills:
            raise InvalidInput("select_sequence: the skill library is empty")
        for n, skill in enumerate(skills):
            if not isinstance(skill, Skill):
                raise InvalidInput(f"select_sequence: library item {n} is a {type(skill).__name__}, "
                                   f"not a skillseq.Skill")
            if skill.conditions is None:
                raise InvalidInput(f"select_sequence: skill '{skill.name}' has no condition models (learn it with "
                                   f"Skill.learn or load a skill file that holds them)")
        names = [skill.name for skill in skills]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise InvalidInput(f"select_sequence: skill names must be unique, {duplicates} appear more than once")
        if options is not None and not isinstance(options, SelectionOptions):
            raise InvalidInput(f"options: must be a SelectionOptions, got {type(options).__name__}")
        self.skills = {skill.name: skill for skill in skills}
        self.options = options or SelectionOptions()
        self._tasks: dict[tuple[str, ...], Task] = {}
        self._reach = {name: reachability(skill.model.trans) for name, skill in self.skills.items()}
        self._bound = {name: path_bound(skill) for name, skill in self.skills.items()}
        self._preconditions = {name: Preconditions.of(skill, self.options.free_gripper)
                               for name, skill in self.skills.items()}
        self._chi2 = {d: float(chi2.ppf(1.0 - self.options.significance, d)) for d in (1, 3, 6, 7)}

    def task(self, names: Sequence[str]) -> Task:
        """The composed task of ``names`` (Alg. 1), from the cache or cascaded onto the cached prefix."""
        return self._task(tuple(names))[0]

    def _task(self, names: tuple[str, ...]) -> tuple[Task, bool]:
        if names in self._tasks:
            return self._tasks[names], True
        unknown = [name for name in names if name not in self.skills]
        if unknown or not names:
            raise InvalidInput(f"skill sequence {list(names)}: unknown skill(s) {unknown}; the library has "
                               f"{sorted(self.skills)}")
        skill = self.skills[names[-1]]
        if len(names) == 1:
            task = Task.compose([skill], self.options.cascade)
        else:
            prefix, _ = self._task(names[:-1])
            result = cascade(prefix.model, prefix.conditions, skill.model, skill.conditions, len(names) - 1,
                             skill.name, self.options.cascade)
            task = Task(skills=prefix.skills + (skill,), model=result.model, conditions=result.conditions,
                        junctions=prefix.junctions + (result.junction,), options=self.options.cascade)
        self._tasks[names] = task
        return task, False

    def select(self, state: State, goal: Goal | np.ndarray, max_length: int = 4) -> Selection:
        """Candidates best first (see :func:`select_sequence`)."""
        if not isinstance(state, State):
            raise InvalidInput(f"state: expected a skillseq.State, got {type(state).__name__}")
        if not isinstance(goal, Goal):
            goal = Goal(robot=goal)
        if isinstance(max_length, bool) or not isinstance(max_length, (int, np.integer)) or max_length < 1:
            raise InvalidInput(f"max_length: must be a positive integer, got {max_length!r}")
        missing = sorted(set(goal.objects) - set(state.objects))
        if missing:
            raise UnknownFrame(f"goal: object(s) {missing} are not in the observed state "
                               f"(objects: {sorted(state.objects)})")
        counts = dict.fromkeys(SearchCounts.__dataclass_fields__, 0)
        observed = Prediction(state.robot, np.zeros((7, 7)),
                               {name: (pose, np.zeros((6, 6))) for name, pose in state.objects.items()})
        frontier: list[_Node] = [_Node((), None, {-1: observed})]
        reaching: list[tuple[float, _Node, dict[int, float]]] = []
        start_terms: dict[str, float] = {}
        cache: dict = {}
        for _ in range(max_length):
            grown = []
            for node in frontier:
                for name, skill in self.skills.items():
                    counts["considered"] += 1
                    child = self._grow(node, name, skill, state, counts, cache)
                    if child is None:
                        continue
                    grown.append(child)
                    reached = {k: self._goal_terms(prediction, goal) for k, prediction in child.live.items()}
                    reached = {k: term for k, term in reached.items() if term is not None}
                    if not reached:
                        counts["goal_unreached"] += 1
                        continue
                    first = child.names[0]
                    if first not in start_terms:
                        start_terms[first] = self._start_bound(self.skills[first], state, child.admitted_initial)
                    bound = np.inf if goal.robot is not None else \
                        start_terms[first] + child.bound + max(reached.values())
                    reaching.append((bound, child, reached))
            frontier = grown
        # best-first by the upper bound; a candidate whose bound is below the best score cannot win
        reaching.sort(key=lambda item: -item[0])
        candidates: list[Candidate] = []
        best = -np.inf
        for bound, node, reached in reaching:
            if bound < best:
                counts["bounded"] += 1
                continue
            counts["planned"] += 1
            candidate = self._score(node, reached, state, goal)
            if candidate is None:
                counts["infeasible"] += 1
                continue
            candidates.append(candidate)
            best = max(best, candidate.log_likelihood)
        candidates.sort(key=lambda c: -c.log_likelihood)
        return Selection(tuple(candidates), SearchCounts(**counts))

    # ---------------------------------------------------------------------------------------------
    # one search step

    def _grow(self, node: _Node, name: str, skill: Skill, state: State, counts: dict, cache: dict) -> _Node | None:
        """``node`` + ``skill`` if some live final component of ``node`` admits it, else None (counted)."""
        admitted = {f: self._admitted(name, prediction, cache) for f, prediction in node.live.items()}
        if not any(len(a) for a in admitted.values()):
            counts["precondition"] += 1
            return None
        task, cached = self._task(node.names + (name,))
        counts["cached" if cached else "composed"] += 1
        reach = self._reach[name]
        finals = skill.model.final_components
        k_skill = skill.model.n_components
        live_finals: list[int] = []
        blocked = list(node.blocked)
        if not node.names:
            live_finals = [int(k) for k in finals if reach[admitted[-1], k].any()]
        else:
            junction = task.junctions[-1]
            # eq. (4) as the paper's softmax over the next skill's initial components, pruned below ρ — for held
            # starts only: an empty-hand start's Γ_1 records where the teacher put the robot, so its costs
            # are no evidence against a branch (the side grasp after translate lost 14+ nats to the top one)
            scores = -junction.costs
            log_weights = scores - np.logaddexp.reduce(scores, axis=1, keepdims=True)
            table = self._preconditions[name]
            free = np.isin(junction.initial, table.components[table.free])
            feasible = (log_weights >= np.log(self.options.junction_ratio)) | free[None, :]
            start = task.model.n_components - len(junction.final) * k_skill
            for row, f in enumerate(junction.final):
                entered = np.zeros(0, dtype=np.int64)
                if int(f) in admitted:
                    columns = np.searchsorted(junction.initial, admitted[int(f)])
                    entered = admitted[int(f)][feasible[row, columns]]
                    counts["junction_pairs"] += len(admitted[int(f)]) - len(entered)
                offset = start + row * k_skill
                blocked.append((int(f), offset + entered, start))
                live_finals += [offset + int(k) for k in finals if len(entered) and reach[entered, k].any()]
        if not live_finals:
            counts["junction"] += 1
            return None
        live = {k: predict(task.conditions.effect[k], state) for k in live_finals}
        return _Node(node.names + (name,), task, live, admitted[-1] if not node.names else node.admitted_initial,
                     tuple(blocked), node.bound + self._bound[name])

    def _admitted(self, name: str, prediction: Prediction, cache: dict) -> np.ndarray:
        """Initial components of skill ``name`` (its own indices) whose precondition is likely at ``prediction``
        (:mod:`skillseq.selection`)."""
        key = (name, prediction.key)
        if key in cache:
            return cache[key]
        table = self._preconditions[name]
        free = self.options.free_gripper
        likely = np.ones(len(table.components), bool)
        if free is not None:
            likely &= table.free == (prediction.robot[7] >= free)
        for rows, distances in frame_distances(table.held, prediction):
            likely[rows] &= distances <= self._chi2[7]
        cache[key] = table.components[likely]
        return cache[key]

    def _goal_terms(self, prediction: Prediction, goal: Goal) -> float | None:
        """``Σ_o log N(x*_o | μ̂_o, Σ̂_o + Σ_tol)`` if every object goal (and the robot goal) is likely, else
        None."""
        total = 0.0
        for name, target in goal.objects.items():
            mean, covariance = prediction.objects[name]
            tolerance = target.tolerance_covariance
            d = len(tolerance)
            offset = manifold.log(mean, target.pose)[:d]
            distance, log_density = mahalanobis(offset, covariance[:d, :d] + tolerance)
            if distance > self._chi2[d]:
                return None
            total += log_density
        if goal.robot is not None:
            offset = manifold.log(prediction.robot, goal.robot)
            covariance = prediction.robot_cov + np.diag(gaussian.CONDITION_REGULARIZATION)
            if mahalanobis(offset, covariance)[0] > self._chi2[7]:
                return None
        return total

    def _start_bound(self, skill: Skill, state: State, admitted: np.ndarray) -> float:
        """``max_k log N(ξ_1 | μ̂_k, Σ̂_k)`` over the admitted initial components of the first skill (the
        Gaussians of :func:`start_model`)."""
        means, covariances = start_model(skill.model).global_gaussians(state.frame_poses(skill.frames))
        return float(gaussian.log_density_table(state.robot[None], means[admitted], covariances[admitted]).max())

    def _score(self, node: _Node, reached: dict[int, float], state: State, goal: Goal) -> Candidate | None:
        """Plan the composed model from the observed state to the goal (:mod:`skillseq.selection`) or None if infeasible.

        The plan runs on the components that the pruning left on some path from an admitted initial
        component to a goal-reaching final one (the same s* and score as the whole model with the pruned
        transitions removed, at a fraction of the cost)."""
        model = node.task.model
        log_init, log_trans, log_exit = model.log_parameters()
        for row, kept, start in node.blocked:
            values = log_trans[row, kept]
            log_trans[row, start:] = -np.inf
            log_trans[row, kept] = values
        np.fill_diagonal(log_trans, -np.inf)
        edges = np.isfinite(log_trans)
        begin = np.zeros(model.n_components, bool)
        begin[node.admitted_initial] = True
        begin &= np.isfinite(log_init)
        end = np.zeros(model.n_components, bool)
        end[list(reached)] = True
        keep = np.flatnonzero(closure(edges, begin) & closure(edges.T, end))
        if not len(keep):
            return None
        finals = end[keep]
        sub = TPHSMM(frames=model.frames, factor_frames=model.factor_frames[keep],
                     factor_means=model.factor_means[keep], factor_covariances=model.factor_covariances[keep], init=np.where(begin, model.init, 0.0)[keep],
                     trans=np.exp(log_trans[np.ix_(keep, keep)]), exit=np.where(end, model.exit, 0.0)[keep],
                     duration_mean=model.duration_mean[keep], duration_std=model.duration_std[keep],
                     mean_length=model.mean_length)
        horizon = model.mean_length
        poses = state.frame_poses(model.frames)
        means, covariances = sub.global_gaussians(poses)
        table = observation_log_emission(means, covariances, state.robot, goal.robot, horizon)
        start = state.robot[None]              # ξ_1 scored without the robot frame's factors (start_model)
        table[0] += (gaussian.log_density_table(start, *start_model(sub).global_gaussians(poses))[0]
                     - gaussian.log_density_table(start, means, covariances)[0])
        table[-1, finals] += [reached[int(k)] for k in keep[finals]]
        sub_init, sub_trans, sub_exit = sub.log_parameters()
        try:
            result = hsmm_viterbi(table, sub_init, sub_trans, sub_exit, sub.duration_log_pmf(horizon))
        except InfeasibleHorizon:
            return None
        path = keep[result.path]
        final = int(path[-1])
        robot_goal = goal.robot if goal.robot is not None else node.live[final].robot
        return Candidate(names=node.names, log_likelihood=float(result.log_likelihood), task=node.task,
                         goal_log_likelihood=float(reached[final]), final_component=final,
                         robot_goal=np.array(robot_goal, dtype=float), path=path)


def start_model(model: TPHSMM) -> TPHSMM:
    """``model`` with the factors in the robot frame r dropped from every component that has another factor:
    the Gaussians a candidate's start term ``log N(ξ_1 | μ̂_{s_1})`` is scored with.

    Frame r is the robot's pose at the skill's start, which for the first skill is ξ_1 itself: in every
    demonstration the start sits at r's origin, so an r factor of an initial component is a tight Gaussian
    around whatever ξ_1 is observed, and any skill with an r frame would explain any start (a Task-2 selection
    put pick·insert, frames {peg, r} and {r, g}, before grasp·drop by 25–30 nats of that). The other frames
    say whether ξ_1 suits the skill."""
    if ROBOT_FRAME not in model.frames:
        return model
    frames = model.factor_frames.copy()
    in_r = frames == model.frames.index(ROBOT_FRAME)
    others = ((frames >= 0) & ~in_r).any(axis=1)
    frames[in_r & others[:, None]] = -1
    return dataclasses.replace(model, factor_frames=frames)


def select_sequence(skills: Sequence[Skill] | SkillLibrary, state: State, goal: Goal | np.ndarray,
                    max_length: int = 4, options: SelectionOptions | None = None) -> Selection:
    """Choose skill sequences of at most ``max_length`` skills that take ``state`` to ``goal``, best first.

    Args:
        skills: the library (skills with condition models) or a :class:`SkillLibrary` (reuses its cache).
        state: the observed system state; it must hold every object the skills use.
        goal: a :class:`skillseq.goal.Goal` (robot state and/or object poses) or a final robot state ``(8,)``.
        max_length: the longest sequence considered (a skill may repeat).
        options: :class:`SelectionOptions` (only with a list of skills; a library has its own).
    Returns:
        :class:`Selection`: the :class:`Candidate` s best first (empty if none reaches the goal) and the
        search's :class:`SearchCounts`.
    Raises:
        InvalidInput: an empty library, duplicate names, a skill without condition models, a bad goal or
            ``max_length``.
        UnknownFrame: the goal names an object the state does not hold.
    """
    if isinstance(skills, SkillLibrary):
        if options is not None and options != skills.options:
            raise InvalidInput("options: a SkillLibrary carries its own options; pass them when creating it")
        library = skills
    else:
        library = SkillLibrary(skills, options)
    return library.select(state, goal, max_length)
