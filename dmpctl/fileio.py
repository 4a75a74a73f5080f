"""Atomic file writing: an interrupted command never leaves a half-written file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path``; rename it over ``path`` only if the block succeeds.

    The rename is atomic on POSIX, so readers see either the old file or the complete new one,
    also when the process is interrupted (Ctrl-C) in the middle of writing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def _umask() -> int:
    """The process's umask (reading it means setting it; set it straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)


# --------------------------------------------------------------------------------------------
# Reading: regular files only, bounded

#: Upper bounds of what dmpctl reads, by kind of file. A task file is a few kB (the cutting task
#: 14 kB; one of 20 steps with ten waypoints each would be ~50 kB); a 60 s
#: demonstration at 1 kHz with the full MuJoCo state is ~15 MB stored; a primitives file ~20 kB.
#: Anything far larger is a mistake (or /dev/zero behind a name) and is refused before reading.
MAX_TASK_FILE_BYTES = 256 * 2**10
MAX_SCENE_FILE_BYTES = 64 * 2**20
MAX_RECORDING_BYTES = 512 * 2**20
MAX_PRIMITIVES_BYTES = 64 * 2**20
MAX_CSV_BYTES = 256 * 2**20
MAX_RUN_JSON_BYTES = 16 * 2**20


def regular_file(path: str | os.PathLike, what: str, max_bytes: int) -> Path:
    """``path`` if it is a regular file (after links) of at most ``max_bytes``, else a
    :class:`~dmpctl.errors.DataFileError` naming it.

    Why: opening a FIFO blocks forever, /dev/zero never ends, a directory raises an OS error;
    none of them is what a user meant. ``os.stat`` never blocks (it does not open the file)."""
    import stat

    from dmpctl.errors import DataFileError

    path = Path(path)
    text = str(path)
    if not text or "\x00" in text:
        raise DataFileError(f"{text!r}: not a valid file name")
    try:
        info = path.stat()
    except FileNotFoundError:
        raise DataFileError(f"{path}: no such {what}") from None
    except (OSError, ValueError) as error:
        raise DataFileError(f"{path}: cannot read the {what}: {getattr(error, 'strerror', None) or error}") from None
    if stat.S_ISDIR(info.st_mode):
        raise DataFileError(f"{path}: is a directory, not a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise DataFileError(f"{path}: not a regular file (a device, pipe or socket), not a {what}")
    if info.st_size > max_bytes:
        raise DataFileError(f"{path}: {_size(info.st_size)} is too large for a {what} (at most {_size(max_bytes)})")
    return path


def read_bytes(path: str | os.PathLike, what: str, max_bytes: int) -> bytes:
    """The content of a regular file of at most ``max_bytes`` (checked before and while reading:
    the file may grow between the check and the read)."""
    from dmpctl.errors import DataFileError

    path = regular_file(path, what, max_bytes)
    try:
        with open(path, "rb") as handle:
            data = handle.read(max_bytes + 1)
    except OSError as error:
        raise DataFileError(f"{path}: cannot read the {what}: {error.strerror}") from None
    if len(data) > max_bytes:
        raise DataFileError(f"{path}: too large for a {what} (at most {_size(max_bytes)})")
    return data


def _size(n: int) -> str:
    """A byte count as KiB or MiB, for messages."""
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.0f} KiB"
