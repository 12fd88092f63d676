"""The main job's cell jobs run on a Dask cluster's executor (the ``cluster`` extra), with the same results
as in this process: two one-demonstration recording jobs on a local cluster of one worker process."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
distributed = pytest.importorskip("distributed")

from skillseq.demonstration import load_demonstrations  # noqa: E402
from skillseq.experiment import SKILL_SPECS, DemonstrationJob, DemonstrationResult, record_demonstrations  # noqa: E402


def test_demonstration_jobs_run_on_a_dask_executor(tmp_path):
    pick = next(spec for spec in SKILL_SPECS if spec.name == "pick")
    jobs = [DemonstrationJob(pick, 1, seed, str(tmp_path / "cluster")) for seed in (0, 1)]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            results = list(client.get_executor().map(record_demonstrations, jobs))
    assert [type(r) for r in results] == [DemonstrationResult] * 2
    assert [(r.skill, r.cached) for r in results] == [("pick", False)] * 2
    here = record_demonstrations(DemonstrationJob(pick, 1, 1, str(tmp_path / "here")))
    assert not here.cached
    [remote] = load_demonstrations(next((tmp_path / "cluster").glob("pick-1-seed1-*.demos")))
    [local] = load_demonstrations(next((tmp_path / "here").glob("pick-1-seed1-*.demos")))
    np.testing.assert_array_equal(remote.robot, local.robot)           # seeded: the same recording
    for name in local.objects:
        np.testing.assert_array_equal(remote.objects[name], local.objects[name])
