"""Cascade of TP-HSMMs (Alg. 1, docs/theory.md §11), eq. (4) and eq. (5): checks 10–12 of docs/theory.md §16."""

import dataclasses

import numpy as np
import pytest

from skillseq.errors import UnknownFrame
from skillseq.geometry import frames as frame_ops
from skillseq.models.conditions import (ConditionModels, Gaussian, condition_frames, effect_entities,
                                        effect_frames)
from skillseq.models.tphsmm import TPHSMM, Provenance
from skillseq.planning.cascade import CascadeOptions, cascade, junction_costs, resolve_frame
from skillseq.stats import gaussian, kl
from tests.conftest import random_poses, random_robot_states, random_spd

BROAD = 1.0      # variance of an uninformative condition entry
TINY = 1e-8      # variance of an (almost) exact prediction


def chain_model(name, branches, length, skill_frames, rng, mean_length=60, world=None):
    """``branches`` disjoint left-right chains of ``length`` components, one factor per frame.

    The factors of a component are one random world state seen from the frame poses ``world`` (as a
    model learned with frames there would have them), so that their product is well conditioned near
    those frames; ``world`` defaults to random poses.
    """
    k = branches * length
    trans, exit_ = np.zeros((k, k)), np.zeros(k)
    init = np.zeros(k)
    for b in range(branches):
        first = b * length
        init[first] = 1.0 / branches
        for i in range(first, first + length - 1):
            trans[i, i + 1] = 1.0
        exit_[first + length - 1] = 1.0
    n_frames = len(skill_frames)
    world = {p: random_poses(rng, 1)[0] for p in skill_frames} if world is None else world
    poses = np.stack([frame_ops.IDENTITY_POSE if p == "g" else world[p] for p in skill_frames])
    states = random_robot_states(rng, k)
    means = frame_ops.to_local(poses[None], states[:, None])
    covariances = np.stack([random_spd(rng, 7, 1e-3) for _ in range(k * n_frames)]).reshape(k, n_frames, 7, 7)
    return TPHSMM(frames=tuple(skill_frames), factor_frames=np.tile(np.arange(n_frames), (k, 1)),
                  factor_means=means, factor_covariances=covariances, init=init, trans=trans, exit=exit_,
                  duration_mean=np.full(k, mean_length / length), duration_std=np.full(k, 2.0),
                  mean_length=mean_length, provenance=tuple(Provenance(0, name, i) for i in range(k)))


def random_gaussian(rng, point_dim, variance=None):
    mean = random_robot_states(rng, 1)[0] if point_dim == 8 else random_poses(rng, 1)[0]
    covariance = random_spd(rng, point_dim - 1, 1e-2) if variance is None else variance * np.eye(point_dim - 1)
    return Gaussian(mean, covariance)


def random_conditions(model, rng):
    """Γ with random entries on the frame sets of docs/theory.md §7."""
    tp = model.frames
    return ConditionModels(
        precondition={int(k): {p: random_gaussian(rng, 8) for p in condition_frames(tp)}
                      for k in model.initial_components},
        final={int(k): {p: random_gaussian(rng, 8) for p in condition_frames(tp)} for k in model.final_components},
        effect={int(k): {o: {p: random_gaussian(rng, 8 if o == "r" else 7) for p in effect_frames(tp)}
                         for o in effect_entities(tp)} for k in model.final_components})


def skill(name, branches, length, skill_frames, rng, mean_length=60):
    model = chain_model(name, branches, length, skill_frames, rng, mean_length)
    return model, random_conditions(model, rng)


def test_check_10_sizes_and_stochastic_rows_of_two_chains(rng):
    first, gamma1 = skill("a", 1, 3, ("cap",), rng)
    second, gamma2 = skill("b", 1, 2, ("cap", "g"), rng)
    result = cascade(first, gamma1, second, gamma2, 1, "b")
    model = result.model
    assert model.n_components == 5
    np.testing.assert_array_equal(model.init, [1, 0, 0, 0, 0])
    np.testing.assert_array_equal(model.initial_components, first.initial_components)
    np.testing.assert_array_equal(model.final_components, [3 + 1])
    assert model.trans[2, 3] == first.exit[2]          # f → K₁ + initial of Θ₂ carries ε_f (one initial)
    np.testing.assert_allclose(model.trans.sum(axis=1) + model.exit, 1.0, atol=1e-12)
    np.testing.assert_array_equal(model.trans[3:, 3:], second.trans)
    np.testing.assert_array_equal(model.duration_mean, np.r_[first.duration_mean, second.duration_mean])
    assert model.mean_length == first.mean_length + second.mean_length
    assert model.provenance[:3] == first.provenance
    assert model.provenance[3:] == (Provenance(1, "b", 0, (2,)), Provenance(1, "b", 1, (2,)))
    assert sorted(result.conditions.final) == [4] and sorted(result.conditions.precondition) == [0]


def test_transitions_into_the_next_skill_carry_the_exit_probability(rng):
    """Â[f, K₁ + c·K₂ + k_i] = ε_f · ã(f, k_i) with ε_f ≠ 1: Θ₁'s two final components end the skill with
    probability 0.3 and 0.8 and otherwise go back to a chain start, which Θ̂ keeps; ã is eq. (4)'s softmax
    of −c (τ = 1) over Θ₂'s two initial components, computed here from the junction costs."""
    first, gamma1 = skill("a", 2, 2, ("cap",), rng)
    exits = {1: 0.3, 3: 0.8}
    trans, exit_ = first.trans.copy(), first.exit.copy()
    for f, epsilon in exits.items():
        exit_[f] = epsilon
        trans[f, 2 if f == 1 else 0] = 1 - epsilon
    first = dataclasses.replace(first, trans=trans, exit=exit_)
    second, gamma2 = skill("b", 2, 3, ("cap", "g"), rng)
    result = cascade(first, gamma1, second, gamma2, 1, "b")
    model = result.model
    costs = junction_costs(gamma1.final, first.final_components, gamma2.precondition, second.initial_components)
    shifted = np.exp(-(costs - costs.min(axis=1, keepdims=True)))
    softmax = shifted / shifted.sum(axis=1, keepdims=True)
    k1, k2 = first.n_components, second.n_components
    for c, f in enumerate(first.final_components):
        columns = k1 + c * k2 + second.initial_components
        np.testing.assert_allclose(model.trans[f, columns], exits[int(f)] * softmax[c], rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(model.trans[f, :k1], trans[f])
    np.testing.assert_allclose(model.trans.sum(axis=1) + model.exit, 1.0, atol=1e-12)
    assert np.all(model.exit[:k1] == 0)


@pytest.mark.parametrize("second_shape, expected_k, expected_final", [((1, 6, ("cap", "g")), 52, 4),
                                                                     ((3, 6, ("cap", "r", "g")), 100, 12)])
def test_check_10_paper_sizes(rng, second_shape, expected_k, expected_final):
    """grasp (28 = four 7-chains, 4 final) with attach (K = 6) and with drop (K = 18, 3 branches)."""
    grasp, gamma_grasp = skill("grasp", 4, 7, ("cap",), rng)
    branches, length, tp = second_shape
    second, gamma2 = skill("next", branches, length, tp, rng)
    model = cascade(grasp, gamma_grasp, second, gamma2, 1, "next").model
    assert model.n_components == expected_k == 28 + 4 * branches * length
    assert len(model.final_components) == expected_final == 4 * branches
    assert len(model.initial_components) == 4
    # E = E₁ + n_F·(E₂ + |I₂|) before pruning; eq. (4) weights that underflow to 0 are no edges
    junction_edges = np.count_nonzero(np.exp(cascade(grasp, gamma_grasp, second, gamma2, 1, "n").junction.log_weights))
    assert model.n_edges == grasp.n_edges + 4 * second.n_edges + junction_edges
    assert junction_edges <= 4 * len(second.initial_components)
    np.testing.assert_allclose(model.trans.sum(axis=1) + model.exit, 1.0, atol=1e-12)
    assert model.factor_frames.shape[1] == len(tp)     # compact padding: F = max factors used


def test_long_sequences_cascade_recursively(rng):
    """Table III's a_gr·a_at: E = 24 + 4·(5 + 1) = 48; a_gr·a_ro·a_gr·a_at: 28 + 4·12 + 8·28 + 32·6 = 492."""
    grasp = skill("grasp", 4, 7, ("cap",), rng)
    re_orient = skill("re_orient", 2, 6, ("cap", "r", "g"), rng)
    attach = skill("attach", 1, 6, ("cap", "g"), rng)
    assert cascade(*grasp, *attach, 1, "attach").model.n_edges == 48
    model, gamma = grasp
    for position, (second, gamma2) in enumerate([re_orient, grasp, attach], start=1):
        result = cascade(model, gamma, second, gamma2, position, ["re_orient", "grasp", "attach"][position - 1])
        model, gamma = result.model, result.conditions
    assert model.n_components == 492
    assert len(model.final_components) == 32 and len(model.initial_components) == 4
    np.testing.assert_allclose(model.trans.sum(axis=1) + model.exit, 1.0, atol=1e-12)
    assert model.mean_length == 4 * 60
    positions = np.array([p.position for p in model.provenance])
    np.testing.assert_array_equal(np.bincount(positions), [28, 48, 224, 192])
    # a parent path names one final component of every earlier skill, each of the right position
    for record in model.provenance[-192:]:
        assert [model.provenance[k].position for k in record.parent] == [0, 1, 2]
    gamma.check(model.initial_components, model.final_components, "composed")


def test_frame_change_is_the_predicted_pose_composed_with_the_anchor(rng):
    """Check 11 (first part): the moved factor at world frames W equals Θ₂'s factor moved by W_p̂ ∘ Y."""
    first, gamma1 = skill("a", 1, 2, ("peg",), rng)
    second, gamma2 = skill("b", 1, 2, ("cap",), rng)
    final = int(first.final_components[0])
    predicted = random_poses(rng, 1)[0]                          # cap after a, relative to the peg at the start
    effect = {"cap": {"g": Gaussian(random_poses(rng, 1)[0], BROAD * np.eye(6)),
                      "peg": Gaussian(predicted, TINY * np.eye(6))},
              "r": gamma1.effect[final]["r"]}
    gamma1 = ConditionModels(gamma1.precondition, gamma1.final, {final: effect})
    model = cascade(first, gamma1, second, gamma2, 1, "b").model
    assert model.frames == ("peg",)                              # the cap frame is expressed in the peg's
    world = {"peg": random_poses(rng, 1)[0]}
    means, covariances = model.global_gaussians(world)
    expected = gaussian.transform(second.factor_means[:, 0], second.factor_covariances[:, 0],
                                  frame_ops.compose(world["peg"], predicted))
    np.testing.assert_allclose(means[2:], expected[0], atol=1e-9)
    np.testing.assert_allclose(covariances[2:], expected[1], atol=1e-9)
    np.testing.assert_allclose(means[:2], first.global_gaussians(world)[0], atol=1e-12)


def test_cascading_after_a_do_nothing_skill_changes_nothing(rng):
    """Check 11: Γ_1T(k_f)[o][o] = identity (tiny covariance), other frames broad → Θ₂'s global Gaussians
    at the same world frames are unchanged (1e-9)."""
    tp = ("cap", "peg", "r", "g")
    robot = random_robot_states(rng, 1)[0]
    world = {"cap": random_poses(rng, 1)[0], "peg": random_poses(rng, 1)[0], "r": robot[:7]}
    first = chain_model("idle", 1, 2, tp, rng, world=world)
    gamma1 = random_conditions(first, rng)
    final = int(first.final_components[0])
    identity = {"r": np.r_[frame_ops.IDENTITY_POSE, 0.0], "cap": frame_ops.IDENTITY_POSE, "peg": frame_ops.IDENTITY_POSE}
    effect = {o: {p: Gaussian(identity[o], TINY * np.eye(len(identity[o]) - 1)) if p == o
                  else random_gaussian(rng, len(identity[o]), BROAD) for p in effect_frames(tp)}
              for o in effect_entities(tp)}
    gamma1 = ConditionModels(gamma1.precondition, gamma1.final, {final: effect})
    second = chain_model("b", 2, 3, ("peg", "r", "cap", "g"), rng, world=world)
    gamma2 = random_conditions(second, rng)
    result = cascade(first, gamma1, second, gamma2, 1, "b")
    means, covariances = result.model.global_gaussians(world)
    expected_means, expected_covariances = second.global_gaussians(world)
    np.testing.assert_allclose(means[2:], expected_means, atol=1e-9)
    np.testing.assert_allclose(covariances[2:], expected_covariances, atol=1e-9)
    # the copy's effect models are Θ₂'s, in the same frames
    for k in second.final_components:
        for o, entries in gamma2.effect[int(k)].items():
            for p, entry in entries.items():
                moved = result.conditions.effect[2 + int(k)][o][p]
                np.testing.assert_allclose(moved.mean, entry.mean, atol=1e-9)
                np.testing.assert_allclose(moved.covariance, entry.covariance, atol=1e-9)


def test_unmoved_entities_keep_their_frame_and_the_robot_is_re_anchored(rng):
    first, gamma1 = skill("grasp", 1, 3, ("cap",), rng)
    second, gamma2 = skill("place", 1, 3, ("cap", "plate", "r"), rng)
    final = int(first.final_components[0])
    effect = dict(gamma1.effect[final])
    effect["cap"] = {"cap": Gaussian(frame_ops.IDENTITY_POSE, TINY * np.eye(6)), "r": random_gaussian(rng, 7, BROAD),
                     "g": random_gaussian(rng, 7, BROAD)}
    effect["r"] = {"cap": Gaussian(random_robot_states(rng, 1)[0], 1e-6 * np.eye(7)),
                   "r": random_gaussian(rng, 8, BROAD), "g": random_gaussian(rng, 8, BROAD)}
    gamma1 = ConditionModels(gamma1.precondition, gamma1.final, {final: effect})
    model = cascade(first, gamma1, second, gamma2, 1, "place").model
    assert set(model.frames) == {"cap", "plate"}                  # r → cap (grasp pose), plate never moved
    names = np.array(model.frames)[model.factor_frames[3:]]
    np.testing.assert_array_equal(names[:, 0], "cap")
    np.testing.assert_array_equal(names[:, 1], "plate")
    np.testing.assert_array_equal(names[:, 2], "cap")
    np.testing.assert_allclose(model.factor_means[3:, 1], second.factor_means[:, 1], atol=1e-15)
    forced = cascade(first, gamma1, second, gamma2, 1, "place", CascadeOptions(anchors={"r": "g"})).model
    assert np.array(forced.frames)[forced.factor_frames[3, 2]] == "g"


def test_anchor_choice_prefers_the_most_certain_prediction_then_the_entity_then_g(rng):
    pose = random_poses(rng, 1)[0]
    tied = {"cap": {"g": Gaussian(pose, np.eye(6)), "r": Gaussian(pose, np.eye(6)), "cap": Gaussian(pose, np.eye(6))}}
    assert resolve_frame("cap", tied, {}, "")[0] == "cap"
    tied["cap"].pop("cap")
    assert resolve_frame("cap", tied, {}, "")[0] == "g"
    tied["cap"]["r"] = Gaussian(pose, 0.5 * np.eye(6))
    anchor, y = resolve_frame("cap", tied, {}, "")
    assert anchor == "r" and np.array_equal(y, pose)
    assert resolve_frame("g", tied, {}, "") == ("g", frame_ops.IDENTITY_POSE)
    assert resolve_frame("peg", tied, {}, "")[0] == "peg"
    with pytest.raises(UnknownFrame, match="here: the next skill uses frame 'r'"):
        resolve_frame("r", tied, {}, "here")
    with pytest.raises(UnknownFrame, match="anchor 'peg' requested for 'cap'"):
        resolve_frame("cap", tied, {"cap": "peg"}, "here")


def test_check_12_eq_4_favours_the_matching_initial_component(rng):
    first, gamma1 = skill("a", 3, 2, ("cap",), rng)
    second, gamma2 = skill("b", 3, 2, ("cap", "r", "g"), rng)
    finals, initials = first.final_components, second.initial_components
    final = {int(f): gamma2.precondition[int(initials[(i + 1) % 3])] for i, f in enumerate(finals)}
    gamma1 = ConditionModels(gamma1.precondition, final, gamma1.effect)
    costs = junction_costs(gamma1.final, finals, gamma2.precondition, initials)
    np.testing.assert_allclose(costs[np.arange(3), (np.arange(3) + 1) % 3], 0.0, atol=1e-9)
    for weighting in ("paper", "feasibility"):
        result = cascade(first, gamma1, second, gamma2, 1, "b", CascadeOptions(transition_weighting=weighting))
        weights = np.exp(result.junction.log_weights)
        np.testing.assert_array_equal(np.argmax(weights, axis=1), (np.arange(3) + 1) % 3)
        rows = result.model.trans.sum(axis=1) + result.model.exit
        if weighting == "paper":
            np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
            np.testing.assert_allclose(rows, 1.0, atol=1e-12)
        else:
            assert np.all(rows <= 1 + 1e-12)
            np.testing.assert_allclose(weights[np.arange(3), (np.arange(3) + 1) % 3], 1.0, atol=1e-9)


def test_temperature_and_pruning(rng):
    first, gamma1 = skill("a", 2, 2, ("cap",), rng)
    second, gamma2 = skill("b", 3, 2, ("cap", "g"), rng)
    hard = np.exp(cascade(first, gamma1, second, gamma2, 1, "b").junction.log_weights)
    soft = np.exp(cascade(first, gamma1, second, gamma2, 1, "b", CascadeOptions(temperature=1e3)).junction.log_weights)
    assert soft.max() < hard.max()
    np.testing.assert_allclose(soft.sum(axis=1), 1.0)
    pruned = cascade(first, gamma1, second, gamma2, 1, "b", CascadeOptions(temperature=1e3, prune_below=0.34))
    kept = np.isfinite(pruned.junction.log_weights)
    np.testing.assert_array_equal(kept, soft >= 0.34)
    assert 2 <= kept.sum() < kept.size                 # something pruned, the best entry of each row kept
    assert pruned.model.n_edges == first.n_edges + 2 * second.n_edges + kept.sum()
    np.testing.assert_allclose(pruned.model.trans.sum(axis=1) + pruned.model.exit, 1.0, atol=1e-12)


def test_junction_costs_are_both_hershey_olsen_forms_for_single_gaussian_conditions(rng):
    """Eq. (4) costs equal Σ_p D_var and Σ_p D_mb computed pair by pair (docs/theory.md §10, check 8)."""
    first, gamma1 = skill("a", 2, 2, ("cap",), rng)
    second, gamma2 = skill("b", 3, 2, ("cap", "r", "g"), rng)
    finals, initials = first.final_components, second.initial_components
    costs = junction_costs(gamma1.final, finals, gamma2.precondition, initials)
    for divergence in (kl.kl_gmm_variational, kl.kl_gmm_matched):
        for row, f in enumerate(finals):
            for column, i in enumerate(initials):
                end, start = gamma1.final[int(f)], gamma2.precondition[int(i)]
                expected = sum(divergence(np.ones(1), end[p].mean[None], end[p].covariance[None],
                                          np.ones(1), start[p].mean[None], start[p].covariance[None])
                               for p in ("cap", "g"))
                assert costs[row, column] == pytest.approx(expected, rel=1e-12)
    matched = cascade(first, gamma1, second, gamma2, 1, "b", CascadeOptions(divergence="matched")).junction.costs
    np.testing.assert_array_equal(matched, costs)


def test_composition_is_deterministic(rng):
    grasp = skill("grasp", 4, 7, ("cap",), rng)
    drop = skill("drop", 3, 6, ("cap", "r", "g"), rng)
    one, two = cascade(*grasp, *drop, 1, "drop").model, cascade(*grasp, *drop, 1, "drop").model
    for name in ("factor_frames", "factor_means", "factor_covariances", "init", "trans", "exit"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    assert one.frames == two.frames and one.provenance == two.provenance


def test_errors_name_the_problem(rng):
    first, gamma1 = skill("a", 1, 2, ("cap",), rng)
    second, gamma2 = skill("b", 1, 2, ("cap", "r"), rng)
    final = int(first.final_components[0])
    no_robot = ConditionModels(gamma1.precondition, gamma1.final,
                               {final: {o: v for o, v in gamma1.effect[final].items() if o != "r"}})
    with pytest.raises(UnknownFrame, match=r"junction from component 1 to skill 'b': the next skill uses frame 'r'"):
        cascade(first, no_robot, second, gamma2, 1, "b")
    with pytest.raises(ValueError, match="transition_weighting"):
        CascadeOptions(transition_weighting="greedy")
    with pytest.raises(ValueError, match="temperature"):
        CascadeOptions(temperature=0.0)
    wrong = ConditionModels({5: gamma2.precondition[0]}, gamma2.final, gamma2.effect)
    with pytest.raises(ValueError, match="condition models of 'b': preconditions exist for components \\[5\\]"):
        cascade(first, gamma1, second, wrong, 1, "b")
