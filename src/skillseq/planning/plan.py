"""The one planning path of a TP-HSMM: frames → global Gaussians → emission table → modified Viterbi.

    plan = plan_components(model, frame_poses, start, goal, horizon)
    plan.path              # (T,) s*, the component at every step
    plan.means             # (T, 8) μ̂ of s*_t at every step: what the LQT tracks

A skill (:meth:`skillseq.Skill.plan`), a composed task (:meth:`skillseq.Task.plan`) and Alg. 2
(:func:`skillseq.execute`) all plan through :func:`plan_components`; :func:`decode_components` is the same
path with every observation seen (decoding a demonstration).

1. The global Gaussians ``(μ̂_k, Σ̂_k)`` of every component for the observed frames (eq. (1),
   :meth:`TPHSMM.global_gaussians`).
2. The emission table of eq. (3) with missing observations: only ``ξ_1`` (the start) and, with a goal,
   ``ξ_T`` are observed (docs/theory.md, "Planning with missing observations").
3. The HSMM Viterbi recursion over ``T`` steps (:func:`skillseq.planning.viterbi.hsmm_viterbi`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from skillseq import validation
from skillseq.models.tphsmm import TPHSMM
from skillseq.planning.viterbi import Segment, hsmm_viterbi
from skillseq.stats import gaussian


@dataclass(frozen=True, eq=False)
class ComponentPlan:
    """The most likely component sequence s* of a TP-HSMM and the Gaussians it selects.

    Attributes:
        path: ``(T,)`` s*_t, the component active at step t.
        segments: s* run-length encoded: ``(component, start, stop)`` with ``stop`` exclusive.
        log_likelihood: log-probability of s* and the observed emissions (eq. (3)).
        means, covariances: ``(T, 8)``, ``(T, 7, 7)`` the global Gaussians of s*_t at every step.
    """

    path: np.ndarray
    segments: list[Segment]
    log_likelihood: float
    means: np.ndarray
    covariances: np.ndarray

    @property
    def horizon(self) -> int:
        """T, the number of planned steps."""
        return len(self.path)


def observation_log_emission(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
                             goal: np.ndarray | None, horizon: int) -> np.ndarray:
    """Emission table of eq. (3) with missing observations: ``(T, K)``, zero except the first row
    (``log N(ξ_1 | μ̂_k, Σ̂_k)``) and, with a goal, the last row (``log N(ξ_T | μ̂_k, Σ̂_k)``)."""
    horizon = validation.horizon(horizon)
    table = np.zeros((horizon, len(means)))
    start = validation.robot_states(start, "start", ndim=1)
    table[0] += gaussian.log_density_table(start[None], means, covariances)[0]
    if goal is not None:
        goal = validation.robot_states(goal, "goal", ndim=1)
        table[-1] += gaussian.log_density_table(goal[None], means, covariances)[0]
    return table


def plan_components(model: TPHSMM, frame_poses: Mapping[str, np.ndarray], start: np.ndarray,
                    goal: np.ndarray | None = None, horizon: int | None = None,
                    restrict_final: bool = True) -> ComponentPlan:
    """s* of ``model`` from the robot state ``start`` to ``goal`` with the frames at ``frame_poses``.

    Args:
        model: Θ (of a skill or a composed task).
        frame_poses: ``{frame: (7,) pose}`` for every frame of ``model.frames``.
        start: ``(8,)`` the observed robot state ξ_1.
        goal: ``(8,)`` the desired final robot state ξ_T; None observes ξ_1 only.
        horizon: T (default: ``model.mean_length``).
        restrict_final: end s* in a final component (eq. (3) with the exit probabilities ε).
    Raises:
        UnknownFrame: a frame of the model is missing from ``frame_poses``.
        InfeasibleHorizon: no path of T steps exists.
    """
    horizon = model.mean_length if horizon is None else horizon
    means, covariances = model.global_gaussians(frame_poses)
    log_emission = observation_log_emission(means, covariances, start, goal, horizon)
    return _viterbi(model, means, covariances, log_emission, restrict_final)


def decode_components(model: TPHSMM, frame_poses: Mapping[str, np.ndarray], observations: np.ndarray) -> ComponentPlan:
    """s* of a fully observed robot trajectory ``observations`` ``(T, 8)`` (eq. (3) with every observation,
    not restricted to end in a final component)."""
    observations = validation.robot_states(observations, "observations", ndim=2)
    means, covariances = model.global_gaussians(frame_poses)
    log_emission = gaussian.log_density_table(observations, means, covariances)
    return _viterbi(model, means, covariances, log_emission, restrict_final=False)


def _viterbi(model: TPHSMM, means: np.ndarray, covariances: np.ndarray, log_emission: np.ndarray,
             restrict_final: bool) -> ComponentPlan:
    log_init, log_trans, log_exit = model.log_parameters()
    result = hsmm_viterbi(log_emission, log_init, log_trans, log_exit, model.duration_log_pmf(len(log_emission)),
                          restrict_final=restrict_final)
    return ComponentPlan(path=result.path, segments=result.segments, log_likelihood=result.log_likelihood,
                         means=means[result.path], covariances=covariances[result.path])
