"""The one container format of every skillseq file (skills, tasks, demonstrations); never pickle.

A skillseq archive is a zip file (the ``.npz`` layout numpy uses) holding

* ``header.json`` — first entry, UTF-8 JSON object: the caller's header fields plus the reserved fields
  ``format`` (always ``"skillseq"``), ``kind`` (e.g. ``"skill"``, ``"task"``, ``"demonstrations"``),
  ``version`` (the kind's format version, an integer ≥ 1), ``skillseq_version`` (the writer) and
  ``arrays``: ``{name: {"dtype": "<f8", "shape": [..], "sha256": hex}}`` listing every array;
* ``<name>.npy`` — one entry per array in the ``.npy`` format (written and read with
  ``allow_pickle=False``); names may contain ``/`` to group arrays (``demo0/robot``).

:func:`write_archive` validates everything first, then writes to a temporary file in the target's
directory, flushes and fsyncs it and renames it over the target with :func:`os.replace`, so a crash
leaves either the old file or the new one, never a partial file. :func:`read_archive` checks the
container, the header (format, kind, version), the list of arrays and each array's dtype, shape and
SHA-256 checksum, and raises :class:`skillseq.errors.InvalidModelFile` naming the file and the problem.
The layout is documented in ``docs/file-formats.md`` ("Archive container").
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import secrets
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from skillseq.errors import InvalidInput, InvalidModelFile

__all__ = ["FORMAT", "HEADER_ENTRY", "RESERVED_KEYS", "write_archive", "read_archive"]

FORMAT = "skillseq"
"""Value of the ``format`` field that marks a file as a skillseq archive."""

HEADER_ENTRY = "header.json"
"""Name of the zip entry holding the JSON header."""

RESERVED_KEYS = frozenset({"format", "kind", "version", "skillseq_version", "arrays"})
"""Header fields written by the container itself; callers' headers must not use them."""

_ARRAY_SUFFIX = ".npy"
# bool, signed/unsigned integers, floats, complex: everything np.save writes without pickle and
# whose bytes have one meaning. Object arrays need pickle; strings, structured and datetime arrays
# are not needed by skillseq (names and metadata belong in the JSON header).
_ALLOWED_DTYPE_KINDS = "biufc"
# A segment of an array name: no path separators, no control characters, not "." or "..".
_NAME_SEGMENT = re.compile(r"[^/\\\x00-\x1f\x7f]+")
_KIND_PATTERN = re.compile(r"[a-z][a-z0-9_\-]*")
# Fixed zip timestamp so that the same content always gives the same bytes (diffable, cacheable).
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
# header.json is metadata; anything larger than this is not a file we wrote (and could be a zip bomb).
_MAX_HEADER_BYTES = 64 * 2**20
_ZIP_MAGIC = b"PK\x03\x04"


# --------------------------------------------------------------------------------------------------
# writing


def write_archive(path: str | os.PathLike[str], kind: str, version: int, header: Mapping[str, Any],
                  arrays: Mapping[str, np.ndarray]) -> Path:
    """Write a skillseq archive atomically.

    Args:
        path: target file; its directory must exist. An existing file is replaced only once the new one
            is complete on disk.
        kind: what the file holds, lower-case (``"skill"``, ``"task"``, ``"demonstrations"``, ...).
        version: format version of that kind, an integer ≥ 1 (readers refuse newer versions).
        header: JSON-serializable mapping with string keys (tuples come back as lists; NaN and ±inf are
            refused because strict JSON has no such numbers — store them in an array). Must not use the
            reserved keys ``format``, ``kind``, ``version``, ``skillseq_version``, ``arrays``.
        arrays: name → array of bool, integer, float or complex dtype (any shape, including 0-d and
            empty). Names are non-empty ``/``-separated segments without control characters,
            backslashes, ``.`` or ``..`` segments.
    Returns:
        The path written.
    Raises:
        InvalidInput: bad kind, version, header, array name or dtype (e.g. an object array); nothing is
            written in that case.
        OSError: the file system failed; the previous file (if any) is left intact and the temporary
            file is removed.
    """
    path = Path(path)
    _check_kind(kind, f"write_archive({path})")
    if isinstance(version, bool) or not isinstance(version, (int, np.integer)) or version < 1:
        raise InvalidInput(f"write_archive({path}): version must be an integer >= 1, got {version!r}")
    prepared = _prepare_arrays(arrays, path)
    header_bytes = _header_bytes(path, kind, int(version), header, prepared)

    # A unique name in the same directory: os.replace is atomic only within one file system.
    # os.open with O_EXCL and mode 0o666 (not mkstemp's 0o600) so that the final file gets the
    # permissions the user's umask gives any new file.
    directory = path.parent
    for _ in range(100):
        temporary = directory / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 collisions of 48 random bits
        raise OSError(f"write_archive({path}): could not create a temporary file in {directory}")
    try:
        with os.fdopen(descriptor, "wb") as stream:
            with zipfile.ZipFile(stream, "w", compression=zipfile.ZIP_DEFLATED) as container:
                container.writestr(_entry_info(HEADER_ENTRY), header_bytes)
                for name, array in prepared.items():
                    info = _entry_info(name + _ARRAY_SUFFIX)
                    # zip64 must be declared up front for entries that may exceed 2 GiB.
                    with container.open(info, "w", force_zip64=array.nbytes > 2**30) as entry:
                        np.lib.format.write_array(entry, array, allow_pickle=False)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        # Any failure (also KeyboardInterrupt) before the rename: drop the partial temporary file.
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise
    _fsync_directory(directory)
    return path


def _check_kind(kind: object, where: str) -> None:
    if not isinstance(kind, str) or not _KIND_PATTERN.fullmatch(kind):
        raise InvalidInput(f"{where}: kind must be a lower-case name like 'skill', got {kind!r}")


def _prepare_arrays(arrays: Mapping[str, np.ndarray], path: Path) -> dict[str, np.ndarray]:
    """Validated arrays keyed by name, in the caller's order."""
    if not isinstance(arrays, Mapping):
        raise InvalidInput(f"write_archive({path}): arrays must be a mapping name -> array, got {type(arrays).__name__}")
    prepared = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not name or not all(
                _NAME_SEGMENT.fullmatch(segment) and segment not in (".", "..") for segment in name.split("/")):
            raise InvalidInput(f"write_archive({path}): invalid array name {name!r} (use non-empty '/'-separated "
                               f"segments without control characters, backslashes, '.' or '..')")
        array = np.asarray(value)
        if array.dtype.hasobject:
            raise InvalidInput(f"write_archive({path}): array {name!r} has object dtype, which would need pickle; "
                               f"store numbers in numeric arrays and everything else in the JSON header")
        if array.dtype.kind not in _ALLOWED_DTYPE_KINDS or array.dtype.fields is not None:
            raise InvalidInput(f"write_archive({path}): array {name!r} has dtype {array.dtype}; only bool, "
                               f"integer, float and complex arrays are stored")
        prepared[name] = array
    return prepared


def _sha256(array: np.ndarray) -> str:
    """SHA-256 of the array's bytes in C order (its dtype's byte order), as stored in the .npy entry."""
    contiguous = np.ascontiguousarray(array)
    return hashlib.sha256(contiguous.reshape(-1).view(np.uint8)).hexdigest()


def _header_bytes(path: Path, kind: str, version: int, header: Mapping[str, Any],
                  arrays: Mapping[str, np.ndarray]) -> bytes:
    if not isinstance(header, Mapping):
        raise InvalidInput(f"write_archive({path}): header must be a mapping, got {type(header).__name__}")
    clash = sorted(RESERVED_KEYS.intersection(header))
    if clash:
        raise InvalidInput(f"write_archive({path}): header uses reserved field(s) {clash}")
    _check_json_keys(header, path, "header")
    import skillseq  # here, not at module level: skillseq/__init__ may import modules that import this one

    document = dict(header)
    document.update({
        "format": FORMAT,
        "kind": kind,
        "version": version,
        "skillseq_version": skillseq.__version__,
        "arrays": {name: {"dtype": array.dtype.str, "shape": list(array.shape), "sha256": _sha256(array)}
                   for name, array in arrays.items()},
    })
    try:
        text = json.dumps(document, allow_nan=False, ensure_ascii=False, indent=1, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"write_archive({path}): header is not strict JSON ({exc}); use str, int, float, "
                           f"bool, None, lists and dicts, with NaN/inf and large data in arrays") from None
    return text.encode("utf-8")


def _check_json_keys(value: Any, path: Path, where: str) -> None:
    """json.dumps silently turns int/float/bool keys into strings; refuse them so the header round-trips."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise InvalidInput(f"write_archive({path}): {where} has a non-string key {key!r}")
            _check_json_keys(item, path, f"{where}[{key!r}]")
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_json_keys(item, path, f"{where}[{index}]")


def _entry_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    return info


def _fsync_directory(directory: Path) -> None:
    """Make the rename itself durable (POSIX); a no-op where directories cannot be opened."""
    try:
        descriptor = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


# --------------------------------------------------------------------------------------------------
# reading


def read_archive(path: str | os.PathLike[str], kind: str, max_version: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and verify a skillseq archive of the given kind.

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
            truncated or corrupt zip, missing header, header not JSON, not a skillseq file, another kind,
            a newer version, arrays missing from or not listed in the header, dtype/shape/checksum
            mismatch, object (pickle) arrays.
    """
    path = Path(path)
    _check_kind(kind, f"read_archive({path})")
    if not path.exists():
        raise InvalidModelFile(f"{path}: no such file")
    if not path.is_file():
        raise InvalidModelFile(f"{path}: not a regular file")
    try:
        with path.open("rb") as stream:
            magic = stream.read(len(_ZIP_MAGIC))
        container = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, EOFError, ValueError, NotImplementedError) as exc:
        if not magic:
            raise InvalidModelFile(f"{path}: empty file, not a skillseq {kind} file") from None
        if magic != _ZIP_MAGIC:
            raise InvalidModelFile(f"{path}: not a skillseq {kind} file (not a zip archive)") from None
        raise InvalidModelFile(f"{path}: truncated or corrupt zip archive (its directory cannot be read: "
                               f"{exc})") from None
    except OSError as exc:
        raise InvalidModelFile(f"{path}: cannot be read ({exc})") from None
    with container:
        header = _read_header(path, container, kind, max_version)
        arrays = _read_arrays(path, container, header.pop("arrays"))
    return header, arrays


def _read_entry(path: Path, container: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    try:
        with container.open(info) as entry:
            return entry.read()
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, ValueError) as exc:
        raise InvalidModelFile(f"{path}: corrupt entry {info.filename!r} ({exc})") from None


def _read_header(path: Path, container: zipfile.ZipFile, kind: str, max_version: int) -> dict[str, Any]:
    names = container.namelist()
    if len(set(names)) != len(names):
        raise InvalidModelFile(f"{path}: corrupt zip archive (duplicate entry names)")
    if HEADER_ENTRY not in names:
        hint = " (a plain numpy .npz file?)" if names and all(n.endswith(_ARRAY_SUFFIX) for n in names) else ""
        raise InvalidModelFile(f"{path}: not a skillseq {kind} file: missing {HEADER_ENTRY}{hint}")
    info = container.getinfo(HEADER_ENTRY)
    if info.file_size > _MAX_HEADER_BYTES:
        raise InvalidModelFile(f"{path}: {HEADER_ENTRY} is implausibly large ({info.file_size} bytes)")
    raw = _read_entry(path, container, info)
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidModelFile(f"{path}: {HEADER_ENTRY} is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise InvalidModelFile(f"{path}: {HEADER_ENTRY} must hold a JSON object, got {type(header).__name__}")
    if header.get("format") != FORMAT:
        raise InvalidModelFile(f"{path}: not a skillseq file (header format is {header.get('format')!r}, "
                               f"expected {FORMAT!r})")
    found = header.get("kind")
    if found != kind:
        raise InvalidModelFile(f"{path}: is a skillseq {found!r} file, expected a {kind!r} file")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InvalidModelFile(f"{path}: header version must be an integer >= 1, got {version!r}")
    if version > max_version:
        import skillseq

        raise InvalidModelFile(
            f"{path}: {kind} file version {version} is newer than this skillseq ({skillseq.__version__}) "
            f"supports (up to version {max_version}); it was written by skillseq "
            f"{header.get('skillseq_version', 'unknown')} — upgrade skillseq to read it")
    table = header.get("arrays")
    if not isinstance(table, dict):
        raise InvalidModelFile(f"{path}: header field 'arrays' must be an object, got {type(table).__name__}")
    return header


def _read_arrays(path: Path, container: zipfile.ZipFile, table: dict[str, Any]) -> dict[str, np.ndarray]:
    entries = {n[:-len(_ARRAY_SUFFIX)]: n for n in container.namelist() if n.endswith(_ARRAY_SUFFIX)}
    strays = sorted(n for n in container.namelist() if n != HEADER_ENTRY and not n.endswith(_ARRAY_SUFFIX))
    missing = sorted(set(table) - set(entries))
    extra = sorted(set(entries) - set(table))
    if missing:
        raise InvalidModelFile(f"{path}: arrays listed in the header are missing from the archive: {missing}")
    if extra or strays:
        raise InvalidModelFile(f"{path}: archive holds entries not listed in the header: {extra + strays}")
    arrays = {}
    # Entry order is the writer's order (the JSON table is key-sorted); keep it for the caller.
    for name in entries:
        spec = table[name]
        if not (isinstance(spec, dict) and isinstance(spec.get("dtype"), str) and isinstance(spec.get("shape"), list)
                and isinstance(spec.get("sha256"), str)):
            raise InvalidModelFile(f"{path}: header entry for array {name!r} needs 'dtype', 'shape' and 'sha256'")
        if "O" in spec["dtype"]:
            raise InvalidModelFile(f"{path}: array {name!r} has object dtype (pickle), which skillseq never loads")
        raw = _read_entry(path, container, container.getinfo(entries[name]))
        try:
            array = np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
        except ValueError as exc:
            if "pickle" in str(exc):
                raise InvalidModelFile(f"{path}: array {name!r} has object dtype (pickle), which skillseq never "
                                       f"loads") from None
            raise InvalidModelFile(f"{path}: array {name!r} is not a valid .npy entry ({exc})") from None
        except (EOFError, OSError) as exc:
            raise InvalidModelFile(f"{path}: array {name!r} is truncated ({exc})") from None
        if array.dtype.kind not in _ALLOWED_DTYPE_KINDS or array.dtype.fields is not None:
            raise InvalidModelFile(f"{path}: array {name!r} has unsupported dtype {array.dtype}")
        if array.dtype.str != spec["dtype"] or list(array.shape) != spec["shape"]:
            raise InvalidModelFile(f"{path}: array {name!r} is {array.dtype.str} {list(array.shape)}, header says "
                                   f"{spec['dtype']} {spec['shape']}")
        if _sha256(array) != spec["sha256"]:
            raise InvalidModelFile(f"{path}: array {name!r} is corrupt (SHA-256 checksum mismatch)")
        arrays[name] = array
    return arrays
