"""Learning without hand-tuning: instances found from the demonstrations, components allotted per branch,
K chosen by BIC, and every branch's reproduction ending on its instance's final pose (issue 12).

The full 20-seed statistics run with ``SKILLSEQ_SLOW=1`` (and as ``bench/branches.py``)."""

import os
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import skillseq as ss
from skillseq import synthetic
from skillseq.errors import InvalidInput
from skillseq.geometry import manifold, quaternion
from skillseq.models.initialization import allot_components, branch_kbins_labels
from skillseq.models.model_selection import find_branches
from skillseq.skill import local_trajectories

SLOW = os.environ.get("SKILLSEQ_SLOW") == "1"


@given(st.lists(st.integers(1, 40), min_size=1, max_size=6), st.integers(1, 80), st.integers(1, 4))
def test_allotment_sums_to_k_respects_the_minimum_and_follows_the_shares(sizes, n_components, minimum):
    if n_components < len(sizes):
        with pytest.raises(InvalidInput, match="cannot hold"):
            allot_components(sizes, n_components, minimum)
        return
    allotment = allot_components(sizes, n_components, minimum)
    assert allotment.sum() == n_components
    floor = min(minimum, n_components // len(sizes))
    assert np.all(allotment >= floor)
    # largest remainders: every branch is within one component of its exact proportional share
    share = floor + (n_components - floor * len(sizes)) * np.asarray(sizes) / np.sum(sizes)
    assert np.all(np.abs(allotment - share) < 1.0)


def test_branch_kbins_gives_each_branch_its_own_left_right_chain():
    lengths, branch_of_demo, allotment = [10, 7, 12, 9], [0, 1, 0, 1], [3, 4]
    labels = np.split(branch_kbins_labels(lengths, branch_of_demo, allotment), np.cumsum(lengths)[:-1])
    chains = {0: np.arange(0, 3), 1: np.arange(3, 7)}
    for demo_labels, branch in zip(labels, branch_of_demo):
        np.testing.assert_array_equal(np.unique(demo_labels), chains[branch])  # every component of its chain
        assert np.all(np.diff(demo_labels) >= 0)
        assert demo_labels[-1] == chains[branch][-1]                           # ends in its own last one


def _demos(n_instances, seed, per_instance=6):
    return synthetic.approach_demonstrations(per_instance * n_instances, synthetic.INSTANCES[:n_instances],
                                             seed=seed, max_yaw=np.pi)


@pytest.mark.parametrize("n_instances", [1, 2, 3, 4])
@pytest.mark.parametrize("frame_names", [("cap",), ("cap", "r")])
def test_instances_are_found_from_strongly_rotated_frames(n_instances, frame_names):
    for seed in range(3):
        demos = _demos(n_instances, seed)
        found = find_branches([local_trajectories(d, frame_names) for d in demos], seed=seed)
        assert found.n_branches == n_instances, (seed, [c.as_dict() for c in found.candidates])
        # the partition is the instances' (up to renaming)
        pairs = {(label, int(b)) for label, b in zip([d.label for d in demos], found.labels)}
        assert len(pairs) == n_instances


def _final_pose_error(skill, demos, instances, rng, n_frames):
    """Worst (position, angle) between each branch's reproduction end and its instance's true final pose,
    the branch ending in the final component its demonstrations end in (goal = that component's mean)."""
    ends = {}
    for demo, sequence in zip(demos, skill.training.sequences):
        ends.setdefault(demo.label, set()).add(int(sequence[-1]))
    assert all(len(finals) == 1 for finals in ends.values()), ends       # one final component per instance
    assert len({next(iter(f)) for f in ends.values()}) == len(instances)  # ... and its own
    worst = np.zeros(2)
    for _ in range(n_frames):
        yaw = rng.uniform(-np.pi, np.pi)
        cap = np.r_[rng.uniform([0.35, -0.2, 0.0], [0.65, 0.2, 0.0]), np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        state = ss.State(robot=synthetic.random_start_state(rng), objects={"cap": cap})
        means, _ = skill.global_gaussians(state)
        for instance in instances:
            final = next(iter(ends[instance.name]))
            end = skill.reproduce(state, goal=means[final]).states[-1]
            # the instance's grasp pose in the new frame, composed by hand: p = p_c + R_c p_g, q = q_c ⊗ q_g
            position = cap[:3] + quaternion.to_matrix(cap[3:7]) @ instance.grasp[:3]
            orientation = quaternion.multiply(cap[3:7], instance.grasp[3:7])
            angle = 2 * np.arccos(min(1.0, abs(float(np.dot(end[3:7] / np.linalg.norm(end[3:7]), orientation)))))
            worst = np.maximum(worst, [np.linalg.norm(end[:3] - position), angle])
    return worst


@pytest.mark.parametrize("n_instances", [2, 3])
def test_default_learning_finds_b_and_k_and_every_branch_ends_on_its_grasp(n_instances):
    instances = synthetic.INSTANCES[:n_instances]
    demos = _demos(n_instances, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        skill = ss.Skill.learn("grasp", demos, ["cap"], seed=1)
    info = skill.info
    assert info["branches"] == n_instances and info["branches_requested"] is None
    assert info["n_components_requested"] is None
    chosen = min(info["component_bic"], key=lambda pair: pair[1])[0]
    assert chosen == skill.model.n_components <= 16 * n_instances
    assert [c["B"] for c in info["branch_candidates"]][0] == 1
    position, angle = _final_pose_error(skill, demos, instances, np.random.default_rng(7), n_frames=4)
    assert position < 0.01 and angle < 0.05, (position, angle)


def test_giving_b_and_k_keeps_their_meaning():
    demos = _demos(2, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        skill = ss.Skill.learn("grasp", demos, ["cap"], n_components=9, branches=2, seed=0)
    assert skill.model.n_components == 9 and len(skill.model.final_components) == 2
    assert skill.info["branches_requested"] == 2 and "branch_candidates" not in skill.info
    assert "component_bic" not in skill.info
    # 9 components over two branches of six demonstrations each: 5 and 4, disjoint chains
    sequences = skill.training.sequences
    used = [set(np.concatenate([s for d, s in zip(demos, sequences) if d.label == name]).tolist())
            for name in ("top", "side")]
    assert not used[0] & used[1] and sorted(map(len, used)) == [4, 5]
    # each branch's final component lies on its demonstrations' final poses (cap frame, the only one)
    for name, instance in (("top", synthetic.TOP), ("side", synthetic.SIDE)):
        finals = {int(s[-1]) for d, s in zip(demos, sequences) if d.label == name}
        (final,) = finals
        mean = skill.model.factor_means[final, 0]
        assert np.linalg.norm(mean[:3] - instance.grasp[:3]) < 0.005
        assert manifold.orientation_angle(mean[:7], instance.grasp) < 0.02


def test_bad_branch_counts_are_refused():
    demos = _demos(2, seed=0, per_instance=2)
    for bad in (0, 5, 2.0, True):
        with pytest.raises(InvalidInput, match="branches"):
            ss.Skill.learn("grasp", demos, ["cap"], branches=bad)
    with pytest.raises(InvalidInput, match="n_components"):
        ss.Skill.learn("grasp", demos, ["cap"], n_components=0)


@pytest.mark.skipif(not SLOW, reason="20-seed statistics: set SKILLSEQ_SLOW=1 to run")
@pytest.mark.parametrize("n_instances", [2, 3, 4])
def test_statistics_over_20_seeds(n_instances):
    """True B in ≥ 95% of seeds; each branch within 1 cm and 0.05 rad in ≥ 95% of new frames."""
    instances = synthetic.INSTANCES[:n_instances]
    right, within, total = 0, 0, 0
    for seed in range(20):
        demos = _demos(n_instances, seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            skill = ss.Skill.learn("grasp", demos, ["cap"], seed=seed)
        if skill.info["branches"] != n_instances:
            continue
        right += 1
        rng = np.random.default_rng(10_000 + seed)
        for _ in range(5):
            position, angle = _final_pose_error(skill, demos, instances, rng, n_frames=1)
            within += position < 0.01 and angle < 0.05
            total += 1
    assert right >= 19
    assert within >= 0.95 * total
