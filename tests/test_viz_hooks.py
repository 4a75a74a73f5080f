"""dmpctl run/record wiring of the viewers (dmpctl.viz.hooks): one real run of the task with
--rrd and --snapshots (in a child process: MuJoCo must be imported after MUJOCO_GL is chosen)
writes an .rrd holding every execution's start and end event and the whole run on the
sim_time timeline, and one picture per step boundary; wrong or conflicting options are refused
in one line before anything runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dmpctl.cli import app

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "tasks" / "cut_eggplant.yaml"


@pytest.fixture(scope="module")
def viewed_run(shipped_run):
    """The session's run of the whole task with --rrd and --snapshots (conftest.shipped_run)."""
    completed, summary = shipped_run.completed, shipped_run.summary
    assert completed.returncode == (0 if summary["succeeded"] else 1), shipped_run.output
    return completed, summary, shipped_run.rrd, shipped_run.snapshots


def _events_and_end(path: Path, series: str = "/arms/left/position/actual") -> tuple[list[str], float, set[str]]:
    """The text events in order of time, the latest sim_time of ``series``, the entities."""
    import pyarrow as pa
    import rerun as rr

    events: list[tuple[float, str]] = []
    series_end = -np.inf
    entities = set()
    for chunk in rr.chunk.RrdReader(path).stream():
        entities.add(chunk.entity_path)
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times = batch.column(batch.schema.names.index("sim_time")).cast(pa.int64()).to_numpy() / 1e9
        if chunk.entity_path == "/events":
            texts = batch.column(batch.schema.names.index("TextLog:text")).to_pylist()
            events += [(t, text[0]) for t, text in zip(times, texts)]
        elif chunk.entity_path == series:
            series_end = max(series_end, float(times.max()))
    return [text for _, text in sorted(events, key=lambda e: e[0])], series_end, entities


def test_rrd_of_a_run_holds_every_step_event_and_the_whole_run(viewed_run) -> None:
    completed, summary, rrd, _ = viewed_run
    assert f"rrd: {rrd}" in completed.stdout
    events, series_end, entities = _events_and_end(rrd)
    for execution in summary["executions"]:
        label = f"{execution['arm']}.{execution['step']}"
        starts = [e for e in events if e.startswith(label) and " starts" in e]
        ends = [e for e in events if e.startswith(f"{label} ends")]
        executed = sum((e["arm"], e["step"]) == (execution["arm"], execution["step"]) for e in summary["executions"])
        assert len(starts) == len(ends) == executed, (label, events)
    waits = sum(e["waited_from"] is not None for e in summary["executions"])
    assert sum(" waits before " in e for e in events) == waits
    assert events[-1] == ("outcome: success" if summary["succeeded"] else "outcome: failed")
    # the series reach the end of the run (the settling after the last step included)
    run_end = summary["start_time"] + summary["simulated_seconds"]
    assert abs(series_end - run_end) <= 2e-3, (series_end, run_end)
    for entity in ("/world/goals/left", "/world/goals/right", "/world/frames/eggplant", "/arms/right/dmp/phase",
                   "/world/paths/left/executed", "/world/paths/right/demonstrated/cut", "/task/cut_depth"):
        assert entity in entities


def test_snapshots_one_picture_per_step_boundary(viewed_run) -> None:
    completed, summary, _, snapshots = viewed_run
    pictures = sorted(p.name for p in snapshots.glob("*.png"))
    executions = summary["executions"]
    assert len(pictures) == 1 + len(executions)  # the start, then every execution's end
    assert pictures[0] == "00-start.png"
    last = executions[-1]
    suffix = f"-{last['repeat']}" if last["repeats"] > 1 else ""
    assert pictures[-1] == f"{len(executions):02d}-{last['arm']}-{last['step']}{suffix}-end.png"
    import imageio.v3 as iio

    first, final = iio.imread(snapshots / pictures[0]), iio.imread(snapshots / pictures[-1])
    assert first.shape == (480, 640, 3) and first.std() > 5  # a picture, not a blank
    assert np.abs(first.astype(int) - final.astype(int)).mean() > 0.5  # the scene changed


VIDEO_CHILD = """
import json, sys
from pathlib import Path
from dmpctl.viz.hooks import RunVisualizer
from dmpctl.task import execution, placement
from dmpctl.task.staleness import load_learned
from dmpctl.task.loading import load_task
from dmpctl.task.teaching import initial_simulation
task_file, out = load_task(sys.argv[1]), Path(sys.argv[2])
viz = RunVisualizer(task_file, video=out / "run.mp4", video_fps=20, video_size=(160, 112), show_progress=False)
learned, _ = load_learned(task_file)
sim, _ = initial_simulation(task_file)
placement.prepare(task_file, learned, sim, {})
with viz:  # what run_task does with the hooks dmpctl run passes, for the first 0.6 s of the run
    viz.on_start(sim)
    result = execution.execute(task_file, learned, sim, max_seconds=0.6, on_tick=viz.on_tick_hook(),
                               on_step_start=viz.on_step_start, progress=viz.on_step_end)
    written = viz.close(result)
print(json.dumps({"written": {k: str(v) for k, v in written.items()}, "frames": viz.video.frames,
                  "simulated": result.simulated_seconds, "stop": str(result.stop)}))
"""


def test_video_of_a_short_run_is_a_readable_mp4_with_a_frame_per_period(task_copy: Path, tmp_path: Path) -> None:
    """--video through RunVisualizer's hooks (the CLI's), on the first 0.6 s of the task at
    20 frames per simulated second and 160x112 pixels: an MP4 imageio reads back, one frame at
    the start and one per 1/20 s, of that size, showing the arms move."""
    iio2 = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    env = {key: value for key, value in os.environ.items() if key != "DISPLAY"}
    env.setdefault("MUJOCO_GL", "egl")
    completed = subprocess.run([sys.executable, "-c", VIDEO_CHILD, str(task_copy), str(tmp_path)], capture_output=True,
                               text=True, cwd=REPO, env=env, timeout=300)
    if completed.returncode != 0 and any(word in completed.stderr for word in ("EGL", "OpenGL", "gladLoadGL", "offscreen renderer")):
        pytest.skip(f"no headless OpenGL on this machine: {completed.stderr.strip().splitlines()[-1]}")
    assert completed.returncode == 0, completed.stderr
    info = json.loads(completed.stdout.strip().splitlines()[-1])
    assert "did not finish within 0.6 s" in info["stop"]  # the run was cut short, as asked
    video = tmp_path / "run.mp4"
    assert info["written"] == {"video": str(video)}
    expected = int(np.floor(info["simulated"] * 20 + 1e-6)) + 1  # the start, then every 0.05 s
    assert info["frames"] == expected == 13
    with iio2.get_reader(video, format="FFMPEG") as reader:
        frames = [frame for frame in reader]
        assert reader.get_meta_data()["fps"] == pytest.approx(20)
    assert len(frames) == expected and frames[0].shape == (112, 160, 3) and frames[0].dtype == np.uint8
    assert frames[0].std() > 5  # a picture, not a blank
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.1  # the arms moved
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]  # no temporary file left


@pytest.mark.parametrize(("arguments", "message"), [
    (["--rerun", "--rrd", "x.rrd"], "--rerun and --rrd: choose one Rerun sink"),
    (["--rrd", "x.rrd", "--connect", "rerun+http://127.0.0.1:9876/proxy"], "--rrd and --connect: choose one Rerun sink"),
    (["--rrd", "x.txt"], "a Rerun recording file ends in .rrd"),
    (["--connect", "ftp://somewhere"], "expected a Rerun gRPC URL"),
    (["--connect", "rerun+http://127.0.0.1:1/proxy"], "no Rerun viewer listens at 127.0.0.1:1"),
    (["--video", "run.avi"], "a video is saved as .mp4"),
])
def test_conflicting_or_bad_viewer_options_are_refused_in_one_line(arguments, message, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MUJOCO_GL", "egl")  # --video: configure_gl keeps the user's choice
    for command in (["run", str(TASK)], ["record", str(TASK), "--all", "--force"]):
        if command[0] == "record" and arguments[0] == "--video":
            continue
        result = CliRunner().invoke(app, [*command, *arguments])
        assert result.exit_code == 2, result.output
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.output
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_snapshots_refuse_a_folder_that_holds_pictures(tmp_path) -> None:
    (tmp_path / "old.png").write_bytes(b"")
    result = CliRunner().invoke(app, ["run", str(TASK), "--snapshots", str(tmp_path)])
    assert result.exit_code == 2 and "already holds pictures" in result.output, result.output


def test_a_refused_placement_writes_no_rrd_and_keeps_a_previous_one(task_copy: Path, tmp_path) -> None:
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"RRF2 a previous recording")
    result = CliRunner().invoke(app, ["run", str(task_copy), "--place", "eggplant=5,5,0deg", "--rrd", str(rrd)])
    assert result.exit_code == 2 and "placement refused" in result.output, result.output
    assert rrd.read_bytes() == b"RRF2 a previous recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]  # no temporary file left


def test_record_logs_each_saved_recording(task_copy: Path, tmp_path) -> None:
    """record --rrd: the recorded step's path, series and events, without touching teaching."""
    pytest.importorskip("rerun")
    rrd = tmp_path / "record.rrd"
    result = CliRunner().invoke(app, ["record", str(task_copy), "--arm", "right", "--step", "position_knife",
                                      "--force", "--rrd", str(rrd)])
    assert result.exit_code == 0, result.output
    events, series_end, entities = _events_and_end(rrd, "/arms/right/position/actual")
    assert events[0] == "right.position_knife demonstration starts"
    assert events[1].startswith("right.position_knife demonstration ends")
    assert events[-1] == "recording done"
    assert "/world/paths/right/demonstrated/position_knife" in entities
    from dmpctl.task.loading import load_task
    from dmpctl.task.recording import load

    recording = load(load_task(task_copy).recording_path("right", "position_knife"))
    assert "/arms/right/position/actual" in entities
    assert series_end <= recording.extra["sim_time_start"] + recording.t[-1] + 1e-9
    assert series_end >= recording.extra["sim_time_start"] + recording.t[-1] - 5e-3  # the whole demonstration

pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')
