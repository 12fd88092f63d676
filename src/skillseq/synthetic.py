"""Synthetic demonstrations for examples, tests and benchmarks (no simulator needed).

:func:`approach_demonstrations` plays a teacher who reaches an object from one of several sides:
each demonstration starts at a random pose above the table, passes a pre-grasp via-point and ends at
the grasp pose, both fixed *relative to the object*, where the gripper closes and holds, with minimum-jerk timing, a speed varied by ±20%
and millimetre noise. Every instance (branch) is a :class:`ApproachInstance`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.demonstration import Demonstration
from skillseq.geometry import frames, manifold, quaternion


@dataclass(frozen=True)
class ApproachInstance:
    """One way of reaching the object: pre-grasp and grasp poses ``(7,)`` in the object frame."""

    name: str
    pregrasp: np.ndarray
    grasp: np.ndarray


def _pose(position: tuple[float, float, float], rotation_vector: tuple[float, float, float]) -> np.ndarray:
    return np.concatenate([position, manifold.quat_exp(0.5 * np.asarray(rotation_vector, dtype=float))])


# The tool's z axis points down onto the object from the top, or horizontally along +x from the side.
TOP = ApproachInstance("top", _pose((0.0, 0.0, 0.12), (np.pi, 0.0, 0.0)), _pose((0.0, 0.0, 0.03), (np.pi, 0.0, 0.0)))
SIDE = ApproachInstance("side", _pose((-0.12, 0.0, 0.04), (0.0, np.pi / 2, 0.0)),
                        _pose((-0.03, 0.0, 0.04), (0.0, np.pi / 2, 0.0)))
OPEN_WIDTH, CLOSED_WIDTH = 0.08, 0.0


def turned(instance: ApproachInstance, yaw: float, name: str) -> ApproachInstance:
    """``instance`` turned by ``yaw`` (rad) about the object's z axis, renamed."""
    turn = np.array([0.0, 0.0, 0.0, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    return ApproachInstance(name, frames.compose(turn, instance.pregrasp), frames.compose(turn, instance.grasp))


# Side approaches from the object's +y and −y sides (the side approach comes from −x).
FLAT_LEFT = turned(SIDE, np.pi / 2, "flat-left")
FLAT_RIGHT = turned(SIDE, -np.pi / 2, "flat-right")
INSTANCES = (TOP, SIDE, FLAT_LEFT, FLAT_RIGHT)
"""Four instances of reaching the object, as the paper's grasp (top, side and two flat grasps)."""


def minimum_jerk(n_samples: int) -> np.ndarray:
    """Minimum-jerk phase ``10s³ − 15s⁴ + 6s⁵`` on ``n_samples`` points of [0, 1], shape ``(n_samples,)``."""
    s = np.linspace(0.0, 1.0, n_samples)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def geodesic(start: np.ndarray, end: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Points ``Exp_start(phase · Log_start(end))`` along the geodesic, shape ``(len(phase), n)``."""
    return manifold.exp(start, phase[:, None] * manifold.log(start, end)[None])


def random_object_pose(rng: np.random.Generator, center=(0.5, 0.0, 0.0), spread=(0.15, 0.2, 0.0),
                       max_yaw: float = np.pi / 3) -> np.ndarray:
    """A pose on the table: position uniform in ``center ± spread``, yaw uniform in ±``max_yaw``."""
    position = np.asarray(center) + rng.uniform(-1, 1, 3) * np.asarray(spread)
    yaw = rng.uniform(-max_yaw, max_yaw)
    return np.concatenate([position, [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]])


def random_start_state(rng: np.random.Generator) -> np.ndarray:
    """A robot state ``(8,)`` above the table, tool roughly pointing down, gripper open."""
    position = np.array([0.35, 0.0, 0.45]) + rng.uniform(-1, 1, 3) * np.array([0.08, 0.15, 0.05])
    orientation = manifold.quat_exp(0.5 * (np.array([np.pi, 0.0, 0.0]) + rng.normal(scale=0.15, size=3)))
    return np.concatenate([position, orientation, [OPEN_WIDTH]])


def approach_trajectory(start: np.ndarray, object_pose: np.ndarray, instance: ApproachInstance, n_samples: int,
                        rng: np.random.Generator, noise: float = 0.001) -> np.ndarray:
    """Robot states ``(n_samples, 8)``: start → pre-grasp → grasp (world poses of the instance at
    ``object_pose``), then the gripper closes (15% of the samples) and holds closed (the last 10%), so
    that a model of the demonstrations ends in a closed-gripper component."""
    pregrasp = np.concatenate([frames.to_world(object_pose, instance.pregrasp), [OPEN_WIDTH]])
    grasp = np.concatenate([frames.to_world(object_pose, instance.grasp), [OPEN_WIDTH]])
    n_reach = int(0.5 * n_samples)
    n_close = int(0.15 * n_samples)
    n_hold = int(0.1 * n_samples)
    n_approach = n_samples - n_reach - n_close - n_hold
    reach = geodesic(start, pregrasp, minimum_jerk(n_reach))
    approach = geodesic(pregrasp, grasp, minimum_jerk(n_approach + 1)[1:])
    closing = np.repeat(grasp[None], n_close + n_hold, axis=0)
    closing[:n_close, 7] = OPEN_WIDTH + (CLOSED_WIDTH - OPEN_WIDTH) * minimum_jerk(n_close)
    closing[n_close:, 7] = CLOSED_WIDTH
    states = np.concatenate([reach, approach, closing])
    jitter = np.concatenate([rng.normal(scale=noise, size=(n_samples, 3)), rng.normal(scale=noise, size=(n_samples, 3)),
                             np.zeros((n_samples, 1))], axis=1)
    states = manifold.exp(states, jitter)
    states[:, 3:7] = quaternion.make_continuous(states[:, 3:7])
    return states


def approach_demonstrations(n_demonstrations: int, instances: tuple[ApproachInstance, ...] = (TOP,),
                            seed: int = 0, n_samples: int = 100, object_name: str = "cap",
                            dt: float = 0.02, max_yaw: float = np.pi / 3) -> list[Demonstration]:
    """Demonstrations of reaching ``object_name`` (instances cycled in turn), seeded.

    Each demonstration has ``n_samples ± 20%`` samples, a random object pose (yaw uniform in
    ±``max_yaw``) and a random start.
    """
    rng = np.random.default_rng(seed)
    demonstrations = []
    for index in range(n_demonstrations):
        instance = instances[index % len(instances)]
        length = int(round(n_samples * rng.uniform(0.8, 1.2)))
        object_pose = random_object_pose(rng, max_yaw=max_yaw)
        robot = approach_trajectory(random_start_state(rng), object_pose, instance, length, rng)
        demonstrations.append(Demonstration(robot=robot, objects={object_name: object_pose}, dt=dt,
                                            label=instance.name))
    return demonstrations
