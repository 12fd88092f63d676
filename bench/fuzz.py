"""Seeded fuzzing of skillseq's file readers: mutated ``.demos``, ``.skill`` and ``.task`` files, each loaded
(and, when accepted, used) in a memory- and time-limited child process; prints a markdown table.

For every format a small valid file is made once (synthetic demonstrations, a skill learned from them, a
two-skill task). Every case copies it and applies one seeded mutation:

* **bytes** — flipped, zeroed or inserted bytes, truncation, appended junk (mostly caught by the zip's CRCs);
* **header** — one value of ``header.json`` replaced by a hostile one (NaN/Infinity literals, 1e400, a
  5 000-digit integer, 100 000 levels of nesting, wrong types, negative, zero, huge, empty), a key removed or
  added, a list entry dropped or repeated; the arrays and their checksums stay valid, so the loaders'
  field checks are what is tested;
* **array** — one array's values (NaN, ±inf, huge, tiny, negative), dtype (float16, float32, complex,
  integer, bool, big-endian), shape (a row more or less, transposed, empty) or an object (pickle) array,
  with the header's dtype, shape and SHA-256 updated to match, so the semantic checks are what is tested;
* **zip** — encryption flag, bzip2/lzma entries, duplicate, stray, missing or reordered entries, an end
  record announcing 65 535 entries, and two zip bombs: an array declaring 300 MB of zeros with a correct
  checksum, and a 10-element array whose entry inflates to 300 MB.

Each file is loaded in a child process limited by ``resource.setrlimit`` (address space ``--memory`` GiB,
CPU time) and a wall-clock limit per file (``--timeout``). Outcomes:

* *rejected*: a :class:`skillseq.errors.SkillseqError`;
* *accepted*: loaded, checked by this file's own validity oracle (written from docs/file-formats.md, not
  with the library's checks) and used (``reproduce`` / ``plan`` from a fixed state; finite output);
* *invalid accepted*: loaded although the oracle finds it invalid, or its use gives non-finite output;
* *crash*: any other exception while loading or using it (also ``MemoryError`` from the limit);
* *hang*: no answer within the time limit, or ended by the CPU-time limit (the child is killed and a new one
  goes on). A file that hung or killed its child is tried again alone in a fresh child: only a repeat
  counts; one that then answers is listed as a *stall not reproduced* (a niced child on a loaded machine
  can go without CPU for that long).

Run: ``nice .venv/bin/python bench/fuzz.py [--count 10000] [--seed 0]`` (about 20 minutes for 3 × 10 000 on
one core). ``tests/test_fuzz.py`` runs a few hundred per format in ``make test``.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import io
import json
import os
import random
import resource
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np

FORMATS = ("demos", "skill", "task")
HEADER = "header.json"
FAMILIES = (("bytes", 0.2), ("header", 0.4), ("array", 0.3), ("zip", 0.1))

# Values a hostile header may hold; RAW texts are spliced into the JSON text as they are.
HOSTILE_VALUES = [-1, 0, 1, 2.5, -0.0, 1e20, 1e308, 1e-320, True, False, None, "", "abc", "x" * 10_000, [], [1, 2],
                  ["a", "a"], {}, {"a": 1}, 2**63, -(2**63) - 1, 10**30, [[[[[]]]]], 0.02, -0.02, 100000]
RAW_VALUES = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "9" * 5000, "[" * 100_000 + "]" * 100_000,
              '{"a":' * 20_000 + "1" + "}" * 20_000, "1" + "0" * 400 + ".5"]
HOSTILE_FLOATS = [np.nan, np.inf, -np.inf, -1.0, 0.0, 1e300, -1e300, 1e-300, 2.0, 1e7, 0.5, -1e-9, 1e13]
DTYPES = ["<f2", "<f4", "<c16", "<i8", "|b1", ">f8", "|u1", "<f16", "<i4"]


# ------------------------------------------------------------------------------------------------
# the valid files every case starts from


def make_seed_files(folder: Path) -> dict[str, Path]:
    """One small valid file per format (deterministic)."""
    import skillseq as ss
    from skillseq import synthetic

    demos = synthetic.approach_demonstrations(3, seed=0, n_samples=40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a small K-for-the-data warning: the seed file only needs to be valid
        skill = ss.Skill.learn("approach", demos, ["cap"], 4, seed=0)
    task = ss.Task.compose([skill, skill])
    return {"demos": ss.save_demonstrations(folder / "seed.demos", demos),
            "skill": skill.save(folder / "seed.skill"), "task": task.save(folder / "seed.task")}


def usage_state():
    """The state every accepted skill and task is reproduced / planned from."""
    import skillseq as ss
    from skillseq import synthetic

    return synthetic.approach_demonstrations(1, seed=5, n_samples=40)[0].state_at(0), ss


# ------------------------------------------------------------------------------------------------
# mutations


def read_zip(data: bytes) -> list[tuple[zipfile.ZipInfo, bytes]]:
    with zipfile.ZipFile(io.BytesIO(data)) as container:
        return [(info, container.read(info)) for info in container.infolist()]


def write_zip(entries, compress_type=zipfile.ZIP_DEFLATED, flag_bits: int = 0) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as container:
        for name, content in entries:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = compress_type
            container.writestr(info, content)
    return with_flag_bits(buffer.getvalue(), flag_bits) if flag_bits else buffer.getvalue()


def with_flag_bits(data: bytes, bits: int) -> bytes:
    """The zip with ``bits`` set in every entry's general-purpose flags, local and central headers
    (zipfile resets the flags it writes)."""
    import struct

    patched = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as container:
        infos = container.infolist()
    end = patched.rfind(b"PK\x05\x06")
    position = struct.unpack("<I", patched[end + 16:end + 20])[0]
    for info in infos:
        patched[info.header_offset + 6] |= bits
        patched[position + 8] |= bits
        lengths = struct.unpack("<HHH", patched[position + 28:position + 34])
        position += 46 + sum(lengths)
    return bytes(patched)


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def spec(array: np.ndarray) -> dict:
    contiguous = np.ascontiguousarray(array)
    return {"dtype": array.dtype.str, "shape": list(array.shape),
            "sha256": hashlib.sha256(contiguous.reshape(-1).view(np.uint8)).hexdigest()}


def json_paths(value, prefix=()):
    """Every path into a JSON value (dict keys and list indices)."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from json_paths(item, prefix + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value[:50]):
            yield from json_paths(item, prefix + (index,))


def mutate_bytes(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    data = bytearray(data)
    kind = rng.choice(["flip", "zero", "insert", "truncate", "append", "flip-many"])
    if kind in ("flip", "flip-many"):
        for _ in range(1 if kind == "flip" else rng.randint(2, 50)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == "zero":
        start = rng.randrange(len(data))
        length = min(rng.randint(1, 200), len(data) - start)
        data[start:start + length] = bytes(length)
    elif kind == "insert":
        position = rng.randrange(len(data))
        data[position:position] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    elif kind == "truncate":
        del data[rng.randrange(len(data)):]
    else:
        data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 2000)))
    return f"bytes:{kind}", bytes(data)


def mutate_header(entries, rng: random.Random) -> tuple[str, bytes]:
    header = json.loads(entries[0][1])
    paths = [path for path in json_paths(header) if path]
    path = rng.choice(paths)
    parent = header
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    operation = rng.choices(["replace", "raw", "delete", "add", "list"], [50, 20, 12, 6, 12])[0]
    raw = None
    if operation == "replace":
        parent[key] = rng.choice(HOSTILE_VALUES)
    elif operation == "raw":
        raw = rng.choice(RAW_VALUES)
        parent[key] = "\u0000RAW\u0000"
    elif operation == "delete":
        del parent[key]
    elif operation == "add":
        target = parent[key] if isinstance(parent[key], dict) else parent
        if isinstance(target, dict):
            target["junk"] = rng.choice(HOSTILE_VALUES)
        else:
            target.append(rng.choice(HOSTILE_VALUES))
    else:
        target = parent[key] if isinstance(parent[key], list) else parent
        if isinstance(target, list) and target:
            if rng.random() < 0.5:
                target.pop(rng.randrange(len(target)))
            else:
                target.append(json.loads(json.dumps(rng.choice(target))))
        elif isinstance(target, dict):
            target[key] = [target[key]]
    text = json.dumps(header)
    if raw is not None:
        text = text.replace('"\\u0000RAW\\u0000"', raw)
    label = "/".join(str(p) for p in path[:3])
    return f"header:{operation}:{label}", write_zip([(HEADER, text.encode())] + [(i.filename, d) for i, d in entries[1:]])


def mutate_array(entries, rng: random.Random) -> tuple[str, bytes]:
    header = json.loads(entries[0][1])
    index = rng.randrange(1, len(entries))
    name = entries[index][0].filename[:-4]
    array = np.lib.format.read_array(io.BytesIO(entries[index][1]))
    operation = rng.choice(["value", "value", "scale", "dtype", "shape", "pickle", "swap"])
    detail = ""
    if operation == "value" and array.size:
        array = array.astype(float) if array.dtype.kind != "f" else array.copy()
        value = rng.choice(HOSTILE_FLOATS)
        array.reshape(-1)[rng.randrange(array.size)] = value
        detail = repr(value)
    elif operation == "scale":
        factor = rng.choice([-1.0, 0.0, 1e200, 1e-200, 3.0])
        array = array * factor
        detail = repr(factor)
    elif operation == "dtype":
        detail = rng.choice(DTYPES)
        with np.errstate(all="ignore"):
            array = array.astype(detail) if detail != "<c16" else array + 1e-3j
    elif operation == "shape":
        detail = rng.choice(["drop", "add", "transpose", "flatten", "axis", "empty"])
        if detail == "drop":
            array = array[:-1]
        elif detail == "add" and array.ndim:
            array = np.concatenate([array, array[:1]])
        elif detail == "transpose":
            array = array.T.copy()
        elif detail == "flatten":
            array = array.reshape(-1)
        elif detail == "axis":
            array = array[..., None]
        else:
            array = array[:0]
    elif operation == "pickle":
        array = np.array([{"x": 1}, "payload"], dtype=object)
    elif operation == "swap":
        other = rng.randrange(1, len(entries))
        array = np.lib.format.read_array(io.BytesIO(entries[other][1]))
        detail = entries[other][0].filename
    header["arrays"][name] = spec(array) if array.dtype != object else {"dtype": "|O", "shape": list(array.shape),
                                                                         "sha256": "0" * 64}
    rewritten = [(i.filename, d) for i, d in entries]
    rewritten[0] = (HEADER, json.dumps(header).encode())
    rewritten[index] = (rewritten[index][0], npy_bytes(array))
    return f"array:{operation}:{name.split('/')[-1]}:{detail}", write_zip(rewritten)


def mutate_zip(entries, data: bytes, bombs: dict, rng: random.Random) -> tuple[str, bytes]:
    plain = [(i.filename, d) for i, d in entries]
    kind = rng.choice(["encrypted", "bzip2", "lzma", "duplicate", "stray", "missing", "reorder", "directory",
                       "bomb-declared", "bomb-inflating", "empty"])
    if kind == "encrypted":
        return f"zip:{kind}", write_zip(plain, flag_bits=0x1)
    if kind == "bzip2":
        return f"zip:{kind}", write_zip(plain, compress_type=zipfile.ZIP_BZIP2)
    if kind == "lzma":
        return f"zip:{kind}", write_zip(plain, compress_type=zipfile.ZIP_LZMA)
    if kind == "duplicate":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # zipfile warns about the very thing this case makes
            return f"zip:{kind}", write_zip(plain + [plain[rng.randrange(len(plain))]])
    if kind == "stray":
        return f"zip:{kind}", write_zip(plain + [("notes.txt", b"hello")])
    if kind == "missing":
        drop = rng.randrange(len(plain))
        return f"zip:{kind}", write_zip(plain[:drop] + plain[drop + 1:])
    if kind == "reorder":
        rng.shuffle(plain)
        return f"zip:{kind}", write_zip(plain)
    if kind == "directory":
        patched = bytearray(data)
        end = patched.rfind(b"PK\x05\x06")
        patched[end + 8:end + 12] = b"\xff\xff\xff\xff"
        return f"zip:{kind}", bytes(patched)
    if kind.startswith("bomb"):
        return f"zip:{kind}", bombs[kind]
    return f"zip:{kind}", write_zip([])


BOMB_BYTES = 300 * 2**20


@functools.cache
def deflated_zeros() -> tuple[bytes, str, int]:
    """``BOMB_BYTES`` zeros as one raw deflate stream, their SHA-256 and CRC-32 (computed once, in chunks)."""
    compressor, sha, crc = zlib.compressobj(9, zlib.DEFLATED, -15), hashlib.sha256(), 0
    chunk, parts = bytes(2**20), []
    for _ in range(BOMB_BYTES // 2**20):
        parts.append(compressor.compress(chunk))
        sha.update(chunk)
        crc = zlib.crc32(chunk, crc)
    parts.append(compressor.flush())
    return b"".join(parts), sha.hexdigest(), crc


def make_bombs(data: bytes) -> dict[str, bytes]:
    """Two zip bombs built from a valid file: an array declaring 300 MB of zeros (with their checksum) and a
    10-element array whose entry inflates to 300 MB."""
    entries = read_zip(data)
    name = entries[1][0].filename
    size = BOMB_BYTES
    deflated, digest, _ = deflated_zeros()
    bombs = {}
    for kind, declared in (("bomb-declared", size // 8), ("bomb-inflating", 10)):
        header = json.loads(entries[0][1])
        header["arrays"][name[:-4]] = {"dtype": "<f8", "shape": [declared],
                                      "sha256": digest if kind == "bomb-declared" else "0" * 64}
        npy_header = io.BytesIO()
        np.lib.format.write_array_header_1_0(npy_header, {"descr": "<f8", "fortran_order": False, "shape": (declared,)})
        bombs[kind] = _raw_zip([(HEADER, json.dumps(header).encode(), None)] +
                               [(i.filename, d, None) if i.filename != name else (name, npy_header.getvalue(), deflated)
                                for i, d in entries[1:]], size)
    return bombs


def _raw_zip(entries, bomb_size: int) -> bytes:  # noqa: C901 - one zip layout written out
    """A zip written by hand, so that an entry's deflated data can be given directly (zipfile cannot)."""
    import struct

    out, directory = io.BytesIO(), []
    for name, prefix, deflated in entries:
        if deflated is None:
            payload, crc, size = zlib.compress(prefix)[2:-4], zlib.crc32(prefix), len(prefix)
        else:
            # the .npy header, then the zeros: one raw deflate stream for both
            compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
            head = compressor.compress(prefix) + compressor.flush(zlib.Z_FULL_FLUSH)
            payload = head + deflated
            crc = _crc_after(zlib.crc32(prefix), bomb_size)
            size = len(prefix) + bomb_size
        encoded, offset = name.encode(), out.tell()
        out.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, crc, len(payload), size,
                              len(encoded), 0) + encoded + payload)
        directory.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0x21, crc, len(payload),
                                     size, len(encoded), 0, 0, 0, 0, 0, offset) + encoded)
    start = out.tell()
    out.write(b"".join(directory))
    out.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(directory), len(directory), out.tell() - start,
                          start, 0))
    return out.getvalue()


def _crc_after(crc: int, zeros: int) -> int:
    """CRC-32 continued over ``zeros`` zero bytes, in 1 MiB chunks."""
    chunk = bytes(2**20)
    for _ in range(zeros // len(chunk)):
        crc = zlib.crc32(chunk, crc)
    return zlib.crc32(bytes(zeros % len(chunk)), crc)


def mutated(data: bytes, entries, bombs: dict, rng: random.Random) -> tuple[str, bytes]:
    family = rng.choices([f for f, _ in FAMILIES], [w for _, w in FAMILIES])[0]
    if family == "bytes":
        return mutate_bytes(data, rng)
    if family == "header":
        return mutate_header(entries, rng)
    if family == "array":
        return mutate_array(entries, rng)
    return mutate_zip(entries, data, bombs, rng)


# ------------------------------------------------------------------------------------------------
# the validity oracle (from docs/file-formats.md; independent of the library's own checks)


class Invalid(Exception):
    """The oracle found an accepted object invalid."""


def require(condition, message: str) -> None:
    if not condition:
        raise Invalid(message)


def real64(array, shape=None) -> np.ndarray:
    array = np.asarray(array)
    require(array.dtype == np.float64, f"dtype {array.dtype}, expected float64")
    require(np.all(np.isfinite(array)), "non-finite values")
    if shape is not None:
        require(array.shape == shape, f"shape {array.shape}, expected {shape}")
    return array


def spd(covariances: np.ndarray) -> None:
    covariances = real64(covariances)
    if covariances.size == 0:
        return
    require(np.allclose(covariances, np.swapaxes(covariances, -1, -2), atol=1e-9), "asymmetric covariance")
    eigenvalues = np.linalg.eigvalsh(covariances)
    require(eigenvalues.min() >= 1e-12 and eigenvalues.max() <= 1e12, "covariance eigenvalues out of range")


def unit_quaternions(points: np.ndarray, tol: float) -> None:
    require(np.all(np.abs(np.linalg.norm(points[..., 3:7], axis=-1) - 1) <= tol), "non-unit quaternion")
    coordinates = np.concatenate([points[..., :3], points[..., 7:]], axis=-1)
    require(np.all(np.abs(coordinates) <= 1e6), "coordinates beyond 1e6")


def check_model(model) -> None:
    k = len(model.init)
    require(k >= 1, "no components")
    frames = model.frames
    require(all(isinstance(f, str) and f for f in frames) and len(set(frames)) == len(frames), "bad frames")
    require(isinstance(model.mean_length, int) and not isinstance(model.mean_length, bool)
            and 1 <= model.mean_length <= 20_000, "bad mean_length")
    init, trans, exit_ = real64(model.init, (k,)), real64(model.trans, (k, k)), real64(model.exit, (k,))
    require(np.all(init >= 0) and abs(init.sum() - 1) <= 1e-6, "init is not a distribution")
    require(np.all(trans >= 0) and np.all(exit_ >= 0) and np.all(np.diag(trans) == 0), "bad transitions")
    require(np.all(trans.sum(axis=1) + exit_ <= 1 + 1e-6), "transition rows sum above 1")
    mean, std = real64(model.duration_mean, (k,)), real64(model.duration_std, (k,))
    require(np.all((mean >= 1) & (mean <= 20_000)) and np.all((std >= 1e-3) & (std <= 20_000)), "bad durations")
    factor_frames = np.asarray(model.factor_frames)
    require(factor_frames.dtype.kind == "i" and factor_frames.ndim == 2 and factor_frames.shape[0] == k,
            "bad factor_frames")
    require(np.all((factor_frames >= -1) & (factor_frames < len(frames))), "factor frame out of range")
    require(np.all((factor_frames >= 0).any(axis=1)), "component without a factor")
    f = factor_frames.shape[1]
    means = real64(model.factor_means, (k, f, 8))
    used = factor_frames >= 0
    unit_quaternions(means[used], 1e-6)
    spd(real64(model.factor_covariances, (k, f, 7, 7))[used])
    require(len(model.provenance) == k, "provenance length")


def check_conditions(conditions, model) -> None:
    require(sorted(conditions.precondition) == np.flatnonzero(model.init > 0).tolist(), "preconditions")
    finals = np.flatnonzero(model.exit > 0).tolist()
    require(sorted(conditions.final) == finals and sorted(conditions.effect) == finals, "final conditions")
    entries = [(8, e) for table in (conditions.precondition, conditions.final) for by in table.values()
               for e in by.values()]
    entries += [(8 if o == "r" else 7, e) for by_o in conditions.effect.values() for o, by in by_o.items()
                for e in by.values()]
    for table in (conditions.precondition, conditions.final):
        require(all("g" in by for by in table.values()), "condition without the global frame")
    for n, entry in entries:
        mean = real64(entry.mean, (n,))
        unit_quaternions(mean, 1e-6)
        spd(real64(entry.covariance, (n - 1, n - 1)))


def check_skill(skill) -> None:
    require(isinstance(skill.name, str) and skill.name, "bad name")
    require(isinstance(skill.dt, float) and 1e-6 <= skill.dt <= 60, "bad dt")
    require(isinstance(skill.info, dict), "bad info")
    check_model(skill.model)
    if skill.conditions is not None:
        check_conditions(skill.conditions, skill.model)


def check_task(task) -> None:
    require(len(task.skills) >= 1, "no skills")
    for skill in task.skills:
        check_skill(skill)
        require(abs(skill.dt - task.skills[0].dt) <= 1e-12, "skills disagree on dt")
    check_model(task.model)
    check_conditions(task.conditions, task.model)
    require(len(task.junctions) == len(task.skills) - 1, "junction count")
    for junction in task.junctions:
        shape = (len(junction.final), len(junction.initial))
        real64(junction.costs, shape)
        weights = np.asarray(junction.log_weights)
        require(weights.dtype == np.float64 and weights.shape == shape and not np.isnan(weights).any()
                and np.all(weights <= 1e-9), "bad log weights")
    options = task.options
    require(isinstance(options.temperature, float) and np.isfinite(options.temperature) and options.temperature > 0,
            "bad temperature")
    require(isinstance(options.prune_below, float) and 0 <= options.prune_below <= 1, "bad prune_below")
    require(all(isinstance(a, str) and isinstance(b, str) for a, b in options.anchors.items()), "bad anchors")
    for record in task.model.provenance:
        require(0 <= record.position < len(task.skills) and record.skill == task.skills[record.position].name,
                "provenance")


def check_demos(demos, path: Path) -> None:
    with zipfile.ZipFile(path) as container:
        robots = sum(1 for name in container.namelist() if name.endswith("/robot.npy"))
    require(isinstance(demos, list) and len(demos) == robots, f"{len(demos)} demonstrations from {robots} arrays")
    for demo in demos:
        robot = real64(demo.robot)
        require(robot.ndim == 2 and robot.shape[1] == 8 and len(robot) >= 2, "bad robot shape")
        unit_quaternions(robot, 1e-9)
        require(isinstance(demo.dt, float) and 1e-6 <= demo.dt <= 60, "bad dt")
        require(demo.label is None or isinstance(demo.label, str), "bad label")
        for name, poses in demo.objects.items():
            require(isinstance(name, str) and name and name not in ("r", "g"), "bad object name")
            poses = real64(poses, (len(robot), 7))
            unit_quaternions(poses, 1e-9)


# ------------------------------------------------------------------------------------------------
# the child process


def worker(format_name: str, memory_gib: float, cpu_seconds: int, cases: Path, start: int,
           warm_up: Path | None = None) -> None:
    """Load and judge the files listed in ``cases`` from line ``start`` on, answering one JSON line per file
    on stdout. ``warm_up``: a valid file judged first and not reported, so that one-time costs (compiling
    kernels) are not one file's time."""
    limit = int(memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    resource.setrlimit(resource.RLIMIT_CPU, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    warnings.simplefilter("ignore")
    from skillseq.errors import SkillseqError

    state, ss = usage_state()

    def judge(path: Path, seconds: int = cpu_seconds) -> dict:
        # a CPU-time budget per file: SIGXCPU ends the child, which the parent counts as a hang
        used = resource.getrusage(resource.RUSAGE_SELF)
        budget = int(used.ru_utime + used.ru_stime) + seconds
        resource.setrlimit(resource.RLIMIT_CPU, (budget, resource.RLIM_INFINITY))
        start = time.perf_counter()
        outcome, detail = "accepted", ""
        try:
            if format_name == "demos":
                loaded = ss.load_demonstrations(path)
                check_demos(loaded, path)
            elif format_name == "skill":
                loaded = ss.Skill.load(path)
                check_skill(loaded)
                try:
                    states = loaded.reproduce(state).states
                    require(np.all(np.isfinite(states)), "non-finite reproduction")
                except SkillseqError:
                    pass
            else:
                loaded = ss.Task.load(path)
                check_task(loaded)
                try:
                    plan = loaded.plan(state)
                    require(np.all(np.isfinite(plan.means)), "non-finite plan")
                except SkillseqError:
                    pass
        except SkillseqError as exc:
            outcome, detail = "rejected", f"{type(exc).__name__}"
        except Invalid as exc:
            outcome, detail = "invalid", str(exc)
        except BaseException as exc:  # noqa: BLE001 - what the fuzzer is looking for
            outcome, detail = "crash", f"{type(exc).__name__}: {str(exc)[:200]}"
        peak = peak_memory()
        return {"outcome": outcome, "detail": detail, "seconds": time.perf_counter() - start, "peak": peak}

    if warm_up is not None:
        judge(warm_up, 600)  # compiling the kernels once
    for line in cases.read_text().splitlines()[start:]:
        print(json.dumps(judge(Path(line))), flush=True)


def peak_memory() -> int:
    """This process's peak resident memory in bytes since it started its program.

    Linux keeps the high-water mark of the parent's pages that a forked child shared before its exec in
    ``ru_maxrss`` (a child of a 1 GiB pytest process reports 1 GiB), so the worker reads ``VmHWM``, the peak of
    its own address space, where /proc has it."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


# ------------------------------------------------------------------------------------------------
# the parent


def run_format(format_name: str, seed_path: Path, count: int, seed: int, folder: Path, timeout: float,
               memory_gib: float, log=None) -> dict:
    """Fuzz one format with ``count`` mutated files; returns the counts, the worst times and examples."""
    data = seed_path.read_bytes()
    entries = read_zip(data)
    bombs = make_bombs(data)
    rng = random.Random(f"{seed}-{format_name}")
    cases = []
    for index in range(count):
        label, content = mutated(data, entries, bombs, rng)
        path = folder / f"{format_name}-{index:05d}.{format_name}"
        path.write_bytes(content)
        cases.append((label, path))
    answers = _run_children([path for _, path in cases], format_name, seed_path, folder, timeout, memory_gib, log)
    # A child that gave no answer in time or died is tried again, alone, on that file: a hang or crash counts
    # only when it happens again (on a loaded machine a niced child can stall for seconds without any fault).
    suspects = [index for index, answer in enumerate(answers) if answer["outcome"] in ("hang", "crash")
                and answer.get("child")]
    retried = _run_children([cases[index][1] for index in suspects], format_name, seed_path, folder, timeout,
                            memory_gib, None, "retry")
    stalls = []
    for index, answer in zip(suspects, retried):
        if answer["outcome"] not in ("hang", "crash"):
            stalls.append(f"{cases[index][0]}: {answers[index]['detail']}, then {answer['outcome']} in "
                          f"{answer['seconds']:.2f} s on a retry")
        answers[index] = answer
    results = {"rejected": 0, "accepted": 0, "invalid": 0, "crash": 0, "hang": 0}
    examples: dict[str, list[str]] = {"invalid": [], "crash": [], "hang": [], "stall": stalls}
    for (label, path), answer in zip(cases, answers):
        results[answer["outcome"]] += 1
        if answer["outcome"] in examples:
            examples[answer["outcome"]].append(f"{label}: {answer['detail']}")
        path.unlink(missing_ok=True)
    slowest = max((a["seconds"] for a in answers if "seconds" in a), default=0.0)
    peak = max((a["peak"] for a in answers if "peak" in a), default=0)
    return {"format": format_name, "files": count, **results, "stalls": len(stalls), "slowest": slowest,
            "peak": peak, "examples": examples}


def _run_children(paths: list[Path], format_name: str, seed_path: Path, folder: Path, timeout: float,
                  memory_gib: float, log=None, tag: str = "cases") -> list[dict]:
    """One answer per file, from limited child processes; a child that does not answer within ``timeout``
    (or is ended by its CPU-time limit) is killed and the file marked ``hang`` (a death otherwise:
    ``crash``), and a new child goes on with the next file."""
    answers: list[dict] = []
    script = Path(__file__).resolve()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    listing = folder / f"{tag}-{format_name}.txt"
    listing.write_text("".join(f"{path}\n" for path in paths))
    while len(answers) < len(paths):
        # the child reads the list itself: a pipe in both directions could fill up and block both sides
        child = subprocess.Popen([sys.executable, str(script), "--worker", format_name, "--memory", str(memory_gib),
                                  "--cpu", str(int(timeout) + 1), "--warm-up", str(seed_path), "--cases", str(listing),
                                  "--start", str(len(answers))],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
        lines, first = _Lines(child.stdout.fileno()), True
        while len(answers) < len(paths):
            # the first answer also waits for the child's imports and warm-up
            ready, line = lines.next(timeout + (120 if first else 0))
            if not line:
                child.kill()
                status = child.wait()
                hang = not ready or status == -signal.SIGXCPU
                answers.append({"outcome": "hang" if hang else "crash", "child": True,
                                "detail": f"no answer in {timeout:.0f} s" if not ready else f"child ended ({status})"})
                break
            first = False
            answers.append(json.loads(line))
            if log and len(answers) % 1000 == 0:
                log(f"{format_name}: {len(answers)}/{len(paths)}")
        else:
            child.wait()
    return answers


class _Lines:
    """Lines from a pipe with a timeout (unbuffered, so select never waits for data already read)."""

    def __init__(self, descriptor: int) -> None:
        self.descriptor, self.buffer = descriptor, b""

    def next(self, timeout: float) -> tuple[bool, str]:
        """``(answered in time, line)``; the line is empty at the end of the stream or on a timeout."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buffer:
            remaining = deadline - time.monotonic()
            ready, _, _ = select.select([self.descriptor], [], [], max(remaining, 0))
            if not ready:
                return False, ""
            chunk = os.read(self.descriptor, 65536)
            if not chunk:
                return True, ""
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b"\n", 1)
        return True, line.decode()


def run(count: int, seed: int = 0, timeout: float = 20.0, memory_gib: float = 2.0, formats=FORMATS, log=None) -> list[dict]:
    """Fuzz every format; returns one result row per format (see :func:`run_format`)."""
    folder = Path(tempfile.mkdtemp(prefix="skillseq-fuzz-"))
    try:
        seeds = make_seed_files(folder)
        return [run_format(name, seeds[name], count, seed, folder, timeout, memory_gib, log) for name in formats]
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def table(rows: list[dict]) -> str:
    lines = ["| format | files | rejected (skillseq error) | accepted, valid | accepted but invalid | "
             "non-skillseq exceptions | hangs | stalls not reproduced | slowest file [s] | peak memory [MiB] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['format']} | {row['files']} | {row['rejected']} | {row['accepted']} | {row['invalid']} | "
                     f"{row['crash']} | {row['hang']} | {row['stalls']} | {row['slowest']:.2f} | "
                     f"{row['peak'] / 2**20:.0f} |")
    for row in rows:
        for kind, found in row["examples"].items():
            for example in found[:5]:
                lines.append(f"- {row['format']} {kind}: {example}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--count", type=int, default=10_000, help="mutated files per format (default 10000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per file before it counts as a hang")
    parser.add_argument("--memory", type=float, default=2.0, help="address-space limit of the child in GiB")
    parser.add_argument("--cpu", type=int, default=21, help=argparse.SUPPRESS)  # the worker's CPU seconds per file
    parser.add_argument("--formats", nargs="+", choices=FORMATS, default=list(FORMATS))
    parser.add_argument("--worker", choices=FORMATS, help=argparse.SUPPRESS)
    parser.add_argument("--warm-up", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--cases", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.worker:
        worker(arguments.worker, arguments.memory, arguments.cpu, arguments.cases, arguments.start, arguments.warm_up)
        return
    start = time.perf_counter()
    rows = run(arguments.count, arguments.seed, arguments.timeout, arguments.memory, arguments.formats,
               log=lambda line: print(line, file=sys.stderr, flush=True))
    print(f"seed {arguments.seed}, {arguments.count} mutated files per format, {time.perf_counter() - start:.0f} s; "
          f"child limits: {arguments.memory:g} GiB address space, {arguments.timeout:g} s per file\n")
    print(table(rows))


if __name__ == "__main__":
    main()
