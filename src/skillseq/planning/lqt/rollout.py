"""The closed-loop rollout of one LQT pass on the manifold: a plain numpy reference and the fast path.

    states, velocities, controls, change = rollout(problem, nominal, gains)

With the local state ``z_t = [Log_{x̄_t}(x_t); Γ_{x_t→x̄_t} v_t]`` about the nominal ``x̄``, the law of the
pass is applied on the manifold:

    u_t = Γ_{x̄_t→x_t}(−K̄_t [z_t; 1]),   x_{t+1} = Exp_{x_t}(Δt v_t + b₁ u_t),   v_{t+1} = Γ_{x_t→x_{t+1}}(v_t + Δt u_t).

[decision] The S³ part of ``Log_{x̄_t}(x_t)`` is the sphere's Log without the hemisphere flip
(:func:`skillseq.geometry.manifold.sphere_log`): both quaternion sequences are continuous from the same
start, so the feedback error stays continuous even when a rollout passes half a turn away from its nominal
(with the flip, a first pass towards a target rotated by almost 180° can settle on a spinning reference).
It equals the library's Log whenever the two are less than half a turn apart (docs/theory.md).

:func:`rollout_reference` writes the law with the library's manifold functions, step by step.
:func:`rollout` is the same law compiled with numba, with the Hamilton product, Rodrigues' formula and
the S³ Log written out for 3- and 4-vectors, because the rollout runs once per pass and backtracking step of
every plan and replan (docs/realtime.md). tests/planning/test_lqt.py checks that both agree to round-off.
"""

from __future__ import annotations

import numpy as np

from skillseq.geometry import manifold, quaternion
from skillseq.planning.lqt.options import DIM
from skillseq.planning.lqt.problem import S3, Problem


def rollout_reference(problem: Problem, nominal: np.ndarray,
                      gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The closed-loop rollout written with :mod:`skillseq.geometry.manifold` (see the module docstring).

    Args:
        problem: the tracking problem (start, start velocity, Δt, b₁).
        nominal: ``(T, 8)`` the pass's nominal x̄.
        gains: ``(T−1, 7, 15)`` K̄_t of :func:`skillseq.planning.lqt.riccati.backward`.
    Returns:
        states ``(T, 8)``, velocities ``(T, 7)``, controls ``(T−1, 7)`` and the nominal change
        ``max_t ‖Log_{x̄_t}(x_t)‖`` (with the unflipped S³ Log).
    """
    n_steps = nominal.shape[0]
    states, velocities = [problem.start.copy()], [problem.start_velocity.copy()]
    controls, changes = [], []
    for t in range(n_steps):
        x, v = states[-1], velocities[-1]
        error = manifold.log(nominal[t], x)
        error[S3] = manifold.sphere_log(quaternion.multiply(quaternion.conjugate(nominal[t, 3:7]), x[3:7]))
        changes.append(np.linalg.norm(error))
        if t == n_steps - 1:
            break
        to_nominal = np.eye(DIM)
        to_nominal[S3, S3] = manifold.rotation_exp(error[S3])          # Γ_{x→x̄} = Rot(e)
        local = -gains[t] @ np.concatenate([error, to_nominal @ v, [1.0]])
        u = to_nominal.T @ local                                        # Γ_{x̄→x} = Rot(−e)
        following = manifold.exp(x, problem.dt * v + problem.b1 * u)
        velocities.append(manifold.transport(x, following) @ (v + problem.dt * u))
        states.append(following)
        controls.append(u)
    return (np.array(states), np.array(velocities), np.array(controls).reshape(n_steps - 1, DIM),
            float(max(changes)))


def rollout(problem: Problem, nominal: np.ndarray,
            gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """:func:`rollout_reference` compiled (:func:`skillseq.planning.lqt.kernel.rollout`; same arguments, same
    results up to round-off).

    Only the S³ block is curved (transports are identities on position and gripper); with ``e = Log_{q̄}(q)``
    the transports are ``Γ_{x→x̄} = Rot(e)`` and ``Γ_{x̄→x} = Rot(−e)``, and ``Γ_{x_t→x_{t+1}} =
    Rot(−Log_{q_t}(q_{t+1}))``, written out for 3- and 4-vectors.
    """
    from skillseq.planning.lqt import kernel

    poses, velocities, controls, change = kernel.rollout(
        np.ascontiguousarray(problem.start, dtype=float), np.ascontiguousarray(problem.start_velocity, dtype=float),
        float(problem.dt), float(problem.b1), np.ascontiguousarray(nominal, dtype=float),
        np.ascontiguousarray(gains, dtype=float))
    return poses, velocities, controls, float(change)
