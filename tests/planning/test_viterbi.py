"""Modified HSMM Viterbi, eq. (3): docs/theory.md §9 and check 9 of §16."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillseq.errors import InfeasibleHorizon, InvalidInput
from skillseq.models.durations import duration_log_pmf
from skillseq.planning import ViterbiResult, hsmm_viterbi
from skillseq.planning import viterbi as viterbi_module

NEG_INF = -np.inf


def log(probabilities) -> np.ndarray:
    """log without the divide-by-zero warning: probability 0 is −inf."""
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(probabilities, dtype=float))


# ---------------------------------------------------------------------------------------------------
# independent references


def hmm_viterbi(log_emission, log_init, log_trans, log_exit=None):
    """Textbook HMM Viterbi with explicit loops (no prefix sums, no segments); log ε added at T if given."""
    n_steps, n_components = log_emission.shape
    score = log_init + log_emission[0]
    back = np.zeros((n_steps, n_components), dtype=int)
    for t in range(1, n_steps):
        new = np.empty(n_components)
        for j in range(n_components):
            options = [score[i] + log_trans[i, j] for i in range(n_components)]
            back[t, j] = int(np.argmax(options))
            new[j] = options[back[t, j]] + log_emission[t, j]
        score = new
    if log_exit is not None:
        score = score + log_exit
    state = int(np.argmax(score))
    best = score[state]
    path = [state]
    for t in range(n_steps - 1, 0, -1):
        state = back[t, state]
        path.append(state)
    return best, np.array(path[::-1])


def path_log_probability(segments, log_emission, log_init, log_trans, log_exit, log_duration, restrict_final):
    """log P of a segmentation, summed term by term (the quantity hsmm_viterbi maximizes)."""
    total = log_init[segments[0][0]]
    for index, (component, start, stop) in enumerate(segments):
        total += log_duration[component, stop - start - 1] + log_emission[start:stop, component].sum()
        if index > 0:
            total += log_trans[segments[index - 1][0], component]
    if restrict_final:
        total += log_exit[segments[-1][0]]
    return total


def compositions(n_steps, max_duration):
    """Every tuple of durations in 1..max_duration summing to n_steps."""
    if n_steps == 0:
        yield ()
        return
    for first in range(1, min(n_steps, max_duration) + 1):
        for rest in compositions(n_steps - first, max_duration):
            yield (first,) + rest


def brute_force(log_emission, log_init, log_trans, log_exit, log_duration, restrict_final):
    """(best score, best path, second-best score) over all segmentations with distinct neighbours."""
    n_steps, n_components = log_emission.shape
    log_trans = log_trans.copy()
    np.fill_diagonal(log_trans, NEG_INF)
    scored = []
    for durations in compositions(n_steps, log_duration.shape[1]):
        bounds = np.concatenate([[0], np.cumsum(durations)])
        for labels in itertools.product(range(n_components), repeat=len(durations)):
            if any(a == b for a, b in zip(labels, labels[1:])):
                continue
            segments = [(k, int(bounds[i]), int(bounds[i + 1])) for i, k in enumerate(labels)]
            with np.errstate(invalid="ignore"):
                score = path_log_probability(segments, log_emission, log_init, log_trans, log_exit, log_duration,
                                             restrict_final)
            scored.append((score, segments))
    if not scored:                                  # e.g. K = 1 and T > D: no segmentation at all
        return NEG_INF, None, NEG_INF
    scored.sort(key=lambda item: -item[0])
    best, segments = scored[0]
    path = np.concatenate([np.full(stop - start, k) for k, start, stop in segments])
    second = scored[1][0] if len(scored) > 1 else NEG_INF
    return best, path, second


def random_model(rng, n_components, n_steps, max_duration, sparsity=0.4, impossible_emissions=0.0):
    """Random HSMM with some zero probabilities everywhere (log −inf) and a random emission table."""
    def sparse_log_rows(shape):
        values = rng.uniform(0.05, 1.0, shape) * (rng.random(shape) >= sparsity)
        flat = values.reshape(-1, shape[-1])
        flat[np.arange(flat.shape[0]), rng.integers(0, shape[-1], flat.shape[0])] += 0.1  # no all-zero row
        return log(values / values.sum(axis=-1, keepdims=True))

    log_emission = rng.normal(0.0, 2.0, (n_steps, n_components))
    log_emission[rng.random((n_steps, n_components)) < impossible_emissions] = NEG_INF
    log_trans = sparse_log_rows((n_components, n_components)) if n_components > 1 else np.zeros((1, 1))
    log_exit = log(rng.uniform(0.05, 1.0, n_components) * (rng.random(n_components) >= sparsity))
    return (log_emission, sparse_log_rows((n_components,)), log_trans, log_exit,
            sparse_log_rows((n_components, max_duration)))


def assert_matches_brute_force(model, restrict_final):
    best, path, second = brute_force(*model, restrict_final)
    if best == NEG_INF:
        with pytest.raises(InfeasibleHorizon):
            hsmm_viterbi(*model, restrict_final=restrict_final)
        return
    result = hsmm_viterbi(*model, restrict_final=restrict_final)
    assert result.log_likelihood == pytest.approx(best, abs=1e-9)
    if second < best - 1e-9:                      # the optimum is unique: the path must be it
        np.testing.assert_array_equal(result.path, path)


# ---------------------------------------------------------------------------------------------------
# check 9a: D_max = 1 is HMM Viterbi


def hmm_with_zero_diagonal(rng, n_components, n_steps):
    init = rng.dirichlet(np.ones(n_components))
    trans = rng.uniform(0.1, 1.0, (n_components, n_components)) * (rng.random((n_components, n_components)) > 0.3)
    np.fill_diagonal(trans, 0.0)
    for row in trans:
        if row.sum() == 0:
            row[rng.choice(np.flatnonzero(np.arange(n_components) != 0))] = 1.0
    trans /= trans.sum(axis=1, keepdims=True)
    emission_prob = rng.dirichlet(np.ones(n_steps), n_components)   # (K, T): symbol t is observed at time t
    return init, trans, emission_prob


@pytest.mark.parametrize("seed", range(5))
def test_check_9a_equals_hmmlearn_categorical_hmm(seed):
    hmm = pytest.importorskip("hmmlearn.hmm")
    rng = np.random.default_rng(seed)
    n_components, n_steps = 4, 12
    init, trans, emission_prob = hmm_with_zero_diagonal(rng, n_components, n_steps)
    model = hmm.CategoricalHMM(n_components=n_components, n_features=n_steps, init_params="", params="")
    model.startprob_, model.transmat_, model.emissionprob_ = init, trans, emission_prob
    expected_score, expected_path = model.decode(np.arange(n_steps).reshape(-1, 1), algorithm="viterbi")
    result = hsmm_viterbi(log(emission_prob.T), log(init), log(trans), np.zeros(n_components),
                          np.zeros((n_components, 1)), restrict_final=False)
    np.testing.assert_array_equal(result.path, expected_path)
    assert result.log_likelihood == pytest.approx(expected_score, abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_check_9a_equals_hmmlearn_on_a_log_likelihood_table(seed):
    hmmc = pytest.importorskip("hmmlearn._hmmc")
    if not hasattr(hmmc, "viterbi"):
        pytest.skip("this hmmlearn has no _hmmc.viterbi")
    rng = np.random.default_rng(100 + seed)
    n_components, n_steps = 5, 20
    init, trans, _ = hmm_with_zero_diagonal(rng, n_components, n_steps)
    log_emission = rng.normal(-3.0, 3.0, (n_steps, n_components))      # densities, not probabilities
    expected_score, expected_path = hmmc.viterbi(init, trans, log_emission)
    result = hsmm_viterbi(log_emission, log(init), log(trans), np.zeros(n_components), np.zeros((n_components, 1)),
                          restrict_final=False)
    np.testing.assert_array_equal(result.path, expected_path)
    assert result.log_likelihood == pytest.approx(expected_score, abs=1e-9)


@pytest.mark.parametrize("restrict_final", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_check_9a_equals_hand_written_hmm_viterbi(seed, restrict_final):
    rng = np.random.default_rng(200 + seed)
    n_components, n_steps = 4, 15
    init, trans, _ = hmm_with_zero_diagonal(rng, n_components, n_steps)
    log_emission = rng.normal(0.0, 2.0, (n_steps, n_components))
    log_exit = log([0.0, 0.3, 0.0, 0.6])
    expected_score, expected_path = hmm_viterbi(log_emission, log(init), log(trans),
                                                log_exit if restrict_final else None)
    result = hsmm_viterbi(log_emission, log(init), log(trans), log_exit, np.zeros((n_components, 1)),
                          restrict_final=restrict_final)
    np.testing.assert_array_equal(result.path, expected_path)
    assert result.log_likelihood == pytest.approx(expected_score, abs=1e-9)


# ---------------------------------------------------------------------------------------------------
# check 9b: brute force over all segmentations


@pytest.mark.parametrize("restrict_final", [True, False])
@pytest.mark.parametrize("seed", range(12))
def test_check_9b_equals_brute_force_enumeration(seed, restrict_final):
    rng = np.random.default_rng(seed)
    assert_matches_brute_force(random_model(rng, n_components=3, n_steps=7, max_duration=4), restrict_final)


@pytest.mark.parametrize("n_steps", [1, 2, 3, 5])
def test_brute_force_for_horizons_shorter_than_the_duration_table(n_steps):
    rng = np.random.default_rng(n_steps)
    for _ in range(3):
        assert_matches_brute_force(random_model(rng, 3, n_steps, 4), restrict_final=True)


def test_brute_force_with_impossible_emissions():
    rng = np.random.default_rng(7)
    for _ in range(6):
        model = random_model(rng, 3, 7, 4, sparsity=0.2, impossible_emissions=0.25)
        assert_matches_brute_force(model, restrict_final=True)


# ---------------------------------------------------------------------------------------------------
# check 9c, 9d and missing observations


def test_check_9c_chain_without_emissions():
    log_duration = duration_log_pmf(np.array([3.0, 2.0]), np.array([0.5, 0.5]), 5)
    result = hsmm_viterbi(np.zeros((5, 2)), log([1, 0]), log([[0, 1], [0, 0]]), log([0, 1]), log_duration)
    np.testing.assert_array_equal(result.path, [0, 0, 0, 1, 1])
    assert result.segments == [(0, 0, 3), (1, 3, 5)]
    assert result.log_likelihood == pytest.approx(log_duration[0, 2] + log_duration[1, 1], abs=1e-12)


def two_branch_model(n_steps):
    """0 → 1 → 2 (branch A, probability 0.8) and 0 → 3 → 4 (branch B, 0.2); goals 2 and 4."""
    trans = np.zeros((5, 5))
    trans[0, 1], trans[0, 3], trans[1, 2], trans[3, 4] = 0.8, 0.2, 1.0, 1.0
    log_duration = duration_log_pmf(np.full(5, n_steps / 3), np.full(5, 2.0), n_steps)
    return log([1, 0, 0, 0, 0]), log(trans), log([0, 0, 1, 0, 1]), log_duration


def test_check_9d_final_observation_selects_the_less_likely_branch():
    n_steps = 30
    log_init, log_trans, log_exit, log_duration = two_branch_model(n_steps)
    log_emission = np.zeros((n_steps, 5))
    log_emission[0] = [-1.0, -9.0, -9.0, -9.0, -9.0]        # ξ_1 at the shared initial component
    log_emission[-1] = [-9.0, -9.0, -9.0, -9.0, -1.0]       # ξ_T at branch B's goal
    with_goal = hsmm_viterbi(log_emission, log_init, log_trans, log_exit, log_duration)
    assert [s.component for s in with_goal.segments] == [0, 3, 4]

    log_emission[-1] = 0.0                                  # no final observation: the likelier branch A
    without_goal = hsmm_viterbi(log_emission, log_init, log_trans, log_exit, log_duration)
    assert [s.component for s in without_goal.segments] == [0, 1, 2]


def test_missing_observations_give_modal_durations_in_the_middle():
    """Emissions only at t = 0 and T − 1: the chain spends its most probable duration in each state."""
    duration_mean, n_steps = np.array([4.0, 6.0, 5.0]), 15
    log_duration = duration_log_pmf(duration_mean, np.full(3, 1.0), n_steps)
    log_emission = np.zeros((n_steps, 3))
    log_emission[0] = [0.0, -20.0, -20.0]
    log_emission[-1] = [-20.0, -20.0, 0.0]
    trans = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]])
    result = hsmm_viterbi(log_emission, log([1 / 3] * 3), log(trans), log([0.2, 0.2, 1.0]), log_duration)
    assert result.segments == [(0, 0, 4), (1, 4, 10), (2, 10, 15)]


@pytest.mark.parametrize("seed", range(4))
def test_missing_observations_equal_brute_force(seed):
    rng = np.random.default_rng(50 + seed)
    model = random_model(rng, 3, 7, 4, sparsity=0.3)
    model[0][1:-1] = 0.0                                    # only the first and last observation
    assert_matches_brute_force(model, restrict_final=True)


def test_single_step_horizon_uses_both_observations_in_one_row():
    log_emission = np.array([[-1.0, -0.5, -3.0]])           # T = 1: first and last observation coincide
    result = hsmm_viterbi(log_emission, log([0.5, 0.5, 0.0]), np.full((3, 3), NEG_INF), log([1.0, 0.1, 1.0]),
                          np.zeros((3, 1)))
    assert result.segments == [(0, 0, 1)]                   # -1 + 0 beats -0.5 + log 0.1
    assert result.log_likelihood == pytest.approx(np.log(0.5) - 1.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------------
# infeasible horizons


def chain_with_long_durations(n_components, shortest):
    log_duration = np.full((n_components, shortest + 3), NEG_INF)
    log_duration[:, shortest - 1:] = np.log(0.25)            # durations shortest .. shortest + 3 only
    trans = np.eye(n_components, k=1)
    exit_ = np.zeros(n_components)
    exit_[-1] = 1.0
    init = np.zeros(n_components)
    init[0] = 1.0
    return log(init), log(trans), log(exit_), log_duration


def test_horizon_too_short_for_the_durations_raises():
    log_init, log_trans, log_exit, log_duration = chain_with_long_durations(3, shortest=5)
    with pytest.raises(InfeasibleHorizon, match=r"T=10 .*K=3 .*D=8") as error:
        hsmm_viterbi(np.zeros((10, 3)), log_init, log_trans, log_exit, log_duration)
    assert "Change T" in str(error.value)
    hsmm_viterbi(np.zeros((15, 3)), log_init, log_trans, log_exit, log_duration)    # 3 · 5 steps fit


def test_horizon_too_long_for_the_durations_raises():
    log_init, log_trans, log_exit, log_duration = chain_with_long_durations(2, shortest=2)
    hsmm_viterbi(np.zeros((10, 2)), log_init, log_trans, log_exit, log_duration)    # 2 · 5 steps fit
    with pytest.raises(InfeasibleHorizon, match="T=11"):
        hsmm_viterbi(np.zeros((11, 2)), log_init, log_trans, log_exit, log_duration)


def test_no_reachable_final_component_raises_unless_unrestricted():
    log_init, log_trans, _, log_duration = chain_with_long_durations(3, shortest=1)
    log_exit = log([0.0, 0.0, 1.0])
    log_trans[1, 2] = NEG_INF                                # the final component 2 is cut off
    with pytest.raises(InfeasibleHorizon, match=r"only in components \[1\].*final components .*\[2\]"):
        hsmm_viterbi(np.zeros((6, 3)), log_init, log_trans, log_exit, log_duration)
    result = hsmm_viterbi(np.zeros((6, 3)), log_init, log_trans, log_exit, log_duration, restrict_final=False)
    assert result.path[-1] == 1


# ---------------------------------------------------------------------------------------------------
# implementation details that must not change the result


def test_diagonal_of_the_transition_table_is_ignored():
    rng = np.random.default_rng(3)
    model = list(random_model(rng, 4, 9, 3, sparsity=0.2))
    reference = hsmm_viterbi(*model)
    np.fill_diagonal(model[2], 0.0)                           # a_jj = 1 must not let j follow itself
    result = hsmm_viterbi(*model)
    np.testing.assert_array_equal(result.path, reference.path)
    assert result.log_likelihood == reference.log_likelihood
    assert all(a.component != b.component for a, b in zip(result.segments, result.segments[1:]))


@pytest.mark.parametrize("sparsity", [0.0, 0.5, 0.9])
def test_edge_list_and_dense_predecessor_max_agree(sparsity):
    rng = np.random.default_rng(11)
    for _ in range(5):
        log_emission, log_init, log_trans, log_exit, log_duration = random_model(rng, 12, 40, 6, sparsity=sparsity)
        np.fill_diagonal(log_trans, NEG_INF)
        log_emission[rng.random(log_emission.shape) < 0.1] = NEG_INF
        outcomes = []
        for edge_list in (False, True):
            try:
                result = viterbi_module.decode_reference(log_emission, log_init, log_trans, log_exit, log_duration,
                                                         True, edge_list)
                outcomes.append((result.log_likelihood, result.path.tolist()))
            except InfeasibleHorizon:
                outcomes.append("infeasible")
        assert outcomes[0] == outcomes[1]


def test_ties_go_to_the_lowest_index_and_the_shortest_duration():
    # two interchangeable components, uniform durations 1..3, no emissions, T = 4: the six two-segment
    # paths tie exactly (log ½ + 2 log ⅓); the winner ends in component 0 (lowest index) with d = 1
    log_duration = np.full((2, 3), np.log(1 / 3))
    result = hsmm_viterbi(np.zeros((4, 2)), log([0.5, 0.5]), log([[0, 1], [1, 0]]), log([1, 1]), log_duration)
    assert result.segments == [(1, 0, 3), (0, 3, 4)]
    assert result.log_likelihood == pytest.approx(np.log(0.5) + 2 * np.log(1 / 3), abs=1e-12)


def test_result_is_immutable_and_segments_compare_as_tuples():
    result = hsmm_viterbi(np.zeros((3, 1)), np.zeros(1), np.full((1, 1), NEG_INF), np.zeros(1), np.zeros((1, 3)))
    assert isinstance(result, ViterbiResult)
    assert result.segments == [(0, 0, 3)] and result.segments[0].stop == 3
    assert result.path.dtype == np.int64 and result.path.shape == (3,)
    with pytest.raises(ValueError):
        result.path[0] = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.log_likelihood = 0.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------------
# input validation


def valid_inputs():
    return {"log_emission": np.zeros((5, 3)), "log_init": log([1, 0, 0]), "log_trans": log(np.eye(3, k=1)),
            "log_exit": log([0, 0, 1]), "log_duration": duration_log_pmf(np.full(3, 2.0), np.ones(3), 5)}


@pytest.mark.parametrize("name, bad", [
    ("log_emission", np.zeros(5)),
    ("log_emission", np.zeros((0, 3))),
    ("log_init", np.zeros(4)),
    ("log_init", np.zeros((3, 1))),
    ("log_trans", np.zeros((3, 4))),
    ("log_exit", np.zeros(2)),
    ("log_duration", np.zeros((2, 4))),
    ("log_duration", np.zeros((3, 0))),
    ("log_duration", np.zeros(3)),
])
def test_wrong_shapes_are_rejected_naming_the_argument(name, bad):
    inputs = valid_inputs()
    inputs[name] = bad
    with pytest.raises(InvalidInput, match=f"^{name}: expected shape"):
        hsmm_viterbi(**inputs)


@pytest.mark.parametrize("name", ["log_emission", "log_init", "log_trans", "log_exit", "log_duration"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_nan_and_plus_infinity_are_rejected_naming_the_argument(name, value):
    inputs = valid_inputs()
    inputs[name] = inputs[name].copy()
    inputs[name].flat[1] = value
    with pytest.raises(InvalidInput, match=f"^{name}: .*must be finite or -inf"):
        hsmm_viterbi(**inputs)


@pytest.mark.parametrize("name", ["log_init", "log_trans", "log_exit", "log_duration"])
def test_probabilities_instead_of_log_probabilities_are_rejected(name):
    inputs = valid_inputs()
    inputs[name] = np.exp(inputs[name]) + 0.1
    with pytest.raises(InvalidInput, match=f"^{name}: .*not a log-probability"):
        hsmm_viterbi(**inputs)


def test_non_numeric_and_overflowing_inputs_are_rejected():
    inputs = valid_inputs()
    inputs["log_init"] = ["a", "b", "c"]
    with pytest.raises(InvalidInput, match="^log_init: cannot be read"):
        hsmm_viterbi(**inputs)
    inputs = valid_inputs()
    inputs["log_emission"] = np.full((5, 3), 1e308)
    with pytest.raises(InvalidInput, match="^log_emission: .*overflows"):
        hsmm_viterbi(**inputs)


def test_inputs_are_not_modified():
    inputs = valid_inputs()
    inputs["log_trans"][np.diag_indices(3)] = -1.0
    copies = {name: value.copy() for name, value in inputs.items()}
    hsmm_viterbi(**inputs)
    for name, value in inputs.items():
        np.testing.assert_array_equal(value, copies[name])


# ---------------------------------------------------------------------------------------------------
# properties


models = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(1, 8), st.integers(1, 4),
                   st.sampled_from([0.0, 0.3, 0.6]), st.sampled_from([0.0, 0.15]))


def draw_model(parameters):
    seed, n_components, n_steps, max_duration, sparsity, impossible = parameters
    rng = np.random.default_rng(seed)
    return random_model(rng, n_components, n_steps, max_duration, sparsity, impossible)


@settings(max_examples=60, deadline=None)
@given(models, st.booleans())
def test_property_score_is_the_log_probability_of_the_returned_path(parameters, restrict_final):
    model = draw_model(parameters)
    try:
        result = hsmm_viterbi(*model, restrict_final=restrict_final)
    except InfeasibleHorizon:
        assert brute_force(*model, restrict_final)[0] == NEG_INF
        return
    log_emission, log_init, log_trans, log_exit, log_duration = model
    segments = result.segments
    assert segments[0].start == 0 and segments[-1].stop == log_emission.shape[0]
    assert all(a.stop == b.start and a.component != b.component for a, b in zip(segments, segments[1:]))
    assert all(1 <= s.stop - s.start <= log_duration.shape[1] for s in segments)
    np.testing.assert_array_equal(result.path, np.concatenate([[s.component] * (s.stop - s.start) for s in segments]))
    recomputed = path_log_probability(segments, *model, restrict_final)
    assert result.log_likelihood == pytest.approx(recomputed, abs=1e-9)
    if restrict_final:
        assert np.isfinite(log_exit[result.path[-1]])
        unrestricted = hsmm_viterbi(*model, restrict_final=False)
        assert unrestricted.log_likelihood >= result.log_likelihood - log_exit[result.path[-1]] - 1e-9


@settings(max_examples=60, deadline=None)
@given(models, st.booleans())
def test_property_equals_brute_force(parameters, restrict_final):
    assert_matches_brute_force(draw_model(parameters), restrict_final)


@settings(max_examples=40, deadline=None)
@given(models, st.integers(0, 7), st.floats(-50.0, 50.0))
def test_property_a_common_emission_offset_shifts_the_score_only(parameters, row, offset):
    model = draw_model(parameters)
    row = row % model[0].shape[0]
    try:
        reference = hsmm_viterbi(*model)
    except InfeasibleHorizon:
        return
    shifted_emission = model[0].copy()
    shifted_emission[row] += offset                           # log b_j(t) + c for every j: same posterior
    shifted = (shifted_emission,) + model[1:]
    result = hsmm_viterbi(*shifted)
    assert result.log_likelihood == pytest.approx(reference.log_likelihood + offset, abs=1e-9)
    # the old optimum is still optimal (the new path may differ only within rounding of a tie)
    assert path_log_probability(reference.segments, *shifted, True) == pytest.approx(result.log_likelihood, abs=1e-9)


# ---------------------------------------------------------------------------------------------------
# the compiled kernel against the plain numpy reference


def banded_model(rng, n_components, n_steps, sparsity, impossible, observed_rows):
    """A random model with per-component duration supports (−inf outside a random band) and an emission
    table that is zero except at ``observed_rows`` (planning observes ξ_1 and ξ_T only)."""
    log_emission, log_init, log_trans, log_exit, _ = random_model(rng, n_components, n_steps, 1, sparsity, impossible)
    max_duration = int(rng.integers(1, 12))
    durations = np.arange(1, max_duration + 1)
    lo = rng.integers(1, max_duration + 1, n_components)
    hi = np.minimum(lo + rng.integers(0, 5, n_components), max_duration)
    log_duration = rng.normal(-2.0, 1.0, (n_components, max_duration))
    log_duration[(durations < lo[:, None]) | (durations > hi[:, None])] = NEG_INF
    log_duration -= np.logaddexp.reduce(log_duration, axis=1, keepdims=True)
    hidden = np.setdiff1d(np.arange(n_steps), observed_rows)
    log_emission[hidden] = 0.0
    return log_emission, log_init, log_trans, log_exit, log_duration


def outcome(decode, model, restrict_final):
    try:
        result = decode(*model, restrict_final=restrict_final)
    except InfeasibleHorizon as exc:
        return "infeasible", str(exc)
    return result.log_likelihood, result.path.tolist(), [tuple(s) for s in result.segments]


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 9), st.integers(1, 60), st.sampled_from([0.0, 0.5, 0.8]),
       st.sampled_from([0.0, 0.1]), st.booleans(), st.booleans())
def test_property_compiled_kernel_equals_the_numpy_reference(seed, n_components, n_steps, sparsity, impossible,
                                                             sparse_rows, restrict_final):
    """Same score, path, segments and error to the last bit, with banded durations, unreachable cells, −inf
    emissions, and the sparse-row entry point (only ξ_1 and ξ_T observed) against the dense reference."""
    rng = np.random.default_rng(seed)
    rows = np.unique([0, n_steps - 1]) if sparse_rows else np.arange(n_steps)
    model = banded_model(rng, n_components, n_steps, sparsity, impossible, rows)
    expected = outcome(viterbi_module.decode_reference, model, restrict_final)
    assert outcome(hsmm_viterbi, model, restrict_final) == expected
    log_emission, log_init, log_trans, log_exit, log_duration = model

    def observed(*_, restrict_final):
        graph = viterbi_module.hsmm_graph(log_init, log_trans, log_exit)
        return viterbi_module.viterbi_observed(graph, log_duration, n_steps, rows, log_emission[rows], restrict_final)
    assert outcome(observed, model, restrict_final) == expected


def test_compiled_kernel_equals_the_reference_on_a_composed_chain_model():
    """A long chain of branches (the shape of a composed task) with duration supports: many cells are
    unreachable and skipped; the result must not change."""
    rng = np.random.default_rng(5)
    n_chains, length, n_steps = 6, 8, 300
    n_components = n_chains * length
    trans = np.zeros((n_components, n_components))
    for c in range(n_chains):
        for k in range(length - 1):
            trans[c * length + k, c * length + k + 1] = 1.0
        if c + 1 < n_chains:                            # chains hang off each other's ends
            trans[c * length + length - 1, (c + 1) * length] = 0.5
    exit_ = np.zeros(n_components)
    exit_[length - 1::length] = 0.5
    exit_[-1] = 1.0
    init = np.zeros(n_components)
    init[0] = 1.0
    log_duration = duration_log_pmf(rng.uniform(4, 9, n_components), rng.uniform(0.5, 2.0, n_components), n_steps)
    log_emission = np.zeros((n_steps, n_components))
    log_emission[[0, -1]] = rng.normal(-5.0, 3.0, (2, n_components))
    model = (log_emission, log(init), log(trans), log(exit_), log_duration)
    expected = outcome(viterbi_module.decode_reference, model, True)
    assert expected[0] != "infeasible"
    assert outcome(hsmm_viterbi, model, True) == expected


def test_observed_rows_are_checked():
    graph = viterbi_module.hsmm_graph(log([1.0, 0.0]), log([[0.0, 1.0], [0.0, 0.0]]), log([0.0, 1.0]))
    duration = np.zeros((2, 1))
    with pytest.raises(InvalidInput, match="^rows: expected strictly increasing"):
        viterbi_module.viterbi_observed(graph, duration, 2, np.array([1, 0]), np.zeros((2, 2)))
    with pytest.raises(InvalidInput, match="^rows: expected strictly increasing"):
        viterbi_module.viterbi_observed(graph, duration, 2, np.array([0, 2]), np.zeros((2, 2)))
    with pytest.raises(InvalidInput, match=r"^log_emission_rows: expected shape \(1, 2\)"):
        viterbi_module.viterbi_observed(graph, duration, 2, np.array([0]), np.zeros((2, 2)))
    result = viterbi_module.viterbi_observed(graph, duration, 2, np.array([0]), np.zeros((1, 2)))
    assert result.path.tolist() == [0, 1]
