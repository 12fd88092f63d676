"""Force-guided centring of a held part on the feature it is placed over, before it is released (touch-off).

A part held off the pads' centre is placed that far off however well the hand is positioned, and the pads
only centre it along their closing axis. Before a skill's reference opens the gripper on a part that sits over a
feature with clearance (the cap's bore over the peg), the cell can measure where the feature is instead: lift
the part ``lift`` m above where it stands, tare the wrist sensor (:mod:`skillseq.sim.wrist`), and along each of the hand's two
horizontal axes move the part slowly both ways until the sensor feels the contact (the lateral force against
the motion above ``threshold``); the feature's centre along that axis is the midpoint of the two contact
positions (a contact's detection lag, the same both ways, cancels). The part is moved to that centre and set
down until the feature carries it (the upward force past ``threshold``), and the rest of the reference (the
release and the retreat) is tracked shifted by the correction from the reference's release pose to there:

    c_a = (p_a⁺ + p_a⁻) / 2     for each axis a,     c = p₀ + Σ_a ((c_a − p₀) · a) a

with ``p_a^±`` the TCP positions where contact was felt and ``p₀`` the lifted start. An axis with no contact on
one side (nothing there within ``reach``) is left uncorrected. This is a scripted execution primitive of the cell
(what a robot programmer would add to a placing skill), not part of the learned skill's model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import quaternion
from skillseq.sim.cell import Cell
from skillseq.sim.controller import ImpedanceController
from skillseq.sim.wrist import WristSensor


@dataclass(frozen=True)
class Centring:
    """Touch-off centring before release (module docstring) for the references of ``skills``.

    ``lift`` (m) above the placing pose, ``reach`` (m) of each probing move from the centre, ``speed`` (m/s),
    ``threshold`` (N) of lateral force that counts as contact, ``sensor`` the wrist sensor's noise."""

    skills: tuple[str, ...] = ("attach",)
    lift: float = 0.003
    reach: float = 0.022
    speed: float = 0.02
    threshold: float = 3.0
    sensor: WristSensor = field(default_factory=WristSensor)

    def __post_init__(self):
        for name in ("lift", "reach", "speed", "threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise SimError(f"Centring.{name}: expected a positive number, got {value!r}")


def release_sample(widths: np.ndarray, opening: float = 0.005) -> int | None:
    """Index of the first sample where the gripper reference ``widths`` (T,) opens ``opening`` m beyond its
    start (the release), or None when it never does."""
    widths = np.asarray(widths, dtype=float)
    later = np.flatnonzero(widths > widths[0] + opening)
    return int(later[0]) if len(later) else None


class _Mover:
    """Straight-line moves of the TCP at constant speed under the impedance controller, optionally guarded."""

    def __init__(self, cell: Cell, controller: ImpedanceController, width: float, orientation: np.ndarray,
                 hook: Callable[[Cell], None] | None):
        self.cell, self.controller, self.width, self.orientation, self.hook = cell, controller, width, orientation, hook

    def step(self, position: np.ndarray) -> None:
        self.controller.apply(np.concatenate([position, self.orientation]), None, self.width)
        mujoco.mj_step(self.cell.model, self.cell.data)
        self.cell.safety.step()
        if self.hook is not None:
            self.hook(self.cell)

    def move(self, start: np.ndarray, end: np.ndarray, speed: float, stop: Callable[[], bool] | None = None,
             hold: float = 0.1) -> bool:
        """Move the desired position from ``start`` to ``end``, then hold ``hold`` s; True when ``stop`` fired
        (the desired position then stays where it was)."""
        dt = self.cell.model.opt.timestep
        steps = max(1, int(np.ceil(np.linalg.norm(end - start) / speed / dt)))
        for i in range(1, steps + 1):
            self.step(start + (end - start) * i / steps)
            if stop is not None and i % 5 == 0 and stop():
                return True
        for _ in range(int(round(hold / dt))):
            self.step(end)
        return False


def centre_on_contact(cell: Cell, controller: ImpedanceController, pose: np.ndarray, width: float,
                      options: Centring, rng: np.random.Generator,
                      hook: Callable[[Cell], None] | None = None) -> np.ndarray:
    """Touch-off centring around the desired placing pose ``pose`` (7,) with gripper reference ``width``; returns
    the correction δ (3,) (m) from ``pose`` to where the part was set down (and is held)."""
    mover = _Mover(cell, controller, width, quaternion.normalize(np.asarray(pose[3:7], dtype=float)), hook)
    placed = np.asarray(pose[:3], dtype=float)
    # from where the TCP is, not where it is told to be: a part pressed onto the feature lags the reference,
    # and probing while it still presses would feel friction instead of the feature's walls
    lifted = cell.tcp_pose()[:3] + np.array([0.0, 0.0, options.lift])
    mover.move(placed, lifted, options.speed, hold=0.3)
    tare = np.mean([options.sensor.read(cell, rng) for _ in range(20)], axis=0)
    centre = lifted.copy()
    axes = quaternion.to_matrix(cell.tcp_pose()[3:7])[:, :2].T        # the hand's x and y axes (world)
    for axis in axes:
        axis = axis - axis[2] * np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(axis) < 0.5:                                  # the hand is not pointing down
            continue
        axis /= np.linalg.norm(axis)
        contacts = []
        for sign in (1.0, -1.0):
            direction = sign * axis

            def felt() -> bool:
                force = options.sensor.read(cell, rng, tare)[:3]
                return -float(np.dot(force, direction)) > options.threshold

            if mover.move(centre, centre + options.reach * direction, options.speed, stop=felt):
                contacts.append(cell.tcp_pose()[:3].copy())
            here = cell.tcp_pose()[:3].copy()
            here[2] = centre[2]
            mover.move(here, centre, options.speed)
        if len(contacts) == 2:
            shift = float(np.dot((contacts[0] + contacts[1]) / 2 - centre, axis)) * axis
            mover.move(centre, centre + shift, options.speed)
            centre = centre + shift
    # set it down until the feature carries it (the upward force grows past the threshold), and release there
    def resting() -> bool:
        return float(options.sensor.read(cell, rng, tare)[2]) > options.threshold

    bottom = centre - np.array([0.0, 0.0, options.lift + options.reach])
    mover.move(centre, bottom, options.speed / 2, stop=resting, hold=0.0)
    down = cell.tcp_pose()[:3].copy()
    down[:2] = centre[:2]
    mover.move(down, down, options.speed, hold=0.2)
    return down - placed


def open_in_place(cell: Cell, controller: ImpedanceController, pose: np.ndarray, width: float,
                  hook: Callable[[Cell], None] | None = None, timeout: float = 1.5) -> float:
    """Hold the TCP at ``pose`` (7,) while the gripper opens to ``width`` (m), until the measured opening is within
    2 mm of it or ``timeout`` s have passed (the Franka hand's move is a blocking command: the arm waits for it);
    returns the seconds waited."""
    mover = _Mover(cell, controller, width, quaternion.normalize(np.asarray(pose[3:7], dtype=float)), hook)
    position = np.asarray(pose[:3], dtype=float)
    dt = cell.model.opt.timestep
    for i in range(int(round(timeout / dt))):
        mover.step(position)
        if cell.gripper_width() > width - 0.002:
            return (i + 1) * dt
    return timeout
