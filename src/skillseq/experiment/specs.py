"""The paper's Tables I–III as data, and how this run learns, composes and executes them.

The cell's own facts (skill instances, the paper's frames, the task sequences and their instances) come
from :mod:`skillseq.sim.skills`; this module only adds what the paper's tables and this experiment choose.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from skillseq.models.learning import LearningOptions
from skillseq.planning.cascade import CascadeOptions
from skillseq.sim import skills as cell_skills


@dataclass(frozen=True)
class SkillSpec:
    """One row of the paper's Table I and how this run learns the skill.

    Attributes:
        name: skill name (a key of :data:`skillseq.sim.skills.SKILLS`).
        demonstrations: M_a; components: K_a.
        frames: task parameters used here (the paper's TP_a: :attr:`paper_frames`).
        paper_seconds: the paper's training times t(Θ_a), t(Γ_a) in seconds.
        paper_horizon, paper_times: Table II: T and t(s*), t(u*) in seconds (None where the paper has none).
    """

    name: str
    demonstrations: int
    components: int
    frames: tuple[str, ...]
    paper_seconds: tuple[float, float]
    paper_horizon: int | None = None
    paper_times: tuple[float, float] | None = None

    @property
    def instances(self) -> tuple[str, ...]:
        """The skill's instances in the cell (the paper's branches, B_a = their number)."""
        return cell_skills.SKILLS[self.name]

    @property
    def branches(self) -> int:
        """B_a of Table I."""
        return len(self.instances)

    @property
    def paper_frames(self) -> tuple[str, ...]:
        """The paper's TP_a (:data:`skillseq.sim.skills.FRAMES`)."""
        return cell_skills.FRAMES[self.name]

    @property
    def quick_demonstrations(self) -> int:
        """Demonstrations of a ``quick`` run: two per instance (a smoke test of the pipeline, not the paper)."""
        return 2 * self.branches


SKILL_SPECS: tuple[SkillSpec, ...] = (
    SkillSpec("grasp", 35, 28, ("cap",), (98, 18), 105, (1.5, 0.2)),
    SkillSpec("re_orient", 18, 12, ("cap", "r", "g"), (54, 12), 175, (0.6, 0.3)),
    SkillSpec("translate", 9, 8, ("cap", "r", "g"), (16, 4), 90, (0.1, 0.1)),
    SkillSpec("attach", 7, 6, ("cap", "g"), (12, 4)),
    SkillSpec("drop", 31, 18, ("cap", "r", "g"), (120, 18), 132, (0.9, 0.2)),
    SkillSpec("pick", 6, 5, ("peg", "r"), (9, 3), 135, (0.5, 0.3)),
    SkillSpec("insert", 5, 4, ("r", "g"), (10, 5), 116, (0.2, 0.2)),
)
"""Table I (with Table II's figures). insert uses {r, g} instead of the paper's {p, r} (package docstring)."""

LEARNING_OPTIONS = LearningOptions()
"""Passed to :meth:`Skill.learn`: the library's defaults, the branch-aware start for B > 1 (package docstring)."""


@dataclass(frozen=True)
class TaskSpec:
    """One row of the paper's Table III: a composed (sub-)sequence, the paper's figures for it, and the
    instances (first, last) whose demonstrations give the example start state and goal t(s*) is timed on."""

    skills: tuple[str, ...]
    paper: dict
    example: tuple[str, str]

    @property
    def name(self) -> str:
        """``"grasp·attach"`` etc."""
        return "·".join(self.skills)


TASK_SPECS: tuple[TaskSpec, ...] = (
    TaskSpec(("pick", "insert"), dict(K=11, E=10, K_i=1, K_f=1, T=216, compose=11, plan=0.1), ("peg", "peg")),
    TaskSpec(("grasp", "drop"), dict(K=100, E=92, K_i=4, K_f=12, T=214, compose=21, plan=1),
             ("flat_left", "flat_left")),
    TaskSpec(("grasp", "translate", "grasp", "drop"), dict(K=460, E=440, K_i=4, K_f=76, T=435, compose=57, plan=19),
             ("top", "side")),
    TaskSpec(("grasp", "attach"), dict(K=52, E=48, K_i=4, K_f=4, T=239, compose=10, plan=0.4), ("top", "top")),
    TaskSpec(("grasp", "re_orient", "grasp", "attach"), dict(K=492, E=487, K_i=4, K_f=80, T=521, compose=76, plan=17),
             ("flat_left", "top")),
)
"""Table III."""

COMPOSE_OPTIONS = CascadeOptions(transition_weighting="relative")
"""Passed to :meth:`Task.compose` (package docstring)."""

SEQUENCES: dict[str, tuple[str, ...]] = {
    "a1": ("pick·insert", "grasp·attach"),
    "a1'": ("pick·insert", "grasp·re_orient·grasp·attach"),
    "a2": ("grasp·translate·grasp·drop",),
    "a2'": ("grasp·drop",),
}
"""The paper's four task sequences as the composed sub-sequences (names of :data:`TASK_SPECS`) they are
executed by, in order."""

VARIANTS: dict[str, tuple[str, ...]] = {"a1": ("a1",), "a1'": ("a1_flat_left", "a1_flat_right"), "a2": ("a2",),
                                        "a2'": ("a2_flat_left", "a2_flat_right")}
"""The cell's task sequences (keys of :data:`skillseq.sim.skills.TASK_SEQUENCES`, which fix the cap state and
the instances) of each paper sequence."""


def skill_names(sequence: str) -> tuple[str, ...]:
    """The skills of a paper sequence (a key of :data:`SEQUENCES`), in order."""
    return tuple(name for part in SEQUENCES[sequence] for name in part.split("·"))


def paper_sequence(variant: str) -> str:
    """The paper sequence (key of :data:`SEQUENCES`) a cell task sequence belongs to."""
    return next(key for key, variants in VARIANTS.items() if variant in variants)


VIDEO = dict(fps=8, width=320, height=240, shadows=False)
"""Frame rate, size and shadows of the two execution videos (a frame costs 0.1 s to render on the CPU)."""


def default_cache_dir() -> Path:
    """``$SKILLSEQ_CACHE`` or ``$XDG_CACHE_HOME/skillseq`` (``~/.cache/skillseq``), then ``demonstrations/``."""
    root = os.environ.get("SKILLSEQ_CACHE") or (Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                                                / "skillseq")
    return Path(root) / "demonstrations"
