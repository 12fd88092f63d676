"""Learned skills in the cell: a skill learned from scripted demonstrations reproduces (Alg. 2 with one
skill) from a fresh precondition state and passes its success predicate; the task statistics of the
main job (``skillseq demo``) are marked slow.

The default run learns pick from three demonstrations (about 10 s). The slow statistics run the whole
experiment (10 trials per sequence, several minutes each) and hold the levels docs/experiment.md reports.
"""

from __future__ import annotations

import numpy as np
import pytest

import skillseq as ss
from skillseq.sim.demonstrator import ScriptedDemonstrator, generate_demonstrations
from skillseq.sim.environment import SimEnvironment
from skillseq.sim.perception import PerceptionNoise
from skillseq.sim.predicates import skill_succeeded


def test_learned_pick_picks_the_peg_from_a_new_state():
    demos = generate_demonstrations("pick", count=3, seed=0, progress=False)
    skill = ss.Skill.learn("pick", demos, ["peg", "r"], n_components=5, seed=0)
    demonstrator = ScriptedDemonstrator()
    assert demonstrator.prepare("pick", "peg", np.random.default_rng(12_345))
    start = {name: demonstrator.cell.object_pose(name) for name in ("cap", "peg")}
    started_at = demonstrator.cell.time
    env = SimEnvironment.wrap(demonstrator.cell, demonstrator.controller, seed=1, noise=PerceptionNoise.none())
    state = env.observe()
    means, _ = skill.global_gaussians(state)
    result = ss.execute(ss.Task.compose([skill]), env, goal=means[skill.model.final_components[0]])
    verdict = skill_succeeded(env.cell, "pick", "peg", start, started_at)
    assert verdict, verdict.reason
    assert result.steps[0].result.info["max_error"] < 0.02       # the impedance controller follows the LQT


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    from skillseq.experiment import run_experiment

    def run(**options):
        out = tmp_path_factory.mktemp("experiment")
        return run_experiment(out, seed=0, trials=10, progress=False, **options)
    return run


@pytest.mark.slow
def test_task2_succeeds_9_of_10_with_the_papers_perception_noise(experiment):
    result = experiment()
    print(result.markdown)
    for sequence in ("a2", "a2'"):
        successes, trials = result.successes(sequence)
        assert successes >= 9 and trials == 10, (sequence, successes)


@pytest.mark.slow
def test_every_sequence_succeeds_9_of_10_with_5_mm_perception_noise(experiment):
    result = experiment(noise=PerceptionNoise.per_observation(0.005, np.deg2rad(1.5)))
    print(result.markdown)
    for sequence in ("a1", "a1'", "a2", "a2'"):
        successes, trials = result.successes(sequence)
        assert successes >= 9 and trials == 10, (sequence, successes)
