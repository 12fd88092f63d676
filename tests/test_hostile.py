"""Hostile files and inputs: every bad input gets one skillseq error naming it, readers stay within their
limits, saves leave no temporary files, and the CLI answers with one line and status 2."""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skillseq as ss
from skillseq import archive, strictjson, synthetic
from skillseq.cli import main
from skillseq.errors import InvalidDemonstration, InvalidInput, InvalidModelFile, SkillseqError

ROOT = Path(__file__).resolve().parents[1]


def _bench(name: str):
    """A module of bench/ (the fuzzer's zip helpers serve these tests too)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


fuzz = _bench("fuzz")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile")
    demos = synthetic.approach_demonstrations(3, seed=0, n_samples=40)
    skill = ss.Skill.learn("approach", demos, ["cap"], 4, seed=0)
    state = demos[0].state_at(0)
    (folder / "state.json").write_text(json.dumps({"robot": state.robot.tolist(),
                                                   "objects": {"cap": state.objects["cap"].tolist()}}))
    return {"demos": ss.save_demonstrations(folder / "seed.demos", demos), "skill": skill.save(folder / "seed.skill"),
            "task": ss.Task.compose([skill, skill]).save(folder / "seed.task"), "state": state, "folder": folder}


def entries(path: Path) -> list[tuple[str, bytes]]:
    with zipfile.ZipFile(path) as container:
        return [(info.filename, container.read(info)) for info in container.infolist()]


def write_entries(path: Path, items, **info_fields) -> Path:
    with zipfile.ZipFile(path, "w") as container:
        for name, data in items:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            for field, value in info_fields.items():
                setattr(info, field, value)
            container.writestr(info, data)
    return path


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def spec(array: np.ndarray) -> dict:
    digest = hashlib.sha256(np.ascontiguousarray(array).reshape(-1).view(np.uint8)).hexdigest()
    return {"dtype": array.dtype.str, "shape": list(array.shape), "sha256": digest}


def edited(source: Path, target: Path, header_edit=None, arrays: dict | None = None, raw: str | None = None) -> Path:
    """A copy of ``source`` with its header edited (``"\\u0000RAW"`` replaced by ``raw`` in the JSON text) and
    arrays replaced (the header's dtype, shape and checksum updated, so only the content is wrong)."""
    items = entries(source)
    header = json.loads(items[0][1])
    if header_edit is not None:
        header_edit(header)
    replaced = {}
    for name, array in (arrays or {}).items():
        header["arrays"][name] = spec(array)
        replaced[name + ".npy"] = npy(array)
    text = json.dumps(header)
    if raw is not None:
        text = text.replace('"\\u0000RAW"', raw)
    present = {name for name, _ in items}
    return write_entries(target, [("header.json", text.encode())] +
                         [(name, replaced.get(name, data)) for name, data in items[1:]] +
                         [(name, data) for name, data in replaced.items() if name not in present])


def stored(path: Path, name: str) -> np.ndarray:
    kind = path.suffix[1:] if path.suffix != ".demos" else "demonstrations"
    versions = {"skill": ss.skill.FILE_VERSION, "task": ss.task.FILE_VERSION, "demonstrations": 1}
    return dict(archive.read_archive(path, kind, versions[kind])[1])[name]


LOADERS = {"skill": ss.Skill.load, "task": ss.Task.load, "demos": ss.load_demonstrations}


def refused(path: Path, kind: str, pattern: str) -> str:
    with pytest.raises(SkillseqError, match=pattern) as info:
        LOADERS[kind](path)
    assert str(path) in str(info.value), "the message must name the file"
    return str(info.value)


def set_field(*keys, value="\u0000RAW"):
    def edit(header):
        target = header
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value
    return edit


# ------------------------------------------------------------------------------------------------ strict JSON


@pytest.mark.parametrize("text, message", [
    ('{"dt": NaN}', "literal NaN"), ('{"dt": Infinity}', "literal Infinity"), ('[-Infinity]', "literal -Infinity"),
    ('{"dt": 1e400}', "overflows a float64"), ('[' + "9" * 5000 + ']', "integer of 5000 digits"),
    ("[" * 100_000 + "]" * 100_000, "nested 100000 levels deep"), ('{"a": 1, "a": 2}', "the key 'a' twice"),
    (b'{"a": "\xff"}', "not UTF-8"), ("{not json", "not valid JSON"),
])
def test_strict_json_refuses_what_strict_json_does_not_have(text, message):
    with pytest.raises(InvalidInput, match=message):
        strictjson.loads(text, "doc")


strict_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**62, 2**62) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=30)


@settings(max_examples=200, deadline=None)
@given(strict_values)
def test_strict_json_reads_every_strict_document_exactly(value):
    assert strictjson.loads(json.dumps(value), "doc") == value


def test_nesting_depth_ignores_brackets_inside_strings():
    assert strictjson.nesting_depth('{"a": "[[[[{{{{", "b": [[1]]}') == 3
    assert strictjson.loads(json.dumps({"s": "[" * 10_000}), "doc") == {"s": "[" * 10_000}


# ------------------------------------------------------------------------------------------------ archive limits


def test_declared_sizes_above_the_limit_are_refused_before_reading(files, tmp_path):
    path = edited(files["skill"], tmp_path / "huge.skill",
                  set_field("arrays", "model/init", "shape", value=[10**11]))
    refused(path, "skill", r"declare \d+ bytes, above the read limit of 268435456 bytes")
    with archive.read_limits(max_array_bytes=1000):
        refused(files["skill"], "skill", "above the read limit of 1000 bytes")
    assert ss.Skill.load(files["skill"]).name == "approach"


def test_limit_from_the_environment(files, monkeypatch):
    monkeypatch.setenv("SKILLSEQ_MAX_ARRAY_BYTES", "1000")
    refused(files["skill"], "skill", "above the read limit of 1000 bytes")
    monkeypatch.setenv("SKILLSEQ_MAX_ARRAY_BYTES", "lots")
    with pytest.raises(InvalidInput, match="SKILLSEQ_MAX_ARRAY_BYTES"):
        ss.Skill.load(files["skill"])


def test_an_entry_inflating_beyond_its_declared_size_is_cut_off(files, tmp_path):
    """A 10-element array whose entry holds 80 MB of zeros: the reader stops after 81 bytes of data."""
    items = entries(files["skill"])
    name = "model/init"
    declared = np.zeros(10)
    header = json.loads(items[0][1])
    header["arrays"][name] = spec(declared)
    bomb = npy(declared) + bytes(80 * 2**20)
    path = write_entries(tmp_path / "bomb.skill", [("header.json", json.dumps(header).encode())] +
                         [(n, bomb if n == name + ".npy" else d) for n, d in items[1:]])
    assert path.stat().st_size < 2**20
    start = time.perf_counter()
    refused(path, "skill", "holds more data than its shape")
    assert time.perf_counter() - start < 5


@pytest.mark.parametrize("fields, message", [({"compress_type": zipfile.ZIP_BZIP2}, "compression method 12"),
                                             ({"compress_type": zipfile.ZIP_LZMA}, "compression method 14")])
def test_unusual_compression_is_refused(files, tmp_path, fields, message):
    refused(write_entries(tmp_path / "odd.skill", entries(files["skill"]), **fields), "skill", message)


def test_encrypted_entries_are_refused(files, tmp_path):
    path = tmp_path / "locked.skill"
    path.write_bytes(fuzz.with_flag_bits(files["skill"].read_bytes(), 0x1))
    with zipfile.ZipFile(path) as container:
        assert all(info.flag_bits & 0x1 for info in container.infolist())
    refused(path, "skill", "is encrypted")


def test_a_directory_with_too_many_entries_is_refused_before_it_is_parsed(files, tmp_path):
    items = entries(files["skill"])
    path = write_entries(tmp_path / "many.skill", items + [(f"junk/{i}.npy", b"") for i in range(200)])
    with archive.read_limits(max_entries=100):
        refused(path, "skill", r"zip directory announces \d+ entries .* the limit is 100 entries")
    refused(path, "skill", "not listed in the header")


def test_entry_counts_of_the_end_record_are_not_trusted(files, tmp_path):
    data = bytearray(files["skill"].read_bytes())
    end = data.rfind(b"PK\x05\x06")
    data[end + 8:end + 12] = b"\xff\xff\xff\xff"  # 65 535 entries announced; the directory itself is intact
    path = tmp_path / "count.skill"
    path.write_bytes(bytes(data))
    assert ss.Skill.load(path).name == "approach"


def test_npy_header_must_agree_with_the_declared_dtype_and_shape(files, tmp_path):
    items = entries(files["skill"])
    path = write_entries(tmp_path / "disagree.skill", [(n, npy(np.zeros(3)) if n == "model/init.npy" else d)
                                                       for n, d in items])
    refused(path, "skill", r"'model/init' is <f8 \[3\], header says <f8 \[4\]")


# ------------------------------------------------------------------------------------------------ semantic checks


def scaled(path, name, factor):
    return {name: stored(path, name) * factor}


HEADER_CASES = [
    ("skill", ("dt",), "-1", r"dt \(seconds\): must be >= 1e-06"), ("skill", ("dt",), "0", "dt"),
    ("skill", ("dt",), "NaN", "literal NaN"), ("skill", ("dt",), "-Infinity", "literal -Infinity"),
    ("skill", ("dt",), "1e400", "overflows"), ("skill", ("dt",), '"fast"', "dt.*expected a real number"),
    ("skill", ("dt",), "null", "dt.*expected a real number"), ("skill", ("dt",), "[0.02]", "expected a real number"),
    ("skill", ("dt",), "1e308", r"dt \(seconds\): must be <= 60"),
    ("skill", ("info",), '"x"', "info: expected a mapping"), ("skill", ("name",), "7", "name: expected a string"),
    ("skill", ("model", "mean_length"), "0", "mean_length"), ("skill", ("model", "mean_length"), "-4", "mean_length"),
    ("skill", ("model", "mean_length"), "1e20", "mean_length.*expected an integer"),
    ("skill", ("model", "mean_length"), "1000000", r"mean_length \(steps\): must be an integer in 1..20000"),
    ("skill", ("model", "mean_length"), "Infinity", "literal Infinity"),
    ("skill", ("model", "frames"), '["cap", "cap"]', "names a frame twice"),
    ("skill", ("model", "frames"), "[3]", r"frames\[0\]: expected a string"),
    ("skill", ("model", "provenance"), "[]", "expected a list of 4 records"),
    ("skill", ("conditions", "final", 0), '[1e20, "g"]', "component: expected an integer"),
    ("skill", ("conditions", "final", 0), '[4294967296, "g"]', "component: must be an integer in 0..2147483647"),
    ("task", ("options", "anchors"), '"abc"', "anchors: expected a mapping"),
    ("task", ("options", "temperature"), '"x"', "temperature: expected a real number"),
    ("task", ("skills", 1, "dt"), "0.5", "differ from the task's dt"),
    ("task", ("skills",), "[]", "non-empty list"),
    ("demos", ("demonstrations", 0, "dt"), "-1", "dt"), ("demos", ("demonstrations", 0, "label"), "5", "label"),
    ("demos", ("demonstrations", 0, "n_samples"), "2.5", "n_samples: expected an integer"),
    ("demos", ("demonstrations", 0, "objects"), '"cap"', "objects: expected a list of names"),
]


@pytest.mark.parametrize("kind, keys, raw, message", HEADER_CASES)
def test_bad_header_fields_are_refused_naming_the_field(files, tmp_path, kind, keys, raw, message):
    path = edited(files[kind], tmp_path / f"bad.{kind}", set_field(*keys), raw=raw)
    refused(path, kind, message)


def test_a_record_count_that_disagrees_with_the_arrays_is_refused(files, tmp_path):
    path = edited(files["demos"], tmp_path / "fewer.demos", lambda h: h["demonstrations"].pop())
    refused(path, "demos", r"holds arrays no record uses \(the header lists 2 demonstrations\): \['demo2/")


@pytest.mark.parametrize("kind", ["skill", "task"])
def test_arrays_no_record_uses_are_refused(files, tmp_path, kind):
    path = edited(files[kind], tmp_path / f"extra.{kind}", arrays={"model/extra": np.zeros(3)})
    refused(path, kind, r"holds arrays no record uses: \['model/extra'\]")


ARRAY_CASES = [
    ("skill", "model/duration_mean", lambda a: a * 0, r"duration_mean must be in 1..20000 steps"),
    ("skill", "model/duration_mean", lambda a: -a, "duration_mean"),
    ("skill", "model/duration_std", lambda a: a * 1e-9, "duration_std"),
    ("skill", "model/trans", lambda a: a * 3, "outside \\[0, 1\\]|sum to"),
    ("skill", "model/factor_frames", lambda a: a.astype(float), "factor_frames: expected an integer dtype"),
    ("skill", "model/factor_frames", lambda a: a + 5, "indices outside"),
    ("skill", "model/factor_covariances", lambda a: a.astype(complex), "expected a real floating dtype"),
    ("skill", "model/factor_covariances", lambda a: -a, "not symmetric positive definite"),
    ("skill", "model/factor_covariances", lambda a: a * 1e-20, "not symmetric positive definite within the limits"),
    ("skill", "model/factor_means", lambda a: a * 1e150, "coordinates beyond|non-unit"),
    ("skill", "model/init", lambda a: a[:-1], r"expected shape \(3, \*\)|expected shape"),
    ("skill", "conditions/final/means", lambda a: a.astype(bool), "real floating dtype"),
    ("task", "junctions/0/log_weights", lambda a: np.abs(a) + 1, "log_weights must be log-probabilities"),
    ("task", "junctions/0/costs", lambda a: a * np.nan, "costs hold non-finite"),
    ("task", "junctions/0/final", lambda a: a[::-1] + 100, "ascending component indices"),
    ("task", "junctions/0/initial", lambda a: a + 1, "are not the initial components"),
    ("demos", "demo0/robot", lambda a: a.astype(complex), "real floating dtype"),
    ("demos", "demo0/robot", lambda a: a[:-1], "expected shape"),
]


@pytest.mark.parametrize("kind, name, change, message", ARRAY_CASES)
def test_bad_array_content_is_refused_naming_the_array(files, tmp_path, kind, name, change, message):
    with np.errstate(all="ignore"):
        array = change(stored(files[kind], name))
    refused(edited(files[kind], tmp_path / f"bad.{kind}", arrays={name: array}), kind, message)


@pytest.mark.parametrize("dtype", ["<f2", "<f4", ">f8"])
def test_other_real_float_dtypes_load_as_float64(files, tmp_path, dtype):
    name = "model/factor_covariances"
    array = stored(files["skill"], name).astype(dtype)
    path = edited(files["skill"], tmp_path / "f.skill", arrays={name: array})
    try:
        skill = ss.Skill.load(path)
    except InvalidModelFile as exc:  # float16 may round a variance below the eigenvalue floor: refused by name
        assert dtype == "<f2" and "factor_covariances" in str(exc)
        return
    assert skill.model.factor_covariances.dtype == np.float64
    np.testing.assert_array_equal(skill.model.factor_covariances, array.astype(np.float64))


# ------------------------------------------------------------------------------------------------ saving


def test_overwrite_keeps_the_mode_and_writes_through_a_symlink(files, tmp_path):
    skill = ss.Skill.load(files["skill"])
    target = skill.save(tmp_path / "private.skill")
    target.chmod(0o600)
    skill.save(target)
    assert target.stat().st_mode & 0o777 == 0o600
    link = tmp_path / "link.skill"
    link.symlink_to(target)
    before = target.stat().st_mtime_ns
    time.sleep(0.01)
    skill.save(link)
    assert link.is_symlink() and target.stat().st_mtime_ns > before
    assert target.stat().st_mode & 0o777 == 0o600


def test_stale_temporary_files_of_killed_writers_are_removed_by_the_next_save(files, tmp_path):
    dead = 2**22 + 12345  # above any pid Linux hands out (pid_max is at most 2**22)
    stale = tmp_path / f".other.skill.{dead}-0123456789ab.tmp"
    alive = tmp_path / f".other.skill.{os.getppid()}-0123456789ab.tmp"
    unrelated = tmp_path / "notes.tmp"
    for path in (stale, alive, unrelated):
        path.write_bytes(b"partial")
    ss.Skill.load(files["skill"]).save(tmp_path / "new.skill")
    assert not stale.exists() and alive.exists() and unrelated.exists()


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_a_signal_during_a_save_removes_the_temporary_file(tmp_path, signal_name):
    # a process started in the background by a shell inherits SIGINT ignored; the child handles it as an
    # interactive Python does (KeyboardInterrupt), whatever started this test run
    script = textwrap.dedent(f"""
        import signal
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import numpy as np
        from skillseq import archive
        data = np.random.default_rng(0).normal(size=(8_000_000,))
        while True:
            archive.write_archive({str(tmp_path / 'big.skill')!r}, "skill", 1, {{}}, {{"a": data}})
    """)
    child = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
                             stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".big.skill.*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert list(tmp_path.glob(".big.skill.*.tmp")), "the child never started writing"
    child.send_signal(getattr(signal, signal_name))
    assert child.wait(timeout=60) != 0
    assert list(tmp_path.glob("*.tmp")) == [] and [p.name for p in tmp_path.iterdir()] in ([], ["big.skill"])


# ------------------------------------------------------------------------------------------------ public API


def demo_robot(n=5):
    return synthetic.approach_demonstrations(1, seed=0, n_samples=n)[0].robot


API_CASES = [
    (lambda: ss.Demonstration(demo_robot(), dt="0.02"), InvalidDemonstration, "dt .*expected a real number"),
    (lambda: ss.Demonstration(demo_robot(), objects=None), InvalidDemonstration, "objects: expected a mapping"),
    (lambda: ss.Demonstration(demo_robot(), objects={"cap": "abc"}), InvalidDemonstration, "expected an array"),
    (lambda: ss.Demonstration(demo_robot(), label=3, dt=0.02), InvalidDemonstration, "label: expected a string"),
    (lambda: ss.Demonstration(demo_robot() * 1e150), InvalidDemonstration, "exceeds the coordinate limit"),
    (lambda: ss.Demonstration(demo_robot().astype(complex)), InvalidDemonstration, "expected real numbers"),
    (lambda: ss.State(demo_robot()[0], objects="abc"), InvalidInput, "state.objects: expected a mapping"),
    (lambda: ss.State(demo_robot()[0], objects=[("cap", [0, 0, 0, 1, 0, 0, 0])]), InvalidInput, "expected a mapping"),
    (lambda: ss.State(demo_robot()[0], objects={3: [0, 0, 0, 1, 0, 0, 0]}), InvalidInput, "object name"),
    (lambda: ss.State("robot"), InvalidInput, "state.robot: expected an array"),
]


@pytest.mark.parametrize("call, error, message", API_CASES)
def test_bad_constructor_arguments_are_named(call, error, message):
    with pytest.raises(error, match=message):
        call()


@pytest.mark.parametrize("arguments, message", [
    ({"n_components": True}, "n_components: expected an integer"), ({"n_components": 2.0}, "n_components"),
    ({"seed": None}, "seed: expected an integer"), ({"seed": -1}, r"seed: must be an integer in 0\.\."),
    ({"branches": "2"}, "branches"), ({"frames": "cap "}, "frame"),
    ({"options": None}, "options: expected a LearningOptions"),
])
def test_bad_learning_arguments_are_named(files, arguments, message):
    demos = ss.load_demonstrations(files["demos"])
    call = {"name": "x", "demonstrations": demos, "frames": ["cap"], "n_components": 3, **arguments}
    with pytest.raises(SkillseqError, match=message):
        ss.Skill.learn(**call)


def test_demonstrations_given_as_an_array_are_refused(files):
    with pytest.raises(InvalidDemonstration, match="expected a list of skillseq.Demonstration, got ndarray"):
        ss.Skill.learn("x", np.zeros((3, 40, 8)), ["cap"], 3)


@pytest.mark.parametrize("options, message", [
    ({"max_iterations": 0}, "max_iterations"), ({"tol": float("nan")}, "tol: expected a finite number"),
    ({"tol": "x"}, "tol: expected a real number"), ({"regularization": np.zeros(7)}, "regularization"),
    ({"min_duration_std": 0.0}, "min_duration_std"),
])
def test_bad_learning_options_are_named(options, message):
    with pytest.raises(InvalidInput, match=message):
        ss.LearningOptions(**options)


@pytest.mark.parametrize("horizon", [float("nan"), float("inf"), "abc", 10**9, 2.7, True, 0])
def test_bad_horizons_name_the_limit(files, horizon):
    skill, task = ss.Skill.load(files["skill"]), ss.Task.load(files["task"])
    for call in (skill.reproduce, skill.plan, task.plan):
        with pytest.raises(InvalidInput, match="horizon: .*at most MAX_HORIZON = 20000"):
            call(files["state"], horizon=horizon)


def test_a_dict_is_not_a_state(files):
    skill = ss.Skill.load(files["skill"])
    with pytest.raises(InvalidInput, match="state: expected a skillseq.State, got dict"):
        skill.reproduce({"robot": files["state"].robot})


@pytest.mark.parametrize("options, message", [
    ({"anchors": "abc"}, "anchors: expected a mapping"), ({"temperature": "x"}, "temperature: expected a real"),
    ({"temperature": float("nan")}, "temperature: expected a finite"), ({"prune_below": None}, "prune_below"),
    ({"anchors": {"cap": 3}}, "anchors\\['cap'\\]: expected a string"),
])
def test_bad_composition_options_are_named(options, message):
    with pytest.raises(InvalidInput, match=message):
        ss.CascadeOptions(**options)


def test_compose_needs_a_list_of_skills(files):
    with pytest.raises(InvalidInput, match="skills must be a list"):
        ss.Task.compose(ss.Skill.load(files["skill"]))


# ------------------------------------------------------------------------------------------------ command line


def cli(capsys, *arguments) -> str:
    status = main([str(a) for a in arguments])
    error = capsys.readouterr().err
    assert status == 2, error
    assert error.startswith("skillseq: error: ") and error.count("\n") == 1, error
    return error


def test_argparse_errors_are_one_line(capsys):
    assert "unrecognized arguments: --bogus" in cli(capsys, "show", "x.skill", "--bogus")
    assert "required: --name" in cli(capsys, "learn", "d.demos", "--frames", "cap", "--components", "3", "-o", "x")
    assert "invalid int value: 'three'" in cli(capsys, "plan", "t.task", "--state", "s", "--horizon", "three")
    assert "invalid choice" in cli(capsys, "fly")


def test_bad_state_files_are_one_line(files, capsys, tmp_path):
    task = files["task"]
    cases = {"latin1.json": b'{"robot": "\xe9"}', "deep.json": b"[" * 100_000 + b"]" * 100_000,
             "list.json": json.dumps({"robot": files["state"].robot.tolist(), "objects": [[0, 0, 0, 1, 0, 0, 0]]}).encode(),
             "nan.json": b'{"robot": [NaN, 0, 0, 1, 0, 0, 0, 0]}'}
    messages = {"latin1.json": "not UTF-8", "deep.json": "nested 100000 levels", "list.json": "expected a mapping",
                "nan.json": "literal NaN"}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        assert messages[name] in cli(capsys, "plan", task, "--state", tmp_path / name)


def test_huge_horizon_and_negative_seed_are_one_line(files, capsys, tmp_path):
    assert "MAX_HORIZON = 20000" in cli(capsys, "plan", files["task"], "--state", files["folder"] / "state.json",
                                        "--horizon", 1_000_000_000)
    assert "seed: must be an integer in 0.." in cli(capsys, "learn", files["demos"], "--name", "x", "--frames", "cap",
                                                    "--components", 3, "--branches", 2, "--seed", -1,
                                                    "-o", tmp_path / "x.skill")


@pytest.mark.parametrize("raw", ["-1", "NaN"])
def test_show_and_compose_refuse_a_skill_with_a_bad_dt(files, capsys, tmp_path, raw):
    bad = edited(files["skill"], tmp_path / "bad.skill", set_field("dt"), raw=raw)
    assert "bad.skill" in cli(capsys, "show", bad)
    assert "bad.skill" in cli(capsys, "compose", bad, "-o", tmp_path / "t.task")
    assert not (tmp_path / "t.task").exists()


def test_show_refuses_hostile_files_in_one_line(files, capsys, tmp_path):
    (tmp_path / "text.skill").write_text("hello")
    (tmp_path / "folder.skill").mkdir()
    assert "not a zip archive" in cli(capsys, "show", tmp_path / "text.skill")
    assert "not a regular file" in cli(capsys, "show", tmp_path / "folder.skill")
    assert "is a skillseq 'demonstrations' file" in cli(capsys, "show", files["demos"])


def test_an_output_folder_that_is_a_file_is_one_line(capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    assert "exists and is not a directory" in cli(capsys, "demo", "--out", tmp_path / "file")
    assert "exists and is not a directory" in cli(capsys, "demos", "generate", "--skill", "grasp", "--count", 1,
                                                  "--out", tmp_path / "file")


@pytest.mark.parametrize("content, message", [
    ("[]", "expected a mapping"), ('{"tasks": {}, "goals": {}, "labels": {}}', "no task file for"),
    ('{"tasks": {"a1": "missing.task"}, "goals": {}, "labels": {}}', "missing.task: no such file"),
    ("{", "not valid JSON"), ('{"tasks": 3, "goals": {}, "labels": {}}', "tasks: expected a mapping"),
])
def test_run_on_a_corrupt_report_folder_is_one_line(capsys, tmp_path, content, message):
    pytest.importorskip("mujoco")
    (tmp_path / "trial_inputs.json").write_text(content)
    assert message in cli(capsys, "run", tmp_path, "--sequence", "a1")


def test_plans_whose_work_exceeds_the_limit_are_refused(files):
    """A model with durations of thousands of steps at the horizon limit would plan for minutes."""
    from skillseq.planning.plan import MAX_PLAN_WORK

    model = ss.Task.load(files["task"]).model
    k = model.n_components
    slow = ss.TPHSMM(frames=model.frames, factor_frames=model.factor_frames, factor_means=model.factor_means,
                     factor_covariances=model.factor_covariances, init=model.init, trans=model.trans, exit=model.exit,
                     duration_mean=np.full(k, 15_000.0), duration_std=np.full(k, 5_000.0), mean_length=20_000)
    skill = ss.Skill(name="slow", model=slow)
    assert 20_000 * k * 20_000 > MAX_PLAN_WORK
    with pytest.raises(InvalidInput, match=r"T·K·D = .* above the limit MAX_PLAN_WORK = 2.5e\+09"):
        skill.plan(files["state"])
