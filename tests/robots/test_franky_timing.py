"""FrankyEnvironment under speed limits, on the fake robot (tests/robots/fake_franky.py): a reference faster than
``ControllerOptions.speed_limits`` is followed along the same samples in the time-scaled time.

The oracles are written here from the formulas: segment ``k`` of a reference sampled every ``Δt`` moves
``v_k = ‖Δp_k‖/Δt`` and ``ω_k = |Δθ_k|/Δt`` (rotations about one axis), needs ``f_k = max(1, v_k/v_max,
ω_k/ω_max)``, and (spread ``w``) gets ``g_k = max(f_k, mean_{|i−k|≤w} max_{|j−i|≤w} f_j)`` with indices clamped
at the ends; sample ``k`` is then due ``Δt·Σ_{j<k} g_j`` after sample 0, and the velocity sent with it is the
chord over its two segments divided by their two durations. The fake robot moves along the waypoints exactly and its clock
advances 1 ms per state read, so what it did is what the environment asked for.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from skillseq.errors import InvalidInput
from skillseq.execution import Reference
from skillseq.geometry import quaternion
from skillseq.planning.timing import SpeedLimits
from skillseq.robots.franky import DEFAULT_SPEED_LIMITS, ControllerOptions, FrankyEnvironment
from skillseq.robots.timeline import Timeline, reference_velocities
from tests.robots import fake_franky

DT = 0.02
LIMITS = SpeedLimits(linear=0.5, angular=1.0, spread=0)
READ_ERROR = 1e-3    # m: how far a measured state of the fake may be from its sample (see the first test)
#: mm moved and mrad turned (about the world's z) per 20 ms segment: within the limits, 1.6× the linear limit,
#: 1.5× the angular one, both at once, within again
STEPS_MM = np.array([2, 4, 16, 16, 8, 2, 2, 2, 10, 12, 4, 2, 2], dtype=float)
STEPS_MRAD = np.array([0, 0, 0, 5, 5, 30, 30, 10, 24, 24, 5, 0, 0], dtype=float)


@pytest.fixture
def fake():
    with fake_franky.installed() as module:
        yield module


def fast_reference(start: np.ndarray, steps_mm=STEPS_MM, steps_mrad=STEPS_MRAD) -> Reference:
    """From ``start`` along x, turning about the world z: the steps above, one per segment."""
    along = np.r_[0.0, np.cumsum(steps_mm) / 1000]
    angles = np.r_[0.0, np.cumsum(steps_mrad) / 1000]
    states = np.repeat(start[None], len(along), axis=0)
    states[:, 0] += along
    turn = np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], axis=1)
    states[:, 3:7] = [quaternion.multiply(q, start[3:7]) for q in turn]
    return Reference(states=states, velocities=np.zeros((len(states), 7)), dt=DT, skill="fast", position=0)


def factors(steps_mm, steps_mrad, limits: SpeedLimits) -> np.ndarray:
    """The oracle ``g_k`` of the module docstring."""
    f = np.maximum(1.0, np.maximum(np.asarray(steps_mm) / 1000 / DT / limits.linear,
                                   np.asarray(steps_mrad) / 1000 / DT / limits.angular))
    w, n = limits.spread, len(f)
    plateau = [max(f[min(max(j, 0), n - 1)] for j in range(i - w, i + w + 1)) for i in range(n)]
    smooth = [np.mean([plateau[min(max(j, 0), n - 1)] for j in range(i - w, i + w + 1)]) for i in range(n)]
    return np.maximum(f, smooth)


def connect(mode: str = "waypoints", limits: SpeedLimits | None = LIMITS, **options) -> FrankyEnvironment:
    options = {"waypoint_period": DT, "settle": 0.0, "max_speed": 5.0, "max_angular_speed": 5.0, **options}
    return FrankyEnvironment.connect("robot", gripper=False, controller=ControllerOptions(
        mode=mode, speed_limits=limits, **options))


def sent_twists(motion) -> tuple[np.ndarray, np.ndarray]:
    twists = [w.target.velocity.end_effector_twist for w in motion.waypoints]
    return np.stack([t.linear for t in twists]), np.stack([t.angular for t in twists])


def test_the_oracle_reference_is_too_fast_where_it_says():
    g = factors(STEPS_MM, STEPS_MRAD, LIMITS)
    np.testing.assert_allclose(g, [1, 1, 1.6, 1.6, 1, 1.5, 1.5, 1, 1.2, 1.2, 1, 1, 1], rtol=1e-12)


def test_a_reference_too_fast_takes_the_scaled_time_on_the_robots_clock(fake):
    env = connect()
    reference = fast_reference(env.robot_state())
    g = factors(STEPS_MM, STEPS_MRAD, LIMITS)
    instants = DT * np.r_[0.0, np.cumsum(g)]
    result = env.track(reference)
    np.testing.assert_allclose(result.info["durations"], g * DT, rtol=1e-12)
    # the waypoints: one per sample, reached at the scaled instants rounded to whole milliseconds
    motion = env.robot.motions[-1]
    reached_ms = np.cumsum([w.minimum_time.to_sec() * 1000 for w in motion.waypoints])
    np.testing.assert_array_equal(reached_ms, np.round(instants[1:] * 1000))
    # the velocity sent with sample k: the chord over its two segments over their two durations, along x and z
    linear, angular = sent_twists(motion)
    along, angles = np.r_[0.0, np.cumsum(STEPS_MM) / 1000], np.r_[0.0, np.cumsum(STEPS_MRAD) / 1000]
    chord = (along[2:] - along[:-2]) / (instants[2:] - instants[:-2])
    turning = (angles[2:] - angles[:-2]) / (instants[2:] - instants[:-2])
    np.testing.assert_allclose(linear[:-1], np.outer(chord, [1, 0, 0]), atol=1e-12)
    np.testing.assert_allclose(angular[:-1], np.outer(turning, [0, 0, 1]), atol=1e-9)
    assert np.all(np.linalg.norm(linear, axis=1) <= LIMITS.linear + 1e-12)
    assert np.all(np.linalg.norm(angular, axis=1) <= LIMITS.angular + 1e-9)
    # the robot's clock: the whole reference in Δt·Σg (0.312 s instead of 0.26 s), to the motion's last ms
    assert instants[-1] == pytest.approx(0.312, abs=1e-12)
    assert instants[-1] <= result.info["duration"] <= instants[-1] + 0.004
    # measured at the scaled instants: the fake is on sample k then. What separates them: the fake's clock ticks
    # at every read, so the reads around an instant land up to 2 ms after it, and interpolating between them
    # across a change of speed Δv errs by up to 2 ms·Δv ≤ 1 mm (at the unscaled instants: up to 52 ms·0.5 m/s)
    assert result.info["max_error"] < READ_ERROR
    travelled = np.linalg.norm(np.diff(result.states[:, :3], axis=0), axis=1)
    assert np.all(travelled / (g * DT) <= LIMITS.linear * 1.05)


def test_without_limits_the_same_reference_runs_at_its_own_pace(fake):
    env = connect(limits=None)
    result = env.track(fast_reference(env.robot_state()))
    np.testing.assert_array_equal(result.info["durations"], np.full(13, DT))
    assert 0.26 <= result.info["duration"] <= 0.264
    linear, _ = sent_twists(env.robot.motions[-1])
    assert np.linalg.norm(linear, axis=1).max() == pytest.approx(0.016 / DT)         # 0.8 m/s: above the limit


def test_waypoints_are_a_period_apart_on_the_scaled_timeline(fake):
    """``waypoint_period`` 0.1 s = 5 samples: on the scaled timeline the next waypoint is the first sample at least
    5 planned samples' time (Σg ≥ 5) after the previous one, so slowed stretches get waypoints closer in samples
    (far apart in time, the motion generator would take its own path between them)."""
    env = connect(waypoint_period=0.1)
    reference = fast_reference(env.robot_state())
    g = factors(STEPS_MM, STEPS_MRAD, LIMITS)
    cumulative = np.r_[0.0, np.cumsum(g)]      # 0 1 2 3.6 5.2 6.2 7.7 9.2 10.2 11.4 12.6 13.6 14.6 15.6
    result = env.track(reference)
    waypoints = env.robot.motions[-1].waypoints
    sent = np.stack([w.target.pose.end_effector_pose.translation for w in waypoints])
    samples = [int(np.argmin(np.linalg.norm(reference.states[:, :3] - p, axis=1))) for p in sent]
    chosen, previous = [], 0
    for k in range(1, 13):
        if cumulative[k] - cumulative[previous] >= 5 - 1e-9:
            chosen.append(k)
            previous = k
    assert samples == chosen + [13] == [4, 8, 13]                            # every 5th would be 5, 10, 13
    reached_ms = np.cumsum([w.minimum_time.to_sec() * 1000 for w in waypoints])
    np.testing.assert_array_equal(reached_ms, np.round(DT * cumulative[samples] * 1000))
    assert result.info["final_error"] < 1e-9
    uniform = connect(limits=None, waypoint_period=0.1)
    uniform.track(reference)
    sent = [w.target.pose.end_effector_pose.translation for w in uniform.robot.motions[-1].waypoints]
    np.testing.assert_allclose(sent, reference.states[[5, 10, 13], :3], atol=1e-12)


def test_the_spread_slow_down_is_the_one_planned(fake):
    limits = SpeedLimits(linear=0.5, angular=1.0, spread=2)
    env = connect(limits=limits)
    result = env.track(fast_reference(env.robot_state()))
    g = factors(STEPS_MM, STEPS_MRAD, limits)
    assert np.all(g >= factors(STEPS_MM, STEPS_MRAD, LIMITS)) and g.sum() > 14.2
    np.testing.assert_allclose(result.info["durations"], g * DT, rtol=1e-12)
    assert DT * g.sum() <= result.info["duration"] <= DT * g.sum() + 0.004
    assert result.info["max_error"] < READ_ERROR


def test_impedance_streams_the_reference_on_the_scaled_timeline(fake, monkeypatch):
    targets = []
    record = fake.CartesianImpedanceTrackingMotion.set_reference

    def logged(self, reference):
        targets.append((reference.target.translation.copy(), reference.target_twist.linear.copy(),
                        reference.target_twist.angular.copy()))
        record(self, reference)
    monkeypatch.setattr(fake.CartesianImpedanceTrackingMotion, "set_reference", logged)
    env = connect("impedance")
    reference = fast_reference(env.robot_state())
    g = factors(STEPS_MM, STEPS_MRAD, LIMITS)
    result = env.track(reference)
    np.testing.assert_allclose(result.info["durations"], g * DT, rtol=1e-12)
    assert DT * g.sum() <= result.info["duration"] <= DT * g.sum() + 0.004
    # the fake sits on the target streamed one read earlier (the reads' ticks as above)
    assert result.info["max_error"] < READ_ERROR
    linear = np.stack([t[1] for t in targets])
    angular = np.stack([t[2] for t in targets])
    assert np.linalg.norm(linear, axis=1).max() <= LIMITS.linear + 1e-12
    assert np.linalg.norm(angular, axis=1).max() <= LIMITS.angular + 1e-9
    # one target per millisecond of the scaled 0.312 s, moving along x no faster than the limit
    positions = np.stack([t[0] for t in targets])
    assert abs(len(targets) - 312) <= 3
    assert np.all(np.abs(np.diff(positions[:, 0])) <= LIMITS.linear * 0.001 + 1e-12)


@pytest.mark.parametrize("mode", ["waypoints", "impedance"])
def test_until_and_the_next_reference_continue_the_scaled_timeline(fake, mode):
    """Closed loop over a scaled reference: ``until=6`` (samples 0–5 measured, the robot on its way to sample 6 on
    a slowed segment) then the rest from sample 6; both measured at the scaled instants, and the two calls take
    the scaled time of the whole reference (waypoints: the rest's timeline starts when sample 6 was due)."""
    env = connect(mode)
    reference = fast_reference(env.robot_state())
    g = factors(STEPS_MM, STEPS_MRAD, LIMITS)
    began = env.clock()
    first = env.track(reference, until=6)
    assert first.states.shape == (6, 8) and env.robot.is_in_control
    np.testing.assert_allclose(first.info["durations"], g[:6] * DT, rtol=1e-12)
    assert first.info["max_error"] < READ_ERROR
    rest = Reference(states=reference.states[6:], velocities=reference.velocities[6:], dt=DT, skill="fast",
                     position=0)
    second = env.track(rest)
    np.testing.assert_allclose(second.info["durations"], g[6:] * DT, rtol=1e-12)     # spread 0: local factors
    assert second.states.shape == (8, 8) and second.info["max_error"] < READ_ERROR
    elapsed = env.clock() - began
    if mode == "waypoints":      # the rest's timeline starts when sample 6 was due: the whole reference's time
        assert DT * g.sum() <= elapsed <= DT * g.sum() + 0.01
        np.testing.assert_allclose(second.states[0, :3], reference.states[6, :3], atol=READ_ERROR)
    else:      # the impedance target jumped to sample 6 at the return, and the rest starts when the call comes
        skipped = DT * (g.sum() - g[5])
        assert skipped <= elapsed <= skipped + 0.01
    assert second.info["final_error"] < READ_ERROR and not env.robot.is_in_control


@pytest.mark.parametrize("mode", ["waypoints", "impedance"])
def test_a_reference_within_the_limits_is_followed_bit_for_bit_as_without_them(fake, mode):
    def run(limits):
        with fake_franky.installed():
            env = connect(mode, limits=limits)
            slow = fast_reference(env.robot_state(), STEPS_MM / 2.5, STEPS_MRAD / 2)
            whole = env.track(slow)
            part = env.track(fast_reference(env.robot_state(), STEPS_MM / 4, STEPS_MRAD / 4), until=5)
            motion = env.robot.motions[0]
            sent = sent_twists(motion) + (np.array([w.minimum_time.to_sec() for w in motion.waypoints]),) \
                if mode == "waypoints" else (motion.reference.target.translation,)
            return whole, part, sent
    limited, unlimited = run(DEFAULT_SPEED_LIMITS), run(None)
    for a, b in zip(limited[:2], unlimited[:2]):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.info["durations"], b.info["durations"])
        assert a.info["duration"] == b.info["duration"]
    assert np.all(limited[0].info["durations"] == DT)
    for a, b in zip(limited[2], unlimited[2]):
        np.testing.assert_array_equal(a, b)


def test_speed_limits_are_the_environments_and_checked(fake):
    env = connect()
    assert env.speed_limits is LIMITS
    assert FrankyEnvironment.connect("robot").speed_limits == SpeedLimits(0.5, 1.0)
    with pytest.raises(InvalidInput, match=r"ControllerOptions\.speed_limits: expected .*SpeedLimits or None, "
                                           r"got tuple"):
        ControllerOptions(speed_limits=(0.5, 1.0))


# -- the timeline on its own ----------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 0.04), min_size=2, max_size=25), st.lists(st.floats(0.0, 0.06), min_size=2,
                                                                           max_size=25),
       st.integers(0, 4))
def test_the_velocities_of_a_scaled_reference_are_within_the_limits(steps_mm_m, steps_rad, spread):
    """Whatever the reference, the velocities sent with its samples are no faster than the limits, and the
    fractional sample due at each instant is that sample."""
    n = min(len(steps_mm_m), len(steps_rad))
    limits = SpeedLimits(0.5, 1.0, spread)
    states = fast_reference(np.array([0.4, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.08]),
                            np.asarray(steps_mm_m[:n]) * 1000, np.asarray(steps_rad[:n]) * 1000).states
    timeline = Timeline.of(states, DT, limits)
    np.testing.assert_allclose(timeline.scaling, factors(np.asarray(steps_mm_m[:n]) * 1000,
                                                         np.asarray(steps_rad[:n]) * 1000, limits), rtol=1e-9)
    velocities = reference_velocities(states, timeline.durations)
    assert np.all(np.linalg.norm(velocities[:, :3], axis=1) <= limits.linear * (1 + 1e-9))
    assert np.all(2 * np.linalg.norm(velocities[:, 3:6], axis=1) <= limits.angular * (1 + 1e-9) + 1e-12)
    for k in range(n + 1):
        assert timeline.sample(timeline.instant(k)) == pytest.approx(k, abs=1e-9)
    halfway = [timeline.sample(0.5 * (timeline.instant(k) + timeline.instant(k + 1))) for k in range(n)]
    np.testing.assert_allclose(halfway, np.arange(n) + 0.5, atol=1e-9)


def test_a_uniform_timeline_is_exactly_k_dt():
    timeline = Timeline.of(np.tile([0.4, 0, 0.5, 1.0, 0, 0, 0, 0.08], (30, 1)), 0.02, DEFAULT_SPEED_LIMITS)
    assert timeline.uniform
    assert [timeline.instant(k) for k in range(30)] == [k * 0.02 for k in range(30)]
    assert timeline.sample(0.137) == 0.137 / 0.02
    with pytest.raises(InvalidInput, match="segment durations"):
        reference_velocities(np.zeros((4, 8)), np.array([0.02, 0.02]))


def test_execute_does_not_warn_about_a_fast_reference_the_robot_slows_down(fake):
    """Alg. 2's reference of the test grasp turns at up to 6 rad/s from where situation 2 puts the robot (above the
    Panda's 2.5 rad/s): with speed limits FrankyEnvironment follows it more slowly (execute does not warn), without
    them execute warns."""
    import warnings

    import skillseq as ss
    from skillseq.errors import SkillseqWarning
    from tests import pick_place as pp

    task = ss.Task.compose([pp.grasp_skill()])
    state = pp.random_situation(np.random.default_rng(2))
    for limits in (DEFAULT_SPEED_LIMITS, None):
        env = FrankyEnvironment.connect("robot", lambda: {"cap": state.objects["cap"]}, gripper=False,
                                        controller=ControllerOptions(speed_limits=limits, max_speed=5.0,
                                                                     max_angular_speed=10.0))
        env.move_to(state.robot)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = ss.execute(task, env)
        speed = [w for w in caught if issubclass(w.category, SkillseqWarning) and "peak speed" in str(w.message)]
        durations = result.steps[0].result.info["durations"]
        if limits is None:
            assert speed and np.all(durations == DT)
        else:
            assert not speed and durations.max() > 5 * DT     # ≈ 6 rad/s at 1 rad/s
            assert result.steps[0].result.info["duration"] >= durations.sum() - 1e-9


@given(st.integers(1, 40), st.floats(0.001, 0.5))
def test_the_waypoints_of_a_uniform_timeline_are_every_nth_sample(n, period):
    timeline = Timeline.of(np.tile([0.4, 0, 0.5, 1.0, 0, 0, 0, 0.08], (n, 1)), DT, None)
    stride = max(1, round(period / DT))
    assert timeline.every(period) == [*range(stride, n - 1, stride), n - 1]
