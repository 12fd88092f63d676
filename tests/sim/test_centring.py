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


def _opening_while_moving(release_skills: tuple[str, ...]):
    """The empty hand moves 6 cm along x in 1 s while its reference opens from 2 to 8 cm: returns the TCP's x
    travel (m) when the fingers first measure ≥ 7.5 cm open."""
    env = SimEnvironment(seed=1, release_skills=release_skills)
    start = env.cell.robot_state()
    env.track(np.repeat(np.concatenate([start[:7], [0.02]])[None], 40, axis=0))   # close the hand first
    start = env.cell.robot_state()
    reference = np.repeat(np.concatenate([start[:7], [0.02]])[None], 60, axis=0)
    reference[5:, 0] += np.linspace(0.0, 0.06, 55)
    reference[5:, 7] = np.linspace(0.02, 0.08, 55)
    travelled = []
    env.hook = lambda cell: travelled.append((cell.gripper_width(), cell.tcp_pose()[0] - start[0]))
    env.track(Reference(states=reference, velocities=np.zeros((60, 7)), dt=0.02, skill="drop", position=0))
    return next(x for width, x in travelled if width >= 0.075), env


def test_a_release_opens_the_hand_before_the_arm_moves_on():
    moving, _ = _opening_while_moving(())
    assert moving > 0.02                       # the fingers open while the arm travels
    held, env = _opening_while_moving(("drop",))
    assert abs(held) < 0.005                   # the arm waited at the release pose
    assert env.cell.gripper_width() > 0.075    # and the hand stayed open for the rest
