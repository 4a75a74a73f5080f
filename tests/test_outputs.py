"""No command deletes or overwrites anything it did not write (run --out, --snapshots, --video,
--rrd, import -o, record, learn), and a failed run keeps what it executed."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import pytest
from conftest import copy_shipped_task
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.errors import DmpctlError, OutputError
from dmpctl.task import execution
from dmpctl.task.loading import load_task
from dmpctl.task.outputs import VIDEO_TAG, check_run_folder, check_video_file, run_files

runner = CliRunner()


def tree(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` with its content (what must stay as it was)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(args: list[str], message: str) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output and message in result.output, result.output
    return result.output


@pytest.fixture
def user_folder(tmp_path: Path) -> Path:
    """A folder of the user's: a notes file and a sub-folder of documents."""
    folder = tmp_path / "mine"
    (folder / "documents").mkdir(parents=True)
    (folder / "notes.txt").write_text("my notes\n")
    (folder / "documents" / "plan.md").write_text("# plan\n")
    return folder


def test_run_out_into_a_folder_of_the_users_is_refused_and_nothing_changes(task_copy: Path, user_folder: Path) -> None:
    before = tree(user_folder)
    output = refused(["run", str(task_copy), "--out", str(user_folder)], "holds files that are not a dmpctl run")
    assert "notes.txt" in output
    assert tree(user_folder) == before


@pytest.mark.parametrize("where, message", [
    ("{tasks}", "is the folder holding the task file"),
    ("{tasks}/..", "holds the folder holding the task file"),
    ("{tasks}/cut_eggplant", "is the task's data folder"),
    ("{tasks}/../recordings/cut_eggplant", "is the task's recordings"),
    ("{tasks}/../recordings/cut_eggplant/run", "is inside the task's recordings"),
    ("{tasks}/../recordings", "holds the task's recordings"),
    ("{tasks}/cut_eggplant/primitives", "is the task's primitives"),
])
def test_run_out_never_touches_the_tasks_files(task_copy: Path, where: str, message: str) -> None:
    tasks = task_copy.parent
    before = tree(tasks)
    refused(["run", str(task_copy), "--out", where.format(tasks=tasks)], message)
    assert tree(tasks) == before


@pytest.mark.parametrize("out", [".", ""])
def test_run_out_the_working_directory_is_refused(task_copy: Path, tmp_path: Path, monkeypatch, out: str) -> None:
    monkeypatch.chdir(tmp_path)
    refused(["run", str(task_copy), "--out", out], "is the working directory")  # typer reads "" as "."


def test_run_out_below_a_regular_file_or_onto_one_is_refused(task_copy: Path, user_folder: Path) -> None:
    notes = user_folder / "notes.txt"
    refused(["run", str(task_copy), "--out", str(notes / "run")], "is a file, not a folder")
    refused(["run", str(task_copy), "--out", str(notes)], "exists and is not a folder")
    assert notes.read_text() == "my notes\n"


def test_a_previous_runs_folder_is_replaced_but_not_with_a_file_of_the_users_in_it(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"format": "dmpctl-run", "executions": [{"path": "left-a.npz"}]}))
    (run / "left-a.npz").write_bytes(b"x")
    assert run_files(run) == {"run.json", "left-a.npz"}
    assert check_run_folder(run) == run
    (run / "mine.txt").write_text("keep me")
    with pytest.raises(OutputError, match=r"also holds files dmpctl did not write \(mine.txt\)"):
        check_run_folder(run)
    (run / "mine.txt").unlink()
    (run / "run.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(OutputError, match="not a dmpctl run"):
        check_run_folder(run)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_run_folder(empty) == empty and check_run_folder(tmp_path / "new" / "run") == tmp_path / "new" / "run"


def test_the_staged_run_folder_follows_the_umask_and_a_late_change_keeps_both(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        with execution.staged_directory(tmp_path / "run") as staging:
            (staging / "run.json").write_text("{}")
    finally:
        os.umask(old)
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o755
    # a file of the user's appears in the run folder while the run runs: the folder is kept as
    # it is, and this run's files go beside it under a new name
    target = tmp_path / "run"
    (target / "run.json").write_text(json.dumps({"format": "dmpctl-run", "executions": []}))
    with pytest.raises(OutputError, match="this run's files are in"):
        with execution.staged_directory(target, check=check_run_folder) as staging:
            (staging / "run.json").write_text("new")
            (target / "mine.txt").write_text("keep me")
    assert (target / "mine.txt").read_text() == "keep me"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run-")]
    assert len(kept) == 1 and (kept[0] / "run.json").read_text() == "new"


def test_snapshots_video_and_rrd_never_overwrite_a_file_of_the_users(task_copy: Path, user_folder: Path) -> None:
    (user_folder / "holiday.png").write_bytes(b"\x89PNG mine")
    (user_folder / "film.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 not ours")
    (user_folder / "trace.rrd").write_bytes(b"not a rerun file")
    before = tree(user_folder)
    task = str(task_copy)
    refused(["run", task, "--snapshots", str(user_folder)], "already holds pictures")
    refused(["run", task, "--snapshots", str(user_folder / "notes.txt")], "exists and is not a folder")
    refused(["run", task, "--snapshots", str(user_folder / "notes.txt" / "pics")], "is a file, not a folder")
    refused(["run", task, "--video", str(user_folder / "film.mp4")], "was not written by dmpctl")
    refused(["run", task, "--video", str(user_folder / "notes.txt" / "run.mp4")], "is a file, not a folder")
    refused(["run", task, "--rrd", str(user_folder / "trace.rrd")], "is not a Rerun recording")
    assert tree(user_folder) == before


def test_a_video_dmpctl_wrote_may_be_replaced(tmp_path: Path) -> None:
    ours = tmp_path / "ours.mp4"
    ours.write_bytes(b"\x00\x00\x00\x18ftypisom...." + f"comment\x00{VIDEO_TAG}".encode() + b"....")
    assert check_video_file(ours) == ours
    ours.write_bytes(b"\x00\x00\x00\x18ftypisom.... written by someone else")
    with pytest.raises(OutputError, match="was not written by dmpctl"):
        check_video_file(ours)


def test_import_output_and_force_replace_only_recordings(task_copy: Path, tmp_path: Path) -> None:
    csv = tmp_path / "demo.csv"
    csv.write_text("t,x,y,z\n" + "".join(f"{k / 100:.2f},0.5,{0.2 + k / 1e4:.4f},1.0\n" for k in range(1200)))
    base = ["import", str(csv), "--task", str(task_copy), "--arm", "left", "--step", "release", "--force"]
    before = task_copy.read_bytes()
    refused([*base, "-o", str(task_copy)], "a recording is saved as .npz")
    impostor = tmp_path / "data.npz"
    impostor.write_bytes(b"PK\x05\x06" + b"\x00" * 18)  # an empty zip: not a dmpctl recording
    refused([*base, "-o", str(impostor)], "is not a dmpctl file, not a dmpctl recording")
    assert task_copy.read_bytes() == before and impostor.read_bytes() == b"PK\x05\x06" + b"\x00" * 18
    primitives = task_copy.parent / "cut_eggplant" / "primitives" / "left-release.npz"
    refused([*base, "-o", str(primitives)], "is a dmpctl-learned-step file, not a dmpctl recording")


def test_learn_and_record_replace_only_their_own_files(task_copy: Path, tmp_path: Path) -> None:
    root = copy_shipped_task(tmp_path / "copy").parent  # the tasks folder
    task = root / task_copy.name
    primitives = root / "cut_eggplant" / "primitives" / "left-release.npz"
    primitives.write_text("my own file\n")
    refused(["learn", str(task), "--arm", "left", "--step", "release"], "is not a dmpctl file, not a dmpctl primitives file")
    assert primitives.read_text() == "my own file\n"
    recording = root.parent / "recordings" / "cut_eggplant" / "left-release.npz"
    recording.unlink()
    recording.mkdir()
    (recording / "keep.txt").write_text("keep")
    refused(["record", str(task), "--arm", "left", "--step", "release", "--force"], "exists and is not a regular file")
    assert (recording / "keep.txt").read_text() == "keep"


@pytest.mark.parametrize("run, message", [
    ("nope", "no run folder"),
    ("../../../../etc", "is not the folder of a dmpctl run"),
])
def test_plot_of_a_run_that_is_not_there_is_refused(task_copy: Path, run: str, message: str) -> None:
    refused(["plot", str(task_copy), "--run", run, "-o", str(task_copy.parent / "fig.png")], message)
    assert not (task_copy.parent / "fig.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--randomize", "--seed", "-1"], "--seed -1: expected a whole number from 0"),
    (["--connect", "rerun+http://[::1:9876/proxy"], "expected a Rerun gRPC URL"),
    (["--connect", "rerun+http://127.0.0.1:99999/proxy"], "expected a Rerun gRPC URL"),
])
def test_bad_options_are_one_line_errors(task_copy: Path, args: list[str], message: str) -> None:
    refused(["run", str(task_copy), *args], message)


def test_a_run_whose_outcome_cannot_be_judged_keeps_what_it_executed(task_copy: Path, tmp_path: Path, monkeypatch) -> None:
    """An error after execution (here the outcome's) publishes the run folder, marked failed."""
    monkeypatch.setattr(execution, "execute", functools.partial(execution.execute, max_seconds=1.0))

    def broken(*args, **kwargs):
        raise DmpctlError("the outcome could not be judged")

    monkeypatch.setattr(execution, "evaluate_run", broken)
    out = tmp_path / "run"
    with pytest.raises(DmpctlError, match=rf"could not be judged \(the executed recordings are kept in {out}\)"):
        execution.run_task(load_task(task_copy), out=out)
    summary = json.loads((out / "run.json").read_text())
    assert summary["succeeded"] is False and summary["error"] == "the outcome could not be judged"
    saved = sorted(p.name for p in out.glob("*.npz"))
    assert saved and saved == sorted(e["path"] for e in summary["executions"] if e["path"])


def test_run_relearns_over_its_own_primitives_only(task_copy: Path, tmp_path: Path) -> None:
    root = copy_shipped_task(tmp_path / "copy").parent
    primitives = root / "cut_eggplant" / "primitives" / "left-final.npz"
    primitives.write_text("my own file\n")
    refused(["run", str(root / task_copy.name)], "is not a dmpctl file, not a dmpctl primitives file")
    assert primitives.read_text() == "my own file\n"
