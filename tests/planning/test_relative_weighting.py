"""transition_weighting="relative": the plans of "feasibility", without underflow to an infeasible task."""

import numpy as np

import skillseq as ss
from skillseq.stats.kl import transition_log_weights
from tests import pick_place as pp


def test_relative_weights_are_feasibility_weights_scaled_to_a_largest_row_sum_of_one():
    costs = np.array([[900.0, 1200.0], [1000.0, np.inf]])
    feasibility = transition_log_weights(costs, mode="feasibility")
    relative = transition_log_weights(costs, mode="relative")
    np.testing.assert_allclose(relative[np.isfinite(costs)], feasibility[np.isfinite(costs)] + 900.0)
    assert relative.max() == 0.0 and relative[1, 1] == -np.inf
    assert np.all(np.exp(feasibility) == 0.0)            # these costs underflow as plain feasibility weights
    pruned = transition_log_weights(costs, mode="relative", prune_below=np.exp(-150.0))
    assert np.isfinite(pruned).sum() == 2                 # the two pairs within 150 nats of the best
    # two equally good initial components: the row still sums to 1, not 2
    tied = transition_log_weights(np.array([[900.0, 900.0], [950.0, 2000.0]]), mode="relative")
    np.testing.assert_allclose(np.exp(tied).sum(axis=1), [1.0, np.exp(-50.0) / 2])   # one constant factor


def test_relative_plans_as_feasibility_does():
    grasp, place = pp.grasp_skill(), pp.place_skill(top_only=True)
    feasibility = ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting="feasibility"))
    relative = ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting="relative"))
    assert relative.options.transition_weighting == "relative"
    for seed in (3, 4):
        state = pp.random_situation(np.random.default_rng(seed))
        goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
        np.testing.assert_array_equal(relative.plan(state, goal).path, feasibility.plan(state, goal).path)
