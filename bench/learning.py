"""Learning time of TP-HSMMs the size of the paper's skills (Table I), on synthetic demonstrations.

* grasp: 35 demonstrations of about 100 samples, 4 instances (branches), K = 28, one frame {cap}.
* drop: 31 demonstrations of about 130 samples, 3 instances, K = 18, three frames {cap, r, g}.

Side by side in the same run: hmmlearn's GaussianHMM fitted on the same arrays (every sample seen from
every frame) for the same number of EM iterations, and the default learning that finds B and K itself.
Prints a markdown table (median CPU time of a few runs); never asserts. The paper reports 98 s and 120 s.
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


def _cpu_seconds(functions: dict) -> tuple[dict, dict]:
    """Median CPU time of this process per function, the functions called in turn ``N_RUNS`` times (so that
    a change of load on the shared cores hits them alike); returns the medians and the last results."""
    times = {name: [] for name in functions}
    results = {}
    for _ in range(N_RUNS):
        for name, function in functions.items():
            start = time.process_time()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                results[name] = function()
            times[name].append(time.process_time() - start)
    return {name: statistics.median(values) for name, values in times.items()}, results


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
    print("| skill | demos | samples | frames | B, K | K learned | EM iterations | Skill.learn (Θ and Γ) CPU [s] | "
          "Θ alone (learn_tphsmm) [s] | hmmlearn, same iterations [s] | ratio Θ / hmmlearn | B and K chosen: CPU [s] "
          "| K chosen | paper t(Θ) [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, n_demos, n_samples, instances, frames, n_components, paper in CASES:
        demos = synthetic.approach_demonstrations(n_demos, instances, seed=0, n_samples=n_samples)
        local = [ss.skill.local_trajectories(d, frames) for d in demos]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            iterations = len(learn_tphsmm(local, frames, n_components, branches=len(instances)).log_likelihoods)
        seconds, results = _cpu_seconds({
            "skill": lambda: ss.Skill.learn(name, demos, frames, n_components, seed=0, branches=len(instances)),
            "theta": lambda: learn_tphsmm(local, frames, n_components, seed=0, branches=len(instances)),
            "hmmlearn": hmmlearn_fit(demos, frames, n_components, iterations),
            "auto": lambda: ss.Skill.learn(name, demos, frames, seed=0)})
        skill, auto = results["skill"], results["auto"]
        cpu, theta, peer, auto_cpu = (seconds[key] for key in ("skill", "theta", "hmmlearn", "auto"))
        total = sum(len(s) for s in skill.training.sequences)
        print(f"| {name} | {n_demos} | {total} | {{{', '.join(frames)}}} | {len(instances)}, {n_components} | "
              f"{skill.model.n_components} | {iterations} | {cpu:.2f} | {theta:.2f} | {peer:.2f} | {theta / peer:.2f} | "
              f"{auto_cpu:.2f} | {auto.model.n_components} (B = {auto.info['branches']}) | {paper:.0f} |")


if __name__ == "__main__":
    main()
