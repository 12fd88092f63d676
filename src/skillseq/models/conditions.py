"""Condition models Γ = {Γ_1, Γ_T, Γ_1T} of a skill (paper §V-B.1, Schwenkel et al. 2019; docs/theory.md §7).

They describe the system state around a skill, per initial or final component of its TP-HSMM:

* **precondition** ``Γ_1(k_i)[p]`` — the robot's state at the start of the demonstrations that start in
  initial component ``k_i``, seen from frame ``p`` at the start;
* **final condition** ``Γ_T(k_f)[p]`` — the robot's state at the end of the demonstrations that end in
  final component ``k_f``, seen from frame ``p`` at the *end*;
* **effect** ``Γ_1T(k_f)[o][p]`` — where entity ``o`` (an object, or the robot ``"r"``) is at the end of
  those demonstrations, seen from where frame ``p`` was at the *start* ("what the skill does to o").

Frame sets [decision, docs/theory.md §7], with TP_a the skill's frames:
``P_1 = P_T = (TP_a \\ {r}) ∪ {g}``, ``P_1T = TP_a ∪ {r, g}``, moved entities ``O_1T = objects(TP_a) ∪ {r}``.
Every entry is one Gaussian (a one-component GMM): on R³×S³×R¹ for robot states (mean ``(8,)``,
covariance ``(7, 7)``), on R³×S³ for object poses (``(7,)``, ``(6, 6)``), fitted by Karcher mean and
covariance with the condition-model regularization :data:`~skillseq.stats.gaussian.CONDITION_REGULARIZATION`
(a component reached by a single demonstration gets exactly that covariance).

Composed models (docs/theory.md §11 step 5) carry condition models of the same shape, indexed by the
composed model's components and with effect frames re-expressed in the initial state of the whole
sequence; :mod:`skillseq.planning.cascade` builds them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.geometry import frames as frame_ops
from skillseq.state import GLOBAL_FRAME, RESERVED_FRAMES, ROBOT_FRAME, State
from skillseq.stats import gaussian


class Gaussian(NamedTuple):
    """One condition-model entry: ``mean (n,)`` and tangent ``covariance (n−1, n−1)`` (n = 8 robot, 7 pose)."""

    mean: np.ndarray
    covariance: np.ndarray

    @property
    def pose_log_det(self) -> float:
        """``log det`` of the 6×6 pose block (gripper dropped), the certainty used to choose anchors (§11)."""
        return float(gaussian.log_det(self.covariance[:6, :6]))


FrameGaussians = Mapping[str, Gaussian]
"""``{frame name: Gaussian}`` — one condition entry per frame."""


def condition_frames(skill_frames: Sequence[str]) -> tuple[str, ...]:
    """``P_1 = P_T = (TP_a \\ {r}) ∪ {g}``: frames of the pre- and final conditions, in TP_a order."""
    names = [name for name in skill_frames if name != ROBOT_FRAME]
    return tuple(names) if GLOBAL_FRAME in names else tuple(names) + (GLOBAL_FRAME,)


def effect_frames(skill_frames: Sequence[str]) -> tuple[str, ...]:
    """``P_1T = TP_a ∪ {r, g}``: frames (at the skill's start) the effects are seen from, in TP_a order."""
    return tuple(skill_frames) + tuple(name for name in RESERVED_FRAMES if name not in skill_frames)


def effect_entities(skill_frames: Sequence[str]) -> tuple[str, ...]:
    """``O_1T = objects(TP_a) ∪ {r}``: entities a skill may move; all others are assumed not to move."""
    return tuple(name for name in skill_frames if name not in RESERVED_FRAMES) + (ROBOT_FRAME,)


@dataclass(frozen=True, eq=False)
class ConditionModels:
    """Γ of a skill or a composed task (docs/theory.md §7); treat the mappings as read-only.

    Attributes:
        precondition: ``{k_i: {p: Gaussian on M_R}}`` for every initial component k_i.
        final: ``{k_f: {p: Gaussian on M_R}}`` for every final component k_f.
        effect: ``{k_f: {o: {p: Gaussian}}}``, on M_R for ``o = "r"``, on M_O for objects.
    """

    precondition: Mapping[int, FrameGaussians]
    final: Mapping[int, FrameGaussians]
    effect: Mapping[int, Mapping[str, FrameGaussians]]

    @property
    def initial_components(self) -> np.ndarray:
        """Components with a precondition, ascending ``(n_I,)``."""
        return np.array(sorted(self.precondition), dtype=np.int64)

    @property
    def final_components(self) -> np.ndarray:
        """Components with a final condition and an effect, ascending ``(n_F,)``."""
        return np.array(sorted(self.final), dtype=np.int64)

    def check(self, initial: np.ndarray, final: np.ndarray, where: str, entries: bool = True) -> None:
        """Raise :class:`InvalidInput` naming ``where`` unless Γ matches a model with these initial and final
        components, every pre- and final condition has the global frame and (with ``entries``) every entry
        is a finite Gaussian of the right space with an SPD covariance."""
        if not np.array_equal(self.initial_components, np.asarray(initial)):
            raise InvalidInput(f"{where}: preconditions exist for components {self.initial_components.tolist()}, "
                               f"but the model's initial components are {np.asarray(initial).tolist()}")
        if not np.array_equal(self.final_components, np.asarray(final)) or sorted(self.effect) != sorted(self.final):
            raise InvalidInput(f"{where}: final conditions exist for {self.final_components.tolist()} and effects "
                               f"for {sorted(self.effect)}, but the model's final components are "
                               f"{np.asarray(final).tolist()}")
        tables = (("precondition", self.precondition), ("final", self.final))
        for kind, table in tables:
            for k, by_frame in table.items():
                if GLOBAL_FRAME not in by_frame:
                    raise InvalidInput(f"{where}: {kind} of component {k} lacks the global frame 'g' "
                                       f"(docs/theory.md §10 needs it in every common frame set)")
        # the entries of one object are checked once: a skill's Γ is checked again at every composition
        if not entries or self.__dict__.get("_entries_checked", False):
            return
        for kind, table in tables:
            for k, by_frame in table.items():
                for p, entry in by_frame.items():
                    _check_entry(entry, 8, f"{where}: {kind}[{k}]['{p}']")
        for k, entities in self.effect.items():
            for o, by_frame in entities.items():
                for p, entry in by_frame.items():
                    _check_entry(entry, 8 if o == ROBOT_FRAME else 7, f"{where}: effect[{k}]['{o}']['{p}']")
        object.__setattr__(self, "_entries_checked", True)


def learn_conditions(starts: Sequence[State], ends: Sequence[State], first_components: Sequence[int],
                     last_components: Sequence[int], skill_frames: Sequence[str],
                     regularization: np.ndarray = gaussian.CONDITION_REGULARIZATION) -> ConditionModels:
    """Fit Γ_1, Γ_T and Γ_1T from the demonstrations' first and last system states (docs/theory.md §7).

    With ``D(k) = {m : s^m_1 = k}`` (initial) or ``{m : s^m_{T_m} = k}`` (final), X^m_{p,1} and X^m_{p,T}
    the world poses of frame p at the start and at the end of demo m:

    * ``Γ_1(k_i)[p] = fit{ f⁻¹_{X^m_{p,1}}(ξ^m_1) : m ∈ D(k_i) }``,  p ∈ P_1;
    * ``Γ_T(k_f)[p] = fit{ f⁻¹_{X^m_{p,T}}(ξ^m_T) : m ∈ D(k_f) }``,  p ∈ P_T;
    * ``Γ_1T(k_f)[o][p] = fit{ f⁻¹_{X^m_{p,1}}(x^m_{o,T}) : m ∈ D(k_f) }``,  o ∈ O_1T, p ∈ P_1T
      (``x_{r,T} = ξ^m_T`` on M_R, an object's final pose on M_O).

    Args:
        starts, ends: the system state at the first and at the last sample of each of the M demonstrations.
        first_components, last_components: ``(M,)`` decoded component of each demonstration's first and last
            sample (:attr:`skillseq.models.learning.LearningResult.sequences`).
        skill_frames: TP_a, the skill's frame names.
        regularization: per tangent coordinate variance floor ``(7,)`` (the first 6 entries for poses).
    Returns:
        The condition models, keyed by the components that start / end at least one demonstration.
    """
    first = np.asarray(first_components, dtype=np.int64)
    last = np.asarray(last_components, dtype=np.int64)
    if not len(starts) == len(ends) == len(first) == len(last) or not len(starts):
        raise InvalidInput(f"learn_conditions: need the same positive number of start states, end states, first "
                           f"and last components; got {len(starts)}, {len(ends)}, {len(first)}, {len(last)}")

    def fitted(frame_states: Sequence[State], points: Sequence[np.ndarray], p: str) -> Gaussian:
        local = np.stack([frame_ops.to_local(state.frame_poses([p])[p], x) for state, x in zip(frame_states, points)])
        return Gaussian(*gaussian.fit(local, regularization=regularization))

    precondition, final, effect = {}, {}, {}
    for k in np.unique(first):
        members = [starts[m] for m in np.flatnonzero(first == k)]
        precondition[int(k)] = {p: fitted(members, [s.robot for s in members], p)
                                for p in condition_frames(skill_frames)}
    for k in np.unique(last):
        chosen = np.flatnonzero(last == k)
        at_start = [starts[m] for m in chosen]
        at_end = [ends[m] for m in chosen]
        final[int(k)] = {p: fitted(at_end, [s.robot for s in at_end], p) for p in condition_frames(skill_frames)}
        effect[int(k)] = {o: {p: fitted(at_start, [_entity_state(s, o) for s in at_end], p)
                              for p in effect_frames(skill_frames)}
                          for o in effect_entities(skill_frames)}
    return ConditionModels(precondition=precondition, final=final, effect=effect)


def _entity_state(state: State, entity: str) -> np.ndarray:
    """The robot's full state ``(8,)`` for ``"r"``, an object's pose ``(7,)`` otherwise."""
    return state.robot if entity == ROBOT_FRAME else state.frame_poses([entity])[entity]


def _check_entry(entry: Gaussian, point_dim: int, where: str) -> None:
    mean, covariance = np.asarray(entry.mean), np.asarray(entry.covariance)
    d = point_dim - 1
    if mean.shape != (point_dim,) or covariance.shape != (d, d):
        raise InvalidInput(f"{where}: expected mean ({point_dim},) and covariance ({d}, {d}), got "
                           f"{mean.shape} and {covariance.shape}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(covariance))):
        raise InvalidInput(f"{where}: non-finite values")
    coordinates = np.r_[mean[:3], mean[7:]]
    if np.any(np.abs(coordinates) > validation.MAX_COORDINATE):
        raise InvalidInput(f"{where}: the mean has coordinates beyond {validation.MAX_COORDINATE:g}")
    if abs(np.linalg.norm(mean[3:7]) - 1) > 1e-6:
        raise InvalidInput(f"{where}: the mean's quaternion is not a unit quaternion")
    gaussian.check_covariances(np.asarray(covariance, dtype=float), f"{where}: covariance")


# --------------------------------------------------------------------------------------------------
# storage in skillseq archives (docs/file-formats.md, "Condition models")

# objects before the robot, so that a reloaded effect lists its entities in the learned order O_1T = objects + r
_TABLES = (("precondition", 8), ("final", 8), ("effect_objects", 7), ("effect_robot", 8))


def conditions_to_record(conditions: ConditionModels, prefix: str = "conditions/") -> tuple[dict, dict[str, np.ndarray]]:
    """Split Γ into a JSON-able header and four tables of arrays ``prefix + table + "/means"`` / ``"/covariances"``.

    Header: ``{"precondition": [[k, p], ...], "final": [[k, p], ...], "effect_objects": [[k, o, p], ...],
    "effect_robot": [[k, p], ...]}``; row i of a table's header is entry i of its arrays (means
    ``(n, 8)`` / ``(n, 7)``, covariances ``(n, 7, 7)`` / ``(n, 6, 6)``).
    """
    rows: dict[str, list[tuple[list, Gaussian]]] = {name: [] for name, _ in _TABLES}
    for kind in ("precondition", "final"):
        for k, entries in getattr(conditions, kind).items():
            rows[kind] += [([int(k), p], entry) for p, entry in entries.items()]
    for k, entities in conditions.effect.items():
        for o, entries in entities.items():
            for p, entry in entries.items():
                if o == ROBOT_FRAME:
                    rows["effect_robot"].append(([int(k), p], entry))
                else:
                    rows["effect_objects"].append(([int(k), o, p], entry))
    header, arrays = {}, {}
    for name, point_dim in _TABLES:
        header[name] = [key for key, _ in rows[name]]
        arrays[f"{prefix}{name}/means"] = np.array([entry.mean for _, entry in rows[name]]).reshape(-1, point_dim)
        arrays[f"{prefix}{name}/covariances"] = np.array(
            [entry.covariance for _, entry in rows[name]]).reshape(-1, point_dim - 1, point_dim - 1)
    return header, arrays


def conditions_from_record(header: Mapping, arrays: Mapping[str, np.ndarray], where: str,
                           prefix: str = "conditions/") -> ConditionModels:
    """Rebuild Γ written by :func:`conditions_to_record`; raises :class:`InvalidInput` naming ``where``
    when the record is incomplete, a row key is not ``[component, name(s)]``, a key repeats, an array is
    not a real float array of the table's shape or the tables disagree in length (entries are checked by
    :meth:`ConditionModels.check`)."""
    header = validation.mapping(header, f"{where}: conditions record")
    precondition: dict[int, dict[str, Gaussian]] = {}
    final: dict[int, dict[str, Gaussian]] = {}
    effect: dict[int, dict[str, dict[str, Gaussian]]] = {}
    for name, point_dim in _TABLES:
        missing = [key for key in (name, ) if key not in header]
        missing += [key for key in (f"{prefix}{name}/means", f"{prefix}{name}/covariances") if key not in arrays]
        if missing:
            raise InvalidInput(f"{where}: condition record is incomplete (missing {missing})")
        keys = header[name]
        if not isinstance(keys, list):
            raise InvalidInput(f"{where}: conditions.{name} must be a list of keys, got {type(keys).__name__}")
        means = validation.real_array(arrays[f"{prefix}{name}/means"], f"{where}: {prefix}{name}/means",
                                      (None, point_dim))
        covariances = validation.real_array(arrays[f"{prefix}{name}/covariances"],
                                            f"{where}: {prefix}{name}/covariances", (None, point_dim - 1, point_dim - 1))
        if len(keys) != len(means) or len(keys) != len(covariances):
            raise InvalidInput(f"{where}: condition table '{name}' lists {len(keys)} entries but holds "
                               f"{len(means)} means and {len(covariances)} covariances")
        n_names = 2 if name == "effect_objects" else 1
        for row, (key, mean, covariance) in enumerate(zip(keys, means, covariances)):
            here = f"{where}: conditions.{name}[{row}]"
            if not isinstance(key, list) or len(key) != 1 + n_names:
                raise InvalidInput(f"{here}: expected [component{', entity' if n_names == 2 else ''}, frame]")
            k = validation.integer(key[0], f"{here}: component", 0, validation.MAX_INDEX)
            labels = [validation.text(label, f"{here}: name", empty=False) for label in key[1:]]
            entry = Gaussian(mean, covariance)
            if name == "effect_objects":
                if labels[0] == ROBOT_FRAME:
                    raise InvalidInput(f"{here}: the robot's effect belongs in effect_robot")
                table = effect.setdefault(k, {}).setdefault(labels[0], {})
            elif name == "effect_robot":
                table = effect.setdefault(k, {}).setdefault(ROBOT_FRAME, {})
            else:
                table = (precondition if name == "precondition" else final).setdefault(k, {})
            if labels[-1] in table:
                raise InvalidInput(f"{here}: the key {key} appears twice")
            table[labels[-1]] = entry
    return ConditionModels(precondition=precondition, final=final, effect=effect)
