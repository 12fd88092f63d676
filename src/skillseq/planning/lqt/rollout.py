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
:func:`rollout` is the same law unrolled into Python floats — the Hamilton product, Rodrigues' formula and
the S³ Log inlined for 3- and 4-vectors, where each numpy call costs more than the arithmetic — because the
rollout runs once per pass and backtracking step of every plan and replan (its speed against the
reference: docs/decisions.md). tests/planning/test_lqt.py checks that both agree to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from skillseq.geometry import manifold, quaternion
from skillseq.planning.lqt.options import AUGMENTED_DIM, DIM, STATE_DIM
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
    """:func:`rollout_reference` unrolled into floats (same arguments, same results up to round-off).

    Only the S³ block is curved (transports are identities on position and gripper); with ``e = Log_{q̄}(q)``
    the transports are ``Γ_{x→x̄} = Rot(e)`` and ``Γ_{x̄→x} = Rot(−e)``, and ``Γ_{x_t→x_{t+1}} =
    Rot(−Log_{q_t}(q_{t+1}))``. Only the 7×15 gain product uses numpy.
    """
    h, b1 = problem.dt, problem.b1
    n_steps = nominal.shape[0]
    negative_gains = list(-gains)
    nominal_list = nominal.tolist()
    px, py, pz, qw, qx, qy, qz, g = problem.start.tolist()
    v0, v1, v2, v3, v4, v5, v6 = problem.start_velocity.tolist()
    poses = [(px, py, pz, qw, qx, qy, qz, g)]
    velocities = [(v0, v1, v2, v3, v4, v5, v6)]
    controls = []
    local = np.empty(AUGMENTED_DIM)
    local[STATE_DIM] = 1.0
    quarter_pi2 = 0.25 * math.pi * math.pi
    dot, sqrt, sin, cos, atan2 = np.dot, math.sqrt, math.sin, math.cos, math.atan2
    change2 = 0.0
    for t in range(n_steps - 1):
        nx, ny, nz, nw, na, nb, nc, ng = nominal_list[t]
        # e = Log_{x̄}(x); its S³ part is the sphere Log of q̄* ⊗ q *without* the hemisphere flip of
        # manifold.quat_log: both quaternion sequences are continuous from the same start, so e stays
        # continuous in t even if the rollout passes half a turn away from the nominal (equal to the
        # library's Log otherwise, i.e. whenever q̄*·q ≥ 0).
        rw = nw * qw + na * qx + nb * qy + nc * qz
        rx = nw * qx - na * qw - nb * qz + nc * qy
        ry = nw * qy + na * qz - nb * qw - nc * qx
        rz = nw * qz - na * qy + nb * qx - nc * qw
        sine = sqrt(rx * rx + ry * ry + rz * rz)
        if sine < 1e-12 and rw > 0.0:
            scale = 1.0 / rw
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = e0 * e0 + e1 * e1 + e2 * e2
            a, b = 1.0 - e2norm / 6.0, 0.5 - e2norm / 24.0  # Rodrigues coefficients, series
        else:
            angle = atan2(sine, rw)
            scale = angle / sine
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = angle * angle
            half = sin(0.5 * angle)
            a, b = sin(angle) / angle, 2.0 * half * half / e2norm  # Rot(e) = I + a[e]× + b[e]×²
        d0, d1, d2, d6 = px - nx, py - ny, pz - nz, g - ng
        change2 = max(change2, d0 * d0 + d1 * d1 + d2 * d2 + d6 * d6 + e2norm)
        # w = Rot(e) v (velocity transported to the nominal's tangent space)
        c0, c1, c2 = e1 * v5 - e2 * v4, e2 * v3 - e0 * v5, e0 * v4 - e1 * v3
        local[:STATE_DIM] = (d0, d1, d2, e0, e1, e2, d6, v0, v1, v2,
                             v3 + a * c0 + b * (e1 * c2 - e2 * c1),
                             v4 + a * c1 + b * (e2 * c0 - e0 * c2),
                             v5 + a * c2 + b * (e0 * c1 - e1 * c0), v6)
        u0, u1, u2, l3, l4, l5, u6 = dot(negative_gains[t], local).tolist()
        # u = Rot(−e) (−K̄ z̄) back in the tangent space of x_t
        c0, c1, c2 = e1 * l5 - e2 * l4, e2 * l3 - e0 * l5, e0 * l4 - e1 * l3
        u3 = l3 - a * c0 + b * (e1 * c2 - e2 * c1)
        u4 = l4 - a * c1 + b * (e2 * c0 - e0 * c2)
        u5 = l5 - a * c2 + b * (e0 * c1 - e1 * c0)
        controls.append((u0, u1, u2, u3, u4, u5, u6))
        # x_{t+1} = Exp_{x_t}(s), s = Δt v + b₁ u
        px += h * v0 + b1 * u0
        py += h * v1 + b1 * u1
        pz += h * v2 + b1 * u2
        g += h * v6 + b1 * u6
        s0, s1, s2 = h * v3 + b1 * u3, h * v4 + b1 * u4, h * v5 + b1 * u5
        theta2 = s0 * s0 + s1 * s1 + s2 * s2
        if theta2 < 1e-16:
            sinc, ew, b = 1.0 - theta2 / 6.0, 1.0 - 0.5 * theta2, 0.5 - theta2 / 24.0
        else:
            theta = sqrt(theta2)
            half = sin(0.5 * theta)
            sinc, ew, b = sin(theta) / theta, cos(theta), 2.0 * half * half / theta2
        ea, eb, ec = sinc * s0, sinc * s1, sinc * s2
        qw, qx, qy, qz = (qw * ew - qx * ea - qy * eb - qz * ec,
                          qw * ea + qx * ew + qy * ec - qz * eb,
                          qw * eb - qx * ec + qy * ew + qz * ea,
                          qw * ec + qx * eb - qy * ea + qz * ew)
        norm = sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
        # v_{t+1} = Rot(−Log_{q_t}(q_{t+1})) (v + Δt u); that Log is s itself while ‖s‖ ≤ π/2, so
        # Rot(−s) reuses the coefficients of Exp_e(s): sinc ‖s‖ and 2 sin²(‖s‖/2)/‖s‖².
        y0, y1, y2 = v3 + h * u3, v4 + h * u4, v5 + h * u5
        if theta2 > quarter_pi2:  # > (π/2)²: a step of more than a half turn, never in practice
            rotation = manifold.rotation_exp(-manifold.quat_log(np.array([ew, ea, eb, ec])))
            v3, v4, v5 = (rotation @ np.array([y0, y1, y2])).tolist()
        else:
            a = sinc
            c0, c1, c2 = s1 * y2 - s2 * y1, s2 * y0 - s0 * y2, s0 * y1 - s1 * y0
            v3 = y0 - a * c0 + b * (s1 * c2 - s2 * c1)
            v4 = y1 - a * c1 + b * (s2 * c0 - s0 * c2)
            v5 = y2 - a * c2 + b * (s0 * c1 - s1 * c0)
        v0, v1, v2, v6 = v0 + h * u0, v1 + h * u1, v2 + h * u2, v6 + h * u6
        poses.append((px, py, pz, qw, qx, qy, qz, g))
        velocities.append((v0, v1, v2, v3, v4, v5, v6))
    # The last step's distance to the nominal, with the same unwrapped S³ Log as in the loop.
    nx, ny, nz, nw, na, nb, nc, ng = nominal_list[-1]
    rx = nw * qx - na * qw - nb * qz + nc * qy
    ry = nw * qy + na * qz - nb * qw - nc * qx
    rz = nw * qz - na * qy + nb * qx - nc * qw
    angle = atan2(sqrt(rx * rx + ry * ry + rz * rz), nw * qw + na * qx + nb * qy + nc * qz)
    change2 = max(change2, (px - nx) ** 2 + (py - ny) ** 2 + (pz - nz) ** 2 + (g - ng) ** 2 + angle * angle)
    return (np.array(poses), np.array(velocities), np.array(controls).reshape(n_steps - 1, DIM),
            math.sqrt(change2))
