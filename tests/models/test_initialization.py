"""k-means features of multi-branch initialization: per-column and per-block scaling."""

import numpy as np
import pytest

from skillseq.errors import InvalidInput
from skillseq.models.initialization import sample_features
from skillseq.skill import local_trajectories
from skillseq import synthetic


def _local_points(frames):
    demos = synthetic.approach_demonstrations(4, (synthetic.TOP, synthetic.SIDE), seed=2)
    return [local_trajectories(demo, frames) for demo in demos]


def test_column_scaling_gives_unit_variance_columns():
    features = sample_features(_local_points(["cap", "r"]))
    assert features.shape[1] == 12 * 2 + 2
    np.testing.assert_allclose(features.std(axis=0), 1.0, atol=1e-9)


def test_block_scaling_weighs_every_frame_block_alike_and_time_like_all_frames():
    n_frames = 3
    features = sample_features(_local_points(["cap", "r", "g"]), scaling="block")
    variance = features.var(axis=0)
    blocks = [variance[12 * p + offset:12 * p + offset + width] for p in range(n_frames)
              for offset, width in ((0, 3), (3, 9))]
    np.testing.assert_allclose([block.sum() for block in blocks], 1.0, atol=1e-9)
    np.testing.assert_allclose(variance[-2:], n_frames, atol=1e-9)     # gripper, phase


def test_unknown_scaling_is_refused():
    with pytest.raises(InvalidInput, match="feature_scaling"):
        sample_features(_local_points(["cap"]), scaling="row")
