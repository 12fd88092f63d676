"""Why a composed model has no plan: unreachable final components (eq. (4)) or a horizon that does not fit.

    message = infeasibility_message(model, junctions, names, options, horizon, viterbi_message)

:meth:`skillseq.Task.plan` raises :class:`skillseq.errors.InfeasibleHorizon` with this message when the
modified Viterbi finds no path; the cascade (:mod:`skillseq.planning.cascade`) made the junctions it reads.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.cascade import CascadeOptions, Junction


def reachable_components(model: TPHSMM) -> np.ndarray:
    """``(K,)`` bool: components some path from an initial component reaches through nonzero transitions."""
    reachable = np.zeros(model.n_components, bool)
    frontier = list(model.initial_components)
    reachable[frontier] = True
    while frontier:
        successors = np.flatnonzero(model.trans[frontier].sum(axis=0) > 0)
        frontier = [k for k in successors if not reachable[k]]
        reachable[frontier] = True
    return reachable


def infeasibility_message(model: TPHSMM, junctions: Sequence[Junction], names: Sequence[str],
                          options: CascadeOptions, horizon: int, viterbi_message: str) -> str:
    """Explain an infeasible plan of the composed ``model`` of the skills ``names`` over ``horizon`` steps.

    When no final component of the last skill is reachable, name the first junction whose eq. (4) weights
    left no way into the next skill (its largest weight and smallest KL cost) and what to change; otherwise
    the horizon does not fit the durations, and the message says what the default horizon would be.
    """
    reachable = reachable_components(model)
    head = f"Task.plan ('{'·'.join(names)}', T={horizon}): "
    positions = np.array([p.position for p in model.provenance])
    blocked = [h for h in range(1, len(names)) if not reachable[positions == h].any()]
    if reachable[model.final_components].any() or not blocked:
        return (head + f"{viterbi_message} The default horizon is the sum of the skills' mean lengths, "
                f"{model.mean_length} steps.")
    first = blocked[0]
    junction = junctions[first - 1]
    largest = float(np.exp(junction.log_weights.max()))
    return (head + f"no final component of the last skill can be reached: no transition from skill "
            f"'{names[first - 1]}' into skill '{names[first]}' survives eq. (4) "
            f"(transition_weighting={options.transition_weighting!r}, prune_below={options.prune_below:g}; "
            f"largest weight {largest:.3g}, smallest KL cost {junction.costs.min():.4g} nats at "
            f"temperature {options.temperature:g}): none of its end states matches a precondition of the "
            f"next skill. Raise the temperature, lower prune_below, or use transition_weighting='paper'.")
