"""Every scripted skill instance succeeds from randomized precondition states (≥ 19/20), physically.

The default run does one seeded trial per instance; the 20-trial statistics are marked slow
(conftest.py). Trials use seeds 0..N−1 through ``ScriptedDemonstrator.prepare`` (random scene,
random start pose, prerequisite skills executed through the controller).
"""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.sim import skills as sk
from skillseq.sim.demonstrator import ScriptedDemonstrator

INSTANCES = [(skill, instance) for skill, instances in sk.SKILLS.items() for instance in instances]


def _successes(skill: str, instance: str, trials: int, seed0: int = 0) -> tuple[int, list[str]]:
    demonstrator = ScriptedDemonstrator()
    ok, failures = 0, []
    for seed in range(seed0, seed0 + trials):
        rng = np.random.default_rng(seed)
        ready = demonstrator.prepare(skill, instance, rng)
        if not ready:
            failures.append(f"seed {seed}: {ready.reason}")
            continue
        run = demonstrator.run_skill(skill, instance, rng)
        ok += bool(run.verdict)
        if not run.verdict:
            failures.append(f"seed {seed}: {run.verdict.reason}")
    return ok, failures


@pytest.mark.parametrize("skill,instance", INSTANCES, ids=[f"{s}-{i}" for s, i in INSTANCES])
def test_scripted_skill_succeeds_once(skill, instance):
    ok, failures = _successes(skill, instance, trials=1, seed0=100)
    assert ok == 1, failures


@pytest.mark.slow
@pytest.mark.parametrize("skill,instance", INSTANCES, ids=[f"{s}-{i}" for s, i in INSTANCES])
def test_scripted_skill_succeeds_19_of_20(skill, instance):
    ok, failures = _successes(skill, instance, trials=20)
    print(f"{skill}/{instance}: {ok}/20")
    assert ok >= 19, failures


def test_grasp_holds_by_friction_only():
    """A held cap is in contact with both pads and nothing else holds it: opening drops it."""
    demonstrator = ScriptedDemonstrator()
    rng = np.random.default_rng(3)
    demonstrator.prepare("grasp", "top", rng)
    assert demonstrator.run_skill("grasp", "top", rng).verdict
    cell = demonstrator.cell
    z_held = cell.object_pose("cap")[2]
    pose = cell.tcp_pose()
    demonstrator.move_to(pose, width=0.08, duration=0.4)
    assert cell.finger_contacts("cap") == (False, False)
    assert cell.object_pose("cap")[2] < z_held - 0.05  # it fell back onto the platform
