"""Warnings for likely mistakes (SkillseqWarning), the held-out score and the BIC, and the short reprs."""

import warnings

import numpy as np
import pytest

import skillseq as ss
from skillseq import datasets, synthetic
from skillseq.errors import InvalidDemonstration, SkillseqWarning, UnknownFrame

DOWN = [0.0, 1.0, 0.0, 0.0]  # tool pointing down: w = 0, but the last entry is 0 too


def line(n=40, gripper=0.04, quaternion=DOWN, offset=0.0, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    robot = np.zeros((n, 8))
    robot[:, 0] = np.linspace(0.3, 0.5, n) + offset + rng.normal(0, noise, n)
    robot[:, 1] = 0.1 * np.linspace(0, 1, n) ** 2 + rng.normal(0, noise, n)
    robot[:, 2] = 0.2 + rng.normal(0, noise, n)
    robot[:, 3:7] = quaternion
    robot[:, 7] = gripper
    return robot


def no_warning(function, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error", SkillseqWarning)
        return function(*args, **kwargs)


def test_default_dt_warns_and_is_used():
    with pytest.warns(SkillseqWarning, match=r"dt: not given; assuming 0.02 s") as record:
        demo = ss.Demonstration(robot=line())
    assert demo.dt == 0.02
    assert record[0].filename == __file__  # attributed to the caller's line
    assert no_warning(ss.Demonstration, robot=line(), dt=0.1).dt == 0.1


@pytest.mark.parametrize("gripper, warns", [(0.08, False), (0.2, False), (0.21, True), (100.0, True)])
def test_implausible_gripper_opening_warns(gripper, warns):
    if warns:
        with pytest.warns(SkillseqWarning, match=rf"gripper opening up to {gripper:g} m"):
            ss.Demonstration(robot=line(gripper=gripper), dt=0.02)
    else:
        no_warning(ss.Demonstration, robot=line(gripper=gripper), dt=0.02)


def test_scalar_last_quaternions_of_the_hand_are_suspected():
    with pytest.warns(SkillseqWarning, match=r"robot: every quaternion has w ≈ 0 and its last entry ≈ ±1"):
        ss.Demonstration(robot=line(quaternion=[0.0, 0.0, 0.0, 1.0]), dt=0.02)
    with pytest.warns(SkillseqWarning, match=r"'demo3': robot: every quaternion"):
        ss.Demonstration(robot=line(quaternion=[0.05, 0.0, 0.0, -0.99875]), dt=0.02, label="demo3")
    # w = 0 with the last entry 0 (pointing down), or the last entry near 1 with w not near 0: no warning;
    # an object turned half a turn about z is an ordinary pose: no warning either
    no_warning(ss.Demonstration, robot=line(quaternion=[0.7071, 0, 0, 0.7071]), dt=0.02)
    no_warning(ss.Demonstration, robot=line(), objects={"cap": [0.5, 0, 0, 0.02, 0.0, 0.0, -0.9998]}, dt=0.02)


def test_one_sample_of_a_turning_demonstration_near_scalar_last_does_not_warn():
    robot = line(quaternion=[0.0, 0.0, 0.0, 1.0])
    robot[0, 3:7] = [1.0, 0.0, 0.0, 0.0]
    no_warning(ss.Demonstration, robot=robot, dt=0.02)


def test_the_shipped_baxter_data_loads_without_warnings():
    demos = no_warning(datasets.baxter_valve)
    assert demos[0].robot[0, 7] == 100.0  # unchanged, as documented


def test_many_components_for_few_samples_warn():
    demos = [ss.Demonstration(robot=line(noise=1e-3, seed=s), dt=0.02) for s in range(3)]  # 120 samples
    with pytest.warns(SkillseqWarning, match=r"K = 4 components for 120 samples is 30.0 samples per component"):
        ss.Skill.learn("reach", demos, frames=["g"], n_components=4)
    no_warning(ss.Skill.learn, "reach", demos, frames=["g"], n_components=3)  # 40 per component


def independent_speeds(states, dt):
    linear = [np.linalg.norm(b[:3] - a[:3]) / dt for a, b in zip(states[:-1], states[1:])]
    angular = [2 * np.arccos(min(1.0, abs(float(np.dot(a[3:7], b[3:7]))))) / dt for a, b in zip(states[:-1], states[1:])]
    return max(linear), max(angular)


def test_a_reproduction_faster_than_the_panda_warns():
    demos = synthetic.approach_demonstrations(6, seed=0)
    skill = ss.Skill.learn("reach", demos, frames=["cap"], n_components=6)
    state = demos[0].state_at(0)
    normal = no_warning(skill.reproduce, state)
    linear, angular = independent_speeds(normal.states, skill.dt)
    assert linear < 1.7 and angular < 2.5
    # the same recordings with dt ten times too small: every speed ten times higher
    rushed = [ss.Demonstration(robot=demo.robot, objects=demo.objects, dt=0.002) for demo in demos]
    skill = ss.Skill.learn("reach", rushed, frames=["cap"], n_components=6)
    with pytest.warns(SkillseqWarning, match=r"reproduction over \d+ steps: peak speed .* exceeds the Panda's") as record:
        fast = skill.reproduce(state)
    linear, angular = independent_speeds(fast.states, skill.dt)
    assert linear > 1.7 or angular > 2.5
    assert f"{linear:.2f} m/s" in str(record[0].message)


def test_held_out_score_matches_gaussian_log_densities():
    """K = 1 in the world frame, orientation and gripper constant: the path is one component for both
    held-out demonstrations, so the difference of their scores times T is the difference of their
    summed log-densities, written here from the Gaussian's formula on the position coordinates."""
    train = [ss.Demonstration(robot=line(noise=2e-3, seed=s), dt=0.02) for s in range(4)]
    skill = ss.Skill.learn("line", train, frames=["g"], n_components=1)
    mean, covariance = (array[0] for array in skill.model.global_gaussians({}))
    precision = np.linalg.inv(covariance)
    a, b = line(noise=2e-3, seed=10), line(noise=2e-3, seed=11, offset=0.01)

    def summed_log_density(robot):
        total = 0.0
        for x in robot:
            v = np.zeros(7)
            v[:3] = x[:3] - mean[:3]
            total += -0.5 * (7 * np.log(2 * np.pi) + np.linalg.slogdet(covariance)[1] + v @ precision @ v)
        return total

    score_a = skill.score([ss.Demonstration(robot=a, dt=0.02)])
    score_b = skill.score([ss.Demonstration(robot=b, dt=0.02)])
    assert 40 * (score_a - score_b) == pytest.approx(summed_log_density(a) - summed_log_density(b), rel=1e-6)
    assert score_a > score_b  # shifted by 1 cm: less likely
    both = skill.score([ss.Demonstration(robot=a, dt=0.02), ss.Demonstration(robot=b, dt=0.02)])
    assert both == pytest.approx((score_a + score_b) / 2)


def test_bic_counts_parameters_and_penalizes_extra_components():
    demos = synthetic.approach_demonstrations(6, seed=1)
    skill = ss.Skill.learn("reach", demos, frames=["cap", "r"], n_components=5)
    model = skill.model
    rows = [np.count_nonzero(model.trans[k]) + (model.exit[k] > 0) for k in range(model.n_components)]
    expected = (35 * 2 * model.n_components + 2 * model.n_components + np.count_nonzero(model.init) - 1
                + sum(r - 1 for r in rows if r > 0))
    assert skill.n_parameters == expected
    n = sum(demo.n_samples for demo in demos)
    assert skill.bic(demos) == pytest.approx(-2 * skill.score(demos) * n + expected * np.log(n))


def test_score_refuses_other_rates_and_missing_frames():
    demos = synthetic.approach_demonstrations(3, seed=0)
    skill = ss.Skill.learn("reach", demos, frames=["cap"], n_components=3)
    with pytest.raises(InvalidDemonstration, match=r"dt = 0.1 differs from the skill's dt = 0.02"):
        skill.score([ss.Demonstration(robot=demos[0].robot, objects=demos[0].objects, dt=0.1)])
    with pytest.raises(UnknownFrame, match="demonstration 0: .*cap"):
        skill.score([ss.Demonstration(robot=demos[0].robot, dt=0.02)])
    with pytest.raises(InvalidDemonstration, match="none given"):
        skill.score([])


def test_reprs_are_one_short_line():
    demos = synthetic.approach_demonstrations(6, seed=0)
    skill = ss.Skill.learn("reach", demos, frames=["cap"], n_components=6)
    state = demos[0].state_at(0)
    task = ss.Task.compose([skill])
    for value, start in ((skill, "Skill('reach', K="), (skill.reproduce(state), "Reproduction("),
                         (task, "Task(reach: K="), (task.plan(state), "Plan(")):
        text = repr(value)
        assert text.startswith(start) and "\n" not in text and len(text) < 300, text
