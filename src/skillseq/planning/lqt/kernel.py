"""The LQT's per-pass work compiled with numba: the local problem, the backward Riccati recursion, the rollout.

    stacked, augmented = local_problem(means, precisions, nominal, dt, b1, terminal_velocity_weight)
    gains, info = backward(stacked, augmented, control_weight)
    poses, velocities, controls, change = rollout(start, start_velocity, dt, b1, nominal, gains)

Same maths as their plain numpy references, :func:`skillseq.planning.lqt.riccati.local_problem_reference`,
:func:`skillseq.planning.lqt.riccati.backward_reference` and :func:`skillseq.planning.lqt.rollout.rollout_reference`
(tests/planning/test_lqt.py checks that they agree).
The backward step skips the structural zeros of ``[Ā_t | B̄_t]`` (about three quarters of it) and gets the
gain from one 7×7 Cholesky factor.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skillseq.geometry.manifold_kernel import log_into, rodrigues

N = 15      # augmented state [z; 1]
M = 7       # controls


@njit(cache=True)
def local_problem(means, precisions, nominal, h, b1, terminal_velocity_weight):
    """``[Ā_t | B̄_t]`` ``(T−1, 15, 22)`` and ``Q̄_t`` ``(T, 15, 15)`` about the nominal (see
    :func:`skillseq.planning.lqt.riccati.local_problem_reference` for the maths)."""
    n_steps = nominal.shape[0]
    stacked = np.zeros((max(n_steps - 1, 0), N, N + M))
    augmented = np.zeros((n_steps, N, N))
    offset, target = np.empty(M), np.empty(M)
    rotation = np.empty((3, 3))
    gamma = np.eye(M)
    half = np.empty((M, M))
    for t in range(n_steps - 1):
        log_into(nominal[t], nominal[t + 1], offset)          # c_t; Γ_{x̄_t→x̄_{t+1}} = Rot(−c_t) on S³
        rodrigues(-offset[3], -offset[4], -offset[5], rotation)
        gamma[3:6, 3:6] = rotation
        step = stacked[t]
        for i in range(M):
            shift = 0.0
            for j in range(M):
                g = gamma[i, j]
                step[i, j] = g
                step[i, M + j] = h * g
                step[M + i, M + j] = g
                step[i, N + j] = b1 * g
                step[M + i, N + j] = h * g
                shift += g * offset[j]
            step[i, 2 * M] = -shift
        step[2 * M, 2 * M] = 1.0
    for t in range(n_steps):
        log_into(nominal[t], means[t], target)                 # ρ_t; Γ_{μ̂_t→x̄_t} = Rot(+ρ_t) on S³
        rodrigues(target[3], target[4], target[5], rotation)
        gamma[3:6, 3:6] = rotation
        weights = augmented[t]
        for i in range(M):
            for j in range(M):
                total = 0.0
                for k in range(M):
                    total += gamma[i, k] * precisions[t, k, j]
                half[i, j] = total
        quadratic = 0.0
        for i in range(M):
            weighted = 0.0
            for j in range(M):
                total = 0.0
                for k in range(M):
                    total += half[i, k] * gamma[j, k]
                weights[i, j] = total
                weighted += total * target[j]
            weights[i, 2 * M] = -weighted
            weights[2 * M, i] = -weighted
            quadratic += target[i] * weighted
        weights[2 * M, 2 * M] = quadratic
        if t == n_steps - 1:
            for i in range(M, 2 * M):
                weights[i, i] = terminal_velocity_weight
    return stacked, augmented


@njit(cache=True)
def cost(means, precisions, states, velocities, controls, control_weight, terminal_velocity_weight):
    """J of :func:`skillseq.planning.lqt.problem.cost_reference` (same arguments but the problem unpacked)."""
    error = np.empty(M)
    tracking = 0.0
    for t in range(states.shape[0]):
        log_into(means[t], states[t], error)
        for i in range(M):
            row = 0.0
            for j in range(M):
                row += precisions[t, i, j] * error[j]
            tracking += error[i] * row
    effort = 0.0
    for t in range(controls.shape[0]):
        for i in range(M):
            effort += controls[t, i] * controls[t, i]
    final = 0.0
    for i in range(M):
        final += velocities[-1, i] * velocities[-1, i]
    return tracking + control_weight * effort + terminal_velocity_weight * final


@njit(cache=True)
def backward(stacked, augmented, control_weight):
    """``K̄_t`` ``(T−1, 7, 15)`` of the recursion of :func:`skillseq.planning.lqt.riccati.backward_reference`,
    and 0 or the step at which ``R + B̄ᵀ P̄ B̄`` was not positive definite (then ``1 + t``)."""
    n_controls = stacked.shape[0]
    width = N + M
    gains = np.zeros((n_controls, M, N))
    value = augmented[n_controls].copy()
    half = np.empty((width, N))
    block = np.empty((width, width))
    factor = np.empty((M, M))
    solved = np.empty((M, N))
    rows = np.empty((width, N), np.int64)       # the nonzeros of each column of [Ā_t | B̄_t]
    entries = np.empty((width, N))
    counts = np.empty(width, np.int64)
    for t in range(n_controls - 1, -1, -1):
        step = stacked[t]
        for c in range(width):
            count = 0
            for k in range(N):
                if step[k, c] != 0.0:
                    rows[c, count], entries[c, count] = k, step[k, c]
                    count += 1
            counts[c] = count
        # half[c] = (P̄ [Ā | B̄])[:, c], i.e. column c stored as a row (P̄ is symmetric)
        for c in range(width):
            for r in range(N):
                half[c, r] = 0.0
            for n in range(counts[c]):
                k, e = rows[c, n], entries[c, n]
                for r in range(N):
                    half[c, r] += e * value[k, r]
        # block = [Ā | B̄]ᵀ P̄ [Ā | B̄], symmetric: the upper triangle, mirrored
        for a in range(width):
            for c in range(a, width):
                total = 0.0
                for n in range(counts[a]):
                    total += entries[a, n] * half[c, rows[a, n]]
                block[a, c] = total
                block[c, a] = total
        # H = R + B̄ᵀ P̄ B̄ = L Lᵀ
        for i in range(M):
            for j in range(i + 1):
                total = block[N + i, N + j] + (control_weight if i == j else 0.0)
                for k in range(j):
                    total -= factor[i, k] * factor[j, k]
                if i == j:
                    if total <= 0.0:
                        return gains, t + 1
                    factor[i, i] = math.sqrt(total)
                else:
                    factor[i, j] = total / factor[j, j]
        # Y = L⁻¹ (B̄ᵀ P̄ Ā), K̄ = L⁻ᵀ Y
        for c in range(N):
            for i in range(M):
                total = block[N + i, c]
                for k in range(i):
                    total -= factor[i, k] * solved[k, c]
                solved[i, c] = total / factor[i, i]
            for i in range(M - 1, -1, -1):
                total = solved[i, c]
                for k in range(i + 1, M):
                    total -= factor[k, i] * gains[t, k, c]
                gains[t, i, c] = total / factor[i, i]
        # P̄_t = Q̄_t + Āᵀ P̄ Ā − Yᵀ Y, symmetric by construction
        next_value = augmented[t]
        for a in range(N):
            for c in range(a, N):
                total = next_value[a, c] + block[a, c]
                for k in range(M):
                    total -= solved[k, a] * solved[k, c]
                value[a, c] = total
                value[c, a] = total
    return gains, 0


@njit(cache=True)
def rollout(start, start_velocity, h, b1, nominal, gains):
    """The closed-loop manifold rollout (see :mod:`skillseq.planning.lqt.rollout`): poses ``(T, 8)``,
    velocities ``(T, 7)``, controls ``(T−1, 7)`` and the nominal change ``max_t ‖Log_{x̄_t}(x_t)‖``."""
    n_steps = nominal.shape[0]
    poses = np.empty((n_steps, 8))
    velocities = np.empty((n_steps, 7))
    controls = np.empty((max(n_steps - 1, 0), 7))
    local = np.empty(N)
    local[N - 1] = 1.0
    px, py, pz, qw, qx, qy, qz, g = start[0], start[1], start[2], start[3], start[4], start[5], start[6], start[7]
    v0, v1, v2, v3, v4, v5, v6 = (start_velocity[0], start_velocity[1], start_velocity[2], start_velocity[3],
                                  start_velocity[4], start_velocity[5], start_velocity[6])
    poses[0, 0], poses[0, 1], poses[0, 2], poses[0, 3] = px, py, pz, qw
    poses[0, 4], poses[0, 5], poses[0, 6], poses[0, 7] = qx, qy, qz, g
    velocities[0, :] = start_velocity
    quarter_pi2 = 0.25 * math.pi * math.pi
    change2 = 0.0
    for t in range(n_steps - 1):
        nx, ny, nz, nw, na, nb, nc, ng = (nominal[t, 0], nominal[t, 1], nominal[t, 2], nominal[t, 3],
                                          nominal[t, 4], nominal[t, 5], nominal[t, 6], nominal[t, 7])
        # e = Log_{x̄}(x), the S³ part without the hemisphere flip (see the rollout module)
        rw = nw * qw + na * qx + nb * qy + nc * qz
        rx = nw * qx - na * qw - nb * qz + nc * qy
        ry = nw * qy + na * qz - nb * qw - nc * qx
        rz = nw * qz - na * qy + nb * qx - nc * qw
        sine = math.sqrt(rx * rx + ry * ry + rz * rz)
        if sine < 1e-12 and rw > 0.0:
            scale = 1.0 / rw
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = e0 * e0 + e1 * e1 + e2 * e2
            a, b = 1.0 - e2norm / 6.0, 0.5 - e2norm / 24.0
        else:
            angle = math.atan2(sine, rw)
            scale = angle / sine
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = angle * angle
            halfsin = math.sin(0.5 * angle)
            a, b = math.sin(angle) / angle, 2.0 * halfsin * halfsin / e2norm
        d0, d1, d2, d6 = px - nx, py - ny, pz - nz, g - ng
        change2 = max(change2, d0 * d0 + d1 * d1 + d2 * d2 + d6 * d6 + e2norm)
        c0, c1, c2 = e1 * v5 - e2 * v4, e2 * v3 - e0 * v5, e0 * v4 - e1 * v3
        local[0], local[1], local[2], local[3], local[4], local[5], local[6] = d0, d1, d2, e0, e1, e2, d6
        local[7], local[8], local[9] = v0, v1, v2
        local[10] = v3 + a * c0 + b * (e1 * c2 - e2 * c1)
        local[11] = v4 + a * c1 + b * (e2 * c0 - e0 * c2)
        local[12] = v5 + a * c2 + b * (e0 * c1 - e1 * c0)
        local[13] = v6
        u = np.zeros(7)
        for i in range(7):
            total = 0.0
            for k in range(N):
                total -= gains[t, i, k] * local[k]
            u[i] = total
        u0, u1, u2, l3, l4, l5, u6 = u[0], u[1], u[2], u[3], u[4], u[5], u[6]
        c0, c1, c2 = e1 * l5 - e2 * l4, e2 * l3 - e0 * l5, e0 * l4 - e1 * l3
        u3 = l3 - a * c0 + b * (e1 * c2 - e2 * c1)
        u4 = l4 - a * c1 + b * (e2 * c0 - e0 * c2)
        u5 = l5 - a * c2 + b * (e0 * c1 - e1 * c0)
        controls[t, 0], controls[t, 1], controls[t, 2], controls[t, 3] = u0, u1, u2, u3
        controls[t, 4], controls[t, 5], controls[t, 6] = u4, u5, u6
        px += h * v0 + b1 * u0
        py += h * v1 + b1 * u1
        pz += h * v2 + b1 * u2
        g += h * v6 + b1 * u6
        s0, s1, s2 = h * v3 + b1 * u3, h * v4 + b1 * u4, h * v5 + b1 * u5
        theta2 = s0 * s0 + s1 * s1 + s2 * s2
        if theta2 < 1e-16:
            sinc, ew, b = 1.0 - theta2 / 6.0, 1.0 - 0.5 * theta2, 0.5 - theta2 / 24.0
        else:
            theta = math.sqrt(theta2)
            halfsin = math.sin(0.5 * theta)
            sinc, ew, b = math.sin(theta) / theta, math.cos(theta), 2.0 * halfsin * halfsin / theta2
        ea, eb, ec = sinc * s0, sinc * s1, sinc * s2
        qw, qx, qy, qz = (qw * ew - qx * ea - qy * eb - qz * ec,
                          qw * ea + qx * ew + qy * ec - qz * eb,
                          qw * eb - qx * ec + qy * ew + qz * ea,
                          qw * ec + qx * eb - qy * ea + qz * ew)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
        y0, y1, y2 = v3 + h * u3, v4 + h * u4, v5 + h * u5
        if theta2 > quarter_pi2:
            # more than a half turn in one step: Γ = Rot(−Log(Exp(s))) with the hemisphere flip of Log
            fw, fa, fb, fc = ew, ea, eb, ec
            if fw < 0:
                fw, fa, fb, fc = -fw, -fa, -fb, -fc
            fs = math.sqrt(fa * fa + fb * fb + fc * fc)
            fscale = 1.0 / max(fw, 1e-300) if (fs < 1e-12 and fw > 0) else math.atan2(fs, fw) / (1.0 if fs < 1e-12 else fs)
            r0, r1, r2 = -fa * fscale, -fb * fscale, -fc * fscale
            rt = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            ra = 1.0 if rt == 0.0 else math.sin(rt) / rt
            rh = 1.0 if rt == 0.0 else math.sin(0.5 * rt) / (0.5 * rt)
            rb = 0.5 * rh * rh
            k0, k1, k2 = r1 * y2 - r2 * y1, r2 * y0 - r0 * y2, r0 * y1 - r1 * y0
            v3 = y0 + ra * k0 + rb * (r1 * k2 - r2 * k1)
            v4 = y1 + ra * k1 + rb * (r2 * k0 - r0 * k2)
            v5 = y2 + ra * k2 + rb * (r0 * k1 - r1 * k0)
        else:
            c0, c1, c2 = s1 * y2 - s2 * y1, s2 * y0 - s0 * y2, s0 * y1 - s1 * y0
            v3 = y0 - sinc * c0 + b * (s1 * c2 - s2 * c1)
            v4 = y1 - sinc * c1 + b * (s2 * c0 - s0 * c2)
            v5 = y2 - sinc * c2 + b * (s0 * c1 - s1 * c0)
        v0, v1, v2, v6 = v0 + h * u0, v1 + h * u1, v2 + h * u2, v6 + h * u6
        poses[t + 1, 0], poses[t + 1, 1], poses[t + 1, 2], poses[t + 1, 3] = px, py, pz, qw
        poses[t + 1, 4], poses[t + 1, 5], poses[t + 1, 6], poses[t + 1, 7] = qx, qy, qz, g
        velocities[t + 1, 0], velocities[t + 1, 1], velocities[t + 1, 2] = v0, v1, v2
        velocities[t + 1, 3], velocities[t + 1, 4], velocities[t + 1, 5], velocities[t + 1, 6] = v3, v4, v5, v6
    last = n_steps - 1
    nx, ny, nz, nw, na, nb, nc, ng = (nominal[last, 0], nominal[last, 1], nominal[last, 2], nominal[last, 3],
                                      nominal[last, 4], nominal[last, 5], nominal[last, 6], nominal[last, 7])
    rx = nw * qx - na * qw - nb * qz + nc * qy
    ry = nw * qy + na * qz - nb * qw - nc * qx
    rz = nw * qz - na * qy + nb * qx - nc * qw
    angle = math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), nw * qw + na * qx + nb * qy + nc * qz)
    change2 = max(change2, (px - nx) ** 2 + (py - ny) ** 2 + (pz - nz) ** 2 + (g - ng) ** 2 + angle * angle)
    return poses, velocities, controls, math.sqrt(change2)
