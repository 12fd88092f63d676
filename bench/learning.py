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

N_RUNS = 3


GRASP_INSTANCES = synthetic.INSTANCES
DROP_INSTANCES = (synthetic.TOP, synthetic.turned(synthetic.SIDE, np.pi / 2, "inwards"),
                  synthetic.turned(synthetic.SIDE, -np.pi / 2, "outwards"))

CASES = (
    ("grasp", 35, 100, GRASP_INSTANCES, ["cap"], 28, 98.0),
    ("drop", 31, 130, DROP_INSTANCES, ["cap", "r", "g"], 18, 120.0),
)


def _cpu_seconds(function) -> tuple[float, object]:
    """Median CPU time of this process over ``N_RUNS`` calls (less sensitive to other jobs on the cores)."""
    cpu, result = [], None
    for _ in range(N_RUNS):
        start = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = function()
        cpu.append(time.process_time() - start)
    return statistics.median(cpu), result


def hmmlearn_seconds(demos, frames, n_components: int, n_iterations: int) -> float:
    """hmmlearn's GaussianHMM (full covariances, its own k-means initialization) fitted on the same arrays:
    every sample seen from every frame, ``(N, 8P)``, for exactly ``n_iterations`` EM iterations."""
    from hmmlearn import hmm

    arrays = np.concatenate([ss.skill.local_trajectories(d, frames).reshape(d.n_samples, -1) for d in demos])
    lengths = [d.n_samples for d in demos]

    def fit():
        model = hmm.GaussianHMM(n_components, covariance_type="full", n_iter=n_iterations, tol=-np.inf,
                                random_state=0, implementation="scaling")
        return model.fit(arrays, lengths)

    return _cpu_seconds(fit)[0]


def main() -> None:
    print("| skill | demos | samples | frames | B, K | K learned | EM iterations | CPU [s] | hmmlearn, same "
          "iterations [s] | ratio | B and K chosen: CPU [s] | K chosen | paper [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, n_demos, n_samples, instances, frames, n_components, paper in CASES:
        demos = synthetic.approach_demonstrations(n_demos, instances, seed=0, n_samples=n_samples)
        cpu, skill = _cpu_seconds(lambda: ss.Skill.learn(name, demos, frames, n_components, seed=0,
                                                         branches=len(instances)))
        iterations = len(skill.training.log_likelihoods)
        peer = hmmlearn_seconds(demos, frames, n_components, iterations)
        auto_cpu, auto = _cpu_seconds(lambda: ss.Skill.learn(name, demos, frames, seed=0))
        total = sum(len(s) for s in skill.training.sequences)
        print(f"| {name} | {n_demos} | {total} | {{{', '.join(frames)}}} | {len(instances)}, {n_components} | "
              f"{skill.model.n_components} | {iterations} | {cpu:.2f} | {peer:.2f} | {cpu / peer:.2f} | "
              f"{auto_cpu:.2f} | {auto.model.n_components} (B = {auto.info['branches']}) | {paper:.0f} |")


if __name__ == "__main__":
    main()
