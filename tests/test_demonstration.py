import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.errors import InvalidDemonstration, InvalidModelFile


def test_round_trip_is_exact(tmp_path):
    demos = synthetic.approach_demonstrations(3, (synthetic.TOP, synthetic.SIDE), seed=2)
    path = ss.save_demonstrations(tmp_path / "grasp.demos", demos)
    loaded = ss.load_demonstrations(path)
    assert len(loaded) == 3
    for original, copy in zip(demos, loaded):
        np.testing.assert_array_equal(original.robot, copy.robot)
        np.testing.assert_array_equal(original.objects["cap"], copy.objects["cap"])
        assert (copy.dt, copy.label) == (original.dt, original.label)


def test_directory_loads_every_file_in_name_order(tmp_path):
    first = synthetic.approach_demonstrations(2, seed=0)
    second = synthetic.approach_demonstrations(1, seed=1)
    ss.save_demonstrations(tmp_path / "b.demos", second)
    ss.save_demonstrations(tmp_path / "a.demos", first)
    loaded = ss.load_demonstrations(tmp_path)
    np.testing.assert_array_equal(loaded[2].robot, second[0].robot)
    with pytest.raises(InvalidModelFile, match="no demonstration files"):
        (tmp_path / "sub").mkdir()
        ss.load_demonstrations(tmp_path / "sub")


def test_a_skill_file_is_not_a_demonstration_file(tmp_path):
    from skillseq import archive
    archive.write_archive(tmp_path / "x.demos", "skill", 1, {}, {})
    with pytest.raises(InvalidModelFile, match="is a skillseq 'skill' file, expected a 'demonstrations' file"):
        ss.load_demonstrations(tmp_path / "x.demos")


def test_static_object_pose_is_broadcast():
    demo = ss.Demonstration(robot=np.tile([0, 0, 0, 1, 0, 0, 0, 0.04], (5, 1)), objects={"cap": [1, 2, 3, 1, 0, 0, 0]}, dt=0.02)
    assert demo.objects["cap"].shape == (5, 7)
    np.testing.assert_array_equal(demo.frame_pose("cap", -1), [1, 2, 3, 1, 0, 0, 0])
    np.testing.assert_array_equal(demo.frame_pose("r", 0), [0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(demo.frame_pose("g"), [0, 0, 0, 1, 0, 0, 0])


def test_slightly_off_quaternions_are_renormalized():
    robot = np.tile([0, 0, 0, 1.0005, 0, 0, 0, 0.04], (4, 1))
    demo = ss.Demonstration(robot=robot, dt=0.02)
    np.testing.assert_allclose(np.linalg.norm(demo.robot[:, 3:7], axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize("robot, objects, message", [
    (np.zeros((5, 7)), {}, r"demonstration.robot: expected trailing shape \(8,\), got shape \(5, 7\)"),
    (np.tile([0, 0, np.nan, 1, 0, 0, 0, 0], (5, 1)), {}, r"demonstration.robot: non-finite value nan at index \(0, 2\)"),
    (np.tile([0, 0, 0, 1.1, 0, 0, 0, 0], (5, 1)), {}, r"quaternion at index \(0,\) has norm 1.1"),
    (np.tile([0, 0, 0, 1, 0, 0, 0, 0], (1, 1)), {}, "at least 2 samples"),
    (np.tile([0, 0, 0, 1, 0, 0, 0, 0], (5, 1)), {"cap": np.tile([0, 0, 0, 1, 0, 0, 0], (4, 1))},
     r"objects\['cap'\]: has 4 samples but robot has 5"),
    (np.tile([0, 0, 0, 1, 0, 0, 0, 0], (5, 1)), {"r": [0, 0, 0, 1, 0, 0, 0]}, "'r' is reserved"),
])
def test_bad_demonstrations_are_named(robot, objects, message):
    with pytest.raises(InvalidDemonstration, match=message):
        ss.Demonstration(robot=robot, objects=objects, dt=0.02)


def test_bad_dt_is_refused():
    with pytest.raises(InvalidDemonstration, match="dt"):
        ss.Demonstration(robot=np.tile([0, 0, 0, 1, 0, 0, 0, 0], (3, 1)), dt=0.0)
