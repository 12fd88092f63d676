"""The scripted demonstrator: the human teacher of the paper, played by via-point scripts.

For every skill instance a script reads the true object poses at the skill's start, places
via-points in the object frames (jittered by a few mm/cm), turns them into a 50 Hz reference of
minimum-jerk segments whose durations are scaled by a random speed factor in [0.8, 1.2] (and lengthened where
the fastest teacher would exceed the cell's TCP speed limits, so that no joint exceeds its own), and executes
it **through the same impedance controller** (:func:`skillseq.sim.controller.track`) that the planner
uses; the robot state and the object poses are recorded at 50 Hz. Learning sees only the recordings.

Preconditions of chained skills are reached physically by running the scripted prerequisite skills
unrecorded (e.g. ``attach`` starts after a scripted top ``grasp``); resting states a scene can start
in (the peg already in the station, a cap standing at the platform's edge) are sampled directly.

Recordings are :class:`Recording` (plain arrays); :func:`to_demonstration` converts one to
``skillseq.Demonstration`` at the boundary.

Why one file of just over 400 lines: the seven skill scripts (thirteen instances) share the via-point, jitter and
timing helpers above them, and read best next to each other.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput, SimError
from skillseq.geometry import frames, quaternion
from skillseq.sim import skills as sk
from skillseq.sim.cell import Cell
from skillseq.planning.timing import SpeedLimits
from skillseq.sim.controller import (GRIPPER_OPEN, REFERENCE_DT, REFERENCE_SPEED_LIMITS, ImpedanceController,
                                     StepHook, TrackLog, slerp, track)
from skillseq.sim.predicates import Verdict, skill_succeeded
from skillseq.sim.scene import CapState, InitialState, rotation_about, sample_initial_state

DEMONSTRATOR_VERSION = 5
"""Bumped whenever the scripts, the cell or the controller change what a seed records (caches of
demonstrations, e.g. :mod:`skillseq.experiment`'s, are keyed by it). 2: re_orient ends in the ready pose;
3: arm links collide, station and container moved clear of them, side grasp closes along −y; 4: segments
within :data:`~skillseq.sim.controller.REFERENCE_SPEED_LIMITS` (the scripts had turned the hand at up to
5 rad/s, driving wrist joints to 2.1× their speed limits), torque rate limited; 5: the peg is grasped closing
along −y, as the hand starts (a quarter turn less: joints 1/3 and 5/7 no longer pass their alignments)."""

CLOSED = 0.0          # reference width that closes the gripper (the servo force limit decides the grip)
SPEED_RANGE = (0.8, 1.2)  # ± 20 % speed variation of the teacher
SETTLE = 0.3          # s recorded at rest after the last via-point
MIN_JERK_PEAK = 15 / 8  # peak speed of a minimum-jerk segment / its mean speed


@dataclass
class Waypoint:
    """A via-point: TCP ``pose`` (7,) in the world, gripper reference ``width`` (m), nominal
    ``duration`` (s) to reach it from the previous one (divided by the speed factor), then ``hold`` s."""

    pose: np.ndarray
    width: float
    duration: float
    hold: float = 0.0


@dataclass
class Recording:
    """A recorded demonstration as plain arrays: ``robot`` (T, 8), ``objects`` {'cap', 'peg'} (T, 7),
    ``dt`` (s), and what produced it (skill, instance, seed, success verdict)."""

    robot: np.ndarray
    objects: dict[str, np.ndarray]
    dt: float
    skill: str
    instance: str
    seed: int | None = None
    success: bool = True
    reason: str = ""


def to_demonstration(recording: Recording):
    """The recording as ``skillseq.Demonstration`` (the one place to change if that API moves)."""
    from skillseq.demonstration import Demonstration

    return Demonstration(robot=recording.robot, objects=dict(recording.objects), dt=recording.dt,
                         label=recording.instance)


def min_jerk_reference(start: np.ndarray, waypoints: list[Waypoint], speed: float = 1.0,
                       dt: float = REFERENCE_DT, limits: SpeedLimits = REFERENCE_SPEED_LIMITS) -> np.ndarray:
    """Reference (T, 8) from the robot state ``start`` (8,) through ``waypoints``: each segment is a
    minimum-jerk profile ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (position and gripper linear in s, orientation by
    slerp), lasting ``duration / speed`` s, followed by ``hold / speed`` s at rest.

    A segment of distance ``d`` and rotation angle ``θ`` peaks at ``15/8 · d / duration`` (and ``θ``
    likewise); its duration is at least ``15/8 · max(d / limits.linear, θ / limits.angular) · 1.2 / speed``, so
    that the fastest teacher (speed 1.2, :data:`SPEED_RANGE`) just reaches ``limits`` and slower ones keep
    their ±20 % variation."""
    rows = [np.asarray(start, dtype=float)]
    current = rows[0]
    for wp in waypoints:
        target = np.concatenate([wp.pose, [wp.width]])
        if np.dot(target[3:7], current[3:7]) < 0:
            target[3:7] *= -1
        angle = 2.0 * np.arccos(min(1.0, abs(float(np.dot(target[3:7], current[3:7])))))
        distance = float(np.linalg.norm(target[:3] - current[:3]))
        shortest = MIN_JERK_PEAK * max(distance / limits.linear, angle / limits.angular) * SPEED_RANGE[1] / speed
        n = max(2, int(round(wp.duration / speed / dt)), int(np.ceil(shortest / dt)))
        tau = np.arange(1, n + 1) / n
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        segment = current + s[:, None] * (target - current)
        segment[:, 3:7] = slerp(current[3:7], target[3:7], s)
        rows.extend(segment)
        hold = int(round(wp.hold / speed / dt))
        rows.extend([target] * hold)
        current = target
    return np.array(rows)


def _shift(pose: np.ndarray, offset: np.ndarray) -> np.ndarray:
    out = np.array(pose, dtype=float)
    out[:3] += offset
    return out


def _jitter_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-max_angle, max_angle)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _in_hand(cell: Cell, name: str) -> np.ndarray:
    """Pose (7,) of the TCP in the frame of object ``name`` (how the object is held right now)."""
    return frames.to_local(cell.object_pose(name), cell.tcp_pose())


def _yaw(q: np.ndarray) -> float:
    """Heading (rad) of the x axis of orientation ``q`` (4,) in the world's xy plane."""
    x = quaternion.rotate(q, np.array([1.0, 0.0, 0.0]))
    return float(np.arctan2(x[1], x[0]))


# ------------------------------------------------------------------------------------------------
# skill scripts: (cell, instance, rng) -> waypoints, from the true state at the skill's start


def _approach_close_lift(cell: Cell, pre: np.ndarray, grasp: np.ndarray, lift: np.ndarray) -> list[Waypoint]:
    """Reach ``pre`` (about 0.2 m/s, at least 1 s), approach ``grasp`` open, close there, lift to ``lift``."""
    reach = max(1.0, np.linalg.norm(pre[:3] - cell.tcp_pose()[:3]) / 0.2)
    return [Waypoint(pre, GRIPPER_OPEN, reach, 0.1),
            Waypoint(grasp, GRIPPER_OPEN, 1.0, 0.15),
            Waypoint(grasp, CLOSED, 0.5, 0.3),
            Waypoint(lift, CLOSED, 1.0, 0.1)]


def script_grasp(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Approach along the grasp direction from 10 cm, close, lift 8–10 cm (all in the cap frame)."""
    geometry = sk.grasp_geometry(instance, cell.layout)
    cap = cell.object_pose("cap")
    tcp_local = geometry.tcp_in_object.copy()
    tcp_local[:3] += rng.uniform(-0.0015, 0.0015, 3)
    grasp = frames.compose(cap, tcp_local)
    approach = quaternion.rotate(cap[3:], geometry.approach_in_object)
    pre_local = tcp_local.copy()
    pre_local[:3] -= (0.10 + rng.uniform(-0.01, 0.02)) * geometry.approach_in_object
    pre_local[:3] += rng.uniform(-0.01, 0.01, 3) * (1 - np.abs(geometry.approach_in_object))
    pre_local[3:] = quaternion.multiply(pre_local[3:], _jitter_rotation(rng, np.deg2rad(6)))
    pre = frames.compose(cap, pre_local)
    lift = _shift(grasp, [0.0, 0.0, rng.uniform(0.08, 0.10)])
    if instance == "side":  # back off the edge a little while lifting
        lift[:3] -= 0.02 * approach
    return _approach_close_lift(cell, pre, grasp, lift)


def script_pick(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Top-down grasp of the standing peg and a 10–12 cm lift (in the peg frame)."""
    geometry = sk.peg_grasp(cell.layout)
    peg = cell.object_pose("peg")
    tcp_local = geometry.tcp_in_object.copy()
    tcp_local[:3] += rng.uniform(-0.0015, 0.0015, 3)
    tcp_local[3:] = quaternion.multiply(rotation_about("z", rng.uniform(-0.3, 0.3)), tcp_local[3:])
    grasp = frames.compose(peg, tcp_local)
    pre = _shift(grasp, np.concatenate([rng.uniform(-0.01, 0.01, 2), [0.10 + rng.uniform(0, 0.02)]]))
    lift = _shift(grasp, [0.0, 0.0, rng.uniform(0.10, 0.12)])
    return _approach_close_lift(cell, pre, grasp, lift)


def _place(cell: Cell, name: str, target: np.ndarray, rng: np.random.Generator, approach_height: float,
           retreat: np.ndarray, descend: float = 0.0) -> list[Waypoint]:
    """Carry the held object ``name`` so that it ends at world pose ``target`` (7,): above it by
    ``approach_height``, down (optionally via ``descend`` m above the target), open, then move the TCP by
    ``retreat`` (3,) and up. The TCP targets follow from how the object is held at the start."""
    held = _in_hand(cell, name)
    tcp_target = frames.compose(target, held)
    above = _shift(tcp_target, [0.0, 0.0, approach_height])
    start = cell.tcp_pose()
    carry = max(1.4, np.linalg.norm(above[:3] - start[:3]) / 0.2)
    waypoints = [Waypoint(above, CLOSED, carry, 0.15)]
    if descend > 0:
        waypoints.append(Waypoint(_shift(tcp_target, [0, 0, descend]), CLOSED, 0.8, 0.1))
    waypoints += [Waypoint(tcp_target, CLOSED, 0.9, 0.2),
                  Waypoint(tcp_target, GRIPPER_OPEN, 0.4, 0.3)]
    back = _shift(tcp_target, retreat)
    waypoints.append(Waypoint(back, GRIPPER_OPEN, 0.7, 0.0))
    waypoints.append(Waypoint(_shift(back, [0.0, 0.0, 0.08 + rng.uniform(0, 0.03)]), GRIPPER_OPEN, 0.7, 0.0))
    return waypoints


def script_re_orient(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Carry the flat-grasped cap to the edge (right for flat_left, left for flat_right), standing it
    up on the way (±90° about the closing axis), set it down 30 mm from the edge, release, back out, and
    turn the hand to pointing down above the cap (the ready pose grasps start from)."""
    edge = sk.reorient_edge(instance)
    position = sk.edge_place_position(edge, cell.layout) + [rng.uniform(-0.015, 0.015), rng.uniform(-0.003, 0.003),
                                                           0.002]
    target = np.concatenate([position, rotation_about("z", rng.uniform(-0.07, 0.07))])
    held = _in_hand(cell, "cap")
    approach = quaternion.rotate(frames.compose(target, held)[3:], np.array([0.0, 0.0, 1.0]))
    waypoints = _place(cell, "cap", target, rng, approach_height=0.06, retreat=-0.08 * approach)
    # The teacher ends in the ready pose the grasp demonstrations start from (hand pointing down, above the
    # work area): the next skill of a1' is a top grasp, and eq. (4) joins re_orient's final condition to
    # grasp's preconditions. Ending with the hand horizontal beside the cap matched a *flat* grasp's start
    # seen from the cap (a horizontal hand beside a standing cap looks, in the cap frame, like a downward
    # hand above a flat one), so the planner chose a flat grasp of the standing cap.
    ready = random_start_pose(rng, "grasp")
    ready[:2] = waypoints[-1].pose[:2] + rng.uniform(-0.02, 0.02, 2)
    waypoints.append(Waypoint(ready, GRIPPER_OPEN, 1.0, 0.1))
    return waypoints


def script_translate(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Carry the top-grasped cap to the left edge, turning it to a 90° yaw (so that its side faces
    the edge for the side grasp), set it down, release, lift."""
    position = sk.edge_place_position("left", cell.layout) + [rng.uniform(-0.015, 0.015), rng.uniform(-0.003, 0.003),
                                                             0.002]
    # yaw 90° modulo the octagon's 90° symmetry is not used: the cap frame must end at +90°
    target = np.concatenate([position, rotation_about("z", np.pi / 2 + rng.uniform(-0.06, 0.06))])
    return _place(cell, "cap", target, rng, approach_height=0.06, retreat=np.zeros(3))


def script_attach(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Put the top-grasped cap over the peg standing in the station: above, down to 15 mm, seat,
    release, lift. The cap keeps its yaw."""
    peg = cell.object_pose("peg")
    layout = cell.layout
    seated = peg[2] + layout.peg_height / 2 + layout.cap_top - layout.cap_height / 2
    cap = cell.object_pose("cap")
    target = np.concatenate([[peg[0], peg[1], seated + 0.002], rotation_about("z", _yaw(cap[3:]))])
    return _place(cell, "cap", target, rng, approach_height=0.08, retreat=np.zeros(3), descend=0.015)


def script_insert(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Put the held peg into the station's hole: above by 10 cm, to the hole's mouth, down to 3 mm
    above the bottom, release, lift."""
    layout = cell.layout
    sx, sy = layout.station_center
    peg = cell.object_pose("peg")
    z = layout.hole_bottom + layout.peg_height / 2 + 0.003
    target = np.concatenate([[sx, sy, z], rotation_about("z", _yaw(peg[3:]))])
    return _place(cell, "peg", target, rng, approach_height=0.10, retreat=np.zeros(3), descend=0.03)


def script_drop(cell: Cell, instance: str, rng: np.random.Generator) -> list[Waypoint]:
    """Carry the side- or flat-grasped cap over the container (keeping the hand's orientation: the cap
    falls in facing inwards or outwards), open, wait for it to fall, back off up."""
    layout = cell.layout
    cx, cy = layout.container_center
    cap = cell.object_pose("cap")
    position = np.array([cx, cy, layout.container_height + 0.08]) + np.concatenate(
        [rng.uniform(-0.03, 0.03, 2), [rng.uniform(0.0, 0.03)]])
    tcp_target = frames.compose(np.concatenate([position, cap[3:]]), _in_hand(cell, "cap"))
    start = cell.tcp_pose()
    carry = max(1.5, np.linalg.norm(tcp_target[:3] - start[:3]) / 0.2)
    up = _shift(tcp_target, [0.0, 0.0, 0.08])
    return [Waypoint(tcp_target, CLOSED, carry, 0.2),
            Waypoint(tcp_target, GRIPPER_OPEN, 0.4, 0.8),
            Waypoint(up, GRIPPER_OPEN, 0.7, 0.0)]


SCRIPTS: dict[str, Callable[[Cell, str, np.random.Generator], list[Waypoint]]] = {
    "grasp": script_grasp, "pick": script_pick, "re_orient": script_re_orient, "translate": script_translate,
    "attach": script_attach, "insert": script_insert, "drop": script_drop,
}

#: Prerequisite scripted skills reaching each instance's precondition (run unrecorded).
PREREQUISITES: dict[tuple[str, str], tuple[tuple[str, str], ...]] = {
    ("re_orient", "flat_left"): (("grasp", "flat_left"),),
    ("re_orient", "flat_right"): (("grasp", "flat_right"),),
    ("translate", "standing"): (("grasp", "top"),),
    ("attach", "top"): (("grasp", "top"),),
    ("drop", "side"): (("grasp", "side"),),
    ("drop", "flat_left"): (("grasp", "flat_left"),),
    ("drop", "flat_right"): (("grasp", "flat_right"),),
    ("insert", "peg"): (("pick", "peg"),),
}


def precondition_initial_state(skill: str, instance: str, rng: np.random.Generator, cell: Cell) -> InitialState:
    """A sampled episode start from which ``skill``/``instance`` (after its prerequisites) applies."""
    layout = cell.layout
    first = PREREQUISITES.get((skill, instance), ((skill, instance),))[0]
    cap_state = sk.cap_state_of_instance(first[1]) if first[0] == "grasp" else CapState.STANDING
    initial = sample_initial_state(rng, layout, cap_state=cap_state,
                                   defective=(skill in ("drop", "translate") or instance == "side"))
    if first == ("grasp", "side"):  # a cap standing at the left edge, side facing it (as translate leaves it)
        position = sk.edge_place_position("left", layout) + [rng.uniform(-0.015, 0.015), rng.uniform(-0.004, 0.004),
                                                            0.0]
        initial.cap_pose = np.concatenate([position, rotation_about("z", np.pi / 2 + rng.uniform(-0.06, 0.06))])
    if skill == "attach":  # Task-1 has put the peg into the station before
        sx, sy = layout.station_center
        initial.peg_pose = np.array([sx, sy, layout.hole_bottom + layout.peg_height / 2, 1.0, 0.0, 0.0, 0.0])
    return initial


def random_start_pose(rng: np.random.Generator, skill: str) -> np.ndarray:
    """A random TCP start (7,) for a free-start skill: above the work area, pointing down, yawed."""
    centre = np.array([0.33, -0.18, 0.28]) if skill == "pick" else np.array([0.46, 0.0, 0.28])
    position = centre + rng.uniform([-0.06, -0.08, -0.04], [0.06, 0.08, 0.05])
    down = sk.hand_orientation(-sk.EZ, -sk.EY)  # the home orientation of the hand
    return np.concatenate([position, quaternion.multiply(rotation_about("z", rng.uniform(-0.4, 0.4)), down)])


@dataclass
class SkillRun:
    """One scripted execution: the log of the tracked reference, and the predicate's verdict."""

    log: TrackLog
    verdict: Verdict
    start_objects: dict[str, np.ndarray] = field(default_factory=dict)


class ScriptedDemonstrator:
    """Runs the scripts on a :class:`Cell` through an :class:`ImpedanceController`."""

    def __init__(self, cell: Cell | None = None, controller: ImpedanceController | None = None,
                 hook: StepHook | None = None):
        self.cell = cell or Cell()
        self.controller = controller or ImpedanceController(self.cell)
        self.hook = hook

    def move_to(self, pose: np.ndarray, width: float = GRIPPER_OPEN, duration: float = 1.5) -> TrackLog:
        """Move the TCP to ``pose`` (7,) through the controller (a minimum-jerk reference)."""
        reference = min_jerk_reference(self.cell.robot_state(), [Waypoint(pose, width, duration, 0.3)])
        return track(self.cell, self.controller, reference, hook=self.hook)

    def run_skill(self, skill: str, instance: str, rng: np.random.Generator,
                  speed: float | None = None) -> SkillRun:
        """Execute the script of ``skill``/``instance`` from the cell's current state."""
        if instance not in sk.SKILLS[skill]:
            raise SimError(f"{skill} has instances {sk.SKILLS[skill]}, not {instance!r}")
        start_objects = {name: self.cell.object_pose(name) for name in ("cap", "peg")}
        started_at = self.cell.time
        waypoints = SCRIPTS[skill](self.cell, instance, rng)
        speed = rng.uniform(*SPEED_RANGE) if speed is None else speed
        reference = min_jerk_reference(self.cell.robot_state(), waypoints, speed)
        log = track(self.cell, self.controller, reference, hook=self.hook, settle=SETTLE)
        return SkillRun(log, skill_succeeded(self.cell, skill, instance, start_objects, started_at),
                        start_objects)

    def prepare(self, skill: str, instance: str, rng: np.random.Generator) -> Verdict:
        """Reset the cell into a random precondition state of ``skill``/``instance``: sample the scene,
        move to a random start pose (free-start skills) and run the prerequisite skills. Returns the
        verdict of the last prerequisite (or success when there is none)."""
        self.cell.reset(precondition_initial_state(skill, instance, rng, self.cell))
        chain = PREREQUISITES.get((skill, instance), ())
        first = chain[0][0] if chain else skill
        self.move_to(random_start_pose(rng, first))
        verdict = Verdict(True, "no prerequisite")
        for pre_skill, pre_instance in chain:
            verdict = self.run_skill(pre_skill, pre_instance, rng).verdict
            if not verdict:
                return Verdict(False, f"prerequisite {pre_skill}/{pre_instance} failed: {verdict.reason}")
        return verdict

    def demonstrate(self, skill: str, instance: str, seed: int) -> Recording:
        """One demonstration of ``skill``/``instance`` from seed ``seed`` (reproducible): a random
        precondition, then the recorded scripted execution."""
        rng = np.random.default_rng(seed)
        ready = self.prepare(skill, instance, rng)
        if not ready:
            return Recording(np.zeros((0, 8)), {}, REFERENCE_DT, skill, instance, seed, False, ready.reason)
        run = self.run_skill(skill, instance, rng)
        return Recording(run.log.robot, run.log.objects, run.log.dt, skill, instance, seed,
                         bool(run.verdict), run.verdict.reason)


def demonstration_seeds(seed: int, count: int) -> list[int]:
    """Per-demonstration seeds derived from one seed (stable across runs and counts)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(count)]


def generate_demonstrations(skill: str, count: int, seed: int, out_dir: str | Path | None = None,
                            progress: bool = True, instances: tuple[str, ...] | None = None,
                            max_attempts_factor: int = 3) -> list:
    """``count`` successful demonstrations of ``skill``, cycling over its instances (paper Table I).

    Each demonstration comes from its own seed (derived from ``seed``); a demonstration whose
    scripted execution fails its success predicate is discarded and another seed drawn, up to
    ``max_attempts_factor · count`` attempts. With ``out_dir`` they are written by
    ``skillseq.save_demonstrations`` to ``out_dir/<skill>.demos`` (``skillseq.load_demonstrations(out_dir)``
    reads them back). Returns ``skillseq.Demonstration`` objects. Shows a tqdm
    progress bar when ``progress``.
    """
    from tqdm import tqdm

    if skill not in sk.SKILLS:
        raise SimError(f"skill must be one of {sorted(sk.SKILLS)}, got {skill!r}")
    seed = validation.seed(seed)
    count = validation.integer(count, "count", 1)
    if out_dir is not None and Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise InvalidInput(f"out_dir: {out_dir} exists and is not a directory")
    instances = instances or sk.SKILLS[skill]
    demonstrator = ScriptedDemonstrator()
    seeds = demonstration_seeds(seed, count * max_attempts_factor)
    demos = []
    bar = tqdm(total=count, desc=f"demos {skill}", disable=not progress, unit="demo")
    attempt = 0
    while len(demos) < count and attempt < len(seeds):
        instance = instances[len(demos) % len(instances)]
        recording = demonstrator.demonstrate(skill, instance, seeds[attempt])
        attempt += 1
        if recording.success:
            demos.append(to_demonstration(recording))
            bar.update(1)
    bar.close()
    if len(demos) < count:
        raise SimError(f"only {len(demos)} of {count} {skill} demonstrations succeeded in {attempt} attempts")
    if out_dir is not None:
        from skillseq.demonstration import FILE_SUFFIX, save_demonstrations

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        save_demonstrations(out / f"{skill}{FILE_SUFFIX}", demos)
    return demos
