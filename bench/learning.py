"""Learning time of TP-HSMMs the size of the paper's skills (Table I), on synthetic demonstrations.

* grasp: 35 demonstrations of about 100 samples, 4 instances (branches), K = 28, one frame {cap}.
* drop: 31 demonstrations of about 130 samples, 3 instances, K = 18, three frames {cap, r, g}.

Prints a markdown table (median of a few runs); never asserts. The paper reports 98 s and 120 s.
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


def _side(name: str, yaw: float) -> synthetic.ApproachInstance:
    """The side approach turned by ``yaw`` about the object's z axis."""
    turn = np.array([0.0, 0.0, 0.0, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    return synthetic.ApproachInstance(name, ss.geometry.frames.compose(turn, synthetic.SIDE.pregrasp),
                                      ss.geometry.frames.compose(turn, synthetic.SIDE.grasp))


GRASP_INSTANCES = (synthetic.TOP, synthetic.SIDE, _side("flat-left", np.pi / 2), _side("flat-right", -np.pi / 2))
DROP_INSTANCES = (synthetic.TOP, _side("inwards", np.pi / 2), _side("outwards", -np.pi / 2))

CASES = (
    ("grasp", 35, 100, GRASP_INSTANCES, ["cap"], 28, 98.0),
    ("drop", 31, 130, DROP_INSTANCES, ["cap", "r", "g"], 18, 120.0),
)


def time_learning(name, n_demos, n_samples, instances, frames, n_components) -> tuple[float, float, ss.Skill]:
    """Median wall time and CPU time of this process (less sensitive to other jobs on the cores), in s."""
    demos = synthetic.approach_demonstrations(n_demos, instances, seed=0, n_samples=n_samples)
    wall, cpu = [], []
    for _ in range(N_RUNS):
        start, start_cpu = time.perf_counter(), time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            skill = ss.Skill.learn(name, demos, frames, n_components, seed=0, branches=len(instances))
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu), skill


def main() -> None:
    print("| skill | demos | samples | frames | K requested | K learned | branches | EM iterations | "
          "learning time, wall [s] | CPU [s] | paper [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, n_demos, n_samples, instances, frames, n_components, paper in CASES:
        seconds, cpu, skill = time_learning(name, n_demos, n_samples, instances, frames, n_components)
        total = sum(len(s) for s in skill.training.sequences)
        print(f"| {name} | {n_demos} | {total} | {{{', '.join(frames)}}} | {n_components} | "
              f"{skill.model.n_components} | {len(instances)} | {len(skill.training.log_likelihoods)} | "
              f"{seconds:.2f} | {cpu:.2f} | {paper:.0f} |")


if __name__ == "__main__":
    main()
