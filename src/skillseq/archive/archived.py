"""``save``/``load`` for the objects that are one archive each (skills, tasks)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar

from skillseq.archive.reader import check_all_used, read_archive
from skillseq.archive.writer import write_archive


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
