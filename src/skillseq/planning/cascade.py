"""Cascading TP-HSMMs (the paper's Alg. 1, docs/theory.md §11): transitions between skills by eq. (4) (§10) and
the frame change of eq. (5).

``cascade(Θ₁, Γ₁, Θ₂, Γ₂)`` appends one copy of Θ₂ per final component f_c of Θ₁ (ascending), so that
the result has ``K̂ = K₁ + n_F·K₂`` components, indexed ``[Θ₁ | copy 0 | copy 1 | …]`` with copy c at
``K₁ + c·K₂ + k``:

* **transitions** ``Â[f_c, K₁ + c·K₂ + k_i] = ε⁽¹⁾_{f_c} · ã(f_c, k_i)`` for the initial components k_i of
  Θ₂, with ã from the summed KL divergences between Θ₁'s final condition and Θ₂'s precondition over
  their common frames, ``c(k_f, k_i) = Σ_{p ∈ P_c} D(Γ_T,₁^{(p)}(k_f) ‖ Γ_1,₂^{(p)}(k_i))``, turned into
  weights by :func:`skillseq.stats.kl.transition_log_weights` (``"paper"`` softmax or ``"feasibility"``);
* **exit / init**: Θ₁'s components stop being final, the copies' exits are ε⁽²⁾; π̂ = [π⁽¹⁾, 0, …];
* **durations** duplicated per copy, ``T̄̂ = T̄⁽¹⁾ + T̄⁽²⁾``;
* **frame change (eq. (5))**: a factor ``(p, μ, Σ)`` of Θ₂ is in the frame "entity p at the start of a₂".
  In copy c it is re-expressed in a frame of the sequence's *initial* state: unchanged for ``p = g`` and
  for entities Θ₁ never moved; otherwise ``(p̂, f_Y(μ), A_Y Σ A_Yᵀ)`` where Θ₁'s effect model predicts
  entity p's pose after f_c as ``Y`` relative to the anchor frame p̂ (the most certain prediction,
  :func:`resolve_frame`). Θ₂'s effect models are re-expressed the same way (§11 step 5);
* **velocity features** (docs/theory.md §6.7): when both models have them, copy c's factors keep their
  velocity blocks, moved by the same frame change, ``(A_Y v̄, A_Y C A_Yᵀ, A_Y Σ_v A_Yᵀ)``: the composed
  model of velocity skills is a velocity model. Θ₁ and Θ₂ must agree (a position-only skill has no
  velocity information to give; :class:`InvalidInput` otherwise);
* **provenance**: copy c of component k is ``(position, name, k, parent path of f_c + (f_c,))``.

A long sequence is cascaded left to right (:class:`skillseq.task.Task` does this). Everything is
vectorized over copies, components and factors, so composing the paper's largest sequence (≈ 490
components) takes milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput, UnknownFrame
from skillseq.geometry.frames import IDENTITY_POSE
from skillseq.models.conditions import ConditionModels, FrameGaussians, Gaussian
from skillseq.models.tphsmm import TPHSMM, VELOCITY_ARRAYS, Provenance
from skillseq.state import GLOBAL_FRAME, ROBOT_FRAME
from skillseq.stats import gaussian, kl

Divergence = Literal["variational", "matched"]
DIVERGENCES = ("variational", "matched")
TRANSITION_WEIGHTINGS = ("paper", "feasibility", "relative")
_PADDING_MEAN = np.r_[IDENTITY_POSE, 0.0]
_VELOCITY_PADDING = (np.zeros(7), np.zeros((7, 7)), np.eye(7))   # v̄, C, Σ_v of an unused factor slot


@dataclass(frozen=True)
class CascadeOptions:
    """How skills are joined (docs/theory.md §10, §11).

    Attributes:
        temperature: τ_KL > 0 of ``exp(−c/τ_KL)``; 1 is the paper's eq. (4). KL divergences between tight
            condition Gaussians are tens to hundreds of nats, so the softmax is nearly hard at τ = 1;
            larger τ softens it.
        divergence: Hershey–Olsen ``"variational"`` approximation (default) or ``"matched"`` bound of the KL
            between condition GMMs. Condition entries are single Gaussians (docs/theory.md §15), for which both
            are the exact manifold KL, so today the choice does not change the result; it is recorded
            with the task (see :func:`junction_costs`).
        transition_weighting: ``"paper"`` — softmax over Θ₂'s initial components, so every final component
            passes its whole exit mass on; ``"feasibility"`` — ``exp(−c/τ)`` unnormalized, so a junction
            whose final state matches no precondition loses probability (docs/theory.md §10); ``"relative"`` —
            those weights divided by their largest row sum: the same plans as "feasibility" without
            underflowing to an infeasible task when every cost of a junction is large (:func:`skillseq.stats.kl.transition_log_weights`).
        prune_below: eq. (4) weights below this threshold become 0 (paper §VI-C); 0 disables pruning.
        anchors: optional ``{entity: frame}`` overriding the anchor frame p̂ of eq. (5) for an entity.
    """

    temperature: float = 1.0
    divergence: Divergence = "variational"
    transition_weighting: kl.TransitionMode = "paper"
    prune_below: float = 0.0
    anchors: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "temperature", validation.real(self.temperature, "temperature", 0.0, open_low=True))
        if not isinstance(self.divergence, str) or self.divergence not in DIVERGENCES:
            raise InvalidInput(f"divergence: must be one of {list(DIVERGENCES)}, got {self.divergence!r}")
        if not isinstance(self.transition_weighting, str) or self.transition_weighting not in TRANSITION_WEIGHTINGS:
            raise InvalidInput(f"transition_weighting: must be one of {list(TRANSITION_WEIGHTINGS)}, "
                               f"got {self.transition_weighting!r}")
        object.__setattr__(self, "prune_below", validation.real(self.prune_below, "prune_below", 0.0, 1.0))
        anchors = validation.mapping(self.anchors, "anchors")
        for entity, frame in anchors.items():
            validation.text(entity, "anchors: entity", empty=False)
            validation.text(frame, f"anchors[{entity!r}]", empty=False)
        object.__setattr__(self, "anchors", dict(anchors))

    @classmethod
    def from_record(cls, record: object, where: str) -> CascadeOptions:
        """Options from :meth:`to_record`'s form; raises :class:`InvalidInput` naming ``where`` and the field."""
        record = validation.mapping(record, where)
        fields = ("temperature", "divergence", "transition_weighting", "prune_below", "anchors")
        if sorted(record) != sorted(fields):
            raise InvalidInput(f"{where}: expected the fields {list(fields)}, got {sorted(record)}")
        try:
            return cls(**record)
        except InvalidInput as exc:
            raise InvalidInput(f"{where}: {exc}") from None

    def to_record(self) -> dict:
        """JSON-able form (for task files)."""
        return {"temperature": self.temperature, "divergence": self.divergence,
                "transition_weighting": self.transition_weighting, "prune_below": self.prune_below,
                "anchors": dict(self.anchors)}


@dataclass(frozen=True, eq=False)
class Junction:
    """Eq. (4) at one cascade step: from Θ₁'s final components to Θ₂'s initial components.

    Attributes:
        final: ``(n_F,)`` Θ₁'s final components (indices of the model being extended).
        initial: ``(n_I,)`` Θ₂'s initial components (indices of Θ₂'s own model).
        costs: ``(n_F, n_I)`` ``c(k_f, k_i)``, summed divergences over the common frames, in nats.
        log_weights: ``(n_F, n_I)`` ``log ã(k_f, k_i)``; −inf where pruned.
    """

    final: np.ndarray
    initial: np.ndarray
    costs: np.ndarray
    log_weights: np.ndarray


@dataclass(frozen=True, eq=False)
class CascadeResult:
    """Output of :func:`cascade`: the composed model Θ̂, its condition models Γ̂ and the junction of eq. (4)."""

    model: TPHSMM
    conditions: ConditionModels
    junction: Junction


def junction_costs(final_conditions: Mapping[int, FrameGaussians], final: np.ndarray,
                   preconditions: Mapping[int, FrameGaussians], initial: np.ndarray) -> np.ndarray:
    """``c(k_f, k_i) = Σ_{p ∈ P_c} D(Γ_T,₁^{(p)}(k_f) ‖ Γ_1,₂^{(p)}(k_i))`` (eq. (4), docs/theory.md §10).

    P_c are the frames (entities) both condition models have; the global frame is always among them.
    Every entry is a one-component GMM (docs/theory.md §15), for which the Hershey–Olsen variational
    approximation and the matched bound (:attr:`CascadeOptions.divergence`) both equal the exact
    manifold KL, ``KL_M`` evaluated in the tangent space of the first argument (docs/theory.md §10, §16 check 8);
    so all pairs and frames are evaluated in one batched :func:`skillseq.stats.kl.kl_manifold` call.

    Args:
        final_conditions: ``{k_f: {p: Gaussian}}`` of Θ₁; final: ``(n_F,)`` the k_f to use, in row order.
        preconditions: ``{k_i: {p: Gaussian}}`` of Θ₂; initial: ``(n_I,)`` the k_i, in column order.
    Returns:
        ``(n_F, n_I)`` costs in nats.
    Raises:
        UnknownFrame: a pair does not share the global frame ``g``.
    """
    cells, ending, starting = [], [], []
    for row, k_f in enumerate(final):
        end_entries = final_conditions[int(k_f)]
        for column, k_i in enumerate(initial):
            start_entries = preconditions[int(k_i)]
            common = [p for p in end_entries if p in start_entries]
            if GLOBAL_FRAME not in common:
                raise UnknownFrame(f"eq. (4): the final condition of component {int(k_f)} ({sorted(end_entries)}) and "
                                   f"the precondition of component {int(k_i)} ({sorted(start_entries)}) do not share "
                                   f"the global frame 'g'")
            cells += [row * len(initial) + column] * len(common)
            ending += [end_entries[p] for p in common]
            starting += [start_entries[p] for p in common]
    divergences = kl.kl_manifold(np.stack([a.mean for a in ending]), np.stack([a.covariance for a in ending]),
                                 np.stack([b.mean for b in starting]), np.stack([b.covariance for b in starting]))
    costs = np.zeros(len(final) * len(initial))
    np.add.at(costs, cells, divergences)
    return costs.reshape(len(final), len(initial))


def resolve_frame(entity: str, effect: Mapping[str, FrameGaussians], anchors: Mapping[str, str],
                  where: str) -> tuple[str, np.ndarray]:
    """The frame of the sequence's initial state that stands for "entity at the start of the next skill" (eq. (5)).

    * ``g`` stays ``g`` (identity pose);
    * an entity the effect model predicts (it was moved by the skills so far; the robot always is): the
      anchor p̂ = argmin over the frames p' of the prediction of the pose covariance's log det (6×6,
      gripper dropped), ties broken in favour of p' = entity, then ``g``, then the listed order
      [decision, docs/theory.md §11 step 4] — or ``anchors[entity]`` if given; Y = that prediction's mean pose;
    * any other entity was not moved: its own frame, identity pose.

    Args:
        entity: a frame name of the next skill (object, ``"r"`` or ``"g"``).
        effect: ``{o: {p': Gaussian}}``, the effect model Γ̂_1T of one final component of the sequence so far.
        anchors: explicit ``{entity: anchor frame}`` overrides.
        where: names the junction in error messages.
    Returns:
        ``(anchor frame name, Y (7,))``: the factor ``(entity, μ, Σ)`` becomes ``(anchor, f_Y(μ), A_Y Σ A_Yᵀ)``.
    """
    if entity == GLOBAL_FRAME:
        return GLOBAL_FRAME, IDENTITY_POSE
    if entity not in effect:
        if entity == ROBOT_FRAME:
            raise UnknownFrame(f"{where}: the next skill uses frame 'r' (the robot at its start), but the effect "
                               f"model does not predict the robot's pose (it predicts {sorted(effect)})")
        return entity, IDENTITY_POSE
    predictions = effect[entity]
    if entity in anchors:
        anchor = anchors[entity]
        if anchor not in predictions:
            raise UnknownFrame(f"{where}: anchor '{anchor}' requested for '{entity}' is not among the frames its "
                               f"pose is predicted from ({list(predictions)})")
    else:
        def rank(item: tuple[int, str]) -> tuple[float, int, int]:
            order, name = item
            return predictions[name].pose_log_det, 0 if name == entity else 1 if name == GLOBAL_FRAME else 2, order
        anchor = min(enumerate(predictions), key=rank)[1]
    return anchor, np.asarray(predictions[anchor].mean[:7], dtype=float)


def as_first_skill(model: TPHSMM, name: str) -> TPHSMM:
    """The first skill's model with provenance (position 0, its name, k, ()): the root of every parent path."""
    provenance = tuple(Provenance(0, name, k) for k in range(model.n_components))
    return TPHSMM(frames=model.frames, factor_frames=model.factor_frames, factor_means=model.factor_means,
                  factor_covariances=model.factor_covariances, init=model.init, trans=model.trans, exit=model.exit,
                  duration_mean=model.duration_mean, duration_std=model.duration_std,
                  mean_length=model.mean_length, provenance=provenance,
                  **{name: getattr(model, name) for name in VELOCITY_ARRAYS})


def check_provenance(model: TPHSMM, skills: Sequence[tuple[str, int]], where: str) -> None:
    """Raise :class:`InvalidInput` unless every component of the composed ``model`` names a skill position, that
    skill's name and one of its components; ``skills`` holds ``(name, n_components)`` in task order."""
    for k, record in enumerate(model.provenance):
        if not 0 <= record.position < len(skills) or record.skill != skills[record.position][0] \
                or not 0 <= record.component < skills[record.position][1]:
            raise InvalidInput(f"{where}: provenance of component {k} ({record}) does not match the task's "
                               f"skills {[name for name, _ in skills]}")


def cascade(first: TPHSMM, first_conditions: ConditionModels, second: TPHSMM, second_conditions: ConditionModels,
            position: int, name: str, options: CascadeOptions = CascadeOptions()) -> CascadeResult:
    """Alg. 1: cascade ``(Θ₁, Γ₁)`` (a skill or a composed model) with ``(Θ₂, Γ₂)`` (a skill); see the module docstring.

    Args:
        first, first_conditions: Θ₁ and Γ₁ (condition models indexed like Θ₁; effects expressed in Θ₁'s frames;
            their entries are not re-validated).
        second, second_conditions: Θ₂ and Γ₂ of the skill appended at ``position`` under ``name``.
        position: index of a₂ in the task sequence (provenance).
        name: a₂'s name (provenance).
        options: eq. (4) weighting, divergence, temperature, pruning and anchor overrides.
    Returns:
        :class:`CascadeResult` with ``K₁ + n_F·K₂`` components (``n_F`` = Θ₁'s final components) and
        ``n_F·|F₂|`` final components; frames are the entity poses of the sequence's initial state that
        the factors use.
    Raises:
        UnknownFrame: a frame of Θ₂ cannot be re-expressed (no prediction of the robot, a bad anchor) or
            the conditions share no global frame.
        InvalidInput: the condition models do not match their models, or one model has velocity features
            and the other does not.
    """
    if first.has_velocities != second.has_velocities:
        raise InvalidInput(f"cascade: skill '{name}' is {_kind(second)} but the sequence before it is "
                           f"{_kind(first)}; learn every skill of a task with the same "
                           f"LearningOptions.velocities")
    # Θ₁'s entries come from a checked skill or an earlier cascade; only their indexing is checked here
    first_conditions.check(first.initial_components, first.final_components, "cascade: Θ₁'s condition models",
                           entries=False)
    second_conditions.check(second.initial_components, second.final_components,
                            f"cascade: condition models of '{name}'")
    finals, initials = first.final_components, second.initial_components
    n_copies, k1, k2 = len(finals), first.n_components, second.n_components
    where = [f"cascade: junction from component {int(f)} to skill '{name}'" for f in finals]

    # eq. (4): exit mass of every final component routed to the copies' initial components
    costs = junction_costs(first_conditions.final, finals, second_conditions.precondition, initials)
    log_weights = kl.transition_log_weights(costs, options.temperature, options.transition_weighting,
                                            options.prune_below)

    # eq. (5): one anchor frame and pose per (copy, frame of Θ₂ or of its effect models)
    resolved = [{} for _ in range(n_copies)]

    def anchor_of(c: int, entity: str) -> tuple[str, np.ndarray]:
        if entity not in resolved[c]:
            resolved[c][entity] = resolve_frame(entity, first_conditions.effect[int(finals[c])], options.anchors,
                                                where[c])
        return resolved[c][entity]

    frames = list(first.frames)
    anchor_index = np.empty((n_copies, len(second.frames)), dtype=np.int64)
    anchor_pose = np.empty((n_copies, len(second.frames), 7))
    for c in range(n_copies):
        for j, entity in enumerate(second.frames):
            anchor, pose = anchor_of(c, entity)
            if anchor not in frames:
                frames.append(anchor)
            anchor_index[c, j], anchor_pose[c, j] = frames.index(anchor), pose

    used = second.factor_mask                                                   # (K₂, F₂)
    slot = np.where(used, second.factor_frames, 0)
    copy_frames = np.where(used, anchor_index[:, slot], -1)                     # (n_F, K₂, F₂)
    copy_poses = np.where(used[..., None], anchor_pose[:, slot], IDENTITY_POSE)  # (n_F, K₂, F₂, 7)
    copy_means, copy_covariances = gaussian.transform(second.factor_means[None], second.factor_covariances[None],
                                                      copy_poses)
    n_factors = max(first.factor_frames.shape[1], second.factor_frames.shape[1])
    factor_frames = np.concatenate([_pad(first.factor_frames, n_factors, -1),
                                    _pad(copy_frames.reshape(n_copies * k2, -1), n_factors, -1)])
    factor_means = np.concatenate([_pad(first.factor_means, n_factors, _PADDING_MEAN),
                                   _pad(copy_means.reshape(n_copies * k2, -1, 8), n_factors, _PADDING_MEAN)])
    factor_covariances = np.concatenate([_pad(first.factor_covariances, n_factors, np.eye(7)),
                                         _pad(copy_covariances.reshape(n_copies * k2, -1, 7, 7), n_factors, np.eye(7))])
    velocity_arrays = {}
    if second.has_velocities:         # the same frame change moves the velocity blocks (docs/theory.md §6.7)
        moved = gaussian.transform_velocities(second.factor_velocity_means[None], second.factor_velocity_cross[None],
                                              second.factor_velocity_covariances[None], copy_poses)
        for array, copies, padding in zip(VELOCITY_ARRAYS, moved, _VELOCITY_PADDING):
            velocity_arrays[array] = np.concatenate([
                _pad(getattr(first, array), n_factors, padding),
                _pad(copies.reshape((n_copies * k2, -1) + copies.shape[3:]), n_factors, padding)])
    factor_frames, frames = _compact_frames(factor_frames, frames)

    size = k1 + n_copies * k2
    trans = np.zeros((size, size))
    trans[:k1, :k1] = first.trans
    trans[k1:, k1:] = np.kron(np.eye(n_copies), second.trans)
    copy_offsets = k1 + k2 * np.arange(n_copies)
    trans[finals[:, None], copy_offsets[:, None] + initials[None, :]] = first.exit[finals, None] * np.exp(log_weights)

    parents = [first.provenance[int(f)].parent + (int(f),) for f in finals]
    model = TPHSMM(
        frames=tuple(frames), factor_frames=factor_frames, factor_means=factor_means,
        factor_covariances=factor_covariances,
        init=np.concatenate([first.init, np.zeros(n_copies * k2)]),
        trans=trans,
        exit=np.concatenate([np.zeros(k1), np.tile(second.exit, n_copies)]),
        duration_mean=np.concatenate([first.duration_mean, np.tile(second.duration_mean, n_copies)]),
        duration_std=np.concatenate([first.duration_std, np.tile(second.duration_std, n_copies)]),
        mean_length=first.mean_length + second.mean_length,
        provenance=first.provenance + tuple(Provenance(position, name, k, parents[c])
                                            for c in range(n_copies) for k in range(k2)),
        **velocity_arrays,
    )
    effect = {}
    for k in second.final_components:
        copies = _composed_effects(second_conditions.effect[int(k)],
                                   [first_conditions.effect[int(f)] for f in finals], anchor_of)
        effect.update({int(copy_offsets[c] + k): copies[c] for c in range(n_copies)})
    conditions = ConditionModels(
        precondition=dict(first_conditions.precondition),
        final={int(copy_offsets[c] + k): second_conditions.final[int(k)]
               for c in range(n_copies) for k in second.final_components},
        effect=dict(sorted(effect.items())),
    )
    return CascadeResult(model, conditions, Junction(finals, initials, costs, log_weights))


def _composed_effects(second: Mapping[str, FrameGaussians], first: list[Mapping[str, FrameGaussians]],
                      anchor_of: Callable[[int, str], tuple[str, np.ndarray]]) -> list[dict[str, dict[str, Gaussian]]]:
    """Γ̂_1T of one final component of Θ₂ in every copy c (docs/theory.md §11 step 5), transformed in one batch.

    Entities Θ₂ moves: each entry (p, N) becomes (p̂, N ⊗ Y) with copy c's anchor of p; when two entries
    land in the same frame the more certain one (smaller pose log det) is kept. Entities only Θ₁ moved
    keep Θ₁'s prediction (``first[c]``); entities never moved stay absent.
    """
    entries = [(entity, p, entry) for entity, by_frame in second.items() for p, entry in by_frame.items()]
    moved = [[None] * len(entries) for _ in first]
    for point_dim in (8, 7):                 # robot states and object poses are transformed separately
        chosen = [i for i, (_, _, entry) in enumerate(entries) if len(entry.mean) == point_dim]
        if not chosen:
            continue
        poses = np.array([[anchor_of(c, entries[i][1])[1] for i in chosen] for c in range(len(first))])
        means, covariances = gaussian.transform(np.stack([entries[i][2].mean for i in chosen])[None],
                                                np.stack([entries[i][2].covariance for i in chosen])[None], poses)
        log_dets = gaussian.log_det(covariances[..., :6, :6])
        for c in range(len(first)):
            for j, i in enumerate(chosen):
                moved[c][i] = (Gaussian(means[c, j], covariances[c, j]), log_dets[c, j])
    result = []
    for c, previous in enumerate(first):
        effect: dict[str, dict[str, Gaussian]] = {}
        certainty: dict[tuple[str, str], float] = {}
        for (entity, p, _), (candidate, log_det) in zip(entries, moved[c]):
            anchor = anchor_of(c, p)[0]
            if (entity, anchor) not in certainty or log_det < certainty[entity, anchor]:
                effect.setdefault(entity, {})[anchor] = candidate
                certainty[entity, anchor] = log_det
        for entity, by_frame in previous.items():
            effect.setdefault(entity, dict(by_frame))
        result.append(effect)
    return result


def _kind(model: TPHSMM) -> str:
    return "learned with velocity features" if model.has_velocities else "position-only"


def _pad(array: np.ndarray, n_factors: int, fill: np.ndarray | int) -> np.ndarray:
    """Pad the factor axis (axis 1) of ``array`` to ``n_factors`` slots with ``fill``."""
    missing = n_factors - array.shape[1]
    if missing == 0:
        return array
    padding = np.broadcast_to(fill, (array.shape[0], missing) + array.shape[2:])
    return np.concatenate([array, padding.astype(array.dtype)], axis=1)


def _compact_frames(factor_frames: np.ndarray, frames: list[str]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Drop frames no factor uses (so planning never asks for an entity it does not need) and renumber."""
    used = np.unique(factor_frames[factor_frames >= 0])
    renumber = np.full(len(frames) + 1, -1)  # the extra last entry maps padding (index −1) to −1
    renumber[used] = np.arange(len(used))
    return renumber[factor_frames], tuple(frames[i] for i in used)
