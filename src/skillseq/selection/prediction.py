"""The world a prefix predicts (its final components' effect models pushed to the world) and the tests of
the next skill's preconditions and of the goal against it (:mod:`skillseq.selection`)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold
from skillseq.models.conditions import FrameGaussians
from skillseq.planning.cascade import resolve_frame
from skillseq.skill import Skill
from skillseq.state import GLOBAL_FRAME, ROBOT_FRAME, State
from skillseq.stats import gaussian


@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted world state after a final component: robot ``N(mean (8,), cov (7, 7))`` and every object's
    ``(pose (7,), cov (6, 6))`` (observed objects not moved have zero covariance)."""

    robot: np.ndarray
    robot_cov: np.ndarray
    objects: dict[str, tuple[np.ndarray, np.ndarray]]
    local: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)   # robot seen from a frame

    @property
    def key(self) -> bytes:
        """Identical predictions (common: copies whose effects are anchored alike) share precondition tests."""
        parts = [self.robot, self.robot_cov] + [array for name in sorted(self.objects) for array in self.objects[name]]
        return b"".join(np.round(part, 12).tobytes() for part in parts)

    def seen_from(self, frame: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The predicted robot state in ``frame`` with the robot's and the frame's covariances (first order),
        or None when the state lacks the frame's object."""
        if frame not in self.local:
            if frame == GLOBAL_FRAME:
                pose, pose_cov = frame_ops.IDENTITY_POSE, np.zeros((6, 6))
            elif frame in self.objects:
                pose, pose_cov = self.objects[frame]
            else:
                return None
            mean, covariance = gaussian.to_local(self.robot, self.robot_cov, pose)
            jacobian = frame_ops.tangent_jacobian(pose, 7)
            covariance = covariance.copy()
            covariance[:6, :6] += jacobian.T @ pose_cov @ jacobian
            self.local[frame] = (mean, covariance)
        return self.local[frame]


@dataclass(frozen=True, eq=False)
class Preconditions:
    """A skill's Γ_1 stacked for the tests: its initial components, which of them start with an empty hand
    (``free``), and per frame (→ rows, means, covariances) the entries of the others (``held``)."""

    components: np.ndarray
    free: np.ndarray
    held: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]

    @classmethod
    def of(cls, skill: Skill, free_gripper: float | None) -> Preconditions:
        components = skill.conditions.initial_components
        entries = [skill.conditions.precondition[int(k)] for k in components]
        free = np.array([free_gripper is not None and by_frame[GLOBAL_FRAME].mean[7] >= free_gripper
                         for by_frame in entries], bool)
        held = [(index, p) for index, by_frame in enumerate(entries) if not free[index] for p in by_frame]
        tables = {}
        for p in dict.fromkeys(q for _, q in held):
            rows = np.array([index for index, q in held if q == p])
            tables[p] = (rows, np.stack([entries[i][p].mean for i in rows]),
                         np.stack([entries[i][p].covariance for i in rows]))
        return cls(components, free, tables)



def predict(effect: dict[str, FrameGaussians], state: State) -> Prediction:
    """World prediction from one final component's effect model Γ̂_1T(k_f) and the observed initial state."""
    objects = {name: (pose, np.zeros((6, 6))) for name, pose in state.objects.items()}
    robot, robot_cov = state.robot, np.zeros((7, 7))
    for entity, by_frame in effect.items():
        anchor, _ = resolve_frame(entity, effect, {}, "select_sequence")
        entry = by_frame[anchor]
        frame = state.frame_poses([anchor])[anchor]
        mean, covariance = gaussian.transform(entry.mean, entry.covariance, frame)
        if entity == ROBOT_FRAME:
            robot, robot_cov = mean, covariance
        else:
            objects[entity] = (mean, covariance)
    return Prediction(robot, robot_cov, objects)


def frame_distances(tables: dict, prediction: Prediction) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Per frame of ``tables`` (frame → rows, means, covariances): the rows and the squared Mahalanobis
    distances of the predicted robot state seen from the frame under ``N(μ_1, Σ_1 + Σ_loc)`` (+inf where the
    state lacks the frame's object)."""
    for frame, (rows, means, covariances) in tables.items():
        seen = prediction.seen_from(frame)
        if seen is None:
            yield rows, np.full(len(rows), np.inf)
            continue
        local, local_cov = seen
        offsets = manifold.log(means, np.broadcast_to(local, means.shape))
        factors = np.linalg.cholesky(covariances + local_cov)
        whitened = np.linalg.solve(factors, offsets[..., None])[..., 0]
        yield rows, np.sum(whitened ** 2, axis=-1)


def mahalanobis(offset: np.ndarray, covariance: np.ndarray) -> tuple[float, float]:
    """``(d², log N(offset | 0, Σ))`` of a tangent offset ``(d,)`` under ``Σ (d, d)``."""
    factor = gaussian.cholesky(covariance)
    whitened = np.linalg.solve(factor, offset)
    distance = float(whitened @ whitened)
    log_det = 2.0 * float(np.sum(np.log(np.diag(factor))))
    return distance, -0.5 * (len(offset) * np.log(2 * np.pi) + log_det + distance)
