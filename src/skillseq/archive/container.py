"""What writer and reader of the skillseq archive share: the reserved names, the stored dtypes, the kind's
spelling and the arrays' checksum (the layout: :mod:`skillseq.archive`, ``docs/file-formats.md``)."""

from __future__ import annotations

import hashlib
import re

import numpy as np

from skillseq.errors import InvalidInput

FORMAT = "skillseq"
"""Value of the ``format`` field that marks a file as a skillseq archive."""

HEADER_ENTRY = "header.json"
"""Name of the zip entry holding the JSON header."""

RESERVED_KEYS = frozenset({"format", "kind", "version", "skillseq_version", "arrays"})
"""Header fields written by the container itself; callers' headers must not use them."""

ARRAY_SUFFIX = ".npy"
"""Ending of the zip entry of each array (``<name>.npy``)."""

# bool, signed/unsigned integers, floats, complex: everything np.save writes without pickle and
# whose bytes have one meaning. Object arrays need pickle; strings, structured and datetime arrays
# are not needed by skillseq (names and metadata belong in the JSON header).
ALLOWED_DTYPE_KINDS = "biufc"
"""The numpy dtype kinds an archive stores: bool, signed and unsigned integers, floats, complex."""

_KIND_PATTERN = re.compile(r"[a-z][a-z0-9_\-]*")


def check_kind(kind: object, where: str) -> None:
    """Refuse a kind that is not a lower-case name (``"skill"``, ``"demonstrations"``)."""
    if not isinstance(kind, str) or not _KIND_PATTERN.fullmatch(kind):
        raise InvalidInput(f"{where}: kind must be a lower-case name like 'skill', got {kind!r}")


def array_sha256(array: np.ndarray) -> str:
    """SHA-256 of the array's bytes in C order (its dtype's byte order), as stored in the .npy entry."""
    contiguous = np.ascontiguousarray(array)
    return hashlib.sha256(contiguous.reshape(-1).view(np.uint8)).hexdigest()
