"""Choosing the skill sequence from a skill library, the observed state and a goal (beyond the paper).

    candidates = select_sequence(skills, state, Goal(objects={"cap": ObjectGoal(container, 0.05)}))
    best = candidates[0]
    best.names, best.log_likelihood   # ("grasp", "drop"), the score (below)
    best.task.plan(state, goal=best.robot_goal)

In the paper the user gives the sequence a*. Here a best-first enumeration over sequences of the library's
skills (a skill may repeat) of at most ``max_length`` skills chooses it, with the models the skills already
have (paper §V-B):

* **prediction** — after a prefix a_1..a_n, composed by Alg. 1 (:class:`skillseq.task.Task`), every final
  component k_f of the composed model predicts where each entity ends, its effect model
  ``Γ̂_1T(k_f)[o][p]``, a Gaussian seen from frame p of the *observed* initial state; the prediction used is
  the most certain frame's (smallest pose log det, as the anchor of eq. (5)), pushed to the world,
  ``N(μ̂_o, Σ̂_o)``. Entities the prefix does not move stay where they were observed.
* **precondition pruning** — skill a may follow k_f only through initial components k_i whose precondition
  ``Γ_1(k_i)`` fits the predicted state. The gripper opening splits preconditions into empty-hand starts
  (mean opening ≥ :attr:`SelectionOptions.free_gripper`) and held ones; the predicted hand must be in the
  same class. A *held* start must be likely in every frame p of ``Γ_1(k_i)``: the predicted robot state
  seen from the predicted pose of p, ``N(f⁻¹_{X̂_p}(μ̂_r), Σ_loc)`` with Σ_loc the robot's and the frame's
  predicted covariances in p (first order), against ``N(μ_1, Σ_1)``: squared Mahalanobis distance of the mean
  offset under ``Σ_1 + Σ_loc`` at most the χ²₇ quantile ``1 − α`` (:attr:`SelectionOptions.significance`).
  An *empty-hand* start is not tested for its pose (the hand can move anywhere first; such demonstrations
  started wherever the teacher put the robot, which the few demonstrations per component fit far too
  tightly): every branch stays live, and the held starts of the skills after it prune the branches that do
  not fit the objects (a flat grasp of a standing cap leaves the hand where drop was never demonstrated to
  start). The plan's first emission then compares ξ_1 with the admitted components.
* **eq. (4) feasibility** — a pair (k_f, k_i) into a held start must also survive the junction: its weight
  under the paper's softmax of eq. (4) over a's initial components at least ρ
  (:attr:`SelectionOptions.junction_ratio`; empty-hand starts are exempt for the reason above). This only
  removes pairs, never a whole skill: eq. (4)'s costs have no absolute scale (docs/selection.md). Final
  components of a only count when reachable in a's transition graph from an entered k_i.
* **goal** — a prefix reaches the goal in a live final component whose predicted object poses are likely at
  the goal's (``N(x*_o | μ̂_o, Σ̂_o + Σ_tol)``, χ² test at ``α`` in 3 or 6 dimensions, :mod:`skillseq.goal`)
  and, with a robot goal, whose predicted robot state is likely at ξ_T (χ²₇).
* **score** — the composed model's plan (eq. (3), the modified Viterbi over ``T = Σ T̄_{a_n}`` steps) from
  the observed ξ_1, with ξ_T observed if the goal has one, and the object-goal log-likelihoods
  ``Σ_o log N(x*_o | μ̂_o(k), Σ̂_o(k) + Σ_tol)`` added at the last step of every final component k
  (components the pruning removed, initial or final, get −∞ there)::

      score(a*) = max_s [ log π_{s_1} + log N(ξ_1 | μ̂_{s_1}) + Σ segments (log p(d) + log a) + log ε_{s_T}
                          + log N(ξ_T | μ̂_{s_T}) + Σ_o log N(x*_o | μ̂_o(s_T), Σ̂_o(s_T) + Σ_tol) ]

  ``log N(ξ_1 | μ̂_{s_1})`` is evaluated without the factors in the robot frame r, which for the first skill is
  ξ_1 itself (:func:`~skillseq.selection.library.start_model`).

  Every candidate scores the same observed quantities (ξ_1, the goal) as densities in the same spaces under
  its own normalized model, so scores of sequences of different lengths are comparable log-likelihoods; a
  longer sequence pays for every extra segment (duration and transition probabilities ≤ 1) and wins only
  if its models explain the start or the goal better. The score is the best path's (Viterbi), not the
  marginal over paths.

Composed prefixes do not depend on the state: a :class:`SkillLibrary` caches them (and the skills'
reachability) across calls, so repeated selections from new states only evaluate Gaussians and plan.

The modules: :mod:`~skillseq.selection.results` (options, candidates, counts), :mod:`~skillseq.selection.prediction`
(predicted states and the precondition and goal tests), :mod:`~skillseq.selection.graph` (reachability and path
bounds) and :mod:`~skillseq.selection.library` (the search); every public name is here.
"""

from skillseq.selection.library import SkillLibrary, select_sequence
from skillseq.selection.results import Candidate, SearchCounts, Selection, SelectionOptions

__all__ = ["Candidate", "SearchCounts", "Selection", "SelectionOptions", "SkillLibrary", "select_sequence"]
