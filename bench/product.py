"""The product of Gaussians (eq. (1)): time and J of the library's search against a peer, side by side.

The peer is the plain Riemannian Gauss–Newton fixed point of Zeestraten's thesis and of the earlier
library, written here: Λ̃_i = Γ_{μ_i→μ} Λ_i Γᵀ, Δ = (Σ Λ̃_i)⁻¹ Σ Λ̃_i Log_μ(μ_i), μ ← Exp_μ(αΔ) with α halved
until J does not rise, from the most certain factor, until μ moves less than 1e-10 (100 steps at most).

Cases: every component of the Baxter valve skill (K = 8 and 12, leave-one-out folds, frames of the
held-out demonstration, and K = 12 learned on demonstrations 0–3 with the frames of every demonstration),
and the composed grasp·re_orient·grasp·attach model of bench/sequencing.py (K = 492, three frames).

Prints per case: CPU time per call of both (median of repeated calls, one BLAS thread recommended), the
time of ours over ours without the search on the cut loci (``ProductOptions(cut_search=False)``, measured
beside it), how often and by how much the peer's J exceeds ours, our worst gradient norm and the products
that needed the global search or ended on a cut locus (and how many of those the search without the cut
search misses, J more than 1e-8 relative higher). Never asserts.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/product.py``
"""

from __future__ import annotations

import warnings

import numpy as np
from timing import median_wall_and_cpu

import skillseq as ss
from skillseq.datasets import baxter_valve
from skillseq.geometry import manifold
from skillseq.geometry.frames import IDENTITY_POSE
from skillseq.stats import gaussian
from skillseq.stats.product import ProductOptions, product_mode, product_objective


def peer_product(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The peer's means ``(K, n)`` for factors ``(K, P, n)``, ``(K, P, d, d)``, ``mask (K, P)``."""
    mean = np.empty(means.shape[::2])
    for k in range(len(means)):
        factors, spreads = means[k][mask[k]], covariances[k][mask[k]]
        precisions = gaussian.precision(spreads)
        x = factors[np.argmin(gaussian.log_det(spreads))]
        if len(factors) == 1:
            mean[k] = x
            continue
        value = product_objective(x[None], factors[None], precisions[None])[0]
        for _ in range(100):
            gamma = manifold.transport(factors, x[None])
            moved = gamma @ precisions @ np.swapaxes(gamma, -1, -2)
            offsets = manifold.log(x[None], factors)
            step = np.linalg.solve(moved.sum(axis=0), np.einsum("pij,pj->i", moved, offsets))
            scale, trial = 1.0, x
            for _ in range(30):
                trial = manifold.exp(x, scale * step)
                trial_value = product_objective(trial[None], factors[None], precisions[None])[0]
                if trial_value <= value:
                    break
                scale *= 0.5
            else:
                break
            change, x, value = manifold.distance(x, trial), trial, trial_value
            if change < 1e-10:
                break
        mean[k] = x
    return mean


def cpu_ms(function, repeats: int) -> float:
    """Median CPU time of ``function()`` in milliseconds (:func:`timing.median_wall_and_cpu`)."""
    return 1e3 * median_wall_and_cpu(function, repeats)[1]


def baxter_cases() -> list[tuple[str, np.ndarray, np.ndarray]]:
    demos = baxter_valve()
    cases = []
    for k in (8, 12):
        for held in range(8):
            model = ss.Skill.learn("valve", [d for i, d in enumerate(demos) if i != held], ["valve", "target"], k,
                                   seed=0).model
            cases.append((f"Baxter K={k} fold {held}", *_factors(model, demos[held])))
    model = ss.Skill.learn("valve", demos[:4], ["valve", "target"], 12, seed=0).model
    cases += [(f"Baxter K=12 demos 0-3, frames {j}", *_factors(model, demos[j])) for j in range(8)]
    return cases


def _factors(model, demo) -> tuple[np.ndarray, np.ndarray]:
    poses = model.frame_pose_array({"valve": demo.objects["valve"][0], "target": demo.objects["target"][0]})
    return gaussian.transform(model.factor_means, model.factor_covariances, poses[model.factor_frames])


def composed_case() -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    import sequencing
    skills = {name: sequencing.paper_sized_skill(size, seed) for seed, (name, size) in enumerate(sequencing.TABLE_I.items())}
    model = ss.Task.compose([skills[n] for n in ("grasp", "re_orient", "grasp", "attach")]).model
    state = ss.State(sequencing.START, sequencing.WORLD)
    poses = model.frame_pose_array(state.frame_poses(model.frames))
    mask = model.factor_mask
    factor_poses = np.where(mask[..., None], poses[np.where(mask, model.factor_frames, 0)], IDENTITY_POSE)
    means, covariances = gaussian.transform(model.factor_means, model.factor_covariances, factor_poses)
    return "composed K=492 (3 frames)", means, covariances, mask


def main() -> None:
    rows = []
    for name, means, covariances in baxter_cases():
        rows.append(_row(name, means, covariances, np.ones(means.shape[:2], bool), 20))
    rows.append(_row(*composed_case(), 5))
    header = ["case", "K", "ours [ms]", "peer [ms]", "peer/ours", "ours / ours without cut search",
              "peer J worse (>1e-8 rel)", "largest J excess", "our max ‖g‖", "global search kept", "on cut",
              "missed without cut search"]
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        print("| " + " | ".join(str(v) for v in row) + " |")


def _row(name, means, covariances, mask, repeats):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        no_cut = ProductOptions(cut_search=False)
        ours_ms = cpu_ms(lambda: product_mode(means, covariances, mask), repeats)
        no_cut_ms = cpu_ms(lambda: product_mode(means, covariances, mask, options=no_cut), repeats)
        peer_ms = cpu_ms(lambda: peer_product(means, covariances, mask), max(1, repeats // 5))
        _, _, report = product_mode(means, covariances, mask)
        _, _, without = product_mode(means, covariances, mask, options=no_cut)
        peer = peer_product(means, covariances, mask)
    padded = np.where(mask[..., None, None], covariances, np.eye(covariances.shape[-1]))
    precisions = np.where(mask[..., None, None], gaussian.precision(padded), 0.0)
    peer_j = product_objective(peer, means, precisions)
    excess = peer_j - report.objective
    worse = int(np.sum(excess > 1e-8 * np.abs(report.objective)))
    regular = ~report.on_cut
    missed = int(np.sum(without.objective > report.objective * (1 + 1e-8)))
    return [name, len(means), f"{ours_ms:.2f}", f"{peer_ms:.1f}", f"{peer_ms / ours_ms:.1f}",
            f"{ours_ms / no_cut_ms:.2f}", worse, f"{excess.max():.3g}",
            f"{report.gradient_norm[regular].max():.1e}" if regular.any() else "-",
            int(np.sum(report.start >= means.shape[1])), int(report.on_cut.sum()), missed]


if __name__ == "__main__":
    main()
