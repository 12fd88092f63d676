"""The bounds the archive reader enforces before it allocates, and how a caller or the environment changes
them (``docs/file-formats.md``, "Limits")."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, replace

from skillseq import strictjson, validation
from skillseq.errors import InvalidInput


@dataclass(frozen=True)
class ReadLimits:
    """Bounds :func:`~skillseq.archive.read_archive` enforces before it allocates (docs/file-formats.md, "Limits").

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
ENVIRONMENT_LIMIT = "SKILLSEQ_MAX_ARRAY_BYTES"
"""The environment variable that sets ``max_array_bytes`` (bytes) outside a :func:`read_limits` block."""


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
    configured = os.environ.get(ENVIRONMENT_LIMIT)
    if configured:
        try:
            return replace(DEFAULT_LIMITS, max_array_bytes=int(configured))
        except (ValueError, InvalidInput):
            raise InvalidInput(f"${ENVIRONMENT_LIMIT}: expected a positive number of bytes, got {configured!r}") from None
    return DEFAULT_LIMITS
