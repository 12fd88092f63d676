"""Atomic file writing: a crash, a signal or an exception leaves the old file or the new one, never a partial
file; used for archives and for every other file skillseq writes (e.g. exported references)."""

from __future__ import annotations

import os
import re
import secrets
import signal
import stat
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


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
