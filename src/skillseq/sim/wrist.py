"""A wrist force/torque sensor between the Panda's flange and its hand, read from the simulator's contacts.

A real wrist sensor measures the wrench the hand (with the fingers and whatever they hold) exerts on the flange.
Here it is the sum of the contact wrenches acting on the hand and finger bodies from everything outside them:

    F = Σ_c f_c,      τ = Σ_c (p_c − p_tcp) × f_c + m_c n_c        (world frame, about the TCP)

with ``f_c`` the force of contact ``c`` on the hand side, ``p_c`` its position, and ``m_c`` the torsional
friction moment about its normal ``n_c`` (``condim`` 4 pads). A held object's weight and its own contacts reach
the sensor through the finger contacts, as through a real sensor; the pads' squeeze cancels in the sum. Not
modelled: the weight and inertia of the hand itself (a constant a real sensor's tare removes) and the sensor's
bandwidth. :class:`WristSensor` adds independent Gaussian noise per reading (RMS per axis, default 0.5 N and
0.02 N·m, the order of a 6-axis strain-gauge sensor's resolution under vibration) and subtracts a tare.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from skillseq.errors import SimError
from skillseq.sim.cell import Cell

HAND_BODIES = ("hand", "left_finger", "right_finger")
"""The bodies beyond the sensor (the hand and its two fingers)."""


def contact_wrench(cell: Cell) -> np.ndarray:
    """Noise-free wrench (6,) = [F (N), τ (N·m) about the TCP] on the hand and fingers from every contact with a
    body outside them, in the world frame (module docstring)."""
    m, d = cell.model, cell.data
    hand = np.isin(m.geom_bodyid, [m.body(name).id for name in HAND_BODIES])
    tcp = d.site_xpos[cell.tcp_site]
    wrench = np.zeros(6)
    local = np.zeros(6)
    for i in range(d.ncon):
        contact = d.contact[i]
        first, second = hand[contact.geom1], hand[contact.geom2]
        if first == second:               # internal to the hand, or not touching it at all
            continue
        mujoco.mj_contactForce(m, d, i, local)
        frame = contact.frame.reshape(3, 3)            # rows: normal (from geom1 to geom2), two tangents
        force = frame.T @ local[:3]                    # on geom2, world frame
        moment = frame[0] * local[3]                   # torsional friction about the normal, on geom2
        if first:                                      # the hand is geom1: it feels the opposite
            force, moment = -force, -moment
        wrench[:3] += force
        wrench[3:] += np.cross(contact.pos - tcp, force) + moment
    return wrench


@dataclass(frozen=True)
class WristSensor:
    """Noise of the wrist sensor: RMS per axis of force (N) and torque (N·m) readings, independent per reading."""

    force_noise: float = 0.5
    torque_noise: float = 0.02

    def __post_init__(self):
        for name in ("force_noise", "torque_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise SimError(f"WristSensor.{name}: expected a non-negative number, got {value!r}")

    def read(self, cell: Cell, rng: np.random.Generator, tare: np.ndarray | None = None) -> np.ndarray:
        """One reading (6,): :func:`contact_wrench` plus noise, minus ``tare`` (6,) when given."""
        noise = np.concatenate([rng.normal(0.0, self.force_noise, 3), rng.normal(0.0, self.torque_noise, 3)])
        reading = contact_wrench(cell) + noise
        return reading if tare is None else reading - tare
