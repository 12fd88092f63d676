"""The four task sequences, scripted end to end (a1' and a2' for both flat states)."""

from __future__ import annotations

import pytest

from skillseq.sim import skills as sk
from skillseq.sim.scene import CapState
from skillseq.sim.tasks import run_scripted_task, sequence_for

SEQUENCES = list(sk.TASK_SEQUENCES)


def test_sequence_follows_inspection():
    assert sequence_for(CapState.STANDING, False) == "a1"
    assert sequence_for(CapState.FLAT_LEFT, False) == "a1_flat_left"
    assert sequence_for(CapState.STANDING, True) == "a2"
    assert sequence_for(CapState.FLAT_RIGHT, True) == "a2_flat_right"
    assert [s for s, _ in sk.TASK_SEQUENCES["a1_flat_left"]] == ["pick", "insert", "grasp", "re_orient", "grasp",
                                                                 "attach"]


@pytest.mark.parametrize("sequence", ["a1", "a1_flat_right", "a2", "a2_flat_left"])
def test_scripted_task_succeeds_once(sequence):
    run = run_scripted_task(sequence, seed=1)
    assert run.verdict, run.verdict.reason


@pytest.mark.slow
@pytest.mark.parametrize("sequence", SEQUENCES)
def test_scripted_task_succeeds_9_of_10(sequence):
    results = [run_scripted_task(sequence, seed) for seed in range(10)]
    ok = sum(bool(r.verdict) for r in results)
    print(f"{sequence}: {ok}/10")
    assert ok >= 9, [r.verdict.reason for r in results if not r.verdict]
