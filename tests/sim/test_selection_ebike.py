"""Sequence selection with the seven e-bike skills of the main job (slow: learns them from the paper's
demonstration counts; the demonstrations come from the main job's cache or are generated, ~4 min).

The expected sequences are the hand-written rule's (`skillseq.sim.tasks.sequence_for`, the paper's task
logic), for Task-1 after the peg preparation pick·insert, which no goal can select (docs/selection.md).
"""

from __future__ import annotations

import numpy as np
import pytest

import skillseq as ss
from skillseq import experiment
from skillseq.sim import skills as sim_skills
from skillseq.sim.cell import Cell
from skillseq.sim.demonstrator import random_start_pose
from skillseq.sim.perception import Perception
from skillseq.sim.scene import CapState, sample_initial_state
from skillseq.sim.tasks import sequence_for

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def library() -> ss.SkillLibrary:
    skills = []
    for spec in experiment.SKILL_SPECS:
        demos, _ = experiment.demonstrations(spec, spec.demonstrations, 0, experiment.default_cache_dir())
        skills.append(experiment.learn(spec, demos, 0)[0])
    return ss.SkillLibrary(skills)


def test_the_selected_sequence_is_the_rules_for_every_cap(library: ss.SkillLibrary) -> None:
    cell = Cell()
    agree, states = 0, 60
    for seed in range(10_000, 10_000 + states):
        rng = np.random.default_rng(seed)
        cap_state, defective = list(CapState)[seed % 3], bool((seed // 3) % 2)
        initial = sample_initial_state(rng, cap_state=cap_state, defective=defective)
        cell.reset(initial)
        rule = [skill for skill, _ in sim_skills.TASK_SEQUENCES[sequence_for(cap_state, defective)]]
        robot = np.r_[random_start_pose(rng, rule[0]), initial.gripper_width]
        state = ss.State(robot, Perception(cell, seed).object_poses())
        key, names = experiment.select_task_sequence(library, state, defective)
        agree += list(names) == rule
        assert key is None or list(names) == [n for part in experiment.SEQUENCES[key] for n in part.split("·")]
    assert agree >= 0.99 * states
