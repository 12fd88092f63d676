"""The simulated cell as a :class:`skillseq.execution.Environment` for the execution loop (paper Alg. 2).

``observe() -> skillseq.State`` returns the exact robot state (proprioception) and noisy object
poses (:mod:`skillseq.sim.perception`); ``track(reference) -> skillseq.execution.TrackResult`` makes
the impedance controller follow a :class:`skillseq.execution.Reference` (or a bare ``(T, 8)`` array of
robot states) sampled every 0.02 s (gripper column = desired finger opening in m) on the physics, and
reports the measured robot states at the reference instants; the simulator's details (true object
poses, tracking errors, finger contacts) are in ``TrackResult.info``. Nothing else moves the robot or
the objects.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from collections.abc import Sequence

import numpy as np

from skillseq import plausibility
from skillseq.errors import SimError
from skillseq.execution import Reference, TrackResult
from skillseq.sim.cell import Cell
from skillseq.sim.centring import Centring, centre_on_contact, open_in_place, release_sample
from skillseq.planning.timing import SpeedLimits, segment_durations
from skillseq.sim.controller import (GRIPPER_OPEN, REFERENCE_DT, REFERENCE_SPEED_LIMITS, ImpedanceController,
                                     ImpedanceGains, StepHook, track)
from skillseq.sim.demonstrator import Waypoint, min_jerk_reference
from skillseq.sim.perception import Inspection, Perception, PerceptionNoise, fuse_poses
from skillseq.sim.predicates import Verdict, task_succeeded
from skillseq.sim.scene import DEFAULT_LAYOUT, CapState, CellLayout, CellObject, InitialState, sample_initial_state
from skillseq.state import State

#: Largest distance (m) between the current TCP and a reference's first pose that track() accepts.
MAX_START_JUMP = 0.05
#: Gripper references less than this many metres outside 0 … 0.08 m (rounding, an LQT overshoot) are clamped silently.
CLAMP_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Fusion:
    """Camera frames fused into one observation while the robot stands still.

    ``observe()`` with the robot at rest (after a finished reference, or before any) takes ``frames`` readings
    ``period`` s apart, the controller holding the last commanded pose meanwhile (the cell's time advances
    ``(frames − 1) · period``), and returns their mean (:func:`~skillseq.sim.perception.fuse_poses`): the
    independent per-frame error shrinks by √frames, an error shared by the frames does not. In the middle of a
    reference (closed-loop re-observation, ``track(until=...)``) it takes one frame, since the robot is moving.
    ``frames=1`` is a single reading (the default).
    """

    frames: int = 1
    period: float = 0.05

    def __post_init__(self):
        if isinstance(self.frames, bool) or not isinstance(self.frames, (int, np.integer)) or self.frames < 1:
            raise SimError(f"Fusion.frames: expected an integer ≥ 1, got {self.frames!r}")
        if not (isinstance(self.period, (int, float)) and np.isfinite(self.period) and self.period > 0):
            raise SimError(f"Fusion.period: expected a positive number of seconds, got {self.period!r}")



TRIAL_FUSION = Fusion(frames=20, period=0.05)
"""The camera fusion of the main job's trials and single-skill runs: 20 frames at 20 Hz (0.95 s at rest per
observation), which divides the per-observation error by √20 (docs/experiment.md, the table of measures)."""

TRIAL_CENTRING = Centring(skills=("attach",))
"""The main job's touch-off centring: before attach releases the cap over the peg."""

TRIAL_RELEASE = ("re_orient", "translate", "attach", "insert", "drop")
"""The main job's skills whose release opens the hand in place before the arm moves on (``release_skills``): a
learned re_orient opened the fingers while backing out and dragged the cap off the platform's edge."""

def _checked_limits(limits: SpeedLimits | None) -> SpeedLimits | None:
    if limits is not None and not isinstance(limits, SpeedLimits):
        raise SimError(f"speed_limits: expected a skillseq.planning.timing.SpeedLimits or None, got "
                       f"{type(limits).__name__}")
    return limits


class SimEnvironment:
    """The cell behind the ``observe``/``track`` protocol.

    Args:
        seed: seeds the initial state (when ``initial`` is None) and the perception noise.
        cap_state, defective: fix the sampled cap's state / defect flag (random when None).
        initial: an explicit :class:`InitialState` instead of a sampled one.
        noise: the perception model (:class:`~skillseq.sim.perception.PerceptionNoise`; default: persistent
            3 mm, 1° per placement plus 1 cm, 3° per observation; ``PerceptionNoise.none()`` for ground truth).
        gains: impedance gains of the controller.
        hook: called with the cell after every physics step (e.g. ``VideoRecorder.callback``).
        objects: the user's objects and frames (:class:`~skillseq.sim.scene.CellObject`), observed with the
            cap and the peg under their names (docs/simulation.md, "Your own objects").
        fusion: how many camera frames one observation fuses (:class:`Fusion`; default one).
        centring: touch-off centring of a held part before the references of its skills release it
            (:class:`~skillseq.sim.centring.Centring`; default none).
        release_skills: skills whose references, once they open the gripper (the release), hold the arm until
            the fingers have opened (:func:`~skillseq.sim.centring.open_in_place`, as the Franka hand's blocking
            move), and keep the hand open for the rest; default none (the arm moves while the fingers open).
    """

    def __init__(self, seed: int = 0, cap_state: CapState | str | None = None, defective: bool | None = None,
                 initial: InitialState | None = None, layout: CellLayout = DEFAULT_LAYOUT,
                 noise: PerceptionNoise = PerceptionNoise(), gains: ImpedanceGains | None = None,
                 hook: StepHook | None = None,
                 objects: Sequence[CellObject] = (), fusion: Fusion = Fusion(), centring: Centring | None = None,
                 release_skills: tuple[str, ...] = (), speed_limits: SpeedLimits | None = REFERENCE_SPEED_LIMITS):
        self.cell = Cell(layout, tuple(objects))
        self.speed_limits = _checked_limits(speed_limits)
        self.controller = ImpedanceController(self.cell, gains)
        self.hook = hook
        self.fusion = fusion
        self.centring = centring
        self.release_skills = tuple(release_skills)
        self.corrections: list[np.ndarray] = []    # the centring's correction (3,) of every centred release
        self.wrist_rng = np.random.default_rng([seed, 1])   # the wrist sensor's noise
        self._held: np.ndarray | None = None      # last commanded robot state (8,) while at rest, None while moving
        self._moving = False
        rng = np.random.default_rng(seed)
        self.perception = Perception(self.cell, rng, noise)
        self.cell.reset(initial if initial is not None else
                        sample_initial_state(rng, layout, cap_state=cap_state, defective=defective))

    @classmethod
    def wrap(cls, cell: Cell, controller: ImpedanceController | None = None, seed: int = 0,
             noise: PerceptionNoise = PerceptionNoise(), hook: StepHook | None = None, fusion: Fusion = Fusion(),
             centring: Centring | None = None, release_skills: tuple[str, ...] = (),
             speed_limits: SpeedLimits | None = REFERENCE_SPEED_LIMITS) -> SimEnvironment:
        """An environment around an existing, already reset ``cell`` (e.g. one a scripted
        demonstrator has brought into a skill's precondition), without resetting it."""
        env = cls.__new__(cls)
        env.cell = cell
        env.speed_limits = _checked_limits(speed_limits)
        env.controller = controller or ImpedanceController(cell)
        env.hook = hook
        env.fusion, env.centring, env.corrections = fusion, centring, []
        env.release_skills = tuple(release_skills)
        env.wrist_rng = np.random.default_rng([seed, 1])
        env._held, env._moving = None, False
        env.perception = Perception(cell, np.random.default_rng(seed), noise)
        return env

    @classmethod
    def from_state(cls, state: State, objects: Sequence[CellObject] = (), seed: int = 0,
                   noise: PerceptionNoise = PerceptionNoise(), hook: StepHook | None = None,
                   move_duration: float = 2.0, fusion: Fusion = Fusion(), centring: Centring | None = None,
                   release_skills: tuple[str, ...] = (),
                   speed_limits: SpeedLimits | None = REFERENCE_SPEED_LIMITS) -> SimEnvironment:
        """The cell set up in ``state``: the cap and the peg where ``state.objects`` puts them (where ``seed``
        draws them otherwise), every other object of the state added as a bare frame unless ``objects``
        describes it (the objects' poses are taken from the state), and the robot brought to ``state.robot``
        by the controller (a minimum-jerk move of ``move_duration`` s from the home posture; the gripper
        opening is the state's). ``fusion``, ``centring``, ``release_skills`` and ``speed_limits`` as in
        :class:`SimEnvironment`.

        Raises:
            SimError: an object of ``objects`` absent from the state, or a robot state the controller cannot
                reach within 5 mm.
        """
        described = {item.name: item for item in objects}
        missing = sorted(set(described) - set(state.objects))
        if missing:
            raise SimError(f"objects {missing} are described but not in the state's objects "
                           f"{sorted(state.objects)}; the state gives their poses")
        placed = []
        for name, pose in state.objects.items():
            if name in ("cap", "peg"):
                continue
            item = described.get(name, CellObject(name, tuple(pose), shape="frame"))
            placed.append(dataclasses.replace(item, pose=tuple(pose)))
        rng = np.random.default_rng(seed)
        initial = sample_initial_state(rng, DEFAULT_LAYOUT)
        if "cap" in state.objects:
            initial.cap_pose = np.array(state.objects["cap"], dtype=float)
        if "peg" in state.objects:
            initial.peg_pose = np.array(state.objects["peg"], dtype=float)
        initial.gripper_width = float(np.clip(state.robot[7], 0.0, GRIPPER_OPEN))
        env = cls(seed=seed, initial=initial, noise=noise, hook=hook, objects=placed, fusion=fusion, centring=centring,
                  release_skills=release_skills, speed_limits=speed_limits)
        env.move_to(state.robot, move_duration)
        return env

    def move_to(self, robot: np.ndarray, duration: float = 2.0, tolerance: float = 0.005) -> TrackResult:
        """Bring the TCP to the robot state ``robot`` (8,) with a minimum-jerk reference of ``duration`` s and
        hold it 0.5 s; raises :class:`SimError` when it ends more than ``tolerance`` m away."""
        robot = np.asarray(robot, dtype=float)
        start = self.cell.robot_state()
        reference = min_jerk_reference(start, [Waypoint(robot[:7], float(robot[7]), duration, 0.5)])
        result = self.track(reference)
        miss = float(np.linalg.norm(self.cell.tcp_pose()[:3] - robot[:3]))
        if miss > tolerance:
            raise SimError(f"the robot cannot reach {np.round(robot[:3], 3).tolist()} m: it stopped {miss * 1e3:.0f} mm "
                           "away (outside the Panda's workspace or joint limits?)")
        return result

    def observe(self) -> State:
        """Current ``skillseq.State``: exact robot state (8,), noisy poses (7,) of the cap, the peg and every
        user object (the mean of :attr:`fusion` ``.frames`` readings when the robot is at rest)."""
        frames = 1 if self._moving else self.fusion.frames
        readings = [self.perception.object_poses()]
        held = self._held
        current = self.cell.robot_state()
        if held is None or np.linalg.norm(held[:3] - current[:3]) > 0.01:   # moved by something else since
            held = current
        for _ in range(frames - 1):
            track(self.cell, self.controller, held[None], hook=self.hook, settle=self.fusion.period)
            readings.append(self.perception.object_poses())
        objects = readings[0] if frames == 1 else {
            name: fuse_poses(np.stack([reading[name] for reading in readings])) for name in readings[0]}
        return State(robot=self.cell.robot_state(), objects=objects)

    def inspect(self) -> Inspection:
        """The cap's state (classified from an observed cap pose) and defect flag, as the inspection reports them."""
        return self.perception.inspect_cap()

    def track(self, reference: Reference | np.ndarray, dt: float = REFERENCE_DT, settle: float = 0.0,
              until: int | None = None) -> TrackResult:
        """Follow ``reference`` with the impedance controller until its end (then hold it ``settle`` s), or
        only its first ``until`` intervals (closed-loop execution; no settling).

        Args:
            reference: a :class:`skillseq.execution.Reference` (its ``states`` (T, 8) and ``dt`` are used) or a
                bare array (T, 8) of robot states sampled every ``dt`` s.
            dt: sampling period of a bare array (ignored for a ``Reference``).
            settle: seconds to hold the last sample after the reference (not recorded in ``states``).
            until: return after the interval to sample ``until`` (1 ≤ until < T) with ``until`` states, the
                robot on its way to that sample (:func:`skillseq.sim.controller.track`).
        Returns:
            ``TrackResult`` with ``states`` (T, 8) the measured robot states at the reference instants (the
            first is the state before moving) and ``info``: ``objects`` {name: (T, 7)} true poses of every
            object at those instants, ``errors`` (T,) TCP position errors ‖p_ref − p‖ in m, ``max_error`` (m),
            ``contacts`` {name: (T, 2)} bool finger contacts (left, right) of every object with a body,
            ``final_robot`` (8,) the state after settling, ``dt``, ``durations`` (T−1,) the seconds each segment
            took (``dt`` unless :attr:`speed_limits` time-scaled it).
        Warns:
            SkillseqWarning: the gripper column leaves 0 … 0.08 m (the cell clamps it).
        Raises:
            SimError: for a malformed reference or one that starts more than :data:`MAX_START_JUMP` from the
                current TCP (a planner bug, not something to lunge at).
        """
        if isinstance(reference, Reference):
            states, dt = np.asarray(reference.states, dtype=float), float(reference.dt)
        else:
            states = np.asarray(reference, dtype=float)
        if states.ndim != 2 or states.shape[1] != 8 or len(states) < 1:
            raise SimError(f"reference must have shape (T, 8), got {states.shape}")
        if not np.all(np.isfinite(states)):
            raise SimError("reference holds non-finite values")
        widths = states[:, 7]
        if widths.max() > GRIPPER_OPEN + CLAMP_TOLERANCE or widths.min() < -CLAMP_TOLERANCE:
            plausibility.warn(f"reference gripper column spans {widths.min():.4g} … {widths.max():.4g} m; the Panda "
                              f"hand opens 0 … {GRIPPER_OPEN} m, so the cell clamps it", stacklevel=1)
        jump = float(np.linalg.norm(states[0, :3] - self.cell.tcp_pose()[:3]))
        if jump > MAX_START_JUMP:
            raise SimError(f"reference starts {jump * 100:.1f} cm from the TCP (limit {MAX_START_JUMP * 100:.0f} cm)")
        if until is not None and (isinstance(until, bool) or not isinstance(until, (int, np.integer))
                                  or not 1 <= until <= len(states)):
            raise SimError(f"until: expected an integer in 1..{len(states)}, got {until!r}")
        step = self.cell.model.opt.timestep       # whole physics steps, rounded up: never faster than the limits
        durations = np.maximum(1, np.ceil(segment_durations(states, dt, self.speed_limits) / step - 1e-9)) * step
        skill = reference.skill if isinstance(reference, Reference) and until is None else None
        centre = self.centring is not None and skill in self.centring.skills
        release = release_sample(states[:, 7]) if centre or skill in self.release_skills else None
        if release is None or release < 2:
            log = track(self.cell, self.controller, states, dt, hook=self.hook, settle=settle, until=until,
                        durations=durations)
            logs = [log]
        else:   # track to the release; centre the part there and/or open in place; track the rest
            before = track(self.cell, self.controller, states, dt, hook=self.hook, until=release - 1,
                           durations=durations)
            rest = states[release - 1:].copy()
            if centre:
                correction = centre_on_contact(self.cell, self.controller, rest[0, :7], float(rest[0, 7]),
                                               self.centring, self.wrist_rng, self.hook)
                self.corrections.append(correction)
                rest[:, :3] += correction
            if skill in self.release_skills:
                opened = float(np.clip(rest[:, 7].max(), 0.0, GRIPPER_OPEN))
                open_in_place(self.cell, self.controller, rest[0, :7], opened, self.hook)
                rest[:, 7] = opened           # released: the rest of the reference keeps the hand open
            after = track(self.cell, self.controller, rest, dt, hook=self.hook, settle=settle,
                          durations=durations[release - 1:])
            logs = [before, after]
        self._moving = until is not None and until < len(states)
        self._held = None if self._moving else logs[-1].reference[-1].copy()
        robot = np.concatenate([log.robot for log in logs])
        errors = np.concatenate([log.errors for log in logs])
        info = {"objects": {name: np.concatenate([log.objects[name] for log in logs]) for name in logs[0].objects},
                "errors": errors, "max_error": float(errors.max()),
                "contacts": {name: np.concatenate([log.contacts[name] for log in logs]) for name in logs[0].contacts},
                "final_robot": logs[-1].final_robot, "dt": dt,
                "durations": durations if until is None else durations[:until]}
        return TrackResult(states=robot, info=info)

    def success(self, task: str) -> Verdict:
        """Task-1 ('task1') or Task-2 ('task2') success on the physical state."""
        return task_succeeded(self.cell, task)
