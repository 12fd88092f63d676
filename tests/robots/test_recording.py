"""record_demonstration on a scripted robot whose TCP moves along a known path of its own clock."""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
import pytest

from skillseq.errors import InvalidInput, RobotError
from skillseq.robots.recording import Recordable, record_demonstration
from skillseq.state import State

SPEED = 0.1        # m/s along x


class Arm:
    """The TCP slides along x at SPEED m/s of the robot clock, which runs ``rate`` times wall time."""

    def __init__(self, rate: float = 1.0, observe_seconds: float = 0.0, objects=("cap",), change_objects_at=None):
        self.rate = rate
        self.observe_seconds = observe_seconds
        self.objects = objects
        self.change_objects_at = change_objects_at
        self.start = time.perf_counter()
        self.modes: list[str] = []
        self.exited = 0
        self.n_observed = 0

    def clock(self) -> float:
        return (time.perf_counter() - self.start) * self.rate

    def observe(self) -> State:
        t = self.clock()
        time.sleep(self.observe_seconds)
        self.n_observed += 1
        names = self.objects if self.change_objects_at is None or self.n_observed <= self.change_objects_at else ()
        robot = np.array([0.4 + SPEED * t, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0, 0.04])
        return State(robot=robot, objects={name: [0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0] for name in names})

    @contextmanager
    def guiding(self, mode: str):
        self.modes.append(mode)
        try:
            yield
        finally:
            self.exited += 1


def test_samples_lie_on_the_robot_clocks_grid():
    for clock_rate, observe_seconds in ((1.0, 0.0), (0.5, 0.0), (1.0, 0.03)):
        # a simulator at half real time is still sampled every dt of its clock; an observe() slower than the
        # period (30 ms at 50 Hz) skips instants while recording and is interpolated back onto the grid
        arm = Arm(rate=clock_rate, observe_seconds=observe_seconds)
        assert isinstance(arm, Recordable)
        demo = record_demonstration(arm, 0.2, rate=50.0, guiding="zero_torque", label="slide")
        assert demo.n_samples == 11 and demo.dt == pytest.approx(0.02) and demo.label == "slide"
        # the TCP moves linearly in robot time, so the grid samples advance by SPEED·dt (up to the few ms the test
        # process may be descheduled between reading the clock and observing; unresampled late samples would be
        # 1 mm off)
        np.testing.assert_allclose(np.diff(demo.robot[:, 0]), SPEED * 0.02, atol=3e-4)
        np.testing.assert_allclose(demo.robot[:, 3:7], np.repeat([[0.0, 1.0, 0.0, 0.0]], 11, axis=0), atol=1e-12)
        assert demo.objects["cap"].shape == (11, 7)
        assert arm.modes == ["zero_torque"] and arm.exited == 1
        if observe_seconds:
            assert arm.n_observed < 11          # instants were skipped, not sampled late one after another


def test_until_stops_at_the_first_true_sample():
    arm = Arm()
    demo = record_demonstration(arm, 5.0, rate=100.0, until=lambda state: state.robot[0] > 0.41)
    assert demo.robot[-1, 0] > 0.41 and np.all(demo.robot[:-1, 0] <= 0.41)
    assert demo.n_samples < 20


def test_pose_source_changing_its_objects_is_refused_and_guiding_ends():
    arm = Arm(change_objects_at=3)
    with pytest.raises(InvalidInput, match=r"sample 3 has objects \[\] but sample 0 had \['cap'\]"):
        record_demonstration(arm, 0.2)
    assert arm.exited == 1


def test_too_slow_observation_is_reported():
    arm = Arm(observe_seconds=0.05)                 # five periods per observation at 100 Hz
    with pytest.raises(RobotError, match=r"sampled only \d+ of 51 instants \(period 10 ms\)"):
        record_demonstration(arm, 0.5, rate=100.0)
    assert arm.exited == 1
    arm = Arm(observe_seconds=0.6)                  # a stall longer than MAX_GAP
    with pytest.raises(RobotError, match=r"\d+ ms between samples 0 and 1 \(at most 500 ms\)"):
        record_demonstration(arm, 2.0, rate=50.0)


@pytest.mark.parametrize("duration, rate, field", [(0.0, 50.0, "duration"), (1.0, 0.0, "rate"),
                                                   (float("nan"), 50.0, "duration"), (0.01, 50.0, "only 1 sample")])
def test_bad_arguments(duration, rate, field):
    with pytest.raises(InvalidInput, match=field):
        record_demonstration(Arm(), duration, rate=rate)
