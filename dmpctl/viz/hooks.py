"""Glue between the commands and the viewers: Rerun logging, snapshots, videos, progress bars.

``dmpctl run`` feeds a :class:`RunVisualizer` through the hooks of
:func:`dmpctl.task.execution.run_task` (``on_start``, ``on_tick``, ``on_step_start``,
``progress``); ``dmpctl record`` feeds a :class:`RecordVisualizer` with each saved recording
(the only hook :func:`dmpctl.task.teaching.record_steps` offers). Nothing here runs unless an
option asked for it, and the options are checked when the object is made, before any
simulation starts (a wrong suffix or an unreachable viewer costs no 25 s run).

    viz = RunVisualizer(task_file, rrd="run.rrd", snapshots="pictures", video="run.mp4")
    with viz:
        result = run_task(task_file, on_start=viz.on_start, on_tick=viz.on_tick_hook(),
                          on_step_start=viz.on_step_start, progress=viz.on_step_end)
        viz.close(result)

Snapshots and videos need an OpenGL context: :func:`dmpctl.viz.render.configure_gl` runs in
the constructor, so make the visualizer before anything imports mujoco.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import DmpctlError

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.execution import RunResult
    from dmpctl.task.learned import LearnedStep
    from dmpctl.task.loading import TaskFile
    from dmpctl.task.planning import PlannedMotion
    from dmpctl.task.runlog import ExecutionLog
    from dmpctl.task.teaching import StepResult

#: Ticks between two updates of the run's progress bar (0.1 s of simulated time).
PROGRESS_EVERY = 100


def _pose(value: Any) -> tuple[np.ndarray, np.ndarray]:
    """A tracked pose (motion capture) or a ``(position, quaternion)`` pair as the pair."""
    if hasattr(value, "position"):
        return np.asarray(value.position), np.asarray(value.quaternion)
    return np.asarray(value[0]), np.asarray(value[1])


def _execution_label(log: ExecutionLog) -> str:
    return f"{log.arm}-{log.step}" + (f"-{log.repeat}" if log.repeats > 1 else "")


def progress_bar(enabled: bool | None = None, *fields: str) -> Any:
    """A rich progress bar on stdout (description, bar, M/N, elapsed, extra text columns);
    disabled (draws nothing) when stdout is not a terminal, unless ``enabled`` says otherwise."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if enabled is None:
        enabled = sys.stdout.isatty()
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               *(TextColumn(f"{{task.fields[{name}]}}") for name in fields)]
    return Progress(*columns, disable=not enabled, transient=False)


def demonstrated_path(path: Path) -> np.ndarray | None:
    """The TCP positions (n, 3) of a saved recording, read alone (None: no such file or array).

    :func:`dmpctl.task.recording.load` checks and decodes every array (~40 ms a file); a run
    has already checked its recordings when it loaded the primitives learned from them."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as archive:
            return np.ascontiguousarray(archive["tcp_pos"], dtype=np.float32)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


class RunVisualizer:
    """What ``dmpctl run`` shows: a Rerun logger (``--rerun`` / ``--rrd`` / ``--connect``),
    pictures at the step boundaries (``--snapshots DIR``: ``00-start.png``, then one per
    execution's end), an MP4 (``--video FILE``, ``video_fps`` frames per simulated second of
    ``video_size`` = (width, height) pixels) and a progress bar (on a terminal)."""

    def __init__(self, task_file: TaskFile, *, spawn: bool = False, rrd: str | Path | None = None,
                 connect: str | None = None, snapshots: str | Path | None = None,
                 video: str | Path | None = None, show_progress: bool | None = None,
                 video_fps: float = 30.0, video_size: tuple[int, int] = (640, 480), camera: str = "overview") -> None:
        self.task_file = task_file
        self.video_fps, self.video_size = video_fps, video_size
        from dmpctl.viz.render import named_view

        self.view = named_view(camera)  # checked before anything runs
        from dmpctl.task.outputs import check_snapshot_folder, check_video_file

        self.snapshot_directory = check_snapshot_folder(snapshots) if snapshots is not None else None
        self.video_path = check_video_file(video) if video is not None else None
        if self.video_path is not None and (video_size[0] % 16 or video_size[1] % 16):
            raise DmpctlError(f"video size {video_size[0]}x{video_size[1]}: width and height must be multiples of 16 (H.264 blocks)")
        if self.snapshot_directory is not None or self.video_path is not None:
            from dmpctl.viz.render import configure_gl

            configure_gl()  # before anything imports mujoco
        from dmpctl.viz.rerun_log import RerunLogger

        self.logger = RerunLogger.open(spawn=spawn, save=rrd, connect=connect, name=f"dmpctl run {task_file.task.name}")
        self.snapshots: Any = None
        self.video: Any = None
        self.sim: Simulation | None = None
        total = sum(step.repeats for side in ("left", "right") for step in task_file.task.steps(side))
        self.bar = progress_bar(show_progress, "time")
        self._bar_task = self.bar.add_task(f"running {task_file.task.name}", total=total, time="t = 0.0 s")
        self._ticks: list[Callable[[Simulation], Any]] = []
        self._closed = False

    # -- hooks ---------------------------------------------------------------------------------

    def on_start(self, sim: Simulation) -> None:
        """The objects are placed and nothing moved yet: static scene, demonstrations, first picture."""
        self.sim = sim
        self.bar.start()
        if self.logger.enabled:
            self.logger.log_model(sim.model, sim.data)
            for side in ("left", "right"):
                for step in self.task_file.task.steps(side):
                    path = self.task_file.recording_path(side, step.name)
                    positions = demonstrated_path(path)
                    if positions is not None:
                        self.logger.log_demonstration(side, step.name, positions)
            self.logger.event(sim.time, f"run of {self.task_file.task.name} starts")
            self._ticks.append(self.logger.tick)
        if self.snapshot_directory is not None:
            from dmpctl.viz.render import SnapshotSeries

            self.snapshots = SnapshotSeries(self.snapshot_directory, sim.model, view=self.view)
            self.snapshots.take(sim.data, "start")
        if self.video_path is not None:
            from dmpctl.viz.render import VideoWriter

            self.video = VideoWriter(self.video_path, sim.model, fps=self.video_fps, width=self.video_size[0],
                                     height=self.video_size[1], view=self.view)
            self.video.add(sim.data)
            self._ticks.append(lambda s: self.video.add(s.data))
        if not self.bar.disable:
            self._ticks.append(self._update_bar)

    def on_tick_hook(self) -> Callable[[Simulation], None] | None:
        """The per-tick hook to pass to ``run_task`` (None when nothing needs the ticks, so the
        1 kHz loop pays nothing). Decided by the options, before ``on_start``."""
        others = self.video_path is not None or not self.bar.disable
        if self.logger.enabled and not others:
            return self.logger.tick  # the only per-tick work: no dispatch in between
        return self.on_tick if self.logger.enabled or others else None

    def on_tick(self, sim: Simulation) -> None:
        for hook in self._ticks:
            hook(sim)

    def _update_bar(self, sim: Simulation) -> None:
        if sim.tick % PROGRESS_EVERY == 0:
            self.bar.update(self._bar_task, time=f"t = {sim.time:.1f} s")

    def on_step_start(self, log: ExecutionLog, motion: PlannedMotion, learned: LearnedStep) -> None:
        """An execution was planned: its goal, the object frame the goal follows, its DMP terms, a wait."""
        logger = self.logger
        if not logger.enabled:
            return
        from dmpctl.task.objects import tracked_poses
        from dmpctl.viz.rerun_series import dmp_terms

        if log.waited_from is not None:
            logger.event(log.waited_from, f"{log.arm} waits before {log.step}")
        frame = None
        if learned.goal_frame != "world":
            assert self.sim is not None  # on_start gave it
            position, quaternion = _pose(tracked_poses(self.task_file.task, self.sim)[learned.goal_frame])
            frame = (learned.goal_frame, position, quaternion)
        logger.step_started(log.arm, log.step, log.start, goal=(motion.goal.position, motion.goal.quaternion),
                            frame=frame, repeat=log.repeat if log.repeats > 1 else None)
        logger.log_dmp(log.arm, log.start, *dmp_terms(learned.primitive, motion, stride=logger.series_stride))

    def on_step_end(self, log: ExecutionLog) -> None:
        """An execution ended: its path and an event in the recording, a picture, one more step on the bar."""
        self.logger.step_finished(log.arm, log.step, log.end,
                                  note=f"{log.goal_error_mm:.1f} mm / {log.goal_error_deg:.1f} deg from its goal")
        if self.snapshots is not None and self.sim is not None:
            self.snapshots.take(self.sim.data, f"{_execution_label(log)}-end")
        self.bar.advance(self._bar_task)

    # -- the end -------------------------------------------------------------------------------

    def close(self, result: RunResult | None = None, reason: str = "run interrupted") -> dict[str, Path]:
        """Log the outcome (``reason`` when there is no result), finish the files; returns what
        was written (``rrd``, ``video``, ``snapshots``)."""
        if self._closed:
            return {}
        self._closed = True
        written: dict[str, Path] = {}
        if result is not None and self.sim is not None:
            self.bar.update(self._bar_task, time=f"t = {self.sim.time:.1f} s")
        self.bar.stop()
        if self.sim is None and result is None:
            self.logger.discard()  # refused before the run began: nothing to see, keep a previous file
            return written
        try:
            if result is None:
                outcome = reason
            else:
                if result.stop is not None:
                    self.logger.event(result.stop.time, f"run stopped: {result.stop}", level="WARN")
                verdict = "success" if result.succeeded else "failed"
                outcome = f"outcome: {verdict}"
            path = self.logger.close(outcome, t=None if self.sim is None else self.sim.time)
            if path is not None:
                written["rrd"] = path
        finally:
            if self.snapshots is not None:
                self.snapshots.close()
                assert self.snapshot_directory is not None  # the snapshots were taken there
                written["snapshots"] = self.snapshot_directory
            if self.video is not None:
                if result is None:
                    self.video.abort()
                else:
                    video = self.video.close()
                    if video is not None:
                        written["video"] = video
        return written

    def __enter__(self) -> RunVisualizer:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if not self._closed:  # an error or Ctrl-C before close(result): keep the .rrd so far, drop the video
            self.close(None, "run interrupted" if kind is KeyboardInterrupt or kind is None else f"run failed: {value}")


class RecordVisualizer:
    """What ``dmpctl record`` shows: each saved recording logged to Rerun (the TCP path as a line
    strip, position and finger series on the ``sim_time`` timeline, the objects' frames at the
    step's end, start and end events) and a progress bar over the steps (on a terminal)."""

    #: Keep every n-th sample of a 1 kHz recording for the time series (200 Hz).
    STRIDE = 5

    def __init__(self, task_file: TaskFile, steps: int, *, spawn: bool = False, rrd: str | Path | None = None,
                 connect: str | None = None, show_progress: bool | None = None) -> None:
        from dmpctl.viz.rerun_log import RerunLogger

        self.logger = RerunLogger.open(spawn=spawn, save=rrd, connect=connect, name=f"dmpctl record {task_file.task.name}")
        self.bar = progress_bar(show_progress)
        self._bar_task = self.bar.add_task(f"teaching {task_file.task.name}", total=steps)
        self._end = 0.0  # simulated time where the latest recording ended
        self._closed = False

    def __enter__(self) -> RecordVisualizer:
        self.bar.start()
        if self.logger.enabled:
            import rerun as rr

            from dmpctl.viz.rerun_series import FINGER_COLUMNS

            self.logger.recording.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            for side in ("left", "right"):
                self.logger.recording.log(f"arms/{side}/position/actual",
                                          rr.SeriesLines(names=[f"{side} TCP {n}" for n in "xyz"]), static=True)
                self.logger.recording.log(f"arms/{side}/fingers/actual",
                                          rr.SeriesLines(names=[f"{side} {n}" for n in FINGER_COLUMNS]), static=True)
        return self

    def on_step(self, result: StepResult) -> None:
        """A step was recorded and saved: log it, advance the bar."""
        self.bar.advance(self._bar_task)
        if not self.logger.enabled:
            return
        import rerun as rr

        from dmpctl.viz.rerun_scene import xyzw
        from dmpctl.viz.rerun_series import TIMELINE, send_scalars

        rec, recording = self.logger.recording, result.recording
        start = float(recording.extra.get("sim_time_start", 0.0))
        end = start + float(recording.t[-1])
        self._end = max(self._end, end)
        side = recording.arm
        self.logger.event(start, f"{side}.{recording.step} demonstration starts")
        self.logger.log_demonstration(side, recording.step, recording.tcp_pos)
        keep = slice(None, None, self.STRIDE)
        times = [rr.TimeColumn(TIMELINE, duration=start + recording.t[keep])]
        send_scalars(rec, f"arms/{side}/position/actual", times, recording.tcp_pos[keep])
        send_scalars(rec, f"arms/{side}/fingers/actual", times, recording.hand_q[keep])
        rec.set_time(TIMELINE, duration=end)
        for k, name in enumerate(recording.object_names):
            pose = recording.objects[-1, k]
            rec.log(f"world/frames/{name}", rr.Transform3D(translation=pose[:3], quaternion=xyzw(pose[3:])),  # type: ignore[arg-type]  # rerun types quaternion= as Quaternion only; it takes any xyzw array
                    rr.TransformAxes3D(0.12))
        events = recording.extra.get("safety_events") or []
        note = f": safety: {events[0]}" if events else ""
        self.logger.event(end, f"{side}.{recording.step} demonstration ends ({recording.duration:.2f} s) -> {result.path.name}{note}",
                          level="WARN" if events else "INFO")

    def close(self, outcome: str | None = "recording done") -> Path | None:
        if self._closed:
            return None
        self._closed = True
        self.bar.stop()
        return self.logger.close(outcome, t=self._end)

    def __exit__(self, kind, value, traceback) -> None:
        self.close("recording done" if kind is None else "recording interrupted")
