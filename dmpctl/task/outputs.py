"""What a command may write where: no command deletes or overwrites anything it did not write.

A run folder (``run --out DIR``, default ``<task data>/runs/latest``) is replaced whole when a
run ends. It may replace only a folder that dmpctl wrote: an empty or new folder, or a previous
run's folder, recognized by its ``run.json`` (format ``dmpctl-run``), which lists every file the
run wrote; a folder holding anything else is refused, and so are the folders a run must never
touch (the working directory and its parents, the folder holding the task file, the task's
recordings and primitives). A single output file (``--video``, ``import -o``, a recording, a
primitives file) replaces only a file that dmpctl wrote: a dmpctl ``.npz`` of the right format,
or an MP4 whose metadata says dmpctl made it.
"""

from __future__ import annotations

import json
import mmap
import os
import stat
import zipfile
from collections.abc import Sequence
from pathlib import Path

from dmpctl.errors import OutputError
from dmpctl.fileio import MAX_RUN_JSON_BYTES

RUN_FILE = "run.json"
RUN_FORMAT = "dmpctl-run"
#: Written into every MP4 dmpctl makes (ffmpeg's ``comment`` tag), so a later run may replace it.
VIDEO_TAG = "written by dmpctl"
#: The JSON header member of dmpctl's .npz files is far smaller than this.
_MAX_HEADER_BYTES = 4 * 2**20


def _named(path: str | os.PathLike, option: str) -> Path:
    text = os.fspath(path)
    if not text.strip():
        raise OutputError(f"{option} {text!r}: give a path")
    if "\x00" in text:
        raise OutputError(f"{option} {text!r}: not a valid path (NUL byte)")
    return Path(text)


def _writable_parent(path: Path, option: str) -> None:
    """The nearest existing ancestor of ``path`` must be a directory we can write into."""
    parent = path.absolute().parent
    while not parent.exists():
        if parent.is_symlink():  # a dangling link
            raise OutputError(f"{option} {path}: {parent} is a broken link")
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: cannot write in {parent} (permission denied)")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


# --------------------------------------------------------------------------------------------
# Run folders


def run_files(directory: Path) -> set[str] | None:
    """The names a previous run wrote into ``directory`` (``run.json`` and the executions it
    lists), or None when ``directory`` holds no readable dmpctl run.json."""
    marker = directory / RUN_FILE
    try:
        info = marker.lstat()
        if not stat.S_ISREG(info.st_mode) or info.st_size > MAX_RUN_JSON_BYTES:
            return None
        summary = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    if not isinstance(summary, dict) or summary.get("format") != RUN_FORMAT:
        return None
    names = {RUN_FILE}
    for execution in summary.get("executions") or []:
        if isinstance(execution, dict) and isinstance(execution.get("path"), str):
            names.add(execution["path"])
    return names


def check_run_folder(target: str | os.PathLike, holds: Sequence[tuple[Path, str]] = (), keep_out: Sequence[tuple[Path, str]] = (),
                     option: str = "--out") -> Path:
    """``target`` if a run may write its folder there (replacing it whole), else an
    :class:`OutputError` saying why. The run folder must not be or hold any folder of ``holds``
    (the task file's folder: a run folder may lie inside it), nor be, hold or lie inside any of
    ``keep_out`` (the task's recordings and primitives); each is given as (folder, what it is)."""
    target = _named(target, option)
    resolved = target.resolve()
    cwd = Path.cwd().resolve()
    if _inside(cwd, resolved):
        raise OutputError(f"{option} {target}: is the working directory or holds it; a run replaces its folder whole: name a new folder")
    for folder, what in [*holds, *keep_out]:
        folder = folder.resolve()
        if _inside(folder, resolved):
            relation = "is" if resolved == folder else "holds"
            raise OutputError(f"{option} {target}: {relation} {what} ({folder}); a run replaces its folder whole: name another folder")
    for folder, what in keep_out:
        if _inside(resolved, folder.resolve()):
            raise OutputError(f"{option} {target}: is inside {what} ({folder.resolve()}): a run never writes there")
    if target.exists() or target.is_symlink():
        if target.is_symlink() or not target.is_dir():
            raise OutputError(f"{option} {target}: exists and is not a folder")
        entries = {entry.name for entry in target.iterdir()}
        if entries:
            written = run_files(target)
            if written is None:
                raise OutputError(f"{option} {target}: the folder holds files that are not a dmpctl run "
                                  f"({_listing(entries)}); name an empty or new folder")
            foreign = entries - written
            if foreign:
                raise OutputError(f"{option} {target}: the previous run's folder also holds files dmpctl did not write "
                                  f"({_listing(foreign)}); move them, or name another folder")
        if not os.access(target.absolute().parent, os.W_OK | os.X_OK):
            raise OutputError(f"{option} {target}: cannot write in {target.absolute().parent} (permission denied)")
    else:
        _writable_parent(target, option)
    return target


def _listing(names: set[str], most: int = 4) -> str:
    shown = sorted(names)[:most]
    return ", ".join(shown) + (f" and {len(names) - most} more" if len(names) > most else "")


# --------------------------------------------------------------------------------------------
# Single files


def npz_format(path: Path) -> str | None:
    """The ``format`` of a dmpctl ``.npz`` (its JSON header's), or None when it is not one.
    Reads only the header member, after checking its size (never a whole archive)."""
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            return None
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo("header.npy")
            if info.file_size > _MAX_HEADER_BYTES:
                return None
            import numpy as np

            with archive.open(info) as member:
                header = np.lib.format.read_array(member, allow_pickle=False)
        document = json.loads(str(header[()]) if header.shape == () else "".join(map(str, header.ravel())))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError, RecursionError, UnicodeDecodeError):
        return None
    return document.get("format") if isinstance(document, dict) else None


def check_replaceable_npz(path: str | os.PathLike, expected_format: str, what: str, option: str | None = None) -> Path:
    """``path`` if writing a dmpctl file there replaces nothing dmpctl did not write: it is
    new, or a dmpctl ``.npz`` of ``expected_format``."""
    label = f"{option} {path}" if option else f"{path}"
    path = _named(path, option or "path")
    if path.exists() or path.is_symlink():
        if path.is_symlink() or not path.is_file():
            raise OutputError(f"{label}: exists and is not a regular file")
        found = npz_format(path)
        if found != expected_format:
            kind = "is not a dmpctl file" if found is None else f"is a {found} file"
            raise OutputError(f"{label}: exists and {kind}, not a {what}: dmpctl replaces only what it wrote")
    else:
        _writable_parent(path, option or "path")
    return path


def video_written_by_dmpctl(path: Path) -> bool:
    """Whether the MP4 at ``path`` carries dmpctl's tag (ffmpeg writes it into the moov atom)."""
    try:
        with open(path, "rb") as handle:
            if os.fstat(handle.fileno()).st_size == 0:
                return False
            with mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as view:
                return view.find(VIDEO_TAG.encode()) >= 0
    except (OSError, ValueError):
        return False


def check_video_file(path: str | os.PathLike, option: str = "--video") -> Path:
    """``path`` if an MP4 may be written there: new, or a video dmpctl wrote before."""
    path = _named(path, option)
    if path.suffix.lower() != ".mp4":
        raise OutputError(f"{option} {path}: a video is saved as .mp4")
    if path.exists() or path.is_symlink():
        if path.is_symlink() or not path.is_file():
            raise OutputError(f"{option} {path}: exists and is not a regular file")
        if not video_written_by_dmpctl(path):
            raise OutputError(f"{option} {path}: exists and was not written by dmpctl: remove it or name another file")
    else:
        _writable_parent(path, option)
    return path


def check_snapshot_folder(path: str | os.PathLike, option: str = "--snapshots") -> Path:
    """``path`` if snapshots may go there: a new or an empty folder, or one without PNGs (they
    are added beside what is there, never over it)."""
    path = _named(path, option)
    if path.resolve() == Path.cwd().resolve():
        raise OutputError(f"{option} {path}: is the working directory: name a folder for the pictures")
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise OutputError(f"{option} {path}: exists and is not a folder")
        if any(path.glob("*.png")):
            raise OutputError(f"{option} {path}: already holds pictures (name an empty or new folder)")
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"{option} {path}: cannot write in it (permission denied)")
    else:
        _writable_parent(path, option)
    return path
