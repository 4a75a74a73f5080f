"""Saving and loading learned primitives: a versioned ``.npz`` anyone can read with numpy.

File format ``dmpctl-primitive``, version 1 (readable without dmpctl)::

    data = numpy.load(path, allow_pickle=False)
    header = json.loads(str(data["header"]))
    # {"format": "dmpctl-primitive", "version": 1, "kind": "DMP" | "QuaternionDMP" |
    #  "RhythmicDMP" | "PoseDMP", "parameters": {...scalars...}, "arrays": [names]}
    weights = data["weights"]          # (n_basis, D) float64, etc.

Every other entry is a float64 array named in ``header["arrays"]``; nested primitives use
dotted prefixes (``position.weights``, ``orientation.inner.weights``). Scalars are stored in
the JSON header as shortest round-trip decimal text, so a save/load round trip is bit-exact.

Reading is bounded (:class:`NpzReader`): only a regular file of at most
``dmpctl.fileio.MAX_PRIMITIVES_BYTES`` is opened (never a FIFO or a device), a member the header
does not name is refused before anything is decompressed, and so is an archive whose members
would decompress to more than that; every member's ``.npy`` header is read (and its size checked
against its shape) before its data. No pickle is ever loaded.
"""

from __future__ import annotations

import json
import lzma
import math
import os
import stat
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from dmpctl.fileio import MAX_PRIMITIVES_BYTES, atomic_open, regular_file

FORMAT = "dmpctl-primitive"
VERSION = 1
#: Largest ``header`` member (a .npy of a unicode string, 4 bytes a character) read: ours are
#: about 1 kB (a primitive) to 10 kB (a learned step with its JSON); anything larger is refused.
MAX_HEADER_BYTES = 4 * 2**20
#: What reading a damaged archive may raise (zip structure, checksums, decompressors, .npy headers).
NPZ_ERRORS = (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, lzma.LZMAError, NotImplementedError, RuntimeError)


class NpzReader:
    """An ``.npz`` archive opened for checked, bounded reading (raises ``ValueError`` and
    :data:`NPZ_ERRORS`, without the path: callers add it).

    ``members`` maps each array's name (``NAME`` of ``NAME.npy``) to its ``zipfile.ZipInfo``,
    whose ``file_size`` (the decompressed size) a caller checks before reading anything;
    :meth:`peek` reads a member's ``.npy`` header alone (a few hundred bytes) and checks that
    the member holds exactly the bytes its shape and dtype say; :meth:`read` reads the array
    (allow_pickle=False) and so checks its CRC. The file is opened non-blocking and must be a
    regular file when open (a FIFO swapped in after the caller's ``os.stat`` is refused too).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise ValueError("not a regular file")
            self._file = os.fdopen(fd, "rb")
        except BaseException:
            os.close(fd)
            raise
        try:
            self.archive = zipfile.ZipFile(self._file)
        except BaseException:
            self._file.close()
            raise
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in self.archive.infolist():
            if info.is_dir() or not info.filename.endswith(".npy") or "/" in info.filename:
                self.close()
                raise ValueError(f"member {info.filename!r} is not an array (.npy)")
            name = info.filename[:-4]
            if name in self.members:
                self.close()
                raise ValueError(f"member {info.filename!r} appears twice")
            self.members[name] = info
        self._peeked: dict[str, tuple[tuple[int, ...], np.dtype]] = {}

    def __enter__(self) -> NpzReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.archive.close()
        self._file.close()

    def size(self, name: str) -> int:
        """Decompressed size of a member, bytes (from the zip directory: nothing is read)."""
        return self.members[name].file_size

    def total_size(self) -> int:
        return sum(info.file_size for info in self.members.values())

    def peek(self, name: str) -> tuple[tuple[int, ...], np.dtype]:
        """``(shape, dtype)`` from the member's ``.npy`` header, read alone; a member holding more
        or fewer bytes than that shape takes (or an object dtype, which needs pickle) is refused."""
        if name in self._peeked:
            return self._peeked[name]
        info = self.members[name]
        with self.archive.open(info) as handle:
            version = np.lib.format.read_magic(handle)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"member {info.filename!r}: .npy format version {version} is not supported here")
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            try:
                shape, _, dtype = read_header(handle)
            except NPZ_ERRORS:
                raise
            except Exception as exc:  # the header is Python literal text: a damaged one fails in many ways
                raise ValueError(f"member {info.filename!r}: unreadable .npy header ({type(exc).__name__}: {exc})") from None
            offset = handle.tell()
        if dtype.hasobject:
            raise ValueError(f"member {info.filename!r} holds Python objects (pickle), which dmpctl never loads")
        if any(not isinstance(n, int) or n < 0 for n in shape):
            raise ValueError(f"member {info.filename!r}: bad shape {shape}")
        data_bytes = math.prod(shape) * dtype.itemsize
        if info.file_size != offset + data_bytes:
            raise ValueError(
                f"member {info.filename!r} holds {info.file_size - offset} bytes of data, "
                f"but its shape {shape} of {dtype} takes {data_bytes}"
            )
        self._peeked[name] = (tuple(shape), dtype)
        return self._peeked[name]

    def read(self, name: str) -> np.ndarray:
        """The member's array (after :meth:`peek`'s checks); reading it whole checks its CRC."""
        shape, dtype = self.peek(name)
        with self.archive.open(self.members[name]) as handle:
            array = np.lib.format.read_array(handle, allow_pickle=False)
            if handle.read(1):  # pragma: no cover - peek checked the size
                raise ValueError(f"member {self.members[name].filename!r} has bytes after its array")
        if array.shape != shape or array.dtype != dtype:  # pragma: no cover - read_array reads what peek read
            raise ValueError(f"member {self.members[name].filename!r} changed while it was read")
        return array

    def text(self, name: str, max_bytes: int) -> str:
        """A 0-d unicode member (a JSON header) of at most ``max_bytes`` decompressed."""
        info = self.members[name]
        if info.file_size > max_bytes:
            raise ValueError(f"member {info.filename!r} would decompress to {info.file_size / 2**20:.1f} MiB, more than a header may take ({max_bytes / 2**20:.0f} MiB)")
        shape, dtype = self.peek(name)
        if shape != () or dtype.kind != "U":
            raise ValueError(f"member {info.filename!r} is not a text (a {dtype} array of shape {shape})")
        return str(self.read(name)[()])


#: The kinds of primitive a file may hold (the header's ``kind``), in the order messages list them.
KINDS = ("DMP", "QuaternionDMP", "RhythmicDMP", "PoseDMP")
#: Each kind's class. The classes fill it in as they are defined (:meth:`Storable.__init_subclass__`),
#: so that this module never imports them: they import it (for :class:`Storable`), and an import
#: back would be a cycle. Importing any of them imports :mod:`dmpctl.dmp` first, which defines all.
_CLASSES: dict[str, type[Storable]] = {}


def _kinds() -> dict[str, type[Storable]]:
    return {kind: _CLASSES[kind] for kind in KINDS if kind in _CLASSES}


class Storable:
    """``save``/``load`` methods shared by every primitive (one file format, this module's).

    A subclass that names one of :data:`KINDS` as its own ``kind`` is the class that kind is read
    back as (the first one defined); a subclass that inherits its ``kind`` is saved as that kind."""

    kind: ClassVar[str]

    if TYPE_CHECKING:  # every kind's class defines it (load reads the file back with it)

        @classmethod
        def from_arrays(cls, params: dict, arrays: dict[str, np.ndarray]) -> Storable: ...

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        kind = cls.__dict__.get("kind")
        if kind in KINDS:
            _CLASSES.setdefault(kind, cls)

    def save(self, path: str | os.PathLike) -> None:
        """Write this primitive to a versioned ``.npz`` file, atomically."""
        save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read a primitive of this class; a file holding another kind is a ``ValueError``."""
        primitive = load(path)
        if not isinstance(primitive, cls):
            raise ValueError(f"{path}: holds a {type(primitive).__name__}, not a {cls.__name__}")
        return primitive


def save(primitive, path: str | os.PathLike) -> None:
    """Write ``primitive`` to ``path`` (``.npz``) atomically: temp file, then rename."""
    kind, params, payload = to_parts(primitive)
    header = {"format": FORMAT, "version": VERSION, "kind": kind, "parameters": params, "arrays": sorted(payload)}
    with atomic_open(path, "wb") as handle:
        np.savez(handle, header=np.array(json.dumps(header, sort_keys=True)), **payload)  # type: ignore[arg-type]  # mypy matches **payload against allow_pickle: bool too


def load(path: str | os.PathLike):
    """Read a primitive written by :func:`save`; a missing file is a ``FileNotFoundError``,
    anything else wrong (not a regular file, too large, damaged, another format, version or
    kind, arrays the header does not name) a ``ValueError`` naming it."""
    from dmpctl.errors import DataFileError

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such primitive file")
    try:
        regular_file(path, "primitive file", MAX_PRIMITIVES_BYTES)
    except DataFileError as exc:
        raise ValueError(str(exc)) from None
    try:
        with NpzReader(path) as npz:
            if "header" not in npz.members:
                raise ValueError(f"{path}: not a dmpctl primitive file (no 'header' entry)")
            header = _read_header(path, npz)
            names = header.get("arrays")
            present = sorted(name for name in npz.members if name != "header")
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or sorted(names) != present:
                raise ValueError(f"{path}: the arrays listed in the header {names} do not match the file's {present}")
            if npz.total_size() > MAX_PRIMITIVES_BYTES:
                raise ValueError(
                    f"{path}: the arrays would decompress to {npz.total_size() / 2**20:.1f} MiB, "
                    f"more than a primitive file holds ({MAX_PRIMITIVES_BYTES / 2**20:.0f} MiB): the file is corrupt"
                )
            contents = {}
            for name in present:
                shape, dtype = npz.peek(name)
                if dtype != np.float64:
                    raise ValueError(f"{path}: array {name!r} must be finite float64, got {dtype} {shape}")
                contents[name] = npz.read(name)
    except ValueError as exc:
        if str(exc).startswith(f"{path}: "):
            raise
        raise ValueError(f"{path}: not a dmpctl primitive file (unreadable .npz: {exc})") from None
    except NPZ_ERRORS as exc:
        raise ValueError(f"{path}: not a dmpctl primitive file (unreadable .npz: {exc})") from None
    return from_parts(header["kind"], header.get("parameters"), contents, str(path))


def to_parts(primitive) -> tuple[str, dict, dict[str, np.ndarray]]:
    """A primitive as (kind, scalar parameters, float64 arrays): what a file or a message holds."""
    if getattr(primitive, "kind", None) not in _kinds():
        raise ValueError(f"cannot store a {type(primitive).__name__}: not a dmpctl primitive")
    params, arrays = primitive.to_arrays()
    return primitive.kind, params, {name: np.asarray(value, dtype=np.float64) for name, value in arrays.items()}


def from_parts(kind: Any, params: Any, arrays: dict[str, np.ndarray], where: str = "primitive"):
    """The primitive of :func:`to_parts`' parts, checked as a file's are (a known kind, finite
    float64 arrays, parameters its class accepts); anything wrong is a ``ValueError`` naming
    ``where`` (a file's path, a message)."""
    kinds = _kinds()
    if not isinstance(kind, str) or kind not in kinds:
        raise ValueError(f"{where}: unknown primitive kind {kind!r} (known: {', '.join(kinds)})")
    for name, value in arrays.items():
        if value.dtype != np.float64 or not np.all(np.isfinite(value)):
            raise ValueError(f"{where}: array {name!r} must be finite float64, got {value.dtype} {value.shape}")
    if not isinstance(params, dict):
        raise ValueError(f"{where}: header has no 'parameters' object")
    try:
        return kinds[kind].from_arrays(params, arrays)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise ValueError(f"{where}: malformed {kind}: {type(exc).__name__}: {exc}") from None


def _read_header(path: Path, npz: NpzReader) -> dict:
    """The JSON header of a primitive file, its format, version and kind checked."""
    try:
        header = json.loads(npz.text("header", MAX_HEADER_BYTES))
    except (json.JSONDecodeError, TypeError, RecursionError) as exc:
        raise ValueError(f"{path}: malformed header ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path}: not a dmpctl primitive file (format {header.get('format') if isinstance(header, dict) else header!r})")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported format version {header.get('version')!r} (this dmpctl reads version {VERSION})")
    kinds = _kinds()
    kind = header.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
        raise ValueError(f"{path}: unknown primitive kind {kind!r} (known: {', '.join(kinds)})")
    return header
