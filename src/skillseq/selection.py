"""Choosing the skill sequence from a skill library, the observed state and a goal (beyond the paper).

    candidates = select_sequence(skills, state, Goal(objects={"cap": ObjectGoal(container, 0.05)}))
    best = candidates[0]
    best.names, best.log_likelihood   # ("grasp", "drop"), the score (below)
    best.task.plan(state, goal=best.robot_goal)

In the paper the user gives the sequence a*. Here a best-first enumeration over sequences of the library's
skills (a skill may repeat) of at most ``max_length`` skills chooses it, with the models the skills already
have (paper §V-B):

* **prediction** — after a prefix a_1..a_n, composed by Alg. 1 (:class:`skillseq.task.Task`), every final
  component k_f of the composed model predicts where each entity ends, its effect model
  ``Γ̂_1T(k_f)[o][p]``, a Gaussian seen from frame p of the *observed* initial state; the prediction used is
  the most certain frame's (smallest pose log det, as the anchor of eq. (5)), pushed to the world,
  ``N(μ̂_o, Σ̂_o)``. Entities the prefix does not move stay where they were observed.
* **precondition pruning** — skill a may follow k_f only through initial components k_i whose precondition
  ``Γ_1(k_i)`` fits the predicted state. The gripper opening splits preconditions into empty-hand starts
  (mean opening ≥ :attr:`SelectionOptions.free_gripper`) and held ones; the predicted hand must be in the
  same class. A *held* start must be likely in every frame p of ``Γ_1(k_i)``: the predicted robot state
  seen from the predicted pose of p, ``N(f⁻¹_{X̂_p}(μ̂_r), Σ_loc)`` with Σ_loc the robot's and the frame's
  predicted covariances in p (first order), against ``N(μ_1, Σ_1)``: squared Mahalanobis distance of the mean
  offset under ``Σ_1 + Σ_loc`` at most the χ²₇ quantile ``1 − α`` (:attr:`SelectionOptions.significance`).
  An *empty-hand* start is not tested for its pose (the hand can move anywhere first; such demonstrations
  started wherever the teacher put the robot, which the few demonstrations per component fit far too
  tightly): every branch stays live, and the held starts of the skills after it prune the branches that do
  not fit the objects (a flat grasp of a standing cap leaves the hand where drop was never demonstrated to
  start). The plan's first emission then compares ξ_1 with the admitted components.
* **eq. (4) feasibility** — a pair (k_f, k_i) into a held start must also survive the junction: its weight
  under the paper's softmax of eq. (4) over a's initial components at least ρ
  (:attr:`SelectionOptions.junction_ratio`; empty-hand starts are exempt for the reason above). This only
  removes pairs, never a whole skill: eq. (4)'s costs have no absolute scale (docs/selection.md). Final
  components of a only count when reachable in a's transition graph from an entered k_i.
* **goal** — a prefix reaches the goal in a live final component whose predicted object poses are likely at
  the goal's (``N(x*_o | μ̂_o, Σ̂_o + Σ_tol)``, χ² test at ``α`` in 3 or 6 dimensions, :mod:`skillseq.goal`)
  and, with a robot goal, whose predicted robot state is likely at ξ_T (χ²₇).
* **score** — the composed model's plan (eq. (3), the modified Viterbi over ``T = Σ T̄_{a_n}`` steps) from
  the observed ξ_1, with ξ_T observed if the goal has one, and the object-goal log-likelihoods
  ``Σ_o log N(x*_o | μ̂_o(k), Σ̂_o(k) + Σ_tol)`` added at the last step of every final component k
  (components the pruning removed, initial or final, get −∞ there)::

      score(a*) = max_s [ log π_{s_1} + log N(ξ_1 | μ̂_{s_1}) + Σ segments (log p(d) + log a) + log ε_{s_T}
                          + log N(ξ_T | μ̂_{s_T}) + Σ_o log N(x*_o | μ̂_o(s_T), Σ̂_o(s_T) + Σ_tol) ]

  Every candidate scores the same observed quantities (ξ_1, the goal) as densities in the same spaces under
  its own normalized model, so scores of sequences of different lengths are comparable log-likelihoods; a
  longer sequence pays for every extra segment (duration and transition probabilities ≤ 1) and wins only
  if its models explain the start or the goal better. The score is the best path's (Viterbi), not the
  marginal over paths.

Composed prefixes do not depend on the state: a :class:`SkillLibrary` caches them (and the skills'
reachability) across calls, so repeated selections from new states only evaluate Gaussians and plan.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from skillseq.errors import InfeasibleHorizon, InvalidInput, UnknownFrame
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold
from skillseq.goal import Goal
from skillseq.models.conditions import FrameGaussians
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.cascade import CascadeOptions, cascade, resolve_frame
from skillseq.planning.plan import observation_log_emission
from skillseq.planning.viterbi import hsmm_viterbi
from skillseq.skill import Skill
from skillseq.state import GLOBAL_FRAME, ROBOT_FRAME, State
from skillseq.stats import gaussian
from skillseq.task import Task


@dataclass(frozen=True)
class SelectionOptions:
    """How :func:`select_sequence` prunes and composes (module docstring).

    Attributes:
        significance: α in (0, 1): a precondition or goal counts as likely unless its χ² p-value is below α.
        junction_ratio: ρ in (0, 1]: eq. (4) keeps a (final, initial) pair whose softmax weight is at least ρ.
        free_gripper: gripper opening (m) that separates empty-hand starts (at least this wide) from held ones;
            None: every precondition is tested as a held one (pose in every frame).
        cascade: how prefixes are composed (default: the paper's eq. (4) softmax, so that every candidate's
            plan is a normalized probability and scores compare across sequences).
    """

    significance: float = 1e-3
    junction_ratio: float = 1e-6
    free_gripper: float | None = 0.06
    cascade: CascadeOptions = field(default_factory=CascadeOptions)

    def __post_init__(self) -> None:
        if not (isinstance(self.significance, (int, float)) and 0 < self.significance < 1):
            raise InvalidInput(f"significance: must be in (0, 1), got {self.significance!r}")
        if not (isinstance(self.junction_ratio, (int, float)) and 0 < self.junction_ratio <= 1):
            raise InvalidInput(f"junction_ratio: must be in (0, 1], got {self.junction_ratio!r}")
        if self.free_gripper is not None and not (isinstance(self.free_gripper, (int, float))
                                                  and np.isfinite(self.free_gripper)):
            raise InvalidInput(f"free_gripper: must be a width in metres or None, got {self.free_gripper!r}")
        if not isinstance(self.cascade, CascadeOptions):
            raise InvalidInput(f"cascade: must be a CascadeOptions, got {type(self.cascade).__name__}")


@dataclass(frozen=True, eq=False)
class Candidate:
    """A skill sequence that reaches the goal, with its score and composed task.

    Attributes:
        names: the skills' names in order.
        log_likelihood: the score: the log-likelihood of the scoring plan, object-goal terms included (module
            docstring).
        task: the composed :class:`Task`, ready to plan or execute.
        goal_log_likelihood: the object-goal part of the score at the plan's final component (0 without).
        final_component: the composed model's component s*_T.
        robot_goal: ``(8,)`` the goal's robot state, or else the predicted final robot state of s*_T — what
            to pass as ``goal`` to :meth:`Task.plan` / :func:`skillseq.execute`.
        path: ``(T,)`` s* of the scoring plan.
    """

    names: tuple[str, ...]
    log_likelihood: float
    task: Task
    goal_log_likelihood: float
    final_component: int
    robot_goal: np.ndarray
    path: np.ndarray


@dataclass(frozen=True)
class SearchCounts:
    """What one selection did: (prefix, next skill) pairs ``considered``; of those, pruned because no
    precondition was likely (``precondition``) or no pair survived eq. (4) (``junction``); (final, initial)
    pairs whose preconditions were likely but eq. (4) removed (``junction_pairs``); prefixes that
    were ``composed`` in this call or taken from the cache (``cached``); ``goal_unreached`` surviving
    prefixes whose effects do not reach the goal (expanded further, not scored); goal-reaching prefixes
    not planned because an upper bound of their score was below the best score found (``bounded``);
    ``planned`` candidates and ``infeasible`` plans among them (no path of T steps)."""

    considered: int = 0
    precondition: int = 0
    junction: int = 0
    junction_pairs: int = 0
    composed: int = 0
    cached: int = 0
    goal_unreached: int = 0
    bounded: int = 0
    planned: int = 0
    infeasible: int = 0


@dataclass(frozen=True, eq=False)
class Selection(Sequence):
    """The candidates best first (indexable and iterable like a tuple) and the search's :class:`SearchCounts`."""

    candidates: tuple[Candidate, ...]
    counts: SearchCounts

    def __getitem__(self, index):
        return self.candidates[index]

    def __len__(self) -> int:
        return len(self.candidates)

    def __iter__(self) -> Iterator[Candidate]:
        return iter(self.candidates)


@dataclass(frozen=True, eq=False)
class _Prediction:
    """Predicted world state after a final component: robot ``N(mean (8,), cov (7, 7))`` and every object's
    ``(pose (7,), cov (6, 6))`` (observed objects not moved have zero covariance)."""

    robot: np.ndarray
    robot_cov: np.ndarray
    objects: dict[str, tuple[np.ndarray, np.ndarray]]
    local: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)   # robot seen from a frame

    @property
    def key(self) -> bytes:
        """Identical predictions (common: copies whose effects are anchored alike) share precondition tests."""
        parts = [self.robot, self.robot_cov] + [array for name in sorted(self.objects) for array in self.objects[name]]
        return b"".join(np.round(part, 12).tobytes() for part in parts)

    def seen_from(self, frame: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The predicted robot state in ``frame`` with the robot's and the frame's covariances (first order),
        or None when the state lacks the frame's object."""
        if frame not in self.local:
            if frame == GLOBAL_FRAME:
                pose, pose_cov = frame_ops.IDENTITY_POSE, np.zeros((6, 6))
            elif frame in self.objects:
                pose, pose_cov = self.objects[frame]
            else:
                return None
            mean, covariance = gaussian.to_local(self.robot, self.robot_cov, pose)
            jacobian = frame_ops.tangent_jacobian(pose, 7)
            covariance = covariance.copy()
            covariance[:6, :6] += jacobian.T @ pose_cov @ jacobian
            self.local[frame] = (mean, covariance)
        return self.local[frame]


@dataclass(frozen=True, eq=False)
class _Preconditions:
    """A skill's Γ_1 stacked for the tests: its initial components, which of them start with an empty hand
    (``free``), and per frame (→ rows, means, covariances) the entries of the others (``held``)."""

    components: np.ndarray
    free: np.ndarray
    held: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]

    @classmethod
    def of(cls, skill: Skill, free_gripper: float | None) -> _Preconditions:
        components = skill.conditions.initial_components
        entries = [skill.conditions.precondition[int(k)] for k in components]
        free = np.array([free_gripper is not None and by_frame[GLOBAL_FRAME].mean[7] >= free_gripper
                         for by_frame in entries], bool)
        held = [(index, p) for index, by_frame in enumerate(entries) if not free[index] for p in by_frame]
        tables = {}
        for p in dict.fromkeys(q for _, q in held):
            rows = np.array([index for index, q in held if q == p])
            tables[p] = (rows, np.stack([entries[i][p].mean for i in rows]),
                         np.stack([entries[i][p].covariance for i in rows]))
        return cls(components, free, tables)


@dataclass(frozen=True, eq=False)
class _Node:
    """A surviving prefix in one selection: its task, the live final components with their predictions, the
    first skill's admitted initial components, the transitions the pruning removed (``(row, kept columns,
    first column of the next copies)`` per final component of every junction) and ``bound``, an upper bound
    of the path log-probability through its skills (:meth:`SkillLibrary._path_bound`)."""

    names: tuple[str, ...]
    task: Task | None
    live: dict[int, _Prediction]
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
        self._reach = {name: _reachability(skill.model.trans) for name, skill in self.skills.items()}
        self._bound = {name: _path_bound(skill) for name, skill in self.skills.items()}
        self._preconditions = {name: _Preconditions.of(skill, self.options.free_gripper)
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
        observed = _Prediction(state.robot, np.zeros((7, 7)),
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
        live = {k: _predict(task.conditions.effect[k], state) for k in live_finals}
        return _Node(node.names + (name,), task, live, admitted[-1] if not node.names else node.admitted_initial,
                     tuple(blocked), node.bound + self._bound[name])

    def _admitted(self, name: str, prediction: _Prediction, cache: dict) -> np.ndarray:
        """Initial components of skill ``name`` (its own indices) whose precondition is likely at ``prediction``
        (module docstring)."""
        key = (name, prediction.key)
        if key in cache:
            return cache[key]
        table = self._preconditions[name]
        free = self.options.free_gripper
        likely = np.ones(len(table.components), bool)
        if free is not None:
            likely &= table.free == (prediction.robot[7] >= free)
        for rows, distances in _frame_distances(table.held, prediction):
            likely[rows] &= distances <= self._chi2[7]
        cache[key] = table.components[likely]
        return cache[key]

    def _goal_terms(self, prediction: _Prediction, goal: Goal) -> float | None:
        """``Σ_o log N(x*_o | μ̂_o, Σ̂_o + Σ_tol)`` if every object goal (and the robot goal) is likely, else
        None."""
        total = 0.0
        for name, target in goal.objects.items():
            mean, covariance = prediction.objects[name]
            tolerance = target.tolerance_covariance
            d = len(tolerance)
            offset = manifold.log(mean, target.pose)[:d]
            distance, log_density = _mahalanobis(offset, covariance[:d, :d] + tolerance)
            if distance > self._chi2[d]:
                return None
            total += log_density
        if goal.robot is not None:
            offset = manifold.log(prediction.robot, goal.robot)
            covariance = prediction.robot_cov + np.diag(gaussian.CONDITION_REGULARIZATION)
            if _mahalanobis(offset, covariance)[0] > self._chi2[7]:
                return None
        return total

    def _start_bound(self, skill: Skill, state: State, admitted: np.ndarray) -> float:
        """``max_k log N(ξ_1 | μ̂_k, Σ̂_k)`` over the admitted initial components of the first skill."""
        means, covariances = skill.global_gaussians(state)
        return float(gaussian.log_density_table(state.robot[None], means[admitted], covariances[admitted]).max())

    def _score(self, node: _Node, reached: dict[int, float], state: State, goal: Goal) -> Candidate | None:
        """Plan the composed model from the observed state to the goal (module docstring) or None if infeasible.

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
        keep = np.flatnonzero(_closure(edges, begin) & _closure(edges.T, end))
        if not len(keep):
            return None
        finals = end[keep]
        sub = TPHSMM(frames=model.frames, factor_frames=model.factor_frames[keep],
                     factor_means=model.factor_means[keep], factor_covariances=model.factor_covariances[keep], init=np.where(begin, model.init, 0.0)[keep],
                     trans=np.exp(log_trans[np.ix_(keep, keep)]), exit=np.where(end, model.exit, 0.0)[keep],
                     duration_mean=model.duration_mean[keep], duration_std=model.duration_std[keep],
                     mean_length=model.mean_length)
        horizon = model.mean_length
        means, covariances = sub.global_gaussians(state.frame_poses(model.frames))
        table = observation_log_emission(means, covariances, state.robot, goal.robot, horizon)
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


# ------------------------------------------------------------------------------------------------
# predictions and tests


def _predict(effect: dict[str, FrameGaussians], state: State) -> _Prediction:
    """World prediction from one final component's effect model Γ̂_1T(k_f) and the observed initial state."""
    objects = {name: (pose, np.zeros((6, 6))) for name, pose in state.objects.items()}
    robot, robot_cov = state.robot, np.zeros((7, 7))
    for entity, by_frame in effect.items():
        anchor, _ = resolve_frame(entity, effect, {}, "select_sequence")
        entry = by_frame[anchor]
        frame = state.frame_poses([anchor])[anchor]
        mean, covariance = gaussian.transform(entry.mean, entry.covariance, frame)
        if entity == ROBOT_FRAME:
            robot, robot_cov = mean, covariance
        else:
            objects[entity] = (mean, covariance)
    return _Prediction(robot, robot_cov, objects)


def _frame_distances(tables: dict, prediction: _Prediction) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Per frame of ``tables`` (frame → rows, means, covariances): the rows and the squared Mahalanobis
    distances of the predicted robot state seen from the frame under ``N(μ_1, Σ_1 + Σ_loc)`` (+inf where the
    state lacks the frame's object)."""
    for frame, (rows, means, covariances) in tables.items():
        seen = prediction.seen_from(frame)
        if seen is None:
            yield rows, np.full(len(rows), np.inf)
            continue
        local, local_cov = seen
        offsets = manifold.log(means, np.broadcast_to(local, means.shape))
        factors = np.linalg.cholesky(covariances + local_cov)
        whitened = np.linalg.solve(factors, offsets[..., None])[..., 0]
        yield rows, np.sum(whitened ** 2, axis=-1)


def _mahalanobis(offset: np.ndarray, covariance: np.ndarray) -> tuple[float, float]:
    """``(d², log N(offset | 0, Σ))`` of a tangent offset ``(d,)`` under ``Σ (d, d)``."""
    factor = gaussian.cholesky(covariance)
    whitened = np.linalg.solve(factor, offset)
    distance = float(whitened @ whitened)
    log_det = 2.0 * float(np.sum(np.log(np.diag(factor))))
    return distance, -0.5 * (len(offset) * np.log(2 * np.pi) + log_det + distance)


def _path_bound(skill: Skill) -> float:
    """An upper bound of the log-probability a path through ``skill`` contributes inside any composed model:
    ``max over component paths of Σ max_d log p_k(d) + Σ log a + log ε`` (entry weight ≤ 1 taken as 1,
    durations truncated at the skill's own mean length, the shortest horizon it appears in)."""
    model = skill.model
    log_init, log_trans, log_exit = model.log_parameters()
    np.fill_diagonal(log_trans, -np.inf)
    stay = model.duration_log_pmf(model.mean_length).max(axis=1)
    best = np.where(np.isfinite(log_init), stay, -np.inf)
    for _ in range(model.n_components):            # Bellman-Ford on the max-product semiring; all weights ≤ 0
        grown = np.maximum(best, np.max(best[:, None] + log_trans, axis=0) + stay)
        if np.array_equal(grown, best):
            break
        best = grown
    return float(np.max(best + log_exit))


def _closure(edges: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: the seeds and every component reachable from them along ``edges`` ``(K, K)``."""
    seen = seeds.copy()
    frontier = np.flatnonzero(seeds)
    while len(frontier):
        fresh = edges[frontier].any(axis=0) & ~seen
        seen |= fresh
        frontier = np.flatnonzero(fresh)
    return seen


def _reachability(trans: np.ndarray) -> np.ndarray:
    """``(K, K)`` bool: component j is reachable from i (including i itself) in the transition graph."""
    reach = (np.asarray(trans) > 0) | np.eye(len(trans), dtype=bool)
    while True:
        grown = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
        if np.array_equal(grown, reach):
            return reach
        reach = grown
