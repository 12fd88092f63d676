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
import json
import math
import os
import re
import secrets
import signal
import stat
import struct
import threading
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, BinaryIO, ClassVar, Mapping

import numpy as np

from skillseq import strictjson, validation
from skillseq.errors import InvalidInput, InvalidModelFile

__all__ = ["Archived", "write_atomically", "FORMAT", "HEADER_ENTRY", "RESERVED_KEYS", "ReadLimits", "DEFAULT_LIMITS", "read_limits",
           "current_limits", "write_archive", "read_archive"]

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
_ZIP_MAGIC = b"PK\x03\x04"
# Declared dtypes: byte order, kind letter, item size — what numpy's dtype.str gives for the allowed kinds.
_DTYPE_PATTERN = re.compile(r"[<>|=][biufc](1|2|4|8|16)")
_SHA256_PATTERN = re.compile(r"[0-9a-f]{64}")
_MAX_NDIM = 32  # numpy's own limit is 64; skillseq writes at most 4 axes
_MAX_NPY_HEADER = 10_000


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

    def write(stream: BinaryIO) -> None:
        with zipfile.ZipFile(stream, "w", compression=zipfile.ZIP_DEFLATED) as container:
            container.writestr(_entry_info(HEADER_ENTRY), header_bytes)
            for name, array in prepared.items():
                info = _entry_info(name + _ARRAY_SUFFIX)
                # zip64 must be declared up front for entries that may exceed 2 GiB.
                with container.open(info, "w", force_zip64=array.nbytes > 2**30) as entry:
                    np.lib.format.write_array(entry, array, allow_pickle=False)

    return write_atomically(path, write)


def write_atomically(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Create or replace the file ``path`` with what ``write(stream)`` writes, atomically: a crash, a signal or
    an exception leaves the old file or the new one, never a partial file, and no temporary file behind.

    The data go to a temporary file beside the target, are flushed and fsynced, and the temporary file is
    renamed over the target (:func:`os.replace`); the directory is fsynced too. A symbolic link is written
    through to its target, the mode of a replaced file is kept, and stale temporaries of killed writers are
    removed first. Used for archives and for every other file skillseq writes (e.g. exported references).
    """
    path = Path(path)
    # Write through a symbolic link to its target (replacing the link itself would cut it), keep the mode
    # of the file being replaced, and put the temporary file beside the real target: os.replace is atomic
    # only within one file system.
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    directory = target.parent
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        mode = None
    _remove_stale_temporaries(directory)
    with _signals_raise():
        temporary = None
        try:
            # with the signals held back until the name is known, so that the except clause can remove it
            with _signals_blocked():
                temporary = _create_temporary(directory, target.name)
            with open(temporary, "r+b") as stream:
                write(stream)
                if mode is not None:
                    os.chmod(stream.fileno(), mode)
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(temporary, target)
        except BaseException:
            # Any failure (also KeyboardInterrupt, or SIGTERM while writing) before the rename: drop the
            # partial temporary file.
            if temporary is not None:
                with _signals_blocked():  # a second signal must not interrupt the clean-up
                    try:
                        os.unlink(temporary)
                    except FileNotFoundError:
                        pass
            raise
    _fsync_directory(directory)
    return path


# A temporary file: ".<target name>.<writer's pid>-<12 hex digits>.tmp" (".<name>.<12 hex>.tmp" before 0.2).
_TEMPORARY = re.compile(r"\..+\.(?:(\d+)-)?[0-9a-f]{12}\.tmp")
_STALE_UNOWNED_SECONDS = 3600.0


def _create_temporary(directory: Path, name: str) -> Path:
    """A new empty file in ``directory`` (O_EXCL; mode 0o666 less the umask, as any new file gets)."""
    for _ in range(100):
        temporary = directory / f".{name}.{os.getpid()}-{secrets.token_hex(6)}.tmp"
        try:
            os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666))
            return temporary
        except FileExistsError:
            continue
    raise OSError(f"write_archive: could not create a temporary file in {directory}")  # pragma: no cover


def _remove_stale_temporaries(directory: Path) -> None:
    """Delete temporary files that a killed writer left in ``directory``: those whose writer process no
    longer exists (or, for names without a process id, older than an hour). Best effort: never fails."""
    try:
        candidates = [entry for entry in os.scandir(directory) if entry.name.endswith(".tmp")]
    except OSError:
        return
    for entry in candidates:
        match = _TEMPORARY.fullmatch(entry.name)
        if match is None:
            continue
        try:
            if match.group(1) is not None:
                if _process_exists(int(match.group(1))):
                    continue
            elif time.time() - entry.stat(follow_symlinks=False).st_mtime < _STALE_UNOWNED_SECONDS:
                continue
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
        except OSError:
            continue


def _process_exists(pid: int) -> bool:
    if pid == os.getpid():
        return True  # another thread of this process may be writing
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists but belongs to someone else (or cannot be asked): keep its file
    return True


_HANDLED_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP", "SIGINT") if hasattr(signal, name))


@contextmanager
def _signals_blocked() -> Iterator[None]:
    """Hold back SIGTERM, SIGHUP and SIGINT inside the block (delivered when it ends); POSIX only."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _HANDLED_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class _Terminated(BaseException):
    """SIGTERM (or an unhandled SIGINT/SIGHUP) arrived while a file was being written."""


@contextmanager
def _signals_raise() -> Iterator[None]:
    """While writing, turn SIGTERM, SIGHUP and a default SIGINT into an exception, so that the temporary
    file is removed; then the signal is delivered again with its previous handling (the process ends as it
    would have). Only the main thread can install handlers; elsewhere this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous, received = {}, []

    def handler(number, frame):
        received.append(number)
        raise _Terminated(number)

    for number in _HANDLED_SIGNALS:
        # Only the default action kills without cleaning up: a handler the program installed itself, or
        # Python's KeyboardInterrupt for SIGINT, already lets the except clause remove the file.
        if signal.getsignal(number) is signal.SIG_DFL:
            previous[number] = signal.SIG_DFL
            signal.signal(number, handler)
    try:
        yield
    except _Terminated:
        pass
    finally:
        for number, handling in previous.items():
            signal.signal(number, handling)
    if received:
        os.kill(os.getpid(), received[0])  # the previous (default) handling: the process ends
        raise _Terminated(received[0])  # pragma: no cover - only if the signal is ignored meanwhile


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
    except (TypeError, ValueError, RecursionError) as exc:
        raise InvalidInput(f"write_archive({path}): header is not strict JSON ({exc}); use str, int, float, "
                           f"bool, None, lists and dicts, with NaN/inf and large data in arrays") from None
    encoded = text.encode("utf-8")
    if len(encoded) > strictjson.MAX_BYTES:
        raise InvalidInput(f"write_archive({path}): header of {len(encoded)} bytes exceeds the limit of "
                           f"{strictjson.MAX_BYTES} bytes; store large data in arrays")
    return encoded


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


@dataclass(frozen=True)
class ReadLimits:
    """Bounds :func:`read_archive` enforces before it allocates (docs/file-formats.md, "Limits").

    Attributes:
        max_array_bytes: largest total of the arrays' sizes as the header declares them (dtype × shape);
            every entry is decompressed with this bound, so a file cannot make the reader allocate more.
        max_header_bytes: largest ``header.json``.
        max_entries: most zip entries (each array is one).
    The file on disk may be at most ``max_array_bytes + max_header_bytes`` plus 1 KiB per entry.
    """

    max_array_bytes: int = 256 * 2**20
    max_header_bytes: int = strictjson.MAX_BYTES
    max_entries: int = 100_000

    def __post_init__(self) -> None:
        for name in ("max_array_bytes", "max_header_bytes", "max_entries"):
            validation.integer(getattr(self, name), f"ReadLimits.{name}", 1)

    @property
    def max_file_bytes(self) -> int:
        """Largest file accepted on disk (a deflated entry is never much larger than its content)."""
        return self.max_array_bytes + self.max_header_bytes + 1024 * self.max_entries


DEFAULT_LIMITS = ReadLimits()
"""The limits in force unless :func:`read_limits` or ``$SKILLSEQ_MAX_ARRAY_BYTES`` changes them."""

_LIMITS: ContextVar[ReadLimits | None] = ContextVar("skillseq_read_limits", default=None)
_ENVIRONMENT_LIMIT = "SKILLSEQ_MAX_ARRAY_BYTES"


@contextmanager
def read_limits(limits: ReadLimits | None = None, **changes: int) -> Iterator[ReadLimits]:
    """Use other read limits inside a ``with`` block (this thread or task only), e.g. for a large
    demonstrations file: ``with archive.read_limits(max_array_bytes=4 * 2**30): load_demonstrations(p)``."""
    chosen = replace(limits or current_limits(), **changes)
    token = _LIMITS.set(chosen)
    try:
        yield chosen
    finally:
        _LIMITS.reset(token)


def current_limits() -> ReadLimits:
    """The limits in force: :func:`read_limits`, else ``$SKILLSEQ_MAX_ARRAY_BYTES`` (bytes), else the defaults."""
    chosen = _LIMITS.get()
    if chosen is not None:
        return chosen
    configured = os.environ.get(_ENVIRONMENT_LIMIT)
    if configured:
        try:
            return replace(DEFAULT_LIMITS, max_array_bytes=int(configured))
        except (ValueError, InvalidInput):
            raise InvalidInput(f"${_ENVIRONMENT_LIMIT}: expected a positive number of bytes, got {configured!r}") from None
    return DEFAULT_LIMITS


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
    _check_kind(kind, f"read_archive({path})")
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
                                   f"bytes (raise it with skillseq.archive.read_limits or ${_ENVIRONMENT_LIMIT})")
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
        hint = " (a plain numpy .npz file?)" if names and all(n.endswith(_ARRAY_SUFFIX) for n in names) else ""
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
    entries = {n[:-len(_ARRAY_SUFFIX)]: n for n in container.namelist() if n.endswith(_ARRAY_SUFFIX)}
    strays = sorted(n for n in container.namelist() if n != HEADER_ENTRY and not n.endswith(_ARRAY_SUFFIX))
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
                               f"${_ENVIRONMENT_LIMIT})")
    arrays = {}
    # Entry order is the writer's order (the JSON table is key-sorted); keep it for the caller.
    for name, (dtype, shape, checksum) in declared.items():
        array = _read_npy(path, container, container.getinfo(entries[name]), name, dtype, shape)
        if _sha256(array) != checksum:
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
            if stored_dtype.kind not in _ALLOWED_DTYPE_KINDS or stored_dtype.fields is not None:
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


# --------------------------------------------------------------------------------------------------
# objects stored as archives


class Archived:
    """``save``/``load`` for a class whose objects are one archive each (skills, tasks).

    The class names its ``FILE_KIND`` and ``FILE_VERSION`` and provides ``to_record() -> (header, arrays)``
    and ``from_record(header, arrays, where)``, which checks what it reads and raises
    :class:`InvalidModelFile` naming ``where``.
    """

    FILE_KIND: ClassVar[str]
    FILE_VERSION: ClassVar[int]

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the file atomically: a skillseq archive of the class's kind (docs/file-formats.md), no pickle."""
        return write_archive(path, self.FILE_KIND, self.FILE_VERSION, *self.to_record())  # type: ignore[attr-defined]

    @classmethod
    def load(cls, path: str | os.PathLike[str]):
        """Read a file of the class's kind; corrupt, truncated, foreign, newer or inconsistent files raise
        :class:`InvalidModelFile` naming the file and the problem."""
        header, arrays = read_archive(path, cls.FILE_KIND, cls.FILE_VERSION)
        loaded = cls.from_record(header, arrays, f"{path}")  # type: ignore[attr-defined]
        check_all_used(arrays, loaded.to_record()[1], f"{path}")
        return loaded
