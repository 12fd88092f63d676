"""Writing a skillseq archive: everything validated first, then one atomic write (:mod:`skillseq.archive`)."""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, BinaryIO, Mapping

import numpy as np

from skillseq import strictjson
from skillseq.archive.atomic import write_atomically
from skillseq.archive.container import (ALLOWED_DTYPE_KINDS, ARRAY_SUFFIX, FORMAT, HEADER_ENTRY, RESERVED_KEYS,
                                        array_sha256, check_kind)
from skillseq.errors import InvalidInput

# A segment of an array name: no path separators, no control characters, not "." or "..".
_NAME_SEGMENT = re.compile(r"[^/\\\x00-\x1f\x7f]+")
# Fixed zip timestamp so that the same content always gives the same bytes (diffable, cacheable).
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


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
    check_kind(kind, f"write_archive({path})")
    if isinstance(version, bool) or not isinstance(version, (int, np.integer)) or version < 1:
        raise InvalidInput(f"write_archive({path}): version must be an integer >= 1, got {version!r}")
    prepared = _prepare_arrays(arrays, path)
    header_bytes = _header_bytes(path, kind, int(version), header, prepared)

    def write(stream: BinaryIO) -> None:
        with zipfile.ZipFile(stream, "w", compression=zipfile.ZIP_DEFLATED) as container:
            container.writestr(_entry_info(HEADER_ENTRY), header_bytes)
            for name, array in prepared.items():
                info = _entry_info(name + ARRAY_SUFFIX)
                # zip64 must be declared up front for entries that may exceed 2 GiB.
                with container.open(info, "w", force_zip64=array.nbytes > 2**30) as entry:
                    np.lib.format.write_array(entry, array, allow_pickle=False)

    return write_atomically(path, write)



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
        if array.dtype.kind not in ALLOWED_DTYPE_KINDS or array.dtype.fields is not None:
            raise InvalidInput(f"write_archive({path}): array {name!r} has dtype {array.dtype}; only bool, "
                               f"integer, float and complex arrays are stored")
        prepared[name] = array
    return prepared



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
        "arrays": {name: {"dtype": array.dtype.str, "shape": list(array.shape), "sha256": array_sha256(array)}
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
