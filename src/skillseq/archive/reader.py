"""Reading a skillseq archive strictly: the container, the header and every array checked against its
declaration and the read limits before anything large is allocated (:mod:`skillseq.archive`)."""

from __future__ import annotations

import math
import os
import re
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from skillseq import strictjson
from skillseq.archive.container import (ALLOWED_DTYPE_KINDS, ARRAY_SUFFIX, FORMAT, HEADER_ENTRY, array_sha256,
                                        check_kind)
from skillseq.archive.limits import ENVIRONMENT_LIMIT, ReadLimits, current_limits
from skillseq.errors import InvalidModelFile

_ZIP_MAGIC = b"PK\x03\x04"
# Declared dtypes: byte order, kind letter, item size — what numpy's dtype.str gives for the allowed kinds.
_DTYPE_PATTERN = re.compile(r"[<>|=][biufc](1|2|4|8|16)")
_SHA256_PATTERN = re.compile(r"[0-9a-f]{64}")
_MAX_NDIM = 32  # numpy's own limit is 64; skillseq writes at most 4 axes
_MAX_NPY_HEADER = 10_000


def read_archive(path: str | os.PathLike[str], kind: str, max_version: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and verify a skillseq archive of the given kind, within :func:`current_limits`.

    Args:
        path: the file.
        kind: the kind the caller expects (``"skill"``, ``"task"``, ``"demonstrations"``, ...).
        max_version: newest version of that kind this code understands; older versions are returned as
            they are (``header["version"]`` tells the caller which one to migrate from).
    Returns:
        ``(header, arrays)``: the header as written plus the fields ``format``, ``kind``, ``version`` and
        ``skillseq_version`` (the ``arrays`` table is checked and removed), and the arrays by name with
        their stored dtype and shape, in the order they were written.
    Raises:
        InvalidModelFile: naming the file and the problem — missing file, not a zip archive (foreign),
            truncated or corrupt zip, encrypted or unknown compression, too large, missing header, header
            not strict JSON, not a skillseq file, another kind, a newer version, arrays missing from or not
            listed in the header, dtype/shape/checksum mismatch, object (pickle) arrays.
    The reader trusts none of the zip's size fields: it checks the header's declared dtypes and shapes
    against the limits first, then decompresses each entry with a bound of exactly its declared size.
    """
    path = Path(path)
    check_kind(kind, f"read_archive({path})")
    limits = current_limits()
    if not path.exists():
        raise InvalidModelFile(f"{path}: no such file")
    if not path.is_file():
        raise InvalidModelFile(f"{path}: not a regular file")
    try:
        with path.open("rb") as stream:
            magic = stream.read(len(_ZIP_MAGIC))
            size = os.fstat(stream.fileno()).st_size
            if magic == _ZIP_MAGIC:
                _check_directory_size(path, stream, size, limits)
        if size > limits.max_file_bytes:
            raise InvalidModelFile(f"{path}: file of {size} bytes exceeds the read limit of {limits.max_file_bytes} "
                                   f"bytes (raise it with skillseq.archive.read_limits or ${ENVIRONMENT_LIMIT})")
        container = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, EOFError, ValueError, NotImplementedError, struct.error) as exc:
        if not magic:
            raise InvalidModelFile(f"{path}: empty file, not a skillseq {kind} file") from None
        if magic != _ZIP_MAGIC:
            raise InvalidModelFile(f"{path}: not a skillseq {kind} file (not a zip archive)") from None
        raise InvalidModelFile(f"{path}: truncated or corrupt zip archive (its directory cannot be read: "
                               f"{exc})") from None
    except OSError as exc:
        raise InvalidModelFile(f"{path}: cannot be read ({exc})") from None
    with container:
        _check_entries(path, container, limits)
        header = _read_header(path, container, kind, max_version, limits)
        arrays = _read_arrays(path, container, header.pop("arrays"), limits)
    return header, arrays


def check_all_used(arrays: Mapping[str, np.ndarray], used: Mapping[str, Any], where: str, note: str = "") -> None:
    """Refuse a file holding arrays its records do not use (data that loading would silently drop)."""
    unused = sorted(set(arrays) - set(used))
    if unused:
        raise InvalidModelFile(f"{where}: holds arrays no record uses{note}: {unused[:5]}"
                               f"{' ...' if len(unused) > 5 else ''}")


def _check_directory_size(path: Path, stream: Any, size: int, limits: ReadLimits) -> None:
    """Refuse a zip whose end record announces more entries than allowed, before zipfile builds one object
    per entry (a central directory of millions of tiny entries would otherwise fill the memory)."""
    tail_length = min(size, 22 + 65535)
    stream.seek(size - tail_length)
    tail = stream.read(tail_length)
    end = tail.rfind(b"PK\x05\x06")
    if end < 0 or end + 22 > len(tail):
        return  # zipfile reports the damaged directory
    # end record: signature, disk numbers (2 + 2), entries on this disk (2), entries (2), directory size (4)
    entries, directory_bytes = struct.unpack("<HI", tail[end + 10:end + 16])
    if entries == 0xFFFF or directory_bytes == 0xFFFFFFFF:
        locator = tail.rfind(b"PK\x06\x07", 0, end)
        if locator >= 0 and locator + 20 <= len(tail):
            offset = struct.unpack("<Q", tail[locator + 8:locator + 16])[0]
            if offset + 56 <= size:
                stream.seek(offset)
                record = stream.read(56)
                if record[:4] == b"PK\x06\x06":  # zip64 end record: entries at 32, directory size at 40
                    entries, directory_bytes = struct.unpack("<QQ", record[32:48])
    if entries > limits.max_entries or directory_bytes > limits.max_entries * 1024:
        raise InvalidModelFile(f"{path}: zip directory announces {entries} entries ({directory_bytes} bytes); "
                               f"the limit is {limits.max_entries} entries")


def _check_entries(path: Path, container: zipfile.ZipFile, limits: ReadLimits) -> None:
    infos = container.infolist()
    if len(infos) > limits.max_entries:
        raise InvalidModelFile(f"{path}: {len(infos)} zip entries exceed the limit of {limits.max_entries}")
    for info in infos:
        if info.flag_bits & 0x1:
            raise InvalidModelFile(f"{path}: entry {info.filename!r} is encrypted; skillseq files never are")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise InvalidModelFile(f"{path}: entry {info.filename!r} uses compression method {info.compress_type}; "
                                   f"skillseq files are stored or deflated")


def _read_entry(path: Path, container: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int) -> bytes:
    """The entry's bytes, decompressing at most ``limit + 1`` bytes whatever the zip's size fields say."""
    try:
        with container.open(info) as entry:
            data = entry.read(limit + 1)
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, ValueError, RuntimeError,
            struct.error) as exc:
        raise InvalidModelFile(f"{path}: corrupt entry {info.filename!r} ({exc})") from None
    if len(data) > limit:
        raise InvalidModelFile(f"{path}: entry {info.filename!r} holds more than {limit} bytes")
    return data


def _read_header(path: Path, container: zipfile.ZipFile, kind: str, max_version: int,
                 limits: ReadLimits) -> dict[str, Any]:
    names = container.namelist()
    if len(set(names)) != len(names):
        raise InvalidModelFile(f"{path}: corrupt zip archive (duplicate entry names)")
    if HEADER_ENTRY not in names:
        hint = " (a plain numpy .npz file?)" if names and all(n.endswith(ARRAY_SUFFIX) for n in names) else ""
        raise InvalidModelFile(f"{path}: not a skillseq {kind} file: missing {HEADER_ENTRY}{hint}")
    raw = _read_entry(path, container, container.getinfo(HEADER_ENTRY), limits.max_header_bytes)
    header = strictjson.loads(raw, f"{path}: {HEADER_ENTRY}", InvalidModelFile)
    if not isinstance(header, dict):
        raise InvalidModelFile(f"{path}: {HEADER_ENTRY} must hold a JSON object, got {type(header).__name__}")
    if header.get("format") != FORMAT:
        raise InvalidModelFile(f"{path}: not a skillseq file (header format is {_short(header.get('format'))}, "
                               f"expected {FORMAT!r})")
    found = header.get("kind")
    if found != kind:
        raise InvalidModelFile(f"{path}: is a skillseq {_short(found)} file, expected a {kind!r} file")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InvalidModelFile(f"{path}: header version must be an integer >= 1, got {_short(version)}")
    if version > max_version:
        import skillseq

        raise InvalidModelFile(
            f"{path}: {kind} file version {version} is newer than this skillseq ({skillseq.__version__}) "
            f"supports (up to version {max_version}); it was written by skillseq "
            f"{_short(header.get('skillseq_version', 'unknown'))} — upgrade skillseq to read it")
    table = header.get("arrays")
    if not isinstance(table, dict):
        raise InvalidModelFile(f"{path}: header field 'arrays' must be an object, got {type(table).__name__}")
    return header


def _short(value: Any) -> str:
    shown = repr(value)
    return shown if len(shown) <= 60 else shown[:57] + "..."


def _declared(path: Path, name: str, spec: Any) -> tuple[np.dtype, tuple[int, ...], str]:
    """The dtype, shape and checksum the header declares for an array, checked for type and range."""
    if not (isinstance(spec, dict) and isinstance(spec.get("dtype"), str) and isinstance(spec.get("shape"), list)
            and isinstance(spec.get("sha256"), str)):
        raise InvalidModelFile(f"{path}: header entry for array {name!r} needs 'dtype', 'shape' and 'sha256'")
    if "O" in spec["dtype"]:
        raise InvalidModelFile(f"{path}: array {name!r} has object dtype (pickle), which skillseq never loads")
    if not _DTYPE_PATTERN.fullmatch(spec["dtype"]):
        raise InvalidModelFile(f"{path}: array {name!r} has unsupported dtype {_short(spec['dtype'])}")
    dtype = np.dtype(spec["dtype"])
    shape = spec["shape"]
    if len(shape) > _MAX_NDIM or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n for n in shape):
        raise InvalidModelFile(f"{path}: array {name!r} has an invalid shape {_short(shape)} (at most {_MAX_NDIM} "
                               f"non-negative integer sizes)")
    if not _SHA256_PATTERN.fullmatch(spec["sha256"]):
        raise InvalidModelFile(f"{path}: array {name!r} has an invalid checksum {_short(spec['sha256'])}")
    return dtype, tuple(shape), spec["sha256"]


def _read_arrays(path: Path, container: zipfile.ZipFile, table: dict[str, Any],
                 limits: ReadLimits) -> dict[str, np.ndarray]:
    entries = {n[:-len(ARRAY_SUFFIX)]: n for n in container.namelist() if n.endswith(ARRAY_SUFFIX)}
    strays = sorted(n for n in container.namelist() if n != HEADER_ENTRY and not n.endswith(ARRAY_SUFFIX))
    missing = sorted(set(table) - set(entries))
    extra = sorted(set(entries) - set(table))
    if missing:
        raise InvalidModelFile(f"{path}: arrays listed in the header are missing from the archive: {missing[:5]}"
                               f"{' ...' if len(missing) > 5 else ''}")
    if extra or strays:
        shown = extra + strays
        raise InvalidModelFile(f"{path}: archive holds entries not listed in the header: {shown[:5]}"
                               f"{' ...' if len(shown) > 5 else ''}")
    declared = {name: _declared(path, name, table[name]) for name in entries}
    # Every size is known before the first allocation: refuse the file as a whole if they add up too high.
    total = sum(dtype.itemsize * math.prod(shape) for dtype, shape, _ in declared.values())
    if total > limits.max_array_bytes:
        raise InvalidModelFile(f"{path}: its arrays declare {total} bytes, above the read limit of "
                               f"{limits.max_array_bytes} bytes (raise it with skillseq.archive.read_limits or "
                               f"${ENVIRONMENT_LIMIT})")
    arrays = {}
    # Entry order is the writer's order (the JSON table is key-sorted); keep it for the caller.
    for name, (dtype, shape, checksum) in declared.items():
        array = _read_npy(path, container, container.getinfo(entries[name]), name, dtype, shape)
        if array_sha256(array) != checksum:
            raise InvalidModelFile(f"{path}: array {name!r} is corrupt (SHA-256 checksum mismatch)")
        arrays[name] = array
    return arrays


def _read_npy(path: Path, container: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, dtype: np.dtype,
              shape: tuple[int, ...]) -> np.ndarray:
    """One ``.npy`` entry whose own header must agree with the declared dtype and shape; its data is read
    with a bound of exactly the declared size and must end there."""
    nbytes = dtype.itemsize * math.prod(shape)
    try:
        with container.open(info) as entry:
            version = np.lib.format.read_magic(entry)
            if version not in ((1, 0), (2, 0)):
                raise InvalidModelFile(f"{path}: array {name!r} is a .npy entry of unsupported version {version}")
            reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            stored_shape, fortran_order, stored_dtype = reader(entry, max_header_size=_MAX_NPY_HEADER)
            if stored_dtype.hasobject:
                raise InvalidModelFile(f"{path}: array {name!r} has object dtype (pickle), which skillseq never "
                                       f"loads")
            if stored_dtype.kind not in ALLOWED_DTYPE_KINDS or stored_dtype.fields is not None:
                raise InvalidModelFile(f"{path}: array {name!r} has unsupported dtype {stored_dtype}")
            if stored_dtype.str != dtype.str or tuple(stored_shape) != shape:
                raise InvalidModelFile(f"{path}: array {name!r} is {stored_dtype.str} {list(stored_shape)}, header "
                                       f"says {dtype.str} {list(shape)}")
            buffer = bytearray(nbytes)
            view, filled = memoryview(buffer), 0
            while filled < nbytes:
                count = entry.readinto(view[filled:])
                if not count:
                    raise InvalidModelFile(f"{path}: array {name!r} is truncated ({filled} of {nbytes} bytes)")
                filled += count
            if entry.read(1):
                raise InvalidModelFile(f"{path}: array {name!r} holds more data than its shape {list(shape)}")
    except InvalidModelFile:
        raise
    except ValueError as exc:
        if "pickle" in str(exc) or "object" in str(exc).lower():
            raise InvalidModelFile(f"{path}: array {name!r} has object dtype (pickle), which skillseq never "
                                   f"loads") from None
        raise InvalidModelFile(f"{path}: array {name!r} is not a valid .npy entry ({exc})") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError, SyntaxError,
            TypeError, struct.error) as exc:
        raise InvalidModelFile(f"{path}: corrupt entry {info.filename!r} ({type(exc).__name__}: {exc})") from None
    order = "F" if fortran_order and len(shape) > 1 else "C"
    return np.frombuffer(buffer, dtype=dtype).reshape(shape, order=order)
