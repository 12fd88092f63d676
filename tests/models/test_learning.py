import warnings

import numpy as np
import pytest

from skillseq import synthetic
from skillseq.errors import NotEnoughData
from skillseq.geometry import frames, manifold
from skillseq.models.learning import learn_tphsmm
from tests.conftest import baxter_demonstrations


def _local(demos, names):
    return [np.stack([frames.to_local(d.frame_pose(n), d.robot) for n in names], axis=1) for d in demos]


@pytest.fixture(scope="module")
def baxter_result():
    demos = baxter_demonstrations()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no dead or removed component, EM converges
        result = learn_tphsmm(_local(demos, ["valve", "target"]), ["valve", "target"], 12, seed=0)
    return demos, result


def test_baxter_em_log_likelihood_rises_monotonically(baxter_result):
    _, result = baxter_result
    gains = np.diff(result.log_likelihoods)
    assert np.all(gains >= -1e-7 * np.abs(result.log_likelihoods[1:])), gains
    assert result.log_likelihoods[-1] > result.log_likelihoods[0] + 100
    assert result.converged


def test_baxter_every_component_is_used(baxter_result):
    _, result = baxter_result
    assert result.model.n_components == 12
    used = np.unique(np.concatenate(result.sequences))
    np.testing.assert_array_equal(used, np.arange(12))
    np.testing.assert_array_equal(result.model.initial_components, [0])
    assert np.all(np.diag(result.model.trans) == 0)
    np.testing.assert_allclose(result.model.trans.sum(axis=1) + result.model.exit, 1.0, atol=1e-12)


def test_baxter_global_gaussians_lie_along_each_demo(baxter_result):
    demos, result = baxter_result
    for demo in demos:
        spread = np.sqrt(np.mean(np.sum((demo.robot[:, :3] - demo.robot[:, :3].mean(axis=0)) ** 2, axis=1)))
        means, _ = result.model.global_gaussians({"valve": demo.objects["valve"][0], "target": demo.objects["target"][0]})
        nearest = np.min(np.linalg.norm(demo.robot[:, None, :3] - means[None, :, :3], axis=2), axis=1)
        assert nearest.mean() < 0.2 * spread, (nearest.mean(), spread)


def test_durations_are_proper_and_floored(baxter_result):
    """Check 14."""
    _, result = baxter_result
    model = result.model
    assert np.all(model.duration_std >= 2.0)
    assert np.all(model.duration_mean >= 1.0)
    np.testing.assert_allclose(np.exp(model.duration_log_pmf(200)).sum(axis=1), 1.0, atol=1e-12)
    lengths = [sum(1 for _ in s) for s in result.sequences]
    assert model.mean_length == round(np.mean(lengths))


def test_learning_is_deterministic_given_the_seed():
    demos = synthetic.approach_demonstrations(6, (synthetic.TOP, synthetic.SIDE), seed=3)
    local = _local(demos, ["cap"])
    first = learn_tphsmm(local, ["cap"], 6, seed=7, branches=2).model
    second = learn_tphsmm(local, ["cap"], 6, seed=7, branches=2).model
    for name in ("factor_means", "factor_covariances", "init", "trans", "exit", "duration_mean"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


def test_single_branch_learns_a_left_right_chain():
    demos = synthetic.approach_demonstrations(5, (synthetic.TOP,), seed=1)
    model = learn_tphsmm(_local(demos, ["cap", "r"]), ["cap", "r"], 5, seed=0).model
    np.testing.assert_array_equal(model.init, [1, 0, 0, 0, 0])
    np.testing.assert_allclose(model.trans, np.eye(5, k=1), atol=1e-12)
    np.testing.assert_array_equal(model.final_components, [4])


def test_two_instances_learn_two_branches():
    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)
    result = learn_tphsmm(_local(demos, ["cap"]), ["cap"], 8, seed=0, branches=2)
    model = result.model
    assert len(model.final_components) == 2
    by_label = {label: set(np.concatenate([s for d, s in zip(demos, result.sequences) if d.label == label]).tolist())
                for label in ("top", "side")}
    assert not by_label["top"] & by_label["side"], by_label   # the branches share no component
    final_by_label = {label: by_label[label] & set(model.final_components.tolist()) for label in by_label}
    assert all(len(f) == 1 for f in final_by_label.values()), final_by_label
    for demo, sequence in zip(demos, result.sequences):
        means, _ = model.global_gaussians({"cap": demo.objects["cap"][0]})
        # from the pre-grasp on (the start is random), every sample is close to its decoded component
        approach = slice(int(0.55 * len(sequence)), None)
        distance = np.linalg.norm(demo.robot[approach, :3] - means[sequence[approach], :3], axis=1)
        assert distance.mean() < 0.02, distance.mean()
        instance = synthetic.TOP if demo.label == "top" else synthetic.SIDE
        goal = frames.to_world(demo.objects["cap"][0], instance.grasp)
        final = next(iter(final_by_label[demo.label]))
        assert np.linalg.norm(means[final, :3] - goal[:3]) < 0.01
        assert manifold.orientation_angle(means[final, :7], goal) < 0.05


def test_too_little_data_is_refused():
    demos = synthetic.approach_demonstrations(2, seed=0, n_samples=20)   # 16..24 samples each
    local = _local(demos, ["cap"])
    with pytest.raises(NotEnoughData, match="fewer than the 50 components"):
        learn_tphsmm(local, ["cap"], 50)
    with pytest.raises(NotEnoughData, match=r"demonstration \d has \d+ samples, fewer than the 30 components"):
        learn_tphsmm(local, ["cap"], 30)
