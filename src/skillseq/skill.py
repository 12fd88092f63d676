"""A skill: its TP-HSMM Θ learned from demonstrations, reproduction for a new situation, skill files.

    grasp = Skill.learn("grasp", demos, frames=["cap"], n_components=28, seed=0, branches=4)
    rep = grasp.reproduce(State(robot, {"cap": cap_pose}), goal=goal_robot_state)
    rep.states          # (T, 8) smooth reference for the impedance controller
    grasp.save("grasp.skill"); Skill.load("grasp.skill")

Reproduction (paper §V-A, docs/theory.md §13): frames from the observed state → global Gaussians (eq. (1)) →
modified Viterbi with only the first and last observation (eq. (3)) → Riemannian LQT (§V-A.2).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from skillseq import archive, plausibility, validation
from skillseq.demonstration import Demonstration
from skillseq.errors import InvalidDemonstration, InvalidInput, InvalidModelFile, UnknownFrame
from skillseq.geometry import frames as frame_ops
from skillseq.geometry.velocity import tangent_velocities
from skillseq.models.conditions import ConditionModels, conditions_from_record, conditions_to_record, learn_conditions
from skillseq.models.learning import LearningOptions, LearningResult, learn_tphsmm, quantity_blocks
from skillseq.models.tphsmm import TPHSMM, model_from_record, model_to_record
from skillseq.planning import lqt
from skillseq.planning.lqt import TrackingOptions
from skillseq.planning.plan import ComponentPlan, GoalConditioning, decode_components, plan_components
from skillseq.planning.viterbi import Segment
from skillseq.state import RESERVED_FRAMES, State, as_state

FILE_KIND = "skill"
FILE_VERSION = 2
"""Version 2 adds the model's ``velocities`` flag and, when true, its velocity arrays (docs/file-formats.md);
version 1 files (no velocity features) are read as they are."""
MAX_COMPONENTS = 10_000
"""Most components K a skill may be learned with (the paper uses at most 28)."""


@dataclass(frozen=True, eq=False)
class Reproduction:
    """A reproduced skill: the most likely components and the LQT reference through them.

    Attributes:
        components: ``(T,)`` s*, the component at every step.
        segments: s* run-length encoded: ``(component, start, stop)`` with ``stop`` exclusive.
        states: ``(T, 8)`` reference robot states; velocities: ``(T, 7)`` tangent velocities.
        means, covariances: ``(T, 8)``, ``(T, 7, 7)`` the tracked global Gaussians of s*.
        log_likelihood: log-probability of s* with the first and last observations (eq. (3)).
        tracking: the full :class:`skillseq.planning.lqt.LQTResult` (controls, gains).
    """

    components: np.ndarray
    segments: list[Segment]
    states: np.ndarray
    velocities: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    log_likelihood: float
    tracking: lqt.LQTResult

    def __repr__(self) -> str:
        start, end = self.states[0, :3], self.states[-1, :3]
        return (f"Reproduction({len(self.components)} steps, {len(self.segments)} segments over components "
                f"{[int(segment[0]) for segment in self.segments]}, log_likelihood={self.log_likelihood:.2f}, "
                f"from {np.round(start, 3).tolist()} to {np.round(end, 3).tolist()} m)")


@dataclass(frozen=True, eq=False)
class Skill(archive.Archived):
    """A learned skill: name, TP-HSMM Θ, sampling period, the options it was learned with and its condition
    models Γ (precondition, final condition, effect; docs/theory.md §7), which sequencing needs (None for a
    skill built from a bare model). ``save(path)`` and ``Skill.load(path)`` write and read skill files
    (:class:`skillseq.archive.Archived` over :meth:`to_record` and :meth:`from_record`)."""

    FILE_KIND = FILE_KIND
    FILE_VERSION = FILE_VERSION

    name: str
    model: TPHSMM
    dt: float = 0.02
    info: dict = field(default_factory=dict)
    training: LearningResult | None = field(default=None, repr=False)
    conditions: ConditionModels | None = field(default=None, repr=False)
    learning_seconds: tuple[float, float] | None = field(default=None, repr=False)
    """Wall-clock seconds (t(Θ), t(Γ)) :meth:`learn` took for the TP-HSMM and for the condition models
    (None for a loaded or hand-built skill; not saved)."""

    def __post_init__(self) -> None:
        validation.text(self.name, "Skill.name", empty=False)
        if not isinstance(self.model, TPHSMM):
            raise InvalidInput(f"Skill.model: expected a TPHSMM, got {type(self.model).__name__}")
        object.__setattr__(self, "dt", validation.period(self.dt, "Skill.dt"))
        object.__setattr__(self, "info", dict(validation.mapping(self.info, "Skill.info")))
        if self.conditions is not None and not isinstance(self.conditions, ConditionModels):
            raise InvalidInput(f"Skill.conditions: expected ConditionModels or None, got "
                               f"{type(self.conditions).__name__}")

    @property
    def frames(self) -> tuple[str, ...]:
        """The task parameters TP_a (frame names)."""
        return self.model.frames

    @classmethod
    def learn(cls, name: str, demonstrations: Sequence[Demonstration], frames: Sequence[str],
              n_components: int | None = None, seed: int = 0, branches: int | None = None,
              options: LearningOptions = LearningOptions(),
              on_iteration: Callable[[int, float], None] | None = None) -> Skill:
        """Learn the TP-HSMM of a skill from demonstrations (docs/theory.md §6), then its condition models Γ from the
        demonstrations' first and last states and decoded component sequences (§7).

        Args:
            name: the skill's name (e.g. ``"grasp"``).
            demonstrations: at least one :class:`Demonstration`; all must share ``dt`` and hold every
                object frame.
            frames: task parameters TP_a: object names, ``"r"`` (robot start pose), ``"g"`` (world).
            n_components: K; None chooses K by BIC (:func:`skillseq.models.learning.learn_tphsmm`).
            seed: seeds every random choice (same seed, same model).
            branches: number of skill instances B; None finds B from the demonstrations' end poses in the
                frames (:func:`skillseq.models.model_selection.find_branches`).
            options: EM's limits, variance floors and initialization (:class:`LearningOptions`).
            on_iteration: progress callback ``(iteration, log_likelihood)``.

        ``info`` records what was asked and found: ``n_components_requested`` and ``branches_requested``
        (None: chosen), ``branches`` (B learned), the branch candidates with their BIC and separation and
        the ``(K, BIC)`` pairs tried, when chosen.
        """
        validation.text(name, "name", empty=False)
        demonstrations = _checked_demonstrations(demonstrations)
        frames = _checked_frames(frames, demonstrations, n_components, branches)
        seed = validation.seed(seed)
        dt = demonstrations[0].dt
        for index, demo in enumerate(demonstrations):
            if abs(demo.dt - dt) > 1e-12:
                raise InvalidDemonstration(f"demonstration {index}: dt = {demo.dt} differs from demonstration 0 "
                                           f"(dt = {dt}); resample them to one rate")
        if n_components is not None:  # a chosen K is not checked: the BIC chose it
            plausibility.check_components(n_components, sum(demo.n_samples for demo in demonstrations),
                                          f"skill '{name}'", stacklevel=2)
        start = time.perf_counter()
        local_points = [local_trajectories(demo, frames) for demo in demonstrations]
        velocities = None
        if isinstance(options, LearningOptions) and options.velocities:
            velocities = [local_velocities(points, dt) for points in local_points]
        training = learn_tphsmm(local_points, frames, n_components, seed=seed, branches=branches, skill_name=name,
                                options=options, on_iteration=on_iteration, local_velocities=velocities)
        selection = training.branches
        info = {"n_demonstrations": len(demonstrations),
                "n_components_requested": None if n_components is None else int(n_components),
                "branches_requested": None if branches is None else int(branches),
                "branches": int(selection.n_branches), "seed": int(seed),
                "labels": sorted({demo.label for demo in demonstrations if demo.label is not None})}
        if selection.candidates:
            info["branch_candidates"] = [candidate.as_dict() for candidate in selection.candidates]
        if training.component_scores:
            info["component_bic"] = [[k, score] for k, score in training.component_scores]
        theta_seconds = time.perf_counter() - start
        start = time.perf_counter()
        conditions = learn_conditions([demo.state_at(0) for demo in demonstrations],
                                      [demo.state_at(-1) for demo in demonstrations],
                                      [sequence[0] for sequence in training.sequences],
                                      [sequence[-1] for sequence in training.sequences], frames)
        seconds = (theta_seconds, time.perf_counter() - start)
        return cls(name=name, model=training.model, dt=dt, info=info, training=training, conditions=conditions,
                   learning_seconds=seconds)

    def global_gaussians(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """World Gaussians ``(K, 8)``, ``(K, 7, 7)`` of all components for the frames observed in ``state``."""
        return self.model.global_gaussians(state.frame_poses(self.frames))

    def decode(self, demonstration: Demonstration) -> np.ndarray:
        """Most likely component sequence ``(T,)`` of a demonstration (fully observed HSMM Viterbi, eq. (3)
        with every observation), with the frames taken at its first sample."""
        state = demonstration.state_at(0)
        return decode_components(self.model, state.frame_poses(self.frames), demonstration.robot).path

    def score(self, demonstrations: Sequence[Demonstration]) -> float:
        """Mean log-likelihood per sample of (held-out) demonstrations, in nats: ``Σ_m log p(ξ^m, s*_m | Θ) / Σ_m T_m``.

        Each demonstration is seen with the frames at its first sample (eq. (1)) and scored by its best
        component sequence s*_m (the fully observed HSMM Viterbi of eq. (3), durations included: the
        Viterbi approximation of the HSMM likelihood, docs/theory.md). Higher is better; compare skills
        (different K or frames) on demonstrations none of them was learned from.

        Raises:
            InvalidDemonstration: no demonstrations, or a ``dt`` other than the skill's.
            UnknownFrame: a demonstration lacks one of :attr:`frames`.
        """
        total, samples = self._log_likelihood(demonstrations)
        return total / samples

    def bic(self, demonstrations: Sequence[Demonstration]) -> float:
        """Bayesian information criterion on the demonstrations learned from: ``−2 ℓ + p log N``. Lower is better.

        ``ℓ`` is the summed Viterbi log-likelihood of :meth:`score`, ``N`` the number of samples and ``p``
        :attr:`n_parameters`.
        """
        total, samples = self._log_likelihood(demonstrations)
        return -2.0 * total + self.n_parameters * np.log(samples)

    @property
    def n_parameters(self) -> int:
        """Free parameters ``p`` of Θ: 35 per frame factor (a mean on R³×S³×R¹, 7 dimensions, and a symmetric
        7×7 covariance; 20 when every factor's covariance is block diagonal over position, orientation and
        gripper, docs/theory.md §6.8), 2 per component (duration mean and std), ``|{π_k > 0}| − 1`` initial
        probabilities and ``Σ_k (|{a_kj > 0}| + [ε_k > 0] − 1)`` transition/exit probabilities (each row sums
        to 1). Only the pose part counts: :meth:`score` and :meth:`bic` see the poses (eq. (3))."""
        model = self.model
        factors = int(model.factor_mask.sum())
        rows = np.count_nonzero(model.trans, axis=1) + (model.exit > 0)
        transitions = int(np.sum(np.maximum(rows - 1, 0)))
        used = model.factor_covariances[model.factor_mask]
        blocks = bool(np.all(used[:, ~quantity_blocks(7)] == 0.0))
        per_factor = 20 if blocks else 35
        return per_factor * factors + 2 * model.n_components + len(model.initial_components) - 1 + transitions

    def _log_likelihood(self, demonstrations: Sequence[Demonstration]) -> tuple[float, int]:
        if isinstance(demonstrations, Demonstration):
            demonstrations = [demonstrations]
        if not demonstrations:
            raise InvalidDemonstration("demonstrations: none given")
        total, samples = 0.0, 0
        for index, demo in enumerate(demonstrations):
            if not isinstance(demo, Demonstration):
                raise InvalidDemonstration(f"demonstration {index}: expected a skillseq.Demonstration, "
                                           f"got {type(demo).__name__}")
            if abs(demo.dt - self.dt) > 1e-12:
                raise InvalidDemonstration(f"demonstration {index}: dt = {demo.dt} differs from the skill's "
                                           f"dt = {self.dt}; resample it")
            try:
                poses = demo.state_at(0).frame_poses(self.frames)
            except UnknownFrame as exc:
                raise UnknownFrame(f"demonstration {index}: {exc}") from None
            total += decode_components(self.model, poses, demo.robot).log_likelihood
            samples += demo.n_samples
        return total, samples

    def __repr__(self) -> str:
        model = self.model
        return (f"Skill({self.name!r}, K={model.n_components}, frames={list(self.frames)}, dt={self.dt:g} s, "
                f"mean length {model.mean_length} steps = {model.mean_length * self.dt:.2f} s, "
                f"{len(model.initial_components)} initial / {len(model.final_components)} final components)")

    def plan(self, state: State, goal: np.ndarray | None = None, horizon: int | None = None,
             restrict_final: bool = True, condition_on_goal: bool | GoalConditioning = True) -> ComponentPlan:
        """s* from ``state`` to ``goal`` (paper §V-A.1; :func:`skillseq.planning.plan.plan_components`).

        Args:
            state: the observed system state (robot and the objects of :attr:`frames`).
            goal: desired final robot state ``(8,)``; None plans with the first observation only and ends
                in the most likely final component.
            horizon: number of steps T (default: the mean demonstration length T̄).
            restrict_final: end s* in a final component.
            condition_on_goal: with a goal, end the planned Gaussians at it (True, default; or the
                :class:`~skillseq.planning.plan.GoalConditioning` options); False keeps the paper's plan,
                which uses the goal only to choose s*.
        """
        state = as_state(state)
        return plan_components(self.model, state.frame_poses(self.frames), state.robot, goal, horizon, restrict_final,
                               condition_on_goal=condition_on_goal)

    def reproduce(self, state: State, goal: np.ndarray | None = None, horizon: int | None = None,
                  restrict_final: bool = True, tracking: TrackingOptions = TrackingOptions(),
                  condition_on_goal: bool | GoalConditioning = True) -> Reproduction:
        """Reproduce the skill from ``state`` to ``goal`` (paper §V-A): :meth:`plan`, then the Riemannian
        LQT through the planned Gaussians from the observed robot state (:func:`skillseq.planning.lqt.track`).

        Args: as :meth:`plan`, and ``tracking``: the LQT's weights and limits (``dt`` is the skill's).
        """
        plan = self.plan(state, goal, horizon, restrict_final, condition_on_goal)
        if not isinstance(tracking, TrackingOptions):
            raise InvalidInput(f"tracking: expected a TrackingOptions, got {type(tracking).__name__}")
        result = lqt.track(start=state.robot, dt=self.dt, options=tracking, **plan.tracking_targets)
        plausibility.check_speeds(result.states, self.dt, f"skill '{self.name}': reproduction over {plan.horizon} steps",
                                  stacklevel=2)
        return Reproduction(components=plan.path, segments=plan.segments, states=result.states,
                            velocities=result.velocities, means=plan.means, covariances=plan.covariances,
                            log_likelihood=plan.log_likelihood, tracking=result)

    def to_record(self, prefix: str = "") -> tuple[dict, dict[str, np.ndarray]]:
        """The skill's header fields and arrays as in a skill file (docs/file-formats.md), with ``prefix``
        before every array name (a task file stores its skills under ``skills/<n>/``)."""
        model_header, arrays = model_to_record(self.model, prefix + "model/")
        header = {"name": self.name, "dt": self.dt, "info": self.info, "model": model_header}
        if self.conditions is not None:
            header["conditions"], condition_arrays = conditions_to_record(self.conditions, prefix + "conditions/")
            arrays.update(condition_arrays)
        return header, arrays

    @classmethod
    def from_record(cls, header: Mapping, arrays: Mapping[str, np.ndarray], where: str, prefix: str = "") -> Skill:
        """Rebuild and check a skill written by :meth:`to_record`, every field checked for type and range;
        raises :class:`InvalidModelFile` naming ``where`` and the field that is missing or wrong."""
        try:
            header = validation.mapping(header, f"{where}: skill record")
            missing = [name for name in ("name", "dt", "info", "model") if name not in header]
            if missing:
                raise InvalidInput(f"{where}: lacks the field {missing[0]!r}")
            name = validation.text(header["name"], f"{where}: name", empty=False)
            dt = validation.period(header["dt"], f"{where}: dt")
            info = validation.mapping(header["info"], f"{where}: info")
            model = model_from_record(header["model"], arrays, where, prefix + "model/")
            conditions = None
            if "conditions" in header:
                conditions = conditions_from_record(header["conditions"], arrays, where, prefix + "conditions/")
                conditions.check(model.initial_components, model.final_components, where)
            return cls(name=name, model=model, dt=dt, info=dict(info), conditions=conditions)
        except InvalidInput as exc:
            raise InvalidModelFile(str(exc)) from None



def _checked_demonstrations(demonstrations: object) -> tuple[Demonstration, ...]:
    if not isinstance(demonstrations, (list, tuple)):
        raise InvalidDemonstration(f"demonstrations: expected a list of skillseq.Demonstration, got "
                                   f"{type(demonstrations).__name__}")
    if not demonstrations:
        raise InvalidDemonstration("demonstrations: none given")
    for index, demo in enumerate(demonstrations):
        if not isinstance(demo, Demonstration):
            raise InvalidDemonstration(f"demonstration {index}: expected a skillseq.Demonstration, got {type(demo).__name__}")
    return tuple(demonstrations)


def local_trajectories(demo: Demonstration, frames: Sequence[str]) -> np.ndarray:
    """The demonstration seen from each frame at its start: ``f_{X_p}⁻¹(ξ_t)``, shape ``(T, P, 8)`` (docs/theory.md §6.2)."""
    return np.stack([frame_ops.to_local(demo.frame_pose(name, 0), demo.robot) for name in frames], axis=1)


def local_velocities(local_points: np.ndarray, dt: float) -> np.ndarray:
    """Velocities ``(T, P, 7)`` of a demonstration seen from each frame (``local_points (T, P, 8)`` of
    :func:`local_trajectories`): :func:`skillseq.geometry.velocity.tangent_velocities` per frame, which is
    ``A_pᵀ`` times the world velocity (docs/theory.md §6.7)."""
    return np.stack([tangent_velocities(local_points[:, p], dt) for p in range(local_points.shape[1])], axis=1)


def _checked_frames(frames: Sequence[str], demonstrations: Sequence[Demonstration], n_components: int | None,
                    branches: int | None) -> tuple[str, ...]:
    if isinstance(frames, str):
        frames = [frames]
    frames = validation.names(frames, "frames", noun="a frame")
    if not frames:
        raise InvalidInput("frames: a skill needs at least one frame (an object name, 'r' or 'g')")
    if n_components is not None:
        n_components = validation.integer(n_components, "n_components", 1, MAX_COMPONENTS)
    if branches is not None:
        largest = len(demonstrations) if n_components is None else min(n_components, len(demonstrations))
        validation.integer(branches, f"branches (1..{largest}: at most the components and the demonstrations)",
                           1, max(largest, 1))
    for index, demo in enumerate(demonstrations):
        missing = [name for name in frames if name not in RESERVED_FRAMES and name not in demo.objects]
        if missing:
            raise UnknownFrame(f"demonstration {index}: frame(s) {missing} are not among its objects "
                               f"{sorted(demo.objects)} (nor 'r'/'g')")
    return frames
