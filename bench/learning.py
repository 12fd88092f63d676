"""Learning time of TP-HSMMs the size of the paper's skills (Table I), on synthetic demonstrations.

* grasp: 35 demonstrations of about 100 samples, 4 instances (branches), K = 28, one frame {cap}.
* drop: 31 demonstrations of about 130 samples, 3 instances, K = 18, three frames {cap, r, g}.

Side by side in the same run: hmmlearn's GaussianHMM fitted on the same arrays (every sample seen from
every frame) for the same number of EM iterations, and the default learning that finds B and K itself.
Then one EM iteration of grasp step by step: each compiled step (skillseq.models.em_kernel) beside its
plain numpy reference. Prints markdown tables (median CPU and wall time of a few interleaved runs; the
compiled kernels are warmed up first); never asserts. The paper reports 98 s and 120 s.
Run: ``.venv/bin/python bench/learning.py``
"""

from __future__ import annotations

import statistics
import time
import warnings

import numpy as np

import skillseq as ss
from skillseq import synthetic
from skillseq.models.learning import learn_tphsmm

N_RUNS = 3


GRASP_INSTANCES = synthetic.INSTANCES
DROP_INSTANCES = (synthetic.TOP, synthetic.turned(synthetic.SIDE, np.pi / 2, "inwards"),
                  synthetic.turned(synthetic.SIDE, -np.pi / 2, "outwards"))

CASES = (
    ("grasp", 35, 100, GRASP_INSTANCES, ["cap"], 28, 98.0),
    ("drop", 31, 130, DROP_INSTANCES, ["cap", "r", "g"], 18, 120.0),
)


def _seconds(functions: dict, n_runs: int = N_RUNS) -> tuple[dict, dict, dict]:
    """Median CPU time of this process and wall time per function, the functions called in turn ``n_runs``
    times (so that a change of load on the shared cores hits them alike); returns the CPU and wall medians
    and the last results."""
    cpu = {name: [] for name in functions}
    wall = {name: [] for name in functions}
    results = {}
    for _ in range(n_runs):
        for name, function in functions.items():
            start, start_wall = time.process_time(), time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                results[name] = function()
            cpu[name].append(time.process_time() - start)
            wall[name].append(time.perf_counter() - start_wall)
    return ({name: statistics.median(values) for name, values in cpu.items()},
            {name: statistics.median(values) for name, values in wall.items()}, results)


def em_steps(local, frames, n_components: int, n_branches: int) -> None:
    """Milliseconds of one EM iteration's steps on the converged grasp model, compiled and numpy reference."""
    from skillseq.models import em_kernel, hmm, learning
    from skillseq.models.initialization import allot_components
    from skillseq.stats import gaussian

    result = learn_tphsmm(local, frames, n_components, branches=n_branches)
    lengths = np.array([len(points) for points in local])
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    by_frame = np.ascontiguousarray(np.swapaxes(np.concatenate(local), 0, 1))
    labels = result.branches.labels
    allot = allot_components(np.bincount(labels, minlength=n_branches), n_components)
    bounds = np.concatenate([[0], np.cumsum(allot)])
    groups = tuple((np.flatnonzero(labels == b), np.arange(bounds[b], bounds[b + 1])) for b in range(n_branches))
    # the EM state of the last iteration: the HMM chain of the decoded sequences is not needed, only Gaussians
    means, covariances = result.model.factor_means, result.model.factor_covariances
    if len(means) != n_components:
        print(f"(grasp kept {len(means)} of {n_components} components: step timings skipped)")
        return
    log_emission = learning.padded_emissions(by_frame, means, covariances, offsets, groups)
    trans = np.zeros((n_components, n_components))
    for b in range(n_branches):
        chain = np.arange(bounds[b], bounds[b + 1])
        trans[chain, chain] = 0.9
        trans[chain[:-1], chain[1:]] = 0.1
        trans[chain[-1], chain[-1]] = 1.0
    init = np.zeros(n_components)
    init[bounds[:-1]] = 1.0 / n_branches
    posteriors = hmm.forward_backward(log_emission, lengths, init, trans)
    weights = np.concatenate([posteriors.gamma[m, :length] for m, length in enumerate(lengths)]).T
    regularization = gaussian.TRAJECTORY_REGULARIZATION

    def reference_components():
        for p in range(len(frames)):
            fitted = gaussian.karcher_means(by_frame[p], weights, means[:, p].copy(), 3, warn=False)
            gaussian.weighted_covariances(by_frame[p], fitted, weights, regularization)

    steps = {
        "emissions": (lambda: learning.padded_emissions(by_frame, means, covariances, offsets, groups),
                      lambda: learning.padded_emissions_reference(by_frame, means, covariances, offsets, groups)),
        "forward–backward": (lambda: hmm.forward_backward(log_emission, lengths, init, trans),
                             lambda: hmm.forward_backward_reference(log_emission, lengths, init, trans)),
        "M-step (Karcher means, covariances)": (
            lambda: em_kernel.components(by_frame, weights, means, gaussian.WEIGHT_FLOOR, 3, regularization),
            reference_components),
    }
    functions = {}
    for name, (compiled, reference) in steps.items():
        functions[name, "compiled"], functions[name, "reference"] = compiled, reference
    cpu, wall, _ = _seconds(functions, n_runs=7)
    print()
    print("| one EM iteration of grasp | compiled CPU [ms] | numpy reference CPU [ms] | ratio | compiled wall [ms] | "
          "reference wall [ms] |")
    print("|---|---|---|---|---|---|")
    for name in steps:
        fast, slow = cpu[name, "compiled"], cpu[name, "reference"]
        print(f"| {name} | {1e3 * fast:.1f} | {1e3 * slow:.1f} | {fast / slow:.3f} | "
              f"{1e3 * wall[name, 'compiled']:.1f} | {1e3 * wall[name, 'reference']:.1f} |")


def hmmlearn_fit(demos, frames, n_components: int, n_iterations: int):
    """hmmlearn's GaussianHMM (full covariances, its own k-means initialization) fitted on the same arrays:
    every sample seen from every frame, ``(N, 8P)``, for exactly ``n_iterations`` EM iterations."""
    from hmmlearn import hmm

    arrays = np.concatenate([ss.skill.local_trajectories(d, frames).reshape(d.n_samples, -1) for d in demos])
    lengths = [d.n_samples for d in demos]

    def fit():
        model = hmm.GaussianHMM(n_components, covariance_type="full", n_iter=n_iterations, tol=-np.inf,
                                random_state=0, implementation="scaling")
        return model.fit(arrays, lengths)

    return fit


def main() -> None:
    print("| skill | demos | samples | frames | B, K | K learned | EM iterations | Skill.learn (Θ and Γ) CPU / wall [s] | "
          "Θ alone (learn_tphsmm) CPU / wall [s] | hmmlearn, same iterations CPU / wall [s] | ratio Θ / hmmlearn (CPU) "
          "| B and K chosen: CPU / wall [s] | K chosen | paper t(Θ) [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    warm = synthetic.approach_demonstrations(4, GRASP_INSTANCES[:2], seed=1, n_samples=30)
    with warnings.catch_warnings():             # compile (or load from numba's cache) the kernels first
        warnings.simplefilter("ignore")
        ss.Skill.learn("warm-up", warm, ["cap"], 4, branches=2)
    for name, n_demos, n_samples, instances, frames, n_components, paper in CASES:
        demos = synthetic.approach_demonstrations(n_demos, instances, seed=0, n_samples=n_samples)
        local = [ss.skill.local_trajectories(d, frames) for d in demos]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            iterations = len(learn_tphsmm(local, frames, n_components, branches=len(instances)).log_likelihoods)
        seconds, walls, results = _seconds({
            "skill": lambda: ss.Skill.learn(name, demos, frames, n_components, seed=0, branches=len(instances)),
            "theta": lambda: learn_tphsmm(local, frames, n_components, seed=0, branches=len(instances)),
            "hmmlearn": hmmlearn_fit(demos, frames, n_components, iterations),
            "auto": lambda: ss.Skill.learn(name, demos, frames, seed=0)})
        skill, auto = results["skill"], results["auto"]
        cpu, theta, peer, auto_cpu = (f"{seconds[key]:.2f} / {walls[key]:.2f}"
                                      for key in ("skill", "theta", "hmmlearn", "auto"))
        total = sum(len(s) for s in skill.training.sequences)
        print(f"| {name} | {n_demos} | {total} | {{{', '.join(frames)}}} | {len(instances)}, {n_components} | "
              f"{skill.model.n_components} | {iterations} | {cpu} | {theta} | {peer} | "
              f"{seconds['theta'] / seconds['hmmlearn']:.2f} | {auto_cpu} | {auto.model.n_components} "
              f"(B = {auto.info['branches']}) | {paper:.0f} |", flush=True)
    name, n_demos, n_samples, instances, frames, n_components, _ = CASES[0]
    demos = synthetic.approach_demonstrations(n_demos, instances, seed=0, n_samples=n_samples)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        em_steps([ss.skill.local_trajectories(d, frames) for d in demos], frames, n_components, len(instances))


if __name__ == "__main__":
    main()
