"""Baxter valve leave-one-out: ours (position only and with velocity features) against a Euclidean peer.

Each of the 8 folds learns from 7 demonstrations (frames ``valve`` and ``target``) and reproduces the 8th
from its first state to its last (its goal), over its own length (200 steps of 0.1 s).

* **ours**: ``Skill.learn`` (K = 8 and 12, seed 0) with the default position-only model and with
  ``LearningOptions(velocities=True)``; ``Skill.reproduce`` with its defaults (goal conditioning on; the
  LQT's ``first_nominal="auto"``: ``"start"`` for the position-only model, ``"best"`` with velocities);
  the position-only model also with ``first_nominal="best"``, and with ``"best"`` and block-diagonal
  covariances (``covariance_structure="blocks"``); the velocity model with its default covariances
  (``"auto"``: blocks) and with full ones (``"full"``, its default before).
* **peer**, written here from hmmlearn and a dense batch LQR: per frame the features
  ``[p (3), q (4), ṗ (3), q̇ (4)]`` of the demonstration seen from the frame (quaternions sign-continuous,
  velocities by central differences), all frames side by side in one hmmlearn ``GaussianHMM`` (full
  covariances, a left-right chain started by k-bins as ours, ``min_covar`` 1e-5); the state sequence is the argmax of the marginal
  state probabilities ``π Aᵗ`` stretched over the horizon; every state's frame blocks are moved to the world
  (``blockdiag(R, Q_L, R, Q_L)``, translation on p only) and multiplied as Euclidean Gaussians; a batch LQR
  on the 14-dimensional double integrator tracks them from the start (zero velocity) with the goal as a
  terminal target (σ 0.05 mm / 2e-4 on the quaternion, like our goal conditioning), and the quaternions of
  the result are normalized.

Metrics against the held-out demonstration: DTW path error (dynamic time warping on positions; mean
position error in cm and mean rotation angle in rad over the aligned pairs), the time-aligned (index)
position error, valve approach (closest
distance of the reference to the valve frame's origin, mm), end error (mm), peak linear speed (m/s), RMS
jerk (m/s³), learning and reproduction CPU time (means over folds; ratios against the peer of the same K).
Prints a markdown table and the valve approach per fold; never asserts. Run: ``.venv/bin/python bench/baxter_peer.py`` (about 1–2 min).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

import skillseq as ss
from skillseq.datasets import baxter_valve
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold, quaternion
from skillseq.models.learning import LearningOptions
from skillseq.planning.lqt import TrackingOptions

FRAMES = ("valve", "target")
COMPONENTS = (8, 12)
PEER_CONTROL_WEIGHT = 1.0
MIN_COVAR = 1e-5
GOAL_STD = (5e-5, 2e-4)


def dtw_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index pairs of the dynamic time warping of two position sequences ``(n, 3)``, ``(m, 3)``."""
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    total = np.full((len(a) + 1, len(b) + 1), np.inf)
    total[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        row = cost[i - 1]
        for j in range(1, len(b) + 1):
            total[i, j] = row[j - 1] + min(total[i - 1, j], total[i, j - 1], total[i - 1, j - 1])
    i, j, pairs = len(a), len(b), []
    while i > 0 and j > 0:
        pairs.append((i - 1, j - 1))
        step = int(np.argmin([total[i - 1, j - 1], total[i - 1, j], total[i, j - 1]]))
        i, j = (i - 1, j - 1) if step == 0 else (i - 1, j) if step == 1 else (i, j - 1)
    return np.array(pairs[::-1])


def metrics(states: np.ndarray, demo: ss.Demonstration) -> dict:
    """The bench's figures of one reproduction ``(T, 8)`` against the held-out demonstration."""
    pairs = dtw_pairs(states[:, :3], demo.robot[:, :3])
    position = np.linalg.norm(states[pairs[:, 0], :3] - demo.robot[pairs[:, 1], :3], axis=1).mean()
    rotation = manifold.orientation_angle(states[pairs[:, 0], :7], demo.robot[pairs[:, 1], :7]).mean()
    valve = np.linalg.norm(states[:, :3] - demo.objects["valve"][0, :3], axis=1).min()
    end = np.linalg.norm(states[-1, :3] - demo.robot[-1, :3])
    velocity = np.diff(states[:, :3], axis=0) / demo.dt
    jerk = np.diff(velocity, n=2, axis=0) / demo.dt**2
    aligned = np.linalg.norm(states[:, :3] - demo.robot[:len(states), :3], axis=1).mean()
    return {"dtw_cm": 100 * position, "dtw_rad": rotation, "time_cm": 100 * aligned, "valve_mm": 1e3 * valve,
            "end_mm": 1e3 * end,
            "peak_speed": np.linalg.norm(velocity, axis=1).max(), "jerk": np.sqrt(np.mean(np.sum(jerk**2, axis=1)))}


# ---------------------------------------------------------------- the peer: hmmlearn + batch LQR
def continuous(q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Quaternions ``(T, 4)`` with signs made continuous (the first nearest ``reference``)."""
    q = q.copy()
    previous = q[0] if reference is None else reference
    for t in range(len(q)):
        if q[t] @ previous < 0:
            q[t] = -q[t]
        previous = q[t]
    return q


def peer_features(demo: ss.Demonstration, reference: np.ndarray) -> np.ndarray:
    """``(T, 14 P)``: per frame ``[p, q, ṗ, q̇]`` of the demonstration seen from the frame at its start."""
    blocks = []
    for name in FRAMES:
        local = frame_ops.to_local(demo.frame_pose(name, 0), demo.robot)[:, :7]
        local[:, 3:7] = continuous(local[:, 3:7], reference[name])
        blocks += [local, np.gradient(local, demo.dt, axis=0)]
    features = np.concatenate(blocks, axis=1)
    # order per frame: p, q, ṗ, q̇
    return features


def peer_learn(demos: list[ss.Demonstration], n_components: int):
    from hmmlearn import hmm

    reference = {name: frame_ops.to_local(demos[0].frame_pose(name, 0), demos[0].robot[:1])[0, 3:7] for name in FRAMES}
    data = [peer_features(d, reference) for d in demos]
    model = hmm.GaussianHMM(n_components, covariance_type="full", n_iter=100, tol=1e-4, min_covar=MIN_COVAR,
                            random_state=0, init_params="", params="stmc")
    # k-bins start, as ours: every demonstration cut into K equal time slices, slice k to state k
    slices = [np.array_split(x, n_components) for x in data]
    model.means_ = np.array([np.concatenate([s[j] for s in slices]).mean(axis=0) for j in range(n_components)])
    model.covars_ = np.array([np.cov(np.concatenate([s[j] for s in slices]).T) + MIN_COVAR * np.eye(data[0].shape[1])
                              for j in range(n_components)])
    model.startprob_ = np.eye(n_components)[0]
    length = np.mean([len(x) for x in data])
    stay = 1.0 - n_components / length
    model.transmat_ = np.diag(np.full(n_components, stay)) + np.diag(np.full(n_components - 1, 1 - stay), 1)
    model.transmat_[-1, -1] = 1.0
    model.fit(np.concatenate(data), [len(x) for x in data])
    return model, reference


def peer_reproduce(learned, demo: ss.Demonstration, horizon: int) -> np.ndarray:
    model, reference = learned
    k = model.n_components
    # state sequence: the argmax of the marginals π Aᵗ, the expected progress through the chain
    marginal = model.startprob_.copy()
    path = np.empty(horizon, dtype=int)
    for t in range(horizon):
        path[t] = np.argmax(marginal)
        marginal = marginal @ model.transmat_
    # each state's product of its frame blocks in the world
    means, precisions = np.zeros((k, 14)), np.zeros((k, 14, 14))
    for p, name in enumerate(FRAMES):
        pose = demo.frame_pose(name, 0)
        rotation, left = quaternion.to_matrix(pose[3:7]), quaternion.left_matrix(pose[3:7])
        a = np.zeros((14, 14))
        a[0:3, 0:3], a[3:7, 3:7], a[7:10, 7:10], a[10:14, 10:14] = rotation, left, rotation, left
        b = np.zeros(14)
        b[:3] = pose[:3]
        block = slice(14 * p, 14 * p + 14)
        for j in range(k):
            mean = a @ model.means_[j, block] + b
            covariance = a @ model.covars_[j][block, block] @ a.T
            precision = np.linalg.inv(covariance)
            precisions[j] += precision
            means[j] += precision @ mean
    for j in range(k):
        means[j] = np.linalg.solve(precisions[j], means[j])
    targets, weights = means[path], precisions[path].copy()
    goal = demo.robot[-1, :7].copy()
    goal[3:7] = goal[3:7] if goal[3:7] @ targets[-1, 3:7] >= 0 else -goal[3:7]
    goal_precision = np.zeros((14, 14))
    goal_precision[:3, :3] = np.eye(3) / GOAL_STD[0] ** 2
    goal_precision[3:7, 3:7] = np.eye(4) / GOAL_STD[1] ** 2
    last = weights[-1] + goal_precision
    targets[-1] = np.linalg.solve(last, weights[-1] @ targets[-1] + goal_precision @ np.concatenate([goal, np.zeros(7)]))
    weights[-1] = last
    start = demo.robot[0, :7].copy()
    start[3:7] = start[3:7] if start[3:7] @ targets[0, 3:7] >= 0 else -start[3:7]
    x = batch_lqr(targets, weights, np.concatenate([start, np.zeros(7)]), demo.dt, PEER_CONTROL_WEIGHT)
    states = np.concatenate([x[:, :7], np.full((horizon, 1), demo.robot[0, 7])], axis=1)
    states[:, 3:7] /= np.linalg.norm(states[:, 3:7], axis=1, keepdims=True)
    return states


def batch_lqr(targets: np.ndarray, weights: np.ndarray, start: np.ndarray, dt: float, r: float) -> np.ndarray:
    """Dense least squares of ``Σ (x_t − μ_t)ᵀ Q_t (x_t − μ_t) + r Σ ‖u_t‖²`` for the double integrator
    ``[p; ṗ]`` (7 + 7) with ``x_{t+1} = A x_t + B u_t``; returns the states ``(T, 14)``."""
    n, d = len(targets), 7
    a = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
    b = np.vstack([0.5 * dt**2 * np.eye(d), dt * np.eye(d)])
    sx = np.zeros((n * 2 * d, 2 * d))
    su = np.zeros((n * 2 * d, (n - 1) * d))
    power = np.eye(2 * d)
    powers = [power]
    for _ in range(n):
        power = a @ power
        powers.append(power)
    for t in range(n):
        sx[t * 2 * d:(t + 1) * 2 * d] = powers[t]
        for s in range(t):
            su[t * 2 * d:(t + 1) * 2 * d, s * d:(s + 1) * d] = powers[t - s - 1] @ b
    q = np.zeros((n * 2 * d, n * 2 * d))
    for t in range(n):
        q[t * 2 * d:(t + 1) * 2 * d, t * 2 * d:(t + 1) * 2 * d] = weights[t]
    weighted = su.T @ q
    u = np.linalg.solve(weighted @ su + r * np.eye((n - 1) * d), weighted @ (targets.reshape(-1) - sx @ start))
    return (sx @ start + su @ u).reshape(n, 2 * d)


# ---------------------------------------------------------------- ours
def ours_learn(demos, n_components: int, velocities: bool, structure: str = "auto"):
    return ss.Skill.learn("valve", demos, list(FRAMES), n_components, seed=0,
                          options=LearningOptions(velocities=velocities, covariance_structure=structure))


def ours_reproduce(skill, demo, horizon: int, first_nominal: str = "best") -> np.ndarray:
    state = ss.State(demo.robot[0], {name: demo.objects[name][0] for name in FRAMES})
    return skill.reproduce(state, goal=demo.robot[-1], horizon=horizon,
                           tracking=TrackingOptions(first_nominal=first_nominal)).states


def main() -> None:
    demos = baxter_valve()
    variants = []
    for k in COMPONENTS:
        variants += [(f"peer hmmlearn + batch LQR (pose + velocity), K {k}", k, "peer", None, None),
                     (f"ours, position only (default LQT: first nominal x_1), K {k}", k, False, "start", "auto"),
                     (f"ours, position only, LQT first_nominal=\"best\", K {k}", k, False, "best", "auto"),
                     (f"ours, position only, covariance_structure=\"blocks\", LQT \"best\", K {k}", k, False, "best",
                      "blocks"),
                     (f"ours, with velocities, covariance_structure=\"full\", K {k}", k, True, "best", "full"),
                     (f"ours, with velocities (default: blocks), K {k}", k, True, "best", "auto")]
    with warnings.catch_warnings():      # compile the numba kernels outside the timings
        warnings.simplefilter("ignore")
        for velocities in (False, True):
            ours_reproduce(ours_learn(demos[1:], COMPONENTS[0], velocities), demos[0], demos[0].n_samples)
    results = {name: [] for name, *_ in variants}
    learn_time = {name: 0.0 for name, *_ in variants}
    reproduce_time = {name: 0.0 for name, *_ in variants}
    for held in range(len(demos)):
        train = [d for i, d in enumerate(demos) if i != held]
        test = demos[held]
        for name, k, kind, first, structure in variants:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                start = time.process_time()
                learned = peer_learn(train, k) if kind == "peer" else ours_learn(train, k, kind, structure)
                learn_time[name] += time.process_time() - start
                start = time.process_time()
                states = peer_reproduce(learned, test, test.n_samples) if kind == "peer" else \
                    ours_reproduce(learned, test, test.n_samples, first)
                reproduce_time[name] += time.process_time() - start
            results[name].append(metrics(states, test))
    print("| pipeline | DTW position (cm) | DTW rotation (rad) | time-aligned position (cm) | valve approach (mm) "
          "| end (mm) | peak speed (m/s) | RMS jerk (m/s³) | learning s (ratio) | reproduction s (ratio) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, k, kind, first, structure in variants:
        peer = f"peer hmmlearn + batch LQR (pose + velocity), K {k}"
        mean = {key: np.mean([r[key] for r in results[name]]) for key in results[name][0]}
        worst_valve = max(r["valve_mm"] for r in results[name])
        n = len(demos)
        print(f"| {name} | {mean['dtw_cm']:.2f} | {mean['dtw_rad']:.3f} | {mean['time_cm']:.2f} "
              f"| {mean['valve_mm']:.1f} (max {worst_valve:.1f}) "
              f"| {mean['end_mm']:.2f} | {mean['peak_speed']:.2f} | {mean['jerk']:.1f} "
              f"| {learn_time[name] / n:.3f} ({learn_time[name] / learn_time[peer]:.2f}) "
              f"| {reproduce_time[name] / n:.3f} ({reproduce_time[name] / reproduce_time[peer]:.2f}) |")
    print("\nvalve approach per fold (mm)")
    for name, *_ in variants:
        print(f"| {name} | " + " | ".join(f"{r['valve_mm']:.1f}" for r in results[name]) + " |")
    demo_speed = np.mean([np.linalg.norm(np.diff(d.robot[:, :3], axis=0), axis=1).max() / d.dt for d in demos])
    print(f"\nthe demonstrations' own peak speed: {demo_speed:.2f} m/s (mean over the 8)")


if __name__ == "__main__":
    main()
