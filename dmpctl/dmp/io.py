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
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from dmpctl.fileio import atomic_open

FORMAT = "dmpctl-primitive"
VERSION = 1


def _kinds() -> dict[str, type]:
    from dmpctl.dmp.discrete import DMP
    from dmpctl.dmp.pose import PoseDMP
    from dmpctl.dmp.quaternion import QuaternionDMP
    from dmpctl.dmp.rhythmic import RhythmicDMP

    return {cls.kind: cls for cls in (DMP, QuaternionDMP, RhythmicDMP, PoseDMP)}


class Storable:
    """``save``/``load`` methods shared by every primitive (one file format, this module's)."""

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
    if getattr(primitive, "kind", None) not in _kinds():
        raise ValueError(f"cannot save a {type(primitive).__name__}: not a dmpctl primitive")
    params, arrays = primitive.to_arrays()
    header = {
        "format": FORMAT,
        "version": VERSION,
        "kind": primitive.kind,
        "parameters": params,
        "arrays": sorted(arrays),
    }
    payload = {name: np.asarray(value, dtype=np.float64) for name, value in arrays.items()}
    with atomic_open(path, "wb") as handle:
        np.savez(handle, header=np.array(json.dumps(header, sort_keys=True)), **payload)


def load(path: str | os.PathLike):
    """Read a primitive written by :func:`save`; a bad file is a ``ValueError`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such primitive file")
    try:
        with np.load(path, allow_pickle=False) as data:
            contents = {name: data[name] for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a dmpctl primitive file (unreadable .npz: {exc})") from None
    if "header" not in contents:
        raise ValueError(f"{path}: not a dmpctl primitive file (no 'header' entry)")
    try:
        header = json.loads(str(contents.pop("header")))
    except (json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{path}: malformed header ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path}: not a dmpctl primitive file (format {header.get('format') if isinstance(header, dict) else header!r})")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported format version {header.get('version')!r} (this dmpctl reads version {VERSION})")
    kinds = _kinds()
    kind = header.get("kind")
    if kind not in kinds:
        raise ValueError(f"{path}: unknown primitive kind {kind!r} (known: {', '.join(kinds)})")
    names = header.get("arrays")
    if not isinstance(names, list) or sorted(names) != sorted(contents):
        raise ValueError(f"{path}: the arrays listed in the header {names} do not match the file's {sorted(contents)}")
    for name, value in contents.items():
        if value.dtype != np.float64 or not np.all(np.isfinite(value)):
            raise ValueError(f"{path}: array {name!r} must be finite float64, got {value.dtype} {value.shape}")
    params = header.get("parameters")
    if not isinstance(params, dict):
        raise ValueError(f"{path}: header has no 'parameters' object")
    try:
        return kinds[kind].from_arrays(params, contents)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{path}: malformed {kind}: {type(exc).__name__}: {exc}") from None
