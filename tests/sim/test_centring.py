"""Touch-off centring: a cap held 8 mm off the pads' centre is still put on the peg's axis."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.errors import SimError
from skillseq.execution import Reference
from skillseq.geometry import quaternion
from skillseq.sim.centring import Centring, release_sample
from skillseq.sim.demonstrator import ScriptedDemonstrator, min_jerk_reference, script_attach
from skillseq.sim.environment import SimEnvironment
from skillseq.sim.predicates import cap_on_peg


def _attach_off_centre(centring: Centring | None, offset: float = 0.008):
    """The scripted attach of a top-grasped cap, its whole reference shifted ``offset`` m along the hand's x (the
    pads' long axis, which closing does not centre): as if the cap were held that far off."""
    demonstrator = ScriptedDemonstrator()
    rng = np.random.default_rng(7)
    assert demonstrator.prepare("attach", "top", rng)
    cell = demonstrator.cell
    reference = min_jerk_reference(cell.robot_state(), script_attach(cell, "top", rng))
    hand_x = quaternion.to_matrix(cell.tcp_pose()[3:7])[:, 0]
    shift = np.concatenate([[0.0, 0.0, 0.0], offset * hand_x[:2]])[3:]
    ramp = np.clip(np.arange(len(reference)) / 25.0, 0.0, 1.0)[:, None]   # shift in over the first 0.5 s
    reference[:, :2] += ramp * shift
    env = SimEnvironment.wrap(cell, demonstrator.controller, seed=2, centring=centring)
    env.track(Reference(states=reference, velocities=np.zeros((len(reference), 7)), dt=0.02, skill="attach",
                        position=0), settle=0.3)
    return env, shift


def _off_axis(cell) -> float:
    return float(np.linalg.norm(cell.object_pose("cap")[:2] - cell.object_pose("peg")[:2]))


def test_centring_puts_an_off_centre_cap_on_the_peg_axis():
    plain, shift = _attach_off_centre(None)
    assert _off_axis(plain.cell) > 0.006 and not cap_on_peg(plain.cell)     # the offset fails the predicate
    centred, _ = _attach_off_centre(Centring())
    assert cap_on_peg(centred.cell), cap_on_peg(centred.cell).reason
    assert _off_axis(centred.cell) < 0.003
    (correction,) = centred.corrections
    np.testing.assert_allclose(correction[:2], -shift, atol=0.003)             # it found the offset it undid
    assert not centred.cell.safety.since(0.0)


def test_release_sample_and_options():
    assert release_sample(np.array([0.048, 0.049, 0.05, 0.06, 0.08])) == 3
    assert release_sample(np.array([0.048, 0.047])) is None
    with pytest.raises(SimError, match="threshold"):
        Centring(threshold=0.0)
