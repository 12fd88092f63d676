"""What sequence selection takes and gives: its options, the candidates, the search's counts."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.planning.cascade import CascadeOptions
from skillseq.task import Task


@dataclass(frozen=True)
class SelectionOptions:
    """How :func:`~skillseq.selection.select_sequence` prunes and composes (:mod:`skillseq.selection`).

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
        log_likelihood: the score: the log-likelihood of the scoring plan, object-goal terms included
            (:mod:`skillseq.selection`).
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
