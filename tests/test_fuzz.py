"""Seeded fuzzing of the file readers (bench/fuzz.py with a few hundred mutated files per format, each loaded
in a memory- and time-limited child): no exception other than skillseq's, no invalid object accepted, no
hang, bounded memory. ``bench/fuzz.py`` runs 10 000 per format."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

FILES_PER_FORMAT = 200


@pytest.fixture(scope="module")
def fuzz():
    spec = importlib.util.spec_from_file_location("fuzz", Path(__file__).resolve().parents[1] / "bench" / "fuzz.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mutated_files_are_rejected_cleanly_or_valid(fuzz):
    rows = fuzz.run(FILES_PER_FORMAT, seed=2024, timeout=60.0, memory_gib=2.0)
    report = fuzz.table(rows)
    for row in rows:
        assert row["files"] == FILES_PER_FORMAT
        assert row["rejected"] + row["accepted"] + row["invalid"] + row["crash"] + row["hang"] == FILES_PER_FORMAT
        assert row["crash"] == 0, report
        assert row["invalid"] == 0, report
        assert row["hang"] == 0, report
        assert row["peak"] < 2**30, report
        # the mutations reach the loaders' checks: most files are refused, some (harmless changes) load
        assert row["rejected"] > FILES_PER_FORMAT // 2 and row["accepted"] > 0, report


def test_the_oracle_refuses_what_the_format_forbids(fuzz, tmp_path):
    """The fuzzer's own validity oracle is not vacuous: it finds invalid objects the loader would refuse."""
    import numpy as np

    import skillseq as ss

    seeds = fuzz.make_seed_files(tmp_path)
    skill = ss.Skill.load(seeds["skill"])
    fuzz.check_skill(skill)
    broken = ss.TPHSMM(frames=skill.model.frames, factor_frames=skill.model.factor_frames,
                       factor_means=skill.model.factor_means, factor_covariances=-skill.model.factor_covariances,
                       init=skill.model.init, trans=skill.model.trans, exit=skill.model.exit,
                       duration_mean=skill.model.duration_mean * 0, duration_std=skill.model.duration_std,
                       mean_length=skill.model.mean_length)
    with pytest.raises(fuzz.Invalid):
        fuzz.check_model(broken)
    demos = ss.load_demonstrations(seeds["demos"])
    fuzz.check_demos(demos, seeds["demos"])
    with pytest.raises(fuzz.Invalid, match="2 demonstrations from 3 arrays"):
        fuzz.check_demos(demos[:2], seeds["demos"])
    assert np.isfinite(skill.reproduce(fuzz.usage_state()[0]).states).all()
