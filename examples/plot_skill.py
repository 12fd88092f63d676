"""Figures of a learned skill: the paper's Fig. 3, a reproduction, and a planned vs executed run.

    python examples/plot_skill.py [--out figures] [--seed 0]

Learns a two-branch grasp (from the top or from the side of a cap) from synthetic demonstrations and
writes three figures into ``--out``:

* ``skill.png``: the demonstrations and components in the cap frame, the HSMM graph, the durations;
* ``reproduction.png``: the skill reproduced for a new cap pose with a side-grasp goal, over the
  demonstrations moved into that situation;
* ``tracking.png``: the skill run as a one-skill task (Alg. 2) on a stand-in robot whose pose lags
  behind the reference, the planned reference against the states it reached.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import skillseq as ss
from skillseq import synthetic
from skillseq.execution import Reference, TrackResult
from skillseq.geometry import frames, manifold
from skillseq.plot import plot_reproduction, plot_skill, plot_tracking


class LaggingRobot:
    """An :class:`skillseq.Environment` for the example: static objects, and a robot that moves a fixed
    fraction of the way to each reference pose per step (a first-order lag, like a soft impedance
    controller), so that the executed trajectory visibly trails the planned one."""

    def __init__(self, state: ss.State, gain: float = 0.3) -> None:
        self.robot, self.objects, self.gain = state.robot.copy(), dict(state.objects), gain

    def observe(self) -> ss.State:
        return ss.State(self.robot, self.objects)

    def track(self, reference: Reference) -> TrackResult:
        reached = [self.robot]
        for target in reference.states[1:]:
            self.robot = manifold.exp(self.robot, self.gain * manifold.log(self.robot, target))
            reached.append(self.robot)
        return TrackResult(states=np.array(reached))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("figures"), help="directory of the PNGs (default figures)")
    parser.add_argument("--seed", type=int, default=0)
    arguments = parser.parse_args()

    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=arguments.seed)
    grasp = ss.Skill.learn("grasp", demos, frames=["cap"], n_components=8, branches=2, seed=arguments.seed)
    plot_skill(grasp, demos, path=arguments.out / "skill.png")

    rng = np.random.default_rng(arguments.seed + 1)
    state = ss.State(synthetic.random_start_state(rng), {"cap": synthetic.random_object_pose(rng)})
    goal = np.r_[frames.to_world(state.objects["cap"], synthetic.SIDE.grasp), synthetic.CLOSED_WIDTH]
    plot_reproduction(grasp, grasp.reproduce(state, goal=goal), demos, state=state,
                      path=arguments.out / "reproduction.png")

    result = ss.execute(ss.Task.compose([grasp]), LaggingRobot(state), goal=goal)
    planned = np.concatenate([step.reference.states for step in result.steps])
    executed = np.concatenate([step.result.states for step in result.steps])
    # skill boundaries from the references' lengths (with replanning the plan's own segments would shift)
    stops = np.cumsum([len(step.reference.states) for step in result.steps])
    segments = [(step.skill, stop - len(step.reference.states), stop) for step, stop in zip(result.steps, stops)]
    plot_tracking(planned, executed, grasp.dt, path=arguments.out / "tracking.png", segments=segments,
                  title=f"'{grasp.name}' on a lagging robot: planned vs executed")
    print(f"wrote skill.png, reproduction.png, tracking.png to {arguments.out}/")


if __name__ == "__main__":
    main()
