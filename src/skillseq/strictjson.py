"""Strict, bounded JSON reading for every JSON skillseq reads (archive headers, state files, reports).

Python's :func:`json.loads` accepts ``NaN``, ``Infinity`` and ``-Infinity``, turns ``1e400`` into ``inf``,
parses integers of any length (quadratic time beyond a few thousand digits) and recurses once per
nesting level (``RecursionError`` at ~1000). :func:`loads` refuses all of these, and duplicate object
keys, before or while parsing, with the caller's error type naming the document:

* the text must be UTF-8 and at most :data:`MAX_BYTES` long (files are read with that bound);
* arrays and objects nest at most :data:`MAX_DEPTH` levels deep (counted before parsing);
* a number literal has at most :data:`MAX_NUMBER_CHARS` characters and a float must be finite.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from skillseq.errors import InvalidInput

__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NUMBER_CHARS", "loads", "read"]

MAX_BYTES = 16 * 2**20
"""Largest JSON text read (bytes); skillseq's own headers are a few hundred kB at most."""

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects; skillseq writes at most 5 levels."""

MAX_NUMBER_CHARS = 40
"""Longest number literal (characters): enough for any float64 written by ``repr`` and any int64."""

# A JSON string literal; the pattern has no nested quantifier, so it runs in linear time.
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPEN = np.frombuffer(b"[{", np.uint8)
_CLOSE = np.frombuffer(b"]}", np.uint8)


class _Refused(Exception):
    """Raised from inside the parser's hooks; turned into the caller's error."""


def _integer(literal: str) -> int:
    if len(literal) > MAX_NUMBER_CHARS:
        raise _Refused(f"an integer of {len(literal)} digits (at most {MAX_NUMBER_CHARS} characters)")
    return int(literal)


def _float(literal: str) -> float:
    if len(literal) > MAX_NUMBER_CHARS:
        raise _Refused(f"a number literal of {len(literal)} characters (at most {MAX_NUMBER_CHARS})")
    value = float(literal)
    if not np.isfinite(value):
        raise _Refused(f"the number {literal} overflows a float64")
    return value


def _constant(literal: str) -> Any:
    raise _Refused(f"the literal {literal}, which strict JSON does not have")


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result = dict(pairs)
    if len(result) != len(pairs):
        seen: set[str] = set()
        duplicate = next(key for key, _ in pairs if key in seen or seen.add(key))
        raise _Refused(f"the key {duplicate!r} twice in one object")
    return result


def nesting_depth(text: str) -> int:
    """Deepest nesting of ``[`` / ``{`` outside string literals (0 for a scalar document)."""
    skeleton = np.frombuffer(_STRING.sub('""', text).encode("utf-8"), np.uint8)
    steps = np.isin(skeleton, _OPEN).astype(np.int64) - np.isin(skeleton, _CLOSE)
    return int(np.cumsum(steps).max(initial=0))


def loads(data: bytes | str, where: str, error: type[Exception] = InvalidInput) -> Any:
    """Parse strict JSON, refusing what the module docstring lists with ``error(f"{where}: ...")``."""
    if isinstance(data, bytes):
        if len(data) > MAX_BYTES:
            raise error(f"{where}: JSON text of {len(data)} bytes exceeds the limit of {MAX_BYTES} bytes")
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise error(f"{where}: not valid JSON (not UTF-8 text: {exc})") from None
    elif len(data) > MAX_BYTES:
        raise error(f"{where}: JSON text of {len(data)} characters exceeds the limit of {MAX_BYTES}")
    depth = nesting_depth(data)
    if depth > MAX_DEPTH:
        raise error(f"{where}: JSON nested {depth} levels deep (the limit is {MAX_DEPTH})")
    try:
        return json.loads(data, parse_int=_integer, parse_float=_float, parse_constant=_constant,
                          object_pairs_hook=_object)
    except _Refused as exc:
        raise error(f"{where}: not strict JSON: it holds {exc}") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise error(f"{where}: not valid JSON ({exc})") from None


def read(path: str | Path, error: type[Exception] = InvalidInput) -> Any:
    """Read and parse a strict JSON file of at most :data:`MAX_BYTES` bytes."""
    path = Path(path)
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_BYTES + 1)
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return loads(data, str(path), error)
