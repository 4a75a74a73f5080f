"""Recordings: bit-exact round trip (at the stored precision), readable with numpy alone,
version 1 still read, damaged or foreign files refused by name."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dmpctl.errors import DmpctlError
from dmpctl.task import recording as recording_module
from dmpctl.task.recording import FORMAT, OPTIONAL_UNITS, STORED_DTYPE, VERSION, Recording, check_continuity, load, save, stored

OBJECTS = ("eggplant", "board")


def make_recording(n: int = 2000, arm: str = "right", step: str = "cut", seed: int = 0) -> Recording:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    phase = np.linspace(0.0, 1.0, n)[:, None]
    quat = np.hstack([np.cos(phase), np.sin(phase) * [[0.6, 0.0, 0.8]]])
    objects = np.zeros((n, len(OBJECTS), 7))
    objects[:, :, 3] = 1.0
    objects[:, 0, :3] = [0.55, 0.0, 0.80]
    objects[:, 1, :3] = [0.55, -0.05, 0.76]
    return Recording(
        task="cut_eggplant",
        step=step,
        arm=arm,
        t=t,
        arm_q=np.sin(phase * np.arange(1, 8)) + 1e-4 * rng.standard_normal((n, 7)),
        hand_q=np.cos(phase * np.arange(1, 16)) * 0.5,
        tcp_pos=np.hstack([0.5 + 0.1 * phase, -0.1 * phase, 0.9 - 0.05 * phase]),
        tcp_quat=quat,
        objects=objects,
        object_names=OBJECTS,
        rate_hz=1000.0,
        state_start=rng.standard_normal(120),
        state_end=rng.standard_normal(120),
        state_spec=8191,
        extra={"teacher": {"seed": seed}},
    )


SAMPLES = ("arm_q", "hand_q", "tcp_pos", "tcp_quat", "objects")


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    """Time and states exactly; samples exactly as float32; saving what was loaded changes nothing."""
    original = make_recording()
    path = save(original, tmp_path / "right-cut.npz")
    loaded = load(path, expect_task="cut_eggplant", expect_step="cut", expect_arm="right")
    for name in ("t", "state_start", "state_end"):
        assert getattr(loaded, name).dtype == np.float64
        assert getattr(loaded, name).tobytes() == getattr(original, name).tobytes(), name
    for name in SAMPLES:
        assert getattr(loaded, name).dtype == np.float64  # in memory always float64
        expected = getattr(original, name).astype(np.float32).astype(np.float64)
        assert getattr(loaded, name).tobytes() == expected.tobytes(), name
        assert getattr(loaded, name).tobytes() == getattr(stored(original), name).tobytes(), name
        assert np.abs(getattr(loaded, name) - getattr(original, name)).max() < 1e-6  # float32: ~1e-7 relative
    again = load(save(loaded, tmp_path / "again.npz"))
    for name in (*SAMPLES, "t", "state_start", "state_end"):
        assert getattr(again, name).tobytes() == getattr(loaded, name).tobytes(), name
    assert loaded.object_names == OBJECTS and loaded.state_spec == 8191
    assert loaded.extra == {"teacher": {"seed": 0}} and loaded.source == "simulated"
    assert loaded.rate_hz == 1000.0 and loaded.created_by.startswith("dmpctl ")
    assert np.array_equal(loaded.object_pose("board"), stored(original).objects[:, 1])


def test_readable_with_numpy_alone(tmp_path: Path) -> None:
    path = save(make_recording(arm="left", step="grasp"), tmp_path / "r.npz")
    with np.load(path, allow_pickle=False) as archive:
        header = json.loads(str(archive["header"]))
        assert archive["tcp_quat"].shape == (2000, 4) and archive["objects"].shape == (2000, 2, 7)
        assert list(archive["object_names"]) == list(OBJECTS)
    assert header["format"] == FORMAT and header["version"] == VERSION
    assert (header["task"], header["step"], header["arm"]) == ("cut_eggplant", "grasp", "left")
    assert header["arrays"]["hand_q"]["columns"][:3] == ["left_thumb_j0", "left_thumb_j1", "left_thumb_j2"]
    assert header["arrays"]["arm_q"]["unit"] == "rad" and header["arrays"]["tcp_quat"]["columns"] == ["w", "x", "y", "z"]
    assert header["rate_hz"] == 1000.0 and header["n_samples"] == 2000
    with np.load(path, allow_pickle=False) as archive:
        assert not set(OPTIONAL_UNITS) & set(archive.files)  # optional: written only when recorded
        for name, dtype in STORED_DTYPE.items():
            if name in OPTIONAL_UNITS:
                continue
            assert archive[name].dtype == np.dtype(dtype), name
            if name in header["arrays"]:
                assert header["arrays"][name]["dtype"] == dtype
        assert archive["hand_q"].flags.f_contiguous and archive["objects"].flags.f_contiguous  # column-major: smaller


def test_commanded_fingers_round_trip_and_are_optional(tmp_path: Path) -> None:
    """hand_target (the fingers' commands) is stored like the samples, named in the header, and
    absent (None) in recordings that did not record it; a wrong shape is refused by name."""
    rec = make_recording(arm="left", step="grasp")
    rec.hand_target = np.clip(rec.hand_q + 0.3, 0.0, None)
    path = save(rec, tmp_path / "with.npz")
    loaded = load(path)
    assert loaded.hand_target.tobytes() == rec.hand_target.astype(np.float32).astype(np.float64).tobytes()
    header = json.loads(str(np.load(path)["header"]))
    assert header["arrays"]["hand_target"] == {"unit": "rad", "columns": header["arrays"]["hand_q"]["columns"], "dtype": "float32"}
    assert load(save(make_recording(), tmp_path / "without.npz")).hand_target is None
    rec.hand_target = rec.hand_target[:-3]
    with pytest.raises(DmpctlError, match=r"hand_target has shape \(1997, 15\), expected \(2000, 15\)"):
        save(rec, tmp_path / "bad.npz")


def test_version_2_is_about_half_the_size_of_version_1(tmp_path: Path) -> None:
    rec = make_recording(n=5000)
    v2 = save(rec, tmp_path / "v2.npz").stat().st_size
    v1 = tmp_path / "v1.npz"
    _write_version_1(rec, v1)
    assert v2 < 0.65 * v1.stat().st_size


def _write_version_1(rec: Recording, path: Path) -> None:
    """A version-1 file as dmpctl 0.1.0 wrote it: every array float64, no dtypes in the header."""
    header = rec.header()
    header["version"] = 1
    for entry in header["arrays"].values():
        del entry["dtype"]
    arrays = {name: getattr(rec, name) for name in ("t", *SAMPLES, "state_start", "state_end")}
    np.savez_compressed(path, header=np.array(json.dumps(header)), object_names=np.array(rec.object_names), **arrays)


def test_version_1_files_still_load_bit_exact(tmp_path: Path) -> None:
    rec = make_recording(arm="left", step="grasp")
    path = tmp_path / "v1.npz"
    _write_version_1(rec, path)
    loaded = load(path, expect_task="cut_eggplant", expect_step="grasp", expect_arm="left")
    for name in ("t", *SAMPLES, "state_start", "state_end"):
        assert getattr(loaded, name).tobytes() == getattr(rec, name).tobytes(), name  # float64 kept
    assert loaded.extra == rec.extra and loaded.state_spec == rec.state_spec


def test_truncated_file_is_refused(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DmpctlError, match=r"r\.npz: the recording is truncated or corrupt"):
        load(path)


def test_corrupted_byte_is_refused(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz", compress=False)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("tcp_pos.npy")
    data[info.header_offset + 200] ^= 0xFF  # inside the tcp_pos array's data
    path.write_bytes(bytes(data))
    with pytest.raises(DmpctlError, match=r"corrupt.*tcp_pos"):
        load(path)


def test_recording_of_another_step_task_or_arm_is_refused(tmp_path: Path) -> None:
    path = save(make_recording(step="position_knife"), tmp_path / "right-cut.npz")
    with pytest.raises(DmpctlError, match=r"right-cut\.npz: this is a recording of step 'position_knife'.*expected step 'cut'"):
        load(path, expect_step="cut")
    with pytest.raises(DmpctlError, match=r"recording of task 'cut_eggplant'.*expected task 'peel_potato'"):
        load(path, expect_task="peel_potato")
    with pytest.raises(DmpctlError, match=r"recording of arm 'right'.*expected arm 'left'"):
        load(path, expect_arm="left")


def _rewrite(path: Path, **changes) -> None:
    """Rewrite an archive with some members (or header fields) changed, the way a foreign tool would."""
    with np.load(path, allow_pickle=False) as archive:
        members = {name: archive[name] for name in archive.files}
    header = json.loads(str(members["header"]))
    header.update(changes.pop("header", {}))
    members["header"] = np.array(json.dumps(header))
    members.update(changes)
    np.savez(path, **members)


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ({"format": "other-tool"}, "not a dmpctl recording (format 'other-tool'"),
        ({"version": 3}, "version 3, this dmpctl reads versions 1 and 2 (written by a newer dmpctl"),
        ({"version": 0}, "version 0, this dmpctl reads versions 1 and 2 (record it again"),
        ({"n_samples": 1999}, "header says 1999 samples, t has 2000"),
        ({"arm": "middle"}, "arm 'middle' is neither left nor right"),
    ],
)
def test_wrong_format_version_or_header(tmp_path: Path, header: dict, message: str) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    _rewrite(path, header=header)
    with pytest.raises(DmpctlError) as caught:
        load(path)
    assert str(caught.value).startswith(f"{path}: ") and message in str(caught.value)


def test_inconsistent_lengths_are_refused(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    rec = make_recording()
    _rewrite(path, hand_q=rec.hand_q[:-5])
    with pytest.raises(DmpctlError, match=r"hand_q has shape \(1995, 15\), expected \(2000, 15\).*inconsistent"):
        load(path)


def test_nan_is_refused_by_name(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    rec = make_recording()
    rec.tcp_pos[700, 1] = np.nan
    _rewrite(path, tcp_pos=rec.tcp_pos)
    with pytest.raises(DmpctlError, match=r"tcp_pos holds NaN or infinity \(first at sample 700, t = 0\.7000 s\)"):
        load(path)


def test_non_increasing_time_is_refused(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    rec = make_recording()
    rec.t[1200] = rec.t[1199]
    _rewrite(path, t=rec.t)
    with pytest.raises(DmpctlError, match=r"time does not increase at sample 1200"):
        load(path)


def test_non_unit_quaternion_is_refused(tmp_path: Path) -> None:
    rec = make_recording()
    rec.tcp_quat[10] *= 1.1
    with pytest.raises(DmpctlError, match=r"tcp_quat at sample 10 is not a unit quaternion"):
        save(rec, tmp_path / "r.npz")
    assert not (tmp_path / "r.npz").exists()


def test_save_refuses_inconsistent_recording(tmp_path: Path) -> None:
    rec = make_recording()
    rec.objects = rec.objects[:, :1]
    with pytest.raises(DmpctlError, match=r"objects has shape \(2000, 1, 7\), expected \(2000, 2, 7\)"):
        save(rec, tmp_path / "r.npz")
    rec = make_recording()
    rec.state_spec = None
    with pytest.raises(DmpctlError, match="without state_spec"):
        save(rec, tmp_path / "r.npz")


def test_unknown_arrays_are_all_nan_and_declared(tmp_path: Path) -> None:
    rec = make_recording()
    rec.arm_q[:] = np.nan
    rec.unknown = ("arm_q",)
    loaded = load(save(rec, tmp_path / "r.npz"))
    assert loaded.unknown == ("arm_q",) and np.isnan(loaded.arm_q).all()
    rec.arm_q[3] = 0.0
    with pytest.raises(DmpctlError, match="arm_q is declared unknown but holds values"):
        save(rec, tmp_path / "r.npz")


def test_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(DmpctlError, match=r"absent\.npz: no such recording"):
        load(tmp_path / "absent.npz")
    text = tmp_path / "demo.csv"
    text.write_text("t,x,y,z\n0,0,0,0\n")
    with pytest.raises(DmpctlError, match=r"demo\.csv: not a dmpctl recording \(not an \.npz archive\)"):
        load(text)
    plain = tmp_path / "plain.npz"
    np.savez(plain, t=np.arange(3.0))
    with pytest.raises(DmpctlError, match="without a dmpctl header"):
        load(plain)


def test_interrupted_write_leaves_no_partial_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "r.npz"
    save(make_recording(step="cut"), path)
    before = path.read_bytes()

    def interrupted(handle, **arrays):
        handle.write(b"PK\x03\x04 half of an archive")
        raise KeyboardInterrupt  # Ctrl-C in the middle of writing

    monkeypatch.setattr(recording_module.np, "savez_compressed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save(make_recording(step="cut", seed=1), path)
    assert path.read_bytes() == before  # the old recording is intact ...
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]  # ... and no temp file is left
    monkeypatch.undo()
    assert load(path).arm_q.tobytes() == stored(make_recording(step="cut")).arm_q.tobytes()

    fresh = tmp_path / "new" / "r.npz"
    monkeypatch.setattr(recording_module.np, "savez_compressed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save(make_recording(), fresh)
    assert list(fresh.parent.iterdir()) == []


def test_unwritable_target_is_a_user_error(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    with pytest.raises(DmpctlError, match="is a directory"):
        save(make_recording(), tmp_path / "taken")
    (tmp_path / "file").write_text("")
    with pytest.raises(DmpctlError, match="cannot write the recording"):
        save(make_recording(), tmp_path / "file" / "r.npz")  # a file where a folder should be


def test_continuity_check_finds_jumps() -> None:
    rec = make_recording()
    check_continuity(rec, "r.npz")  # smooth: fine
    rec.tcp_pos[1000:] += [0.05, 0.0, 0.0]
    with pytest.raises(DmpctlError, match=r"r\.npz: discontinuous: the TCP jumps 50\.\d mm between samples 999 and 1000"):
        check_continuity(rec, "r.npz")


def test_object_poses_read_alone_equal_the_full_load(tmp_path: Path) -> None:
    path = save(make_recording(), tmp_path / "r.npz")
    names, objects = recording_module.load_object_poses(path)
    full = load(path)
    assert names == full.object_names and len(names) > 0
    np.testing.assert_array_equal(objects, full.objects)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DmpctlError, match=r"r\.npz: the recording is truncated or corrupt"):
        recording_module.load_object_poses(path)
