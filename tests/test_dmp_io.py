"""Saving and loading primitives: bit-exact, readable without dmpctl, bad files refused."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from dmpctl.dmp import DMP, PoseDMP, QuaternionDMP, RhythmicDMP, load, save
from dmpctl.maths import quat_exp


def primitives():
    t = np.linspace(0, 2, 401)
    s = t / 2
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    Y = np.outer(mj, (0.2, -0.1, 0.3)) + 0.01 * np.sin(np.pi * s)[:, None]
    Q = quat_exp(np.outer(mj, (0.5, 0.2, -0.4)))
    pose = np.hstack((Y, Q, np.outer(mj, np.linspace(0, 1, 15))))
    ring = np.c_[np.sin(2 * np.pi * s), np.cos(2 * np.pi * s) ** 2]
    return {
        "dmp": DMP.fit(t, Y, 30, scale_forcing=True),
        "so3": QuaternionDMP.fit(t, Q, 30),
        "components": QuaternionDMP.fit(t, Q, 30, mode="components"),
        "rhythmic": RhythmicDMP.fit(t, ring, 20),
        "pose": PoseDMP.fit(t, pose, 30),
    }


@pytest.mark.parametrize("name", ["dmp", "so3", "components", "rhythmic", "pose"])
def test_round_trip_is_bit_exact(tmp_path, name) -> None:
    primitive = primitives()[name]
    path = tmp_path / f"{name}.npz"
    save(primitive, path)
    again = load(path)
    assert type(again) is type(primitive)
    params, arrays = primitive.to_arrays()
    params2, arrays2 = again.to_arrays()
    assert params == params2
    assert arrays.keys() == arrays2.keys()
    assert all(np.array_equal(arrays[k], arrays2[k]) for k in arrays)
    for a, b in zip(primitive.rollout(dt=0.01), again.rollout(dt=0.01)):
        assert np.array_equal(a, b)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp file left behind
    assert type(primitive).load(path).to_arrays()[0] == params


def test_file_is_readable_with_numpy_and_json_only(tmp_path) -> None:
    primitive = primitives()["dmp"]
    path = tmp_path / "reach.npz"
    primitive.save(path)
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
        weights = data["weights"]
    assert header["format"] == "dmpctl-primitive" and header["version"] == 1 and header["kind"] == "DMP"
    assert header["parameters"]["scale_forcing"] is True
    assert np.array_equal(weights, primitive.weights)


def rewrite(path, header=None, **arrays):
    with np.load(path, allow_pickle=False) as data:
        contents = {k: data[k] for k in data.files}
    if header is not None:
        contents["header"] = np.array(json.dumps(header))
    contents.update(arrays)
    np.savez(path, **contents)


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "p.npz"
    save(primitives()["dmp"], path)
    with np.load(path) as data:
        header = json.loads(str(data["header"]))
    return path, header


def test_wrong_version_is_refused(saved) -> None:
    path, header = saved
    rewrite(path, {**header, "version": 2})
    with pytest.raises(ValueError, match=rf"{path.name}.*unsupported format version 2"):
        load(path)


def test_other_format_and_kind_are_refused(saved) -> None:
    path, header = saved
    rewrite(path, {**header, "format": "something-else"})
    with pytest.raises(ValueError, match="not a dmpctl primitive"):
        load(path)
    rewrite(path, {**header, "format": "dmpctl-primitive", "kind": "Spline"})
    with pytest.raises(ValueError, match="unknown primitive kind 'Spline'"):
        load(path)


def test_tampered_arrays_are_refused(saved) -> None:
    path, header = saved
    rewrite(path, weights=np.full((30, 3), np.nan))
    with pytest.raises(ValueError, match="weights.*finite"):
        load(path)
    rewrite(path, weights=np.zeros((30, 2)))
    with pytest.raises(ValueError, match=rf"{path.name}: malformed DMP"):
        load(path)
    rewrite(path, extra=np.zeros(3))
    with pytest.raises(ValueError, match="do not match"):
        load(path)


def test_garbage_and_missing_files(tmp_path) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="junk.npz: not a dmpctl primitive file"):
        load(junk)
    headless = tmp_path / "headless.npz"
    np.savez(headless, weights=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="no 'header'"):
        load(headless)
    truncated = tmp_path / "truncated.npz"
    save(primitives()["dmp"], truncated)
    truncated.write_bytes(truncated.read_bytes()[:200])
    with pytest.raises(ValueError, match="truncated.npz"):
        load(truncated)
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "absent.npz")
    assert zipfile.is_zipfile(truncated) is False


def test_kind_mismatch_on_typed_load(tmp_path) -> None:
    path = tmp_path / "ring.npz"
    save(primitives()["rhythmic"], path)
    with pytest.raises(ValueError, match="holds a RhythmicDMP, not a DMP"):
        DMP.load(path)
