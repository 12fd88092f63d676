"""Perception: object poses with seeded noise (the paper's Zivid camera + point-pair features, about
1 cm accuracy) and the cap inspection (its resting state and the defect flag), both from observations.

The noise model is one frozen :class:`PerceptionNoise`. An observed pose is the true pose ``(p, q)`` with
two errors composed on it:

* a **persistent** error ``(n_s, r_s)``, drawn once per object placement (a camera's calibration and the
  pose estimate's bias for the object as it lies): it stays the same for every observation of an object
  that has not moved, and is drawn anew once the true pose has moved more than ``moved_distance`` or
  ``moved_angle`` from where it was when the error was drawn (the object was carried, pushed or released);
* a **per-observation** error ``(n_o, r_o)``, independent for every observation (sensor noise).

    p̂ = p + n_s + n_o,      q̂ = Exp(r_o) ⊗ Exp(r_s) ⊗ q

with ``n ~ N(0, (σ²/3) I₃)`` and world-frame rotation vectors ``r ~ N(0, (σ_r²/3) I₃)``, so that σ is the
RMS position error (m) and σ_r the RMS rotation angle (rad) of each part (``Exp(r)`` the unit quaternion
of rotation vector ``r``). Defaults: persistent 3 mm, 1°; per observation 1 cm, 3°.

The inspection classifies the cap's state from an observed (noisy) cap pose and reads the defect flag
from the episode, reported wrong with probability ``PerceptionNoise.defect_error`` (default 0: the defect
mark is taken to be always visible to the inspection camera).

The robot state is proprioceptive and exact (the arm's encoders), as on the real Panda.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from skillseq import validation
from skillseq.errors import SimError
from skillseq.geometry import manifold, quaternion
from skillseq.sim.cell import Cell
from skillseq.sim.scene import CapState
from skillseq.stats.gaussian import karcher_mean


@dataclass(frozen=True)
class PerceptionNoise:
    """The perception model's RMS errors (module docstring), in m and rad.

    Attributes:
        position, orientation: the per-observation error (default 1 cm, 3°).
        persistent_position, persistent_orientation: the error drawn once per placement (default 3 mm, 1°).
        moved_distance, moved_angle: how far (m, rad) the true pose may move from where the persistent
            error was drawn before it counts as a new placement (default 5 mm, 3°).
        defect_error: probability that the inspection reports the defect flag wrong (default 0).

    Raises :class:`skillseq.errors.InvalidInput` naming the field for a negative or non-finite value or a
    probability outside [0, 1].
    """

    position: float = 0.01
    orientation: float = float(np.deg2rad(3.0))
    persistent_position: float = 0.003
    persistent_orientation: float = float(np.deg2rad(1.0))
    moved_distance: float = 0.005
    moved_angle: float = float(np.deg2rad(3.0))
    defect_error: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            high = 1.0 if name == "defect_error" else None
            object.__setattr__(self, name, validation.real(value, f"PerceptionNoise.{name}", 0.0, high))

    @classmethod
    def none(cls) -> PerceptionNoise:
        """Ground truth: no error of either part."""
        return cls(position=0.0, orientation=0.0, persistent_position=0.0, persistent_orientation=0.0)

    @classmethod
    def per_observation(cls, position: float, orientation: float) -> PerceptionNoise:
        """Only an independent per-observation error (the model of the sessions before the persistent part)."""
        return cls(position=position, orientation=orientation, persistent_position=0.0, persistent_orientation=0.0)

    def describe(self) -> str:
        """One line for reports: ``"per observation 1 cm, 3°; persistent 3 mm, 1° per placement (RMS)"``."""
        def part(position: float, orientation: float) -> str:
            if position == 0 and orientation == 0:
                return "none"
            return f"{_length(position)}, {np.rad2deg(orientation):.3g}°"

        text = (f"per observation {part(self.position, self.orientation)}; persistent "
                f"{part(self.persistent_position, self.persistent_orientation)} per placement (RMS)")
        if self.defect_error:
            text += f"; defect flag wrong with p = {self.defect_error:g}"
        return text


def _length(metres: float) -> str:
    return f"{metres * 100:.3g} cm" if metres >= 0.01 else f"{metres * 1000:.3g} mm"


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
    """What the inspection reports about the cap: its state (None if unrecognized) and defect flag, and
    the observed cap pose (7,) the state was classified from."""

    cap_state: CapState | None
    defective: bool
    cap_pose: np.ndarray | None = None


def _angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle (rad) between two unit quaternions (4,): ``2 arccos |⟨q1, q2⟩|``."""
    return float(2.0 * np.arccos(min(1.0, abs(float(np.dot(q1, q2))))))


def _rotate(rotation_vector: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``Exp(r) ⊗ q`` (4,) for a world-frame rotation vector ``r`` (3,)."""
    return quaternion.normalize(quaternion.multiply(manifold.quat_exp(rotation_vector / 2.0), q))


class Perception:
    """Noisy object poses and the cap inspection for a :class:`Cell` under a :class:`PerceptionNoise`.

    All randomness comes from ``seed`` (an int or a ``numpy.random.Generator``); the same seed and the
    same sequence of observations give the same readings.
    """

    def __init__(self, cell: Cell, seed: int | np.random.Generator | None = 0,
                 noise: PerceptionNoise = PerceptionNoise()):
        if not isinstance(noise, PerceptionNoise):
            raise SimError(f"noise: expected a PerceptionNoise, got {type(noise).__name__}")
        self.cell = cell
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.noise = noise
        # per object: (true pose (7,) when the persistent error was drawn, position error (3,), rotation vector (3,))
        self._persistent: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _draw(self, rms: float) -> np.ndarray:
        return self.rng.normal(0.0, rms / np.sqrt(3.0), 3)

    def persistent_error(self, name: str, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The persistent position error (3,) and rotation vector (3,) of object ``name`` at true ``pose`` (7,):
        the one drawn at this placement, or a new one if the object moved since (module docstring)."""
        kept = self._persistent.get(name)
        if kept is not None:
            anchor, offset, rotation = kept
            moved = np.linalg.norm(pose[:3] - anchor[:3]) > self.noise.moved_distance
            turned = _angle(pose[3:7], anchor[3:7]) > self.noise.moved_angle
            if not (moved or turned):
                return offset, rotation
        offset, rotation = self._draw(self.noise.persistent_position), self._draw(self.noise.persistent_orientation)
        self._persistent[name] = (np.array(pose, dtype=float), offset, rotation)
        return offset, rotation

    def observe_pose(self, name: str) -> np.ndarray:
        """One noisy reading (7,) of object ``name``'s pose (w ≥ 0): persistent plus per-observation error."""
        pose = self.cell.object_pose(name)
        offset, rotation = self.persistent_error(name, pose)
        position = pose[:3] + offset + self._draw(self.noise.position)
        q = _rotate(self._draw(self.noise.orientation), _rotate(rotation, pose[3:7]))
        return np.concatenate([position, q if q[0] >= 0 else -q])

    def object_poses(self) -> dict[str, np.ndarray]:
        """Noisy world poses ``{name: (7,)}`` of every object of the cell (cap, peg and the user's objects)."""
        return {name: self.observe_pose(name) for name in self.cell.object_names}

    def inspect_cap(self) -> Inspection:
        """The cap's state classified from one observation of its pose (:func:`classify_cap_state`), and the
        episode's defect flag, reported wrong with probability ``noise.defect_error``."""
        if self.cell.initial is None:
            raise SimError("the cell has not been reset: there is no cap to inspect")
        observed = self.observe_pose("cap")
        defective = self.cell.initial.defective
        if self.noise.defect_error > 0 and self.rng.random() < self.noise.defect_error:
            defective = not defective
        return Inspection(classify_cap_state(observed), defective, observed)


def fuse_poses(poses: np.ndarray) -> np.ndarray:
    """Mean pose (7,) of readings ``poses`` (n, 7) of one object: the mean position and the Karcher mean of the
    orientations on S³ (:func:`skillseq.stats.gaussian.karcher_mean`, started from the first reading), with a
    non-negative scalar part. Averaging n independent readings divides their RMS error by √n; an error common
    to all of them (a calibration error) stays."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) == 0:
        raise SimError(f"poses to fuse must have shape (n, 7) with n ≥ 1, got {poses.shape}")
    mean = karcher_mean(poses, initial=poses[0])
    if mean[3] < 0:
        mean[3:7] *= -1
    return mean
