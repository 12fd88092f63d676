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

The modules: :mod:`~skillseq.archive.container` (what writer and reader share), :mod:`~skillseq.archive.writer`,
:mod:`~skillseq.archive.atomic` (the one atomic writer of every file), :mod:`~skillseq.archive.limits` (the read
limits), :mod:`~skillseq.archive.reader` and :mod:`~skillseq.archive.archived` (``save``/``load`` of skills and
tasks); every public name is here.
"""

from skillseq.archive.archived import Archived
from skillseq.archive.atomic import write_atomically
from skillseq.archive.container import FORMAT, HEADER_ENTRY, RESERVED_KEYS
from skillseq.archive.limits import DEFAULT_LIMITS, ReadLimits, current_limits, read_limits
from skillseq.archive.reader import check_all_used, read_archive
from skillseq.archive.writer import write_archive

__all__ = ["Archived", "write_atomically", "FORMAT", "HEADER_ENTRY", "RESERVED_KEYS", "ReadLimits", "DEFAULT_LIMITS", "read_limits",
           "current_limits", "write_archive", "read_archive", "check_all_used"]
