"""Hostile data files end in one clear line naming the file: no hang, no traceback, nothing used
silently. Each corrupted file is built in tmp_path from a copy of a shipped recording or
primitives file (or one the API writes); the shipped files themselves are only read.

Cases (from a fuzzing session): a FIFO or a link to /dev/zero where a recording or primitives
file belongs (hung before), a directory in its place, a primitive of 1e6 s, a malformed
``extra.finger_targets_end``, arrays of other shapes than the header says, NaN in measured
samples, finger goals far outside the hand's range, zip bombs and unknown members (refused
before anything is decompressed), oversize headers, pickles. And what must keep working: the
shipped files, executed (stored) recordings, the DMP library's ValueError contract.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT, copy_shipped_task
from typer.testing import CliRunner

from dmpctl import dmp
from dmpctl.cli import app
from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.task import learned, learning, primitives_file, recording, staleness
from dmpctl.task.importing import read_csv
from dmpctl.task.loading import load_task

SHIPPED = REPO_ROOT / "tasks" / "cut_eggplant"
RECORDING = REPO_ROOT / "recordings" / "cut_eggplant" / "left-final.npz"  # the shortest shipped demonstration
PRIMITIVES = SHIPPED / "primitives" / "left-final.npz"

pytestmark = pytest.mark.skipif(not (RECORDING.is_file() and PRIMITIVES.is_file()), reason="no shipped recordings/primitives")


# -- helpers ----------------------------------------------------------------------------------


@contextlib.contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Fail (TimeoutError) instead of hanging: SIGALRM interrupts a blocking open() of a FIFO or
    an endless read of /dev/zero (PEP 475: the call is not retried when the handler raises)."""

    def expire(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: it hangs")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def members_of(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def header_of(members: dict[str, np.ndarray]) -> dict:
    return json.loads(str(members["header"][()]))


def write_npz(path: Path, members: dict[str, np.ndarray], compress: bool = False) -> Path:
    (np.savez_compressed if compress else np.savez)(path, **members)
    return path


def altered(source: Path, target: Path, edit_header: Callable[[dict], None] | None = None, **arrays) -> Path:
    """A copy of ``source`` with header fields and/or arrays changed, as a foreign tool would write it."""
    members = members_of(source)
    if edit_header is not None:
        header = header_of(members)
        edit_header(header)
        members["header"] = np.array(json.dumps(header))
    members.update(arrays)
    return write_npz(target, members)


def add_member(path: Path, name: str, payload: bytes, level: int = 1) -> None:
    """Append a deflated member to an archive (a zip bomb: zeros compress about 1000:1)."""
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as archive, \
            archive.open(name, "w", force_zip64=True) as member:
        member.write(payload)


def replace_member(path: Path, name: str, payload: bytes) -> None:
    """Rewrite an archive with one member's bytes replaced (deflated, level 1)."""
    with zipfile.ZipFile(path) as archive:
        contents = {info.filename: archive.read(info) for info in archive.infolist() if info.filename != name}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for filename, data in contents.items():
            archive.writestr(filename, data)
        with archive.open(name, "w", force_zip64=True) as member:
            member.write(payload)


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def task_with(tmp_path: Path, recordings: dict[str, Path] | None = None, primitives: dict[str, Path] | None = None):
    """A copy of the shipped task in tmp_path with the given recordings / primitives (arm-step: file)."""
    task_file = load_task(copy_shipped_task(tmp_path, recordings=False, primitives=False))
    for folder, files in ((task_file.paths.recordings, recordings or {}), (task_file.paths.primitives, primitives or {})):
        folder.mkdir(parents=True, exist_ok=True)
        for name, source in files.items():
            shutil.copy(source, folder / f"{name}.npz")
    return task_file


def cli(*args) -> tuple[int, str]:
    """``dmpctl ARGS`` in-process (under a deadline): exit code and stderr."""
    with deadline(30):
        result = CliRunner().invoke(app, [str(a) for a in args])
    return result.exit_code, result.stderr


def cli_subprocess(*args) -> tuple[int, str]:
    """``dmpctl ARGS`` as its own process, killed after 30 s (a hang fails the test)."""
    command = [sys.executable, "-c", "from dmpctl.cli import app; app()", *map(str, args)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail(f"dmpctl {' '.join(map(str, args))} hangs (killed after 30 s)")
    return done.returncode, done.stderr


def assert_one_line(code: int, stderr: str, path: Path, *fragments: str) -> None:
    assert code == 2, stderr
    assert "Traceback" not in stderr
    assert stderr.count("\n") == 1 and stderr.startswith(f"error: {path}: "), stderr
    for fragment in fragments:
        assert fragment in stderr, stderr


def raises_naming(path: Path, *fragments: str, error: type[Exception] = DmpctlError):
    """``pytest.raises`` for an error whose message starts with the path and holds the fragments."""

    @contextlib.contextmanager
    def check():
        with pytest.raises(error) as caught:
            yield caught
        message = str(caught.value)
        assert message.startswith(f"{path}: "), message
        assert "\n" not in message, message
        for fragment in fragments:
            assert fragment in message, message

    return check()


# -- 1, 2: not a regular file: refused before it is opened -----------------------------------


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo.npz"
    os.mkfifo(path)
    return path


@pytest.fixture
def dev_zero(tmp_path: Path) -> Path:
    path = tmp_path / "zero.npz"
    path.symlink_to("/dev/zero")
    return path


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory"])
def test_a_recording_or_primitives_file_that_is_no_regular_file_is_refused_by_name(kind, tmp_path, request) -> None:
    if kind == "directory":
        path = tmp_path / "dir.npz"
        path.mkdir()
        expected = "is a directory"
    else:
        path = request.getfixturevalue(kind)
        expected = "not a regular file"
    with deadline(10):
        with raises_naming(path, expected, "recording", error=DataFileError):
            recording.load(path)
        with raises_naming(path, expected, "recording", error=DataFileError):
            recording.load_object_poses(path)
        with raises_naming(path, expected, "primitives file", error=DataFileError):
            primitives_file.load(path)
        with raises_naming(path, expected, error=ValueError):  # the DMP library keeps its contract
            dmp.load(path)
        with raises_naming(path, expected, "CSV file", error=DataFileError):
            read_csv(path)
        with raises_naming(path, expected, error=DataFileError):
            learned.file_sha256(path)


def test_learn_with_a_fifo_recording_ends_in_one_line(tmp_path: Path) -> None:
    task_file = task_with(tmp_path)
    path = task_file.recording_path("left", "final")
    os.mkfifo(path)
    code, stderr = cli_subprocess("learn", task_file.path, "--arm", "left", "--step", "final")
    assert_one_line(code, stderr, path, "not a regular file", "not a recording")


def test_run_with_a_fifo_primitives_file_ends_in_one_line_and_keeps_it(tmp_path: Path) -> None:
    task_file = task_with(tmp_path, recordings={"left-final": RECORDING})
    path = primitives_file.primitives_path(task_file, "left", "final")
    os.mkfifo(path)
    code, stderr = cli_subprocess("run", task_file.path)
    assert_one_line(code, stderr, path, "not a regular file", "not a primitives file")
    assert path.is_fifo()  # refused, not learned again over it


def test_plot_and_run_with_a_recording_linked_to_dev_zero_end_in_one_line(tmp_path: Path) -> None:
    task_file = task_with(tmp_path, primitives={"left-final": PRIMITIVES})
    path = task_file.recording_path("left", "final")
    path.symlink_to("/dev/zero")
    code, stderr = cli("plot", task_file.path, "--arm", "left", "--step", "final")
    assert_one_line(code, stderr, path, "not a regular file", "not a recording")
    with deadline(10):  # run: its staleness check hashed the recording (forever, for /dev/zero) ...
        assert staleness.staleness(task_file, "left", "final") == f"{path}: not a regular file (a device, pipe or socket), not a recording"
        with raises_naming(path, "not a regular file", error=DataFileError):  # ... and learning it again refuses it
            learning.learn_step(task_file, "left", "final")


def test_a_directory_in_place_of_a_recording_is_one_line(tmp_path: Path) -> None:
    task_file = task_with(tmp_path)
    path = task_file.recording_path("left", "final")
    path.mkdir()
    code, stderr = cli("learn", task_file.path, "--arm", "left", "--step", "final")
    assert_one_line(code, stderr, path, "is a directory, not a recording")


# -- 3: header parameters within their ranges -------------------------------------------------


def test_a_primitive_of_a_million_seconds_is_refused_on_load(tmp_path: Path) -> None:
    def million(header: dict) -> None:
        params = header["primitive"]["parameters"]
        params["position"]["duration"] = params["orientation"]["inner"]["duration"] = header["demo"]["duration"] = 1e6

    path = altered(PRIMITIVES, tmp_path / "long.npz", million)
    with raises_naming(path, "duration 1000000.0 s is outside (0, 120] s", error=DataFileError):
        primitives_file.load(path)
    path = altered(PRIMITIVES, tmp_path / "demo.npz", lambda h: h["demo"].update(duration=1e6))
    with raises_naming(path, "demo.duration 1000000.0 s", error=DataFileError):
        primitives_file.load(path)
    # a default rollout of billions of samples, values whose squares overflow: refused as well
    path = altered(PRIMITIVES, tmp_path / "dt.npz", lambda h: h["primitive"]["parameters"]["position"].update(dt=1e-9))
    with raises_naming(path, "the position primitive's dt 1e-09 s is outside [duration / 2000000, duration]", error=DataFileError):
        primitives_file.load(path)
    start = members_of(PRIMITIVES)["primitive.orientation.q_start"].copy()
    start[0] = 1e300
    path = altered(PRIMITIVES, tmp_path / "huge.npz", **{"primitive.orientation.q_start": start})
    with raises_naming(path, "array 'primitive.orientation.q_start' holds values beyond ±1e+09", error=DataFileError):
        primitives_file.load(path)


def test_learning_refuses_a_demonstration_longer_than_a_primitive_may_last(tmp_path: Path) -> None:
    task_file = task_with(tmp_path)
    rec = recording.load(RECORDING)
    stretch = 130.0 / rec.duration
    rec = dataclasses.replace(rec, t=rec.t * stretch, rate_hz=rec.rate_hz / stretch)
    path = recording.save(rec, task_file.recording_path("left", "final"), compress=False)
    with raises_naming(path, "lasts 130.0 s, longer than a step's primitive may (120 s)"):
        learning.learn_step(task_file, "left", "final")


# -- 4: extra.finger_targets_end -------------------------------------------------------------


@pytest.mark.parametrize(
    ("targets", "message"),
    [
        ({"left": [0.0] * 14, "right": [0.0] * 15}, "extra.finger_targets_end.left must be 15 finite numbers (rad), got [0.0,"),
        ({"left": "open", "right": [0.0] * 15}, "extra.finger_targets_end.left must be 15 finite numbers (rad), got 'open'"),
        ({"left": [0.0] * 14 + ["x"], "right": [0.0] * 15}, "extra.finger_targets_end.left must be 15 finite numbers"),
        ({"left": [0.0] * 14 + [float("nan")], "right": [0.0] * 15}, "extra.finger_targets_end.left must be 15 finite numbers"),
        ({"left": [0.0] * 14 + [True], "right": [0.0] * 15}, "extra.finger_targets_end.left must be 15 finite numbers"),
        ({"left": [0.0] * 15, "right": [0.0] * 4 + [10.0] + [0.0] * 10}, "extra.finger_targets_end.right[4] (right_index_j1) is 10 rad"),
        ("both open", "extra.finger_targets_end must map left and right to their 15 finger joint targets (rad), got 'both open'"),
        ({"middle": [0.0] * 15}, "extra.finger_targets_end must map left and right"),
    ],
)
def test_malformed_finger_targets_end_is_refused_naming_file_and_key(tmp_path: Path, targets, message: str) -> None:
    path = altered(RECORDING, tmp_path / "r.npz", lambda h: h["extra"].update(finger_targets_end=targets))
    with raises_naming(path, message):
        recording.load(path)


def test_extra_must_be_an_object(tmp_path: Path) -> None:
    path = altered(RECORDING, tmp_path / "r.npz", lambda h: h.update(extra=["finger_targets_end"]))
    with raises_naming(path, "extra must be an object"):
        recording.load(path)


# -- 5: nothing used silently ------------------------------------------------------------------


def test_primitive_weights_with_a_kernel_fewer_than_the_header_says_are_refused(tmp_path: Path) -> None:
    members = members_of(PRIMITIVES)
    n_basis = header_of(members)["dmp"]["n_basis"]
    weights = members["primitive.position.weights"]
    assert weights.shape == (n_basis, 18)
    path = altered(PRIMITIVES, tmp_path / "p.npz", **{"primitive.position.weights": weights[:-1]})
    with raises_naming(path, f"'primitive.position.weights' is float64 of shape ({n_basis - 1}, 18), the header says float64 of shape ({n_basis}, 18)"):
        primitives_file.load(path)
    # the header's own kernel count is checked too (not only its agreement with the arrays)
    path = altered(PRIMITIVES, tmp_path / "q.npz", lambda h: h["dmp"].update(n_basis=100000))
    with raises_naming(path, "dmp.n_basis 100000 is not a number of kernels from 3 to 300"):
        primitives_file.load(path)
    path = altered(PRIMITIVES, tmp_path / "o.npz", **{"primitive.orientation.q_goal": np.array([1.0, 0.0, 0.0])})
    with raises_naming(path, "'primitive.orientation.q_goal' is float64 of shape (3,), the header says float64 of shape (4,)"):
        primitives_file.load(path)


def test_nan_in_a_measured_hand_q_is_refused(tmp_path: Path) -> None:
    members = members_of(RECORDING)
    assert header_of(members)["unknown"] == [] and header_of(members)["filled"] == {}  # every array measured
    hand_q = members["hand_q"].copy()
    hand_q[100, 4] = np.nan
    path = altered(RECORDING, tmp_path / "r.npz", hand_q=hand_q)
    with raises_naming(path, "hand_q holds NaN or infinity (first at sample 100"):
        recording.load(path)
    # NaN is allowed only where the header declares the array unknown, and then all of it
    path = altered(RECORDING, tmp_path / "u.npz", lambda h: h.update(unknown=["hand_q"]), hand_q=hand_q)
    with raises_naming(path, "hand_q is declared unknown but holds values"):
        recording.load(path)
    everywhere = np.full_like(hand_q, np.nan)
    both = altered(RECORDING, tmp_path / "b.npz", lambda h: h.update(unknown=["hand_q"], filled={"hand_q": "constant"}), hand_q=everywhere)
    with raises_naming(both, "hand_q is declared both unknown (all NaN, not measured) and filled"):
        recording.load(both)
    twice = altered(RECORDING, tmp_path / "t.npz", lambda h: h.update(unknown=["hand_q", "hand_q"]), hand_q=everywhere)
    with raises_naming(twice, "unknown must name each unknown array once"):
        recording.load(twice)
    text = altered(RECORDING, tmp_path / "s.npz", lambda h: h.update(unknown="hand_q"), hand_q=everywhere)
    with raises_naming(text, "the header's unknown must be a list"):
        recording.load(text)


def test_finger_goals_outside_the_hands_range_are_refused(tmp_path: Path) -> None:
    members = members_of(PRIMITIVES)
    goal = members["primitive.position.goal"].copy()
    goal[3 + 4] = 10.0  # index_j1, 10 rad
    fingers = header_of(members)["goal"]["fingers"]
    fingers[4] = 10.0
    path = altered(PRIMITIVES, tmp_path / "p.npz", lambda h: h["goal"].update(fingers=fingers), **{"primitive.position.goal": goal})
    with raises_naming(path, "finger goal of index_j1 is 10 rad, outside the hand's range (-0.50 to 1.98 rad", error=DataFileError):
        primitives_file.load(path)
    only_header = altered(PRIMITIVES, tmp_path / "h.npz", lambda h: h["goal"].update(fingers=fingers))
    with raises_naming(only_header, "goal.fingers of index_j1 is 10 rad"):
        primitives_file.load(only_header)
    # the shipped knife grip commands fingers beyond their joint range, within the margin: loads
    primitives_file.load(SHIPPED / "primitives" / "right-cut.npz")


def test_learning_refuses_fingers_outside_the_hands_range(tmp_path: Path) -> None:
    """learn does not write a primitive that load would refuse: a commanded finger at 10 rad."""
    task_file = task_with(tmp_path)
    rec = recording.load(RECORDING)
    rec.hand_target[:, 4] = 10.0
    path = recording.save(rec, task_file.recording_path("left", "final"), compress=False)
    with raises_naming(path, "the learned finger goal of index_j1 is 10 rad, outside the hand's range"):
        learning.learn_step(task_file, "left", "final")


def test_an_unknown_member_is_refused_by_name_without_being_decompressed(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "r.npz"
    shutil.copy(RECORDING, path)
    add_member(path, "junk.npy", bytes(10 * 2**20))
    prim = tmp_path / "p.npz"
    shutil.copy(PRIMITIVES, prim)
    add_member(prim, "junk.npy", bytes(2**20))
    opened = []
    real_open = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open", lambda self, name, *a, **k: opened.append(getattr(name, "filename", name)) or real_open(self, name, *a, **k))
    with raises_naming(path, "member 'junk.npy' (10.0 MiB decompressed) is not part of a dmpctl recording"):
        recording.load(path)
    with raises_naming(path, "member 'junk.npy'"):
        recording.load_object_poses(path)
    assert "junk.npy" not in opened and opened  # the header was read, the junk never
    with raises_naming(prim, "member 'junk.npy'", "is not part of a dmpctl primitives file", error=DataFileError):
        primitives_file.load(prim)
    assert "junk.npy" not in opened


def test_a_zip_bomb_member_is_refused_before_it_is_decompressed(tmp_path: Path, monkeypatch) -> None:
    """A known member far larger (decompressed) than its shape from the header can take: 64 MiB of
    zeros after hand_q's data (deflated to 64 kB). Refused from the zip directory alone."""
    hand_q = members_of(RECORDING)["hand_q"]
    path = tmp_path / "r.npz"
    shutil.copy(RECORDING, path)
    replace_member(path, "hand_q.npy", npy_bytes(hand_q) + bytes(64 * 2**20))
    assert path.stat().st_size < 2 * RECORDING.stat().st_size
    opened = []
    real_open = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open", lambda self, name, *a, **k: opened.append(getattr(name, "filename", name)) or real_open(self, name, *a, **k))
    with raises_naming(path, "member 'hand_q.npy' would decompress to 64.6 MiB, more than an array of shape (10474, 15) can take"):
        recording.load(path)
    assert "hand_q.npy" not in opened
    task_file = task_with(tmp_path / "task")
    shutil.copy(path, task_file.recording_path("left", "final"))
    code, stderr = cli("learn", task_file.path, "--arm", "left", "--step", "final")
    assert_one_line(code, stderr, task_file.recording_path("left", "final"), "would decompress to 64.6 MiB")


def test_a_member_whose_npy_header_claims_a_huge_shape_is_refused_without_allocating(tmp_path: Path) -> None:
    """file_size small and honest, but the .npy header says (10^9, 15): refused from the header
    (numpy would allocate 60 GB before reading)."""
    hand_q = members_of(RECORDING)["hand_q"]
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": True, "shape": (10**9, 15)})
    path = tmp_path / "r.npz"
    shutil.copy(RECORDING, path)
    replace_member(path, "hand_q.npy", header.getvalue() + hand_q.astype("<f4").tobytes(order="F"))
    with deadline(10), raises_naming(path, "member 'hand_q.npy' holds 628440 bytes of data, but its shape (1000000000, 15) of float32 takes 60000000000"):
        recording.load(path)


def test_a_header_larger_than_its_bound_is_refused(tmp_path: Path) -> None:
    path = altered(RECORDING, tmp_path / "r.npz", lambda h: h["extra"].update(padding="x" * (1 << 20)))
    with raises_naming(path, "member 'header.npy' would decompress to 4.0 MiB, more than a header may take (4 MiB)"):
        recording.load(path)
    prim = altered(PRIMITIVES, tmp_path / "p.npz", lambda h: h.update(padding="x" * (1 << 18)))
    with raises_naming(prim, "member 'header.npy' would decompress to 1.0 MiB, more than a header may take (1 MiB)", error=DataFileError):
        primitives_file.load(prim)


def test_a_wrong_n_samples_or_object_count_in_the_header_is_refused_before_reading(tmp_path: Path) -> None:
    path = altered(RECORDING, tmp_path / "n.npz", lambda h: h.update(n_samples="many"))
    with raises_naming(path, "the header's n_samples 'many' is not a number of samples"):
        recording.load(path)
    path = altered(RECORDING, tmp_path / "o.npz", lambda h: h.update(object_names=["eggplant", "board"]))
    with raises_naming(path, "objects has shape (10474, 3, 7), expected (10474, 2, 7)"):
        recording.load(path)


def test_pickled_members_are_never_loaded(tmp_path: Path, monkeypatch) -> None:
    import pickle

    monkeypatch.setattr(pickle, "loads", lambda *a, **k: pytest.fail("a pickle was loaded"))
    monkeypatch.setattr(pickle, "load", lambda *a, **k: pytest.fail("a pickle was loaded"))
    members = members_of(RECORDING)
    members["object_names"] = np.array(list(members["object_names"]), dtype=object)
    path = tmp_path / "r.npz"
    np.savez(path, allow_pickle=True, **members)
    with raises_naming(path, "object_names.npy", "holds Python objects (pickle), which dmpctl never loads"):
        recording.load(path)
    prim_members = members_of(PRIMITIVES)
    prim_members["primitive.position.goal"] = np.array(list(prim_members["primitive.position.goal"]), dtype=object)
    prim = tmp_path / "p.npz"
    np.savez(prim, allow_pickle=True, **prim_members)
    with raises_naming(prim, "holds Python objects (pickle)", error=DataFileError):
        primitives_file.load(prim)


def test_the_dmp_library_refuses_by_valueerror_and_keeps_filenotfounderror(tmp_path: Path) -> None:
    path = tmp_path / "reach.npz"
    t = np.linspace(0.0, 1.0, 201)
    dmp.DMP.fit(t, np.outer(t**2, [0.1, 0.2]), 10).save(path)
    add_member(path, "junk.npy", bytes(2**20))
    with raises_naming(path, "do not match", error=ValueError):
        dmp.load(path)
    with pytest.raises(FileNotFoundError):
        dmp.load(tmp_path / "absent.npz")


# -- 6: what must keep working ----------------------------------------------------------------


def test_the_shipped_files_load_unchanged() -> None:
    for path in sorted((REPO_ROOT / "recordings" / "cut_eggplant").glob("*.npz")):
        before = path.read_bytes()
        arm, step = path.stem.split("-", 1)
        rec = recording.load(path, expect_task="cut_eggplant", expect_arm=arm, expect_step=step)
        names, objects = recording.load_object_poses(path)
        assert names == rec.object_names and np.array_equal(objects, rec.objects)
        assert path.read_bytes() == before
    for path in sorted((SHIPPED / "primitives").glob("*.npz")):
        arm, step = path.stem.split("-", 1)
        learned = primitives_file.load(path, expect_task="cut_eggplant", expect_arm=arm, expect_step=step)
        assert learned.primitive.position.n_basis == learned.settings["n_basis"]


@pytest.mark.parametrize("compress", [False, 1, True])
def test_executed_recordings_still_round_trip(tmp_path: Path, compress) -> None:
    executed = dataclasses.replace(recording.load(RECORDING), source="executed", extra={"run": {"repeat": 1}})
    path = recording.save(executed, tmp_path / "left-final-1.npz", compress=compress)
    with zipfile.ZipFile(path) as archive:
        assert {info.compress_type for info in archive.infolist()} == {zipfile.ZIP_STORED if compress is False else zipfile.ZIP_DEFLATED}
    again = recording.load(path)
    assert again.source == "executed"
    for name in ("t", "arm_q", "hand_q", "hand_target", "tcp_pos", "tcp_quat", "objects", "state_end"):
        assert getattr(again, name).tobytes() == getattr(executed, name).tobytes(), name


def test_a_corrupted_byte_in_a_stored_recording_still_fails_its_checksum(tmp_path: Path) -> None:
    path = recording.save(recording.load(RECORDING), tmp_path / "r.npz", compress=False)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("hand_q.npy")
    data[info.header_offset + 4096] ^= 0xFF
    path.write_bytes(bytes(data))
    with raises_naming(path, "corrupt (checksum of 'hand_q.npy' fails)"):
        recording.load(path)
