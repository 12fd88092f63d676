"""A synthetic two-skill task for the sequencing tests: grasp a cap from the top or the side, then place
it on a plate.

* ``grasp`` (frames {cap}): :func:`skillseq.synthetic.approach_trajectory` with both instances, followed
  by a short hold with the gripper closed (so that the skill ends in a "closed" component); the cap
  does not move.
* ``place`` (frames {cap, plate}): the robot starts holding the cap with the grip of a grasp instance,
  lifts it, carries it above the plate, lowers it onto its rest pose :data:`REST`, opens the gripper
  and holds still; the cap moves with the gripper until it opens. Taught after both grasps, or only after top grasps (like the
  paper's ``attach``, only taught after top grasps).

The goal (the robot's final state) decides the grasp: the cap rests on the plate either way, but the
robot ends pointing down after a top grasp and horizontally after a side grasp. The skills are learned
once per test session (cached).
"""

from __future__ import annotations

from functools import cache

import numpy as np

import skillseq as ss
from skillseq import synthetic
from skillseq.geometry import frames, manifold, quaternion

REST = np.array([0.0, 0.0, 0.02, 1.0, 0.0, 0.0, 0.0])
"""Pose of a placed cap relative to the plate."""

LIFT = 0.12
"""Height (m) the cap is lifted to before it is carried."""

INSTANCES = {"top": synthetic.TOP, "side": synthetic.SIDE}


def random_plate_pose(rng: np.random.Generator) -> np.ndarray:
    """A plate pose on the table, away from where caps lie."""
    return synthetic.random_object_pose(rng, center=(0.45, 0.42, 0.0), spread=(0.1, 0.06, 0.0), max_yaw=np.pi / 4)


def held_state(cap: np.ndarray, instance: synthetic.ApproachInstance) -> np.ndarray:
    """Robot state ``(8,)`` holding the cap with the instance's grip (gripper closed)."""
    return np.r_[frames.to_world(cap, instance.grasp), synthetic.CLOSED_WIDTH]


def place_goal(plate: np.ndarray, instance: synthetic.ApproachInstance) -> np.ndarray:
    """Robot state ``(8,)`` at the end of ``place``: the cap on the plate, held with the instance's grip, open."""
    return np.r_[frames.to_world(frames.compose(plate, REST), instance.grasp), synthetic.OPEN_WIDTH]


def _jittered(states: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """Millimetre / milliradian noise on the pose (not the gripper), quaternions sign-continuous."""
    jitter = np.concatenate([rng.normal(scale=noise, size=(len(states), 6)), np.zeros((len(states), 1))], axis=1)
    states = manifold.exp(states, jitter)
    states[:, 3:7] = quaternion.make_continuous(states[:, 3:7])
    return states


def grasp_demonstrations_seeded(n_demonstrations: int, seed: int, n_samples: int = 100) -> list[ss.Demonstration]:
    """Grasps from the top and the side in turn: approach (75%) and hold closed (25%), lengths ±20%."""
    rng = np.random.default_rng(seed)
    demonstrations = []
    for index in range(n_demonstrations):
        instance = (synthetic.TOP, synthetic.SIDE)[index % 2]
        length = int(round(n_samples * rng.uniform(0.8, 1.2)))
        n_hold = int(0.25 * length)
        cap = synthetic.random_object_pose(rng)
        approach = synthetic.approach_trajectory(synthetic.random_start_state(rng), cap, instance, length - n_hold, rng)
        hold = _jittered(np.repeat(approach[-1:], n_hold, axis=0), rng, 0.0005)
        demonstrations.append(ss.Demonstration(robot=np.concatenate([approach, hold]), objects={"cap": cap}, dt=0.02,
                                               label=instance.name))
    return demonstrations


def place_demonstration(cap: np.ndarray, plate: np.ndarray, instance: synthetic.ApproachInstance, n_samples: int,
                        rng: np.random.Generator, noise: float = 0.001) -> ss.Demonstration:
    """Lift (20%), carry (35%), lower (20%), open (15%), hold (10%); the cap follows the tool until the
    gripper opens."""
    start = held_state(cap, instance)
    goal = place_goal(plate, instance)
    goal[7] = synthetic.CLOSED_WIDTH
    lifted, above = start.copy(), goal.copy()
    lifted[2] += LIFT
    above[2] += LIFT
    n_lift, n_carry, n_lower, n_open = (int(share * n_samples) for share in (0.2, 0.35, 0.2, 0.15))
    n_hold = n_samples - n_lift - n_carry - n_lower - n_open
    robot = np.concatenate([synthetic.geodesic(start, lifted, synthetic.minimum_jerk(n_lift)),
                            synthetic.geodesic(lifted, above, synthetic.minimum_jerk(n_carry + 1)[1:]),
                            synthetic.geodesic(above, goal, synthetic.minimum_jerk(n_lower + 1)[1:]),
                            np.repeat(goal[None], n_open + n_hold, axis=0)])
    robot[-n_open - n_hold:, 7] += (synthetic.OPEN_WIDTH - synthetic.CLOSED_WIDTH) * np.r_[
        synthetic.minimum_jerk(n_open), np.ones(n_hold)]
    robot = _jittered(robot, rng, noise)
    grip_inverse = frames.inverse(instance.grasp)
    held = n_lift + n_carry + n_lower
    cap_path = frames.to_world(robot[:, :7], grip_inverse)
    cap_path[held:] = cap_path[held - 1]
    return ss.Demonstration(robot=robot, objects={"cap": cap_path, "plate": plate}, dt=0.02, label=instance.name)


def place_demonstrations(n_demonstrations: int, instances: tuple[synthetic.ApproachInstance, ...], seed: int,
                         n_samples: int = 90) -> list[ss.Demonstration]:
    """``place`` demonstrations with the instances cycled, random cap and plate poses, lengths ±20%."""
    rng = np.random.default_rng(seed)
    demonstrations = []
    for index in range(n_demonstrations):
        length = int(round(n_samples * rng.uniform(0.8, 1.2)))
        cap, plate = synthetic.random_object_pose(rng), random_plate_pose(rng)
        demonstrations.append(place_demonstration(cap, plate, instances[index % len(instances)], length, rng))
    return demonstrations


@cache
def grasp_demonstrations() -> tuple[ss.Demonstration, ...]:
    return tuple(grasp_demonstrations_seeded(10, seed=0))


@cache
def place_demonstrations_for(top_only: bool) -> tuple[ss.Demonstration, ...]:
    instances = (synthetic.TOP,) if top_only else (synthetic.TOP, synthetic.SIDE)
    return tuple(place_demonstrations(7 * len(instances), instances, seed=1))


@cache
def grasp_skill() -> ss.Skill:
    """``grasp`` from the top or the side (two branches)."""
    return ss.Skill.learn("grasp", grasp_demonstrations(), frames=["cap"], n_components=8, seed=0, branches=2)


@cache
def place_skill(top_only: bool = False) -> ss.Skill:
    """``place`` taught after both grasps (two branches) or only after top grasps (one branch)."""
    if top_only:
        return ss.Skill.learn("place", place_demonstrations_for(True), frames=["cap", "plate"], n_components=6, seed=0)
    return ss.Skill.learn("place", place_demonstrations_for(False), frames=["cap", "plate"], n_components=10, seed=0,
                          branches=2)


def final_labels(skill: ss.Skill, demonstrations: tuple[ss.Demonstration, ...]) -> dict[int, str]:
    """Which instance label ends in each final component of a learned skill (from its decoded demos)."""
    return {int(sequence[-1]): demo.label for demo, sequence in zip(demonstrations, skill.training.sequences)}


def random_situation(rng: np.random.Generator) -> ss.State:
    """A random start: robot above the table, a cap and a plate."""
    return ss.State(synthetic.random_start_state(rng), {"cap": synthetic.random_object_pose(rng),
                                                        "plate": random_plate_pose(rng)})
