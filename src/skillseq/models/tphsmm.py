"""The TP-HSMM parameter set Θ (paper §III-B, docs/theory.md §6.1) and its global Gaussians (eq. (1)).

A component k has one or more *factors* ``(frame, μ, Σ)``: a Gaussian on R³×S³×R¹ expressed in the
local coordinates of a frame (an entity's pose at the start of the skill or task). A learned skill has
one factor per frame; a composed task model may have factors in other frames (the frame change of
eq. (5)). Factors are stored padded in arrays so that every model, learned or composed, has one format:

==================== ================ ==================================================================
field                shape            meaning
==================== ================ ==================================================================
frames               (P,) names       frames the factors refer to (objects, ``"r"``, ``"g"``)
factor_frames        (K, F) int       frame index of each factor, −1 = padding
factor_means         (K, F, 8)        factor means in their frame
factor_covariances   (K, F, 7, 7)     factor covariances (tangent space at the mean)
init                 (K,)             π, initial-state distribution
trans                (K, K)           a_hk = P(next segment is k | a segment of h ended), a_kk = 0
exit                 (K,)             ε_h = P(the skill ends after a segment of h); Σ_k a_hk + ε_h = 1
duration_mean        (K,)             μ^D in time steps
duration_std         (K,)             σ^D in time steps
mean_length          int              T̄, mean demonstration length in steps (sum over skills if composed)
provenance           (K,) records     which skill and component each component comes from
==================== ================ ==================================================================

A model learned with velocity features (docs/theory.md §6.7) also holds, per factor, the velocity block of
a joint Gaussian of ``[Log_μ(ξ); ξ̇]`` (None otherwise):

=========================== ================ ===========================================================
factor_velocity_means       (K, F, 7)        v̄: mean velocity in the frame (body coordinates, m/s, S³-rad/s)
factor_velocity_cross       (K, F, 7, 7)     Cov(ξ̇, Log_μ(ξ)) in the frame
factor_velocity_covariances (K, F, 7, 7)     Cov(ξ̇) in the frame
=========================== ================ ===========================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput, UnknownFrame
from skillseq.geometry.frames import IDENTITY_POSE, tangent_jacobian
from skillseq.geometry.frames import to_world as frame_to_world
from skillseq.models.durations import duration_log_pmf
from skillseq.state import GLOBAL_FRAME
from skillseq.stats import gaussian
from skillseq.stats.product import gaussian_product


@dataclass(frozen=True)
class Provenance:
    """Where a component of a (possibly composed) model comes from (docs/theory.md §11 step 6).

    Attributes:
        position: index of the skill in the task sequence (0 for a single skill).
        skill: name of that skill.
        component: index of the component in that skill's own model.
        parent: final components of the preceding skills' copies this copy hangs off (empty for skill 0).
    """

    position: int
    skill: str
    component: int
    parent: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class TPHSMM:
    """Parameters Θ of a task-parameterized hidden semi-Markov model (see the module docstring)."""

    frames: tuple[str, ...]
    factor_frames: np.ndarray
    factor_means: np.ndarray
    factor_covariances: np.ndarray
    init: np.ndarray
    trans: np.ndarray
    exit: np.ndarray
    duration_mean: np.ndarray
    duration_std: np.ndarray
    mean_length: int
    provenance: tuple[Provenance, ...] = field(default=())
    factor_velocity_means: np.ndarray | None = None
    factor_velocity_cross: np.ndarray | None = None
    factor_velocity_covariances: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = len(self.init)
        velocity_fields = [getattr(self, name) is None for name in VELOCITY_ARRAYS]
        if any(velocity_fields) and not all(velocity_fields):
            raise InvalidInput(f"TPHSMM: the velocity fields {list(VELOCITY_ARRAYS)} are given together or not at all")
        object.__setattr__(self, "frames", tuple(self.frames))
        if not self.provenance:
            object.__setattr__(self, "provenance", tuple(Provenance(0, "", i) for i in range(k)))
        expected = {"factor_frames": (k, None), "factor_means": (k, None, 8), "factor_covariances": (k, None, 7, 7),
                    "trans": (k, k), "exit": (k,), "duration_mean": (k,), "duration_std": (k,)}
        if self.has_velocities:
            f = self.factor_means.shape[1]
            expected.update({"factor_velocity_means": (k, f, 7), "factor_velocity_cross": (k, f, 7, 7),
                             "factor_velocity_covariances": (k, f, 7, 7)})
        for name, shape in expected.items():
            value = getattr(self, name)
            if value.ndim != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape)):
                raise InvalidInput(f"TPHSMM.{name}: expected shape {shape} (None = any), got {value.shape}")
        if self.factor_means.shape[1] != self.factor_frames.shape[1]:
            raise InvalidInput("TPHSMM: factor_frames and factor_means disagree on the number of factors")
        if len(self.provenance) != k:
            raise InvalidInput(f"TPHSMM.provenance: expected {k} records, got {len(self.provenance)}")
        if np.any(self.factor_frames >= len(self.frames)) or np.any((self.factor_frames < 0).all(axis=1)):
            raise InvalidInput("TPHSMM.factor_frames: every component needs a factor with a frame index < len(frames)")

    @property
    def has_velocities(self) -> bool:
        """Whether the factors are joint Gaussians of pose and velocity (docs/theory.md §6.7)."""
        return self.factor_velocity_means is not None

    @property
    def factor_joint_covariances(self) -> np.ndarray:
        """``(K, F, 14, 14)`` the factors' joint covariances of ``[Log_μ(ξ); ξ̇]`` (velocity models only)."""
        if not self.has_velocities:
            raise InvalidInput("TPHSMM: this model has no velocity features")
        return gaussian.joint_covariances(self.factor_covariances, self.factor_velocity_cross,
                                          self.factor_velocity_covariances)

    @property
    def n_components(self) -> int:
        """Number of components (HSMM states) K."""
        return len(self.init)

    @property
    def initial_components(self) -> np.ndarray:
        """Indices ``{k : π_k > 0}`` (docs/theory.md §6.5), ascending."""
        return np.flatnonzero(self.init > 0)

    @property
    def final_components(self) -> np.ndarray:
        """Indices ``{k : ε_k > 0}``, the components that end a demonstration, ascending."""
        return np.flatnonzero(self.exit > 0)

    @property
    def n_edges(self) -> int:
        """Number of nonzero transitions ``a_hk > 0`` (the paper's E in Table III)."""
        return int(np.count_nonzero(self.trans))

    @property
    def factor_mask(self) -> np.ndarray:
        """``(K, F)`` bool: which factor slots are used."""
        return self.factor_frames >= 0

    def frame_pose_array(self, frame_poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """Stack the world poses ``(P, 7)`` of :attr:`frames`; ``"g"`` defaults to the identity.

        Raises :class:`UnknownFrame` naming the missing frame.
        """
        stacked = np.empty((len(self.frames), 7))
        for index, name in enumerate(self.frames):
            if name in frame_poses:
                stacked[index] = frame_poses[name]
            elif name == GLOBAL_FRAME:
                stacked[index] = IDENTITY_POSE
            else:
                raise UnknownFrame(f"frame '{name}' of the model is missing from the given poses "
                                   f"(given: {sorted(frame_poses)})")
        return stacked

    def global_gaussians(self, frame_poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """World Gaussians of all components for the given frame poses (eq. (1), docs/theory.md §5).

        Every factor ``(p, μ, Σ)`` is transformed to ``(f_{X_p}(μ), A_p Σ A_pᵀ)`` and the factors of a
        component are multiplied.

        Args:
            frame_poses: ``{frame name: (7,) world pose}`` for every name in :attr:`frames`.
        Returns:
            ``means (K, 8)``, ``covariances (K, 7, 7)``.
        """
        return self.global_gaussians_of(self.frame_pose_array(frame_poses))

    def global_gaussians_of(self, poses: np.ndarray, components: np.ndarray | None = None
                            ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`global_gaussians` from the stacked frame poses ``(P, 7)`` (:meth:`frame_pose_array`), for all
        components or only ``components`` ``(n,)`` (e.g. those with a factor in a frame that moved).

        The factors' precisions are rotated from cached local ones (``A Σ⁻¹ Aᵀ``, A orthogonal) instead of
        inverting every world covariance again.
        """
        rows = slice(None) if components is None else np.asarray(components)
        mask = self.factor_mask[rows]
        frames_used = self.factor_frames[rows]
        factor_poses = np.where(mask[..., None], poses[np.where(mask, frames_used, 0)], IDENTITY_POSE)
        means, covariances = gaussian.transform(self.factor_means[rows], self.factor_covariances[rows], factor_poses)
        local_precisions = self._factor_precisions
        jacobian = tangent_jacobian(factor_poses, 8)
        precisions = jacobian @ local_precisions[rows] @ np.swapaxes(jacobian, -1, -2)
        return gaussian_product(means, covariances, mask, precisions=precisions)

    def global_bundle_gaussians_of(self, poses: np.ndarray, components: np.ndarray | None = None
                                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World tangent-bundle Gaussians for the stacked frame poses ``(P, 7)`` (velocity models only):
        ``means (n, 8)``, ``velocity_means (n, 7)``, ``joint covariances (n, 14, 14)`` of all components or
        of ``components``.

        Every factor moves to the world by ``Ã = blockdiag(A_p, A_p)`` (mean ``f_{X_p}(μ)``, velocity
        ``A_p v̄``, covariance ``Ã Σ Ãᵀ``) and the factors of a component are multiplied on the bundle
        (:func:`skillseq.stats.bundle_product.bundle_product`, started from the pose product's mode).
        """
        from skillseq.stats.bundle_product import bundle_product

        if not self.has_velocities:
            raise InvalidInput("TPHSMM: this model has no velocity features")
        rows = slice(None) if components is None else np.asarray(components)
        start, _ = self.global_gaussians_of(poses, components)
        mask = self.factor_mask[rows]
        frames_used = self.factor_frames[rows]
        factor_poses = np.where(mask[..., None], poses[np.where(mask, frames_used, 0)], IDENTITY_POSE)
        means = frame_to_world(factor_poses, self.factor_means[rows])
        jacobian = tangent_jacobian(factor_poses, 8)
        velocity_means = (jacobian @ self.factor_velocity_means[rows][..., None])[..., 0]
        doubled = np.zeros(jacobian.shape[:-2] + (14, 14))
        doubled[..., :7, :7] = doubled[..., 7:, 7:] = jacobian
        precisions = doubled @ self._joint_precisions[rows] @ np.swapaxes(doubled, -1, -2)
        mean, velocity, covariance, _ = bundle_product(np.asarray(means), velocity_means, precisions, mask, start)
        return mean, velocity, covariance

    @cached_property
    def _joint_precisions(self) -> np.ndarray:
        """``(K, F, 14, 14)`` inverses of the factors' joint covariances in their frames (padding: identity)."""
        padded = np.where(self.factor_mask[..., None, None], self.factor_joint_covariances, np.eye(14))
        return gaussian.precision(padded)

    @cached_property
    def _factor_precisions(self) -> np.ndarray:
        """Σ⁻¹ ``(K, F, 7, 7)`` of the factors in their frames (padding: identity)."""
        from skillseq.stats.product_kernel import spd_inverses

        padded = np.where(self.factor_mask[..., None, None], self.factor_covariances, np.eye(7))
        flat = np.ascontiguousarray(padded.reshape(-1, 7, 7))
        precisions, _, ok = spd_inverses(flat)
        if not ok.all():        # the regularized retry of gaussian.cholesky for the rest
            precisions[~ok] = gaussian.precision(flat[~ok])
        return precisions.reshape(padded.shape)

    def duration_log_pmf(self, horizon: int) -> np.ndarray:
        """``log p_k(d)`` for d = 1..D_max (docs/theory.md §6.6), shape ``(K, D_max)``."""
        return duration_log_pmf(self.duration_mean, self.duration_std, horizon)

    def log_parameters(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``log π (K,)``, ``log a (K, K)``, ``log ε (K,)`` with −inf for zero probabilities."""
        with np.errstate(divide="ignore"):
            return np.log(self.init), np.log(self.trans), np.log(self.exit)


MODEL_ARRAYS = ("factor_frames", "factor_means", "factor_covariances", "init", "trans", "exit",
                "duration_mean", "duration_std")

VELOCITY_ARRAYS = ("factor_velocity_means", "factor_velocity_cross", "factor_velocity_covariances")
"""The arrays of a model with velocity features (header field ``velocities``; docs/file-formats.md)."""


def model_to_record(model: TPHSMM, prefix: str = "model/") -> tuple[dict, dict[str, np.ndarray]]:
    """Split a model into a JSON-able header and named arrays (``prefix + field``) for a skillseq archive."""
    header = {"frames": list(model.frames), "mean_length": model.mean_length,
              "provenance": [[p.position, p.skill, p.component, list(p.parent)] for p in model.provenance],
              "velocities": model.has_velocities}
    names = MODEL_ARRAYS + (VELOCITY_ARRAYS if model.has_velocities else ())
    return header, {prefix + name: getattr(model, name) for name in names}


MIN_DURATION_STD = 1e-3
"""Smallest duration standard deviation accepted from a file, in steps (learning floors it at 2)."""

_MAX_PARENTS = 1_000


def model_from_record(header: Mapping, arrays: Mapping[str, np.ndarray], where: str, prefix: str = "model/") -> TPHSMM:
    """Rebuild and check a model written by :func:`model_to_record`.

    Every header field is checked for type and range and every array for dtype (real floats; integer
    ``factor_frames``) and shape before the model is built; then :func:`check_model` checks the content.
    Raises :class:`InvalidInput` naming ``where`` and the field when the content is not a valid TP-HSMM
    (shapes, probabilities outside [0, 1] or rows summing to more than 1, non-finite or non-SPD
    covariances, non-unit quaternions); file readers turn it into ``InvalidModelFile``.
    """
    header = validation.mapping(header, f"{where}: model record")
    missing = [name for name in ("frames", "mean_length", "provenance") if name not in header]
    missing += [prefix + name for name in MODEL_ARRAYS if prefix + name not in arrays]
    if missing:
        raise InvalidInput(f"{where}: model record is incomplete (missing {missing})")
    frames = validation.names(header["frames"], f"{where}: model.frames", noun="a frame")
    if not frames:
        raise InvalidInput(f"{where}: model.frames is empty")
    mean_length = validation.integer(header["mean_length"], f"{where}: model.mean_length (steps)", 1,
                                     validation.MAX_HORIZON)
    init = validation.real_array(arrays[prefix + "init"], f"{where}: {prefix}init", (None,))
    k = len(init)
    if k == 0:
        raise InvalidInput(f"{where}: {prefix}init is empty (a model needs at least one component)")
    factor_frames = validation.real_array(arrays[prefix + "factor_frames"], f"{where}: {prefix}factor_frames",
                                          (k, None), kinds="iu")
    f = factor_frames.shape[1]
    shapes = {"factor_means": (k, f, 8), "factor_covariances": (k, f, 7, 7), "trans": (k, k), "exit": (k,),
              "duration_mean": (k,), "duration_std": (k,)}
    fields = {name: validation.real_array(arrays[prefix + name], f"{where}: {prefix}{name}", shape)
              for name, shape in shapes.items()}
    if np.any(factor_frames < -1) or np.any(factor_frames >= len(frames)):
        raise InvalidInput(f"{where}: {prefix}factor_frames holds indices outside -1..{len(frames) - 1}")
    provenance = _provenance(header["provenance"], k, f"{where}: model.provenance")
    # A record without the field predates velocity features (skill file version 1): position only.
    velocities = validation.flag(header.get("velocities", False), f"{where}: model.velocities")
    if velocities:
        absent = [prefix + name for name in VELOCITY_ARRAYS if prefix + name not in arrays]
        if absent:
            raise InvalidInput(f"{where}: model.velocities is true but the record lacks {absent}")
        velocity_shapes = {"factor_velocity_means": (k, f, 7), "factor_velocity_cross": (k, f, 7, 7),
                           "factor_velocity_covariances": (k, f, 7, 7)}
        fields.update({name: validation.real_array(arrays[prefix + name], f"{where}: {prefix}{name}", shape)
                       for name, shape in velocity_shapes.items()})
    model = TPHSMM(frames=frames, mean_length=mean_length, provenance=provenance, init=init,
                   factor_frames=factor_frames, **fields)
    check_model(model, where)
    return model


def _provenance(records: object, k: int, where: str) -> tuple[Provenance, ...]:
    if not isinstance(records, list) or len(records) != k:
        raise InvalidInput(f"{where}: expected a list of {k} records (one per component), got "
                           f"{len(records) if isinstance(records, list) else type(records).__name__}")
    provenance = []
    for index, record in enumerate(records):
        here = f"{where}[{index}]"
        if not isinstance(record, list) or len(record) != 4 or not isinstance(record[3], list) \
                or len(record[3]) > _MAX_PARENTS:
            raise InvalidInput(f"{here}: expected [position, skill, component, [parents]]")
        provenance.append(Provenance(validation.integer(record[0], f"{here}: position", 0, k),
                                     validation.text(record[1], f"{here}: skill"),
                                     validation.integer(record[2], f"{here}: component", 0, validation.MAX_INDEX),
                                     tuple(validation.integer(i, f"{here}: parent", 0, k - 1) for i in record[3])))
    return tuple(provenance)


def check_model(model: TPHSMM, where: str) -> None:
    """Raise :class:`InvalidInput` naming ``where`` if the parameters are not a valid TP-HSMM: finite,
    probabilities in [0, 1] with ``init`` summing to 1 and every row of ``trans`` plus ``exit`` to at most
    1, zero diagonal, durations in steps (mean in 1..MAX_HORIZON, std in [MIN_DURATION_STD, MAX_HORIZON]),
    factor means with positions within MAX_COORDINATE and unit quaternions, symmetric covariances with
    eigenvalues in :data:`skillseq.stats.gaussian.COVARIANCE_EIGENVALUE_RANGE`."""
    for name in ("init", "trans", "exit", "duration_mean", "duration_std", "factor_means", "factor_covariances"):
        if not np.all(np.isfinite(getattr(model, name))):
            raise InvalidInput(f"{where}: {name} holds non-finite values")
    if len(set(model.frames)) != len(model.frames):
        raise InvalidInput(f"{where}: frames {list(model.frames)} name a frame twice")
    if not 1 <= model.mean_length <= validation.MAX_HORIZON:
        raise InvalidInput(f"{where}: mean_length {model.mean_length} is outside 1..{validation.MAX_HORIZON} steps")
    for name in ("init", "trans", "exit"):
        values = getattr(model, name)
        if np.any(values < 0) or np.any(values > 1 + 1e-9):
            raise InvalidInput(f"{where}: {name} holds probabilities outside [0, 1]")
    if abs(model.init.sum() - 1) > 1e-6:
        raise InvalidInput(f"{where}: init sums to {model.init.sum():.6g}, expected 1")
    outgoing = model.trans.sum(axis=1) + model.exit
    if np.any(outgoing > 1 + 1e-6):
        raise InvalidInput(f"{where}: transitions plus exit of component {int(np.argmax(outgoing))} sum to "
                           f"{outgoing.max():.6g} > 1")
    if np.any(np.diag(model.trans) != 0):
        raise InvalidInput(f"{where}: trans has self-transitions (the HSMM diagonal must be 0)")
    if np.any(model.duration_mean < 1) or np.any(model.duration_mean > validation.MAX_HORIZON):
        raise InvalidInput(f"{where}: duration_mean must be in 1..{validation.MAX_HORIZON} steps, got "
                           f"{model.duration_mean.min():.6g}..{model.duration_mean.max():.6g}")
    if np.any(model.duration_std < MIN_DURATION_STD) or np.any(model.duration_std > validation.MAX_HORIZON):
        raise InvalidInput(f"{where}: duration_std must be in [{MIN_DURATION_STD:g}, {validation.MAX_HORIZON}] "
                           f"steps, got {model.duration_std.min():.6g}..{model.duration_std.max():.6g}")
    mask = model.factor_mask
    if np.any(np.abs(model.factor_means[mask][:, [0, 1, 2, 7]]) > validation.MAX_COORDINATE):
        raise InvalidInput(f"{where}: factor_means hold coordinates beyond {validation.MAX_COORDINATE:g}")
    norms = np.linalg.norm(model.factor_means[..., 3:7], axis=-1)
    if np.any(np.abs(norms[mask] - 1) > 1e-6):
        raise InvalidInput(f"{where}: factor_means hold non-unit quaternions")
    gaussian.check_covariances(model.factor_covariances[mask], f"{where}: factor_covariances")
    if model.has_velocities:
        for name in VELOCITY_ARRAYS:
            if not np.all(np.isfinite(getattr(model, name))):
                raise InvalidInput(f"{where}: {name} holds non-finite values")
        if np.any(np.abs(model.factor_velocity_means[mask]) > validation.MAX_COORDINATE):
            raise InvalidInput(f"{where}: factor_velocity_means hold values beyond {validation.MAX_COORDINATE:g}")
        gaussian.check_covariances(model.factor_joint_covariances[mask],
                                   f"{where}: factor covariances with velocities (factor_velocity_cross, "
                                   f"factor_velocity_covariances)")

