"""Perception: object poses with seeded noise (the paper's Zivid camera + point-pair features, about
1 cm accuracy) and the cap inspection (its resting state and the defect flag).

Noise model, per observation and object, independent of earlier ones:

* position: ``p̂ = p + n``, ``n ~ N(0, (σ_p²/3) I₃)`` so that the RMS position error is ``σ_p``
  (default 1 cm);
* orientation: ``q̂ = Exp(r) ⊗ q`` with a world-frame rotation vector ``r ~ N(0, (σ_r²/3) I₃)``, so
  that the RMS rotation angle is ``σ_r`` (default 3°).

The robot state is proprioceptive and exact (the arm's encoders), as on the real Panda.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import manifold, quaternion
from skillseq.sim.cell import Cell
from skillseq.sim.scene import CapState

#: Default RMS position error (m) and rotation error (rad).
POSITION_NOISE = 0.01
ORIENTATION_NOISE = np.deg2rad(3.0)


def classify_cap_state(cap_pose: np.ndarray, threshold: float = 0.7) -> CapState | None:
    """Cap state from its pose (7,): where the cap's axis (local +z, through the top plate) points.

    ``standing`` if it points up, ``flat_left``/``flat_right`` if it points to +y/−y (the robot's
    left/right); ``None`` when no direction has a cosine above ``threshold`` (tilted, upside down,
    lying along x, or in the air)."""
    axis = quaternion.rotate(np.asarray(cap_pose, dtype=float)[3:7], np.array([0.0, 0.0, 1.0]))
    if axis[2] > threshold:
        return CapState.STANDING
    if axis[1] > threshold:
        return CapState.FLAT_LEFT
    if axis[1] < -threshold:
        return CapState.FLAT_RIGHT
    return None


@dataclass
class Inspection:
    """What the inspection reports about the cap: its state (None if unrecognized) and defect flag."""

    cap_state: CapState | None
    defective: bool


class Perception:
    """Noisy object poses and the cap inspection for a :class:`Cell`.

    ``position_noise`` (m) and ``orientation_noise`` (rad) are RMS errors (module docstring);
    ``misclassification`` is the probability that the defect flag is reported wrong (default 0).
    All randomness comes from ``seed`` (an int or a ``numpy.random.Generator``).
    """

    def __init__(self, cell: Cell, seed: int | np.random.Generator | None = 0,
                 position_noise: float = POSITION_NOISE, orientation_noise: float = ORIENTATION_NOISE,
                 misclassification: float = 0.0):
        self.cell = cell
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.position_noise = float(position_noise)
        self.orientation_noise = float(orientation_noise)
        self.misclassification = float(misclassification)

    def perturb(self, pose: np.ndarray) -> np.ndarray:
        """One noisy reading (7,) of a true pose (7,) (w ≥ 0)."""
        pose = np.asarray(pose, dtype=float)
        position = pose[:3] + self.rng.normal(0.0, self.position_noise / np.sqrt(3.0), 3)
        r = self.rng.normal(0.0, self.orientation_noise / np.sqrt(3.0), 3)
        q = quaternion.normalize(quaternion.multiply(manifold.quat_exp(r / 2.0), pose[3:7]))
        return np.concatenate([position, q if q[0] >= 0 else -q])

    def object_poses(self) -> dict[str, np.ndarray]:
        """Noisy world poses ``{name: (7,)}`` of every object of the cell (cap, peg and the user's objects)."""
        return {name: self.perturb(self.cell.object_pose(name)) for name in self.cell.object_names}

    def inspect_cap(self) -> Inspection:
        """The cap's state (from its true orientation, as a classifier on the point cloud would) and
        the defect flag of the episode (flipped with probability ``misclassification``)."""
        if self.cell.initial is None:
            raise SimError("the cell has not been reset: there is no cap to inspect")
        defective = self.cell.initial.defective
        if self.misclassification > 0 and self.rng.random() < self.misclassification:
            defective = not defective
        return Inspection(classify_cap_state(self.cell.object_pose("cap")), defective)
