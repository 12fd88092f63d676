"""The skillseq archive container: exact round trip, atomic writes, and every bad file rejected clearly."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

import skillseq
from skillseq import archive
from skillseq.errors import InvalidInput, InvalidModelFile

HEADER = {"name": "grasp", "frames": ["cap", "g"], "n_components": 28, "dt": 0.02, "label": None,
          "nested": {"branches": [[0, 1], [2]], "ok": True}, "unicode": "Öse ∘ S³"}


def sample_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    return {
        "means": rng.normal(size=(4, 8)),
        "covariances/0": rng.normal(size=(7, 7)).astype(np.float32),
        "durations": np.arange(12, dtype=np.int64).reshape(3, 4),
        "small_ints": np.array([1, 2, 250], dtype=np.uint8),
        "int32": np.array([-5, 7], dtype=np.int32),
        "mask": np.array([True, False, True]),
        "complex": np.array([1 + 2j, -3j]),
        "big_endian": np.arange(3, dtype=">f8"),
        "scalar": np.array(3.5),
        "empty": np.zeros((0, 3)),
        "strided": np.arange(20.0).reshape(4, 5)[:, ::2],  # not contiguous
        "demo0/object/cap lid": np.ones((2, 7)),
    }


def write_sample(path: Path, kind: str = "skill", version: int = 1) -> Path:
    return archive.write_archive(path, kind, version, HEADER, sample_arrays())


def rewrite(source: Path, target: Path, change) -> Path:
    """Copy a zip entry by entry; ``change(name, data)`` returns new bytes, or None to drop the entry."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for info in old.infolist():
            data = change(info.filename, old.read(info))
            if data is not None:
                new.writestr(info.filename, data)
    return target


def edit_header(source: Path, target: Path, edit) -> Path:
    def change(name, data):
        if name != archive.HEADER_ENTRY:
            return data
        header = json.loads(data)
        edit(header)
        return json.dumps(header).encode()
    return rewrite(source, target, change)


def expect_invalid(path: Path, pattern: str, kind: str = "skill", max_version: int = 1) -> str:
    with pytest.raises(InvalidModelFile, match=pattern) as info:
        archive.read_archive(path, kind, max_version)
    assert str(path) in str(info.value), "the message must name the file"
    return str(info.value)


# ------------------------------------------------------------------------- round trip


def test_exact_round_trip(tmp_path):
    path = write_sample(tmp_path / "a.skill")
    header, arrays = archive.read_archive(path, "skill", 1)
    assert header == {**HEADER, "format": "skillseq", "kind": "skill", "version": 1,
                      "skillseq_version": skillseq.__version__}
    expected = sample_arrays()
    assert list(arrays) == list(expected)
    for name, array in expected.items():
        assert arrays[name].dtype == array.dtype, name
        assert arrays[name].shape == array.shape, name
        np.testing.assert_array_equal(arrays[name], array)


def test_older_versions_are_read_and_reported(tmp_path):
    path = write_sample(tmp_path / "a.skill", version=2)
    header, _ = archive.read_archive(path, "skill", 5)
    assert header["version"] == 2


def test_layout_is_a_deterministic_npz(tmp_path):
    """header.json comes first, arrays are <name>.npy entries (np.load can list them), bytes are reproducible."""
    first = write_sample(tmp_path / "a.skill")
    second = write_sample(tmp_path / "b.skill")
    assert first.read_bytes() == second.read_bytes()
    with zipfile.ZipFile(first) as container:
        assert container.namelist()[0] == "header.json"
        table = json.loads(container.read("header.json"))["arrays"]
    assert table["means"]["shape"] == [4, 8] and table["means"]["dtype"] == "<f8"
    with np.load(first, allow_pickle=False) as npz:
        np.testing.assert_array_equal(npz["durations"], sample_arrays()["durations"])


def test_replaces_an_existing_file(tmp_path):
    path = write_sample(tmp_path / "a.skill")
    archive.write_archive(path, "skill", 1, {"name": "new"}, {"x": np.zeros(2)})
    header, arrays = archive.read_archive(path, "skill", 1)
    assert header["name"] == "new" and list(arrays) == ["x"]


# ------------------------------------------------------------------------- atomicity


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_crash_at_rename_keeps_the_old_file(tmp_path, monkeypatch):
    path = write_sample(tmp_path / "a.skill")
    before = path.read_bytes()

    def crash(src, dst):
        raise OSError("simulated crash")
    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated crash"):
        archive.write_archive(path, "skill", 1, {"name": "new"}, {"x": np.zeros(3)})
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_crash_while_writing_an_array_keeps_the_old_file(tmp_path, monkeypatch, error):
    path = write_sample(tmp_path / "a.skill")
    before = path.read_bytes()
    real_write = np.lib.format.write_array
    calls = []

    def failing_write(stream, array, **kwargs):
        calls.append(1)
        if len(calls) == 2:  # the first array is written, the second fails half-way
            stream.write(b"\x93NUMPY partial")
            raise error("disk on fire")
        return real_write(stream, array, **kwargs)
    monkeypatch.setattr(np.lib.format, "write_array", failing_write)
    with pytest.raises(error):
        archive.write_archive(path, "skill", 1, HEADER, {"a": np.zeros(3), "b": np.ones(3)})
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_crash_leaves_no_file_when_there_was_none(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "replace", lambda src, dst: (_ for _ in ()).throw(OSError("boom")))
    with pytest.raises(OSError):
        write_sample(tmp_path / "a.skill")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix", reason="umask semantics")
def test_new_file_gets_normal_permissions(tmp_path):
    old_mask = os.umask(0o022)
    try:
        path = write_sample(tmp_path / "a.skill")
    finally:
        os.umask(old_mask)
    assert path.stat().st_mode & 0o777 == 0o644


# ------------------------------------------------------------------------- bad input on write


@pytest.mark.parametrize("arrays, pattern", [
    ({"x": np.array([1, "a", None], dtype=object)}, "object dtype"),
    ({"x": np.array(["abc"])}, "dtype"),
    ({"x": np.zeros(2, dtype=[("a", "f8")])}, "dtype"),
    ({"../evil": np.zeros(2)}, "invalid array name"),
    ({"": np.zeros(2)}, "invalid array name"),
    ({"a//b": np.zeros(2)}, "invalid array name"),
    ({"a\\b": np.zeros(2)}, "invalid array name"),
])
def test_write_rejects_bad_arrays_and_writes_nothing(tmp_path, arrays, pattern):
    with pytest.raises(InvalidInput, match=pattern):
        archive.write_archive(tmp_path / "a.skill", "skill", 1, {}, arrays)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind, version, header, pattern", [
    ("skill", 1, {"version": 3}, "reserved"),
    ("skill", 1, {"x": float("nan")}, "strict JSON"),
    ("skill", 1, {"x": np.int64(3)}, "strict JSON"),
    ("skill", 1, {"x": {1: "a"}}, "non-string key"),
    ("skill", 0, {}, "version"),
    ("skill", True, {}, "version"),
    ("Skill!", 1, {}, "kind"),
])
def test_write_rejects_bad_header(tmp_path, kind, version, header, pattern):
    with pytest.raises(InvalidInput, match=pattern):
        archive.write_archive(tmp_path / "a.skill", kind, version, header, {})
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------- bad files on read


def test_missing_file(tmp_path):
    expect_invalid(tmp_path / "nothing.skill", "no such file")


def test_directory_is_not_a_file(tmp_path):
    expect_invalid(tmp_path, "not a regular file")


def test_text_file_is_foreign(tmp_path):
    path = tmp_path / "notes.skill"
    path.write_text("these are not the skills you are looking for\n")
    expect_invalid(path, "not a zip archive")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.skill"
    path.write_bytes(b"")
    expect_invalid(path, "empty file")


def test_plain_npz_is_foreign(tmp_path):
    path = tmp_path / "plain.npz"
    np.savez(path, means=np.zeros((2, 8)))
    expect_invalid(path, r"missing header\.json \(a plain numpy \.npz")


def test_pickle_npz_is_refused(tmp_path):
    """An npz with an object array (pickled) is foreign and never unpickled."""
    path = tmp_path / "pickled.npz"
    np.savez(path, evil=np.array([{"a": 1}, None], dtype=object))
    expect_invalid(path, "missing header")


def test_archive_with_pickled_array_entry_is_refused(tmp_path):
    """A skillseq header whose array entry was replaced by a pickled object array."""
    good = write_sample(tmp_path / "good.skill")
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, means=np.array([{"a": 1}, None], dtype=object))
    with zipfile.ZipFile(pickled) as container:
        evil = container.read("means.npy")
    bad = rewrite(good, tmp_path / "bad.skill", lambda n, d: evil if n == "means.npy" else d)
    expect_invalid(bad, "object dtype")
    # ... and a header that itself declares an object dtype.
    declared = edit_header(bad, tmp_path / "declared.skill",
                           lambda h: h["arrays"]["means"].update(dtype="|O"))
    expect_invalid(declared, "object dtype")


def test_truncated_copy(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    data = good.read_bytes()
    for keep in (len(data) // 2, len(data) - 10, 30):
        path = tmp_path / f"truncated{keep}.skill"
        path.write_bytes(data[:keep])
        expect_invalid(path, "truncated or corrupt")


def test_flipped_byte_in_array_data(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    with zipfile.ZipFile(good) as container:
        info = container.getinfo("means.npy")
    data = bytearray(good.read_bytes())
    # Local file header: 30 bytes + name + extra field, then the compressed data.
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    middle = start + info.compress_size // 2
    data[middle] ^= 0xFF
    path = tmp_path / "flipped.skill"
    path.write_bytes(bytes(data))
    message = expect_invalid(path, "corrupt")
    assert "means" in message


def test_checksum_mismatch(tmp_path):
    """Consistent zip (valid CRC) whose array content differs from the header's SHA-256."""
    good = write_sample(tmp_path / "good.skill")

    def change(name, data):
        if name != "means.npy":
            return data
        stream = __import__("io").BytesIO()
        np.lib.format.write_array(stream, sample_arrays()["means"] + 1e-12)
        return stream.getvalue()
    path = rewrite(good, tmp_path / "tampered.skill", change)
    expect_invalid(path, r"'means' is corrupt \(SHA-256")


def test_header_missing(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = rewrite(good, tmp_path / "noheader.skill", lambda n, d: None if n == "header.json" else d)
    expect_invalid(path, r"missing header\.json")


def test_header_not_json(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = rewrite(good, tmp_path / "badjson.skill", lambda n, d: b"{not json" if n == "header.json" else d)
    expect_invalid(path, "not valid JSON")
    path = rewrite(good, tmp_path / "badutf8.skill", lambda n, d: b"\xff\xfe" if n == "header.json" else d)
    expect_invalid(path, "not valid JSON")
    path = rewrite(good, tmp_path / "list.skill", lambda n, d: b"[1, 2]" if n == "header.json" else d)
    expect_invalid(path, "JSON object")


def test_foreign_format(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = edit_header(good, tmp_path / "foreign.skill", lambda h: h.update(format="otherlib"))
    expect_invalid(path, "not a skillseq file.*'otherlib'")


def test_wrong_kind(tmp_path):
    path = write_sample(tmp_path / "demos.demos", kind="demonstrations")
    message = expect_invalid(path, "'demonstrations' file, expected a 'skill' file")
    assert "demonstrations" in message


def test_newer_version(tmp_path):
    path = write_sample(tmp_path / "future.skill", version=3)
    message = expect_invalid(path, "version 3 is newer", max_version=2)
    assert "up to version 2" in message and skillseq.__version__ in message


@pytest.mark.parametrize("version", ["2", 0, None, True])
def test_bad_version_field(tmp_path, version):
    good = write_sample(tmp_path / "good.skill")
    path = edit_header(good, tmp_path / "badversion.skill", lambda h: h.update(version=version))
    expect_invalid(path, "version must be an integer")


def test_missing_array(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = rewrite(good, tmp_path / "missing.skill", lambda n, d: None if n == "durations.npy" else d)
    expect_invalid(path, r"missing from the archive: \['durations'\]")


def test_extra_array(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = edit_header(good, tmp_path / "extra.skill", lambda h: h["arrays"].pop("mask"))
    expect_invalid(path, r"not listed in the header: \['mask'\]")
    with zipfile.ZipFile(path, "a") as container:
        container.writestr("README.txt", "hello")
    expect_invalid(path, "not listed in the header")


def test_header_array_table_mismatch(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = edit_header(good, tmp_path / "shape.skill", lambda h: h["arrays"]["means"].update(shape=[8, 4]))
    expect_invalid(path, "'means' is <f8 \\[4, 8\\], header says <f8 \\[8, 4\\]")
    path = edit_header(good, tmp_path / "notable.skill", lambda h: h.update(arrays=[]))
    expect_invalid(path, "'arrays' must be an object")
    path = edit_header(good, tmp_path / "spec.skill", lambda h: h["arrays"]["means"].pop("sha256"))
    expect_invalid(path, "needs 'dtype', 'shape' and 'sha256'")


def test_array_entry_not_npy(tmp_path):
    good = write_sample(tmp_path / "good.skill")
    path = rewrite(good, tmp_path / "garbage.skill", lambda n, d: b"garbage" if n == "means.npy" else d)
    expect_invalid(path, "'means' is not a valid .npy entry")
