"""Logging a simulated run to Rerun without slowing the 1 kHz loop: :class:`RerunLogger`, its sinks
(a spawned viewer, a viewer's URL, an ``.rrd`` file) and when it samples and sends.

The scene's geoms are logged once, static, as Rerun primitives under one entity per body; on
the sampled ticks only numbers are copied into preallocated numpy buffers (body poses, commanded
and actual TCP poses, fingers, contact force, cut depth: one row copy per buffer), and the
buffers go to Rerun with one ``send_columns`` per entity: at every step's end for a viewer
watching live (``spawn`` / ``connect``), and for an ``.rrd`` file only when a buffer is full
and at ``close`` (a file is read after the run; each flush costs ~15 ms of fixed work, so
sending one step at a time would cost more than the data). The executed paths are updated at
every step's end either way. Per-call ``rr.log`` at 1 kHz costs about 140 µs a tick, columns
well under 1 µs (shared/guides).

Rates: the time series are sampled at 100 Hz and the scene at about 30 Hz (every third series
sample: 33 Hz) of simulated time, plus each step's last tick, not at the 1 kHz of the loop:
the arms' motions have no content above a few Hz, a plot of a whole run has fewer pixels than
100 Hz samples, and 30 Hz is a video's frame rate; every sample the viewer would not show
costs buffering, encoding and file space.
Contact forces sampled at 100 Hz can miss a 1 ms spike (the executed recordings keep every
tick). Pass ``series_rate_hz`` / ``scene_rate_hz`` to :meth:`RerunLogger.open` for more.

How ``record`` / ``run`` use it (everything is a no-op on a logger without a sink, the default)::

    logger = RerunLogger.open(save="run.rrd")        # or spawn=True, or connect="rerun+http://..."
    logger.log_model(sim.model)                      # once: static geometry, body entities
    logger.log_demonstration("left", "grasp", recording.tcp_pos)   # optional
    ... at a step's start:
    logger.step_started("left", "grasp", sim.time, goal=(position, quaternion),
                        frame=("eggplant", position, quaternion))
    logger.log_dmp("left", sim.time, *dmp_terms(learned.primitive, motion, stride=logger.series_stride))
    ... every tick, after sim.step():
    logger.tick(sim)
    ... at the step's end (the path so far; a live viewer also gets the buffers):
    logger.step_finished("left", "grasp", sim.time)
    logger.event(sim.time, "right waits for left.place_on_board")
    logger.close("outcome: success")                 # or use the logger as a context manager

Entities: ``world/bodies/BODY/GEOM`` (3-D scene), ``world/paths/ARM/{demonstrated,executed}``
(line strips), ``world/goals/ARM`` and ``world/frames/OBJECT`` (frames), ``arms/ARM/...`` (time
series: position, orientation, tracking_error, fingers, contact_force, dmp/phase,
dmp/forcing), ``task/cut_depth``, ``task/blade_force``, ``events`` (text log). Timeline
``sim_time`` (simulated seconds). ``.rrd`` files are written under a temporary name and renamed
when the logger is closed (readers never see half a file).

The parts: :mod:`dmpctl.viz.rerun_scene` (the model's geoms as Rerun entities),
:mod:`dmpctl.viz.rerun_series` (the buffers and how they are sent as columns),
:mod:`dmpctl.viz.rerun_blueprint` (the viewer's default layout).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import DmpctlError
from dmpctl.robot.contract import CONTROL_PERIOD, SIDES
from dmpctl.viz.rerun_blueprint import default_blueprint
from dmpctl.viz.rerun_scene import VISUAL_GROUPS, log_scene, xyzw
from dmpctl.viz.rerun_series import TIMELINE, BodyPoses, SeriesBuffer, log_series_lines, send_scalars

if TYPE_CHECKING:
    import mujoco

    from dmpctl.sim import Simulation

#: Seconds ``close`` waits for the last data to reach the sink (a viewer that went away must not hang the run).
FLUSH_TIMEOUT = 10.0
class RerunLogger:
    """Buffered Rerun logging of a simulation; without a sink (the default) every call returns at once."""

    def __init__(self, recording: Any = None, *, series_rate_hz: float = 100.0, scene_rate_hz: float = 30.0,
                 buffer_seconds: float = 30.0, sink: str = "none", path: Path | None = None,
                 temporary: Path | None = None, flush_at_step_ends: bool | None = None) -> None:
        self.recording = recording
        self.enabled = recording is not None
        self.sink, self.path, self._temporary = sink, path, temporary
        #: Send the buffers at every step's end (default: for a live viewer, not for a file).
        self.flush_at_step_ends = sink in ("spawn", "connect") if flush_at_step_ends is None else flush_at_step_ends
        self.series_stride = max(1, round(1000.0 / series_rate_hz))
        #: The scene is sampled on every scene_every-th series sample (every scene_stride ticks).
        self.scene_every = max(1, round(1000.0 / scene_rate_hz / self.series_stride))
        self.scene_stride = self.scene_every * self.series_stride
        # Ticks until the next sample (1: the first tick is sampled); series samples until the scene's.
        self._countdown = self._scene_countdown = 1
        self._series = SeriesBuffer()  # empty until log_model
        self._poses = BodyPoses()
        self._buffer_seconds = buffer_seconds
        self._executed: dict[str, list[np.ndarray]] = {side: [] for side in SIDES}
        self._path_rows = 0  # rows of the series buffer already added to the executed paths
        self._closed = False
        self._sim: Simulation | None = None
        self._timestep = CONTROL_PERIOD
        self.last_time = 0.0
        self.counts = {"flushes": 0, "series_samples": 0, "scene_samples": 0}

    # -- opening -------------------------------------------------------------------------------

    @classmethod
    def open(cls, *, spawn: bool = False, save: str | Path | None = None, connect: str | None = None,
             name: str = "dmpctl", **options) -> RerunLogger:
        """A logger with one sink: ``spawn`` a viewer, ``save`` an .rrd file, or ``connect`` to a
        viewer's gRPC URL (e.g. ``rerun+http://127.0.0.1:9876/proxy``); none: a logger that does
        nothing (costs one attribute check a call)."""
        chosen = [label for label, value in (("--rerun", spawn), ("--rrd", save), ("--connect", connect)) if value]
        if len(chosen) > 1:
            raise DmpctlError(f"{' and '.join(chosen)}: choose one Rerun sink")
        if not chosen:
            return cls(None, **options)
        import rerun as rr

        recording = rr.RecordingStream(application_id=name)
        blueprint = default_blueprint()
        if save:
            path = Path(save)
            if path.suffix != ".rrd":
                raise DmpctlError(f"{path}: a Rerun recording file ends in .rrd")
            check_rrd_file(path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
                os.close(fd)
            except OSError as error:
                raise DmpctlError(f"{path}: cannot write the Rerun recording: {error.strerror or error}") from None
            recording.save(temporary, default_blueprint=blueprint)
            return cls(recording, sink="save", path=path, temporary=Path(temporary), **options)
        if spawn:
            try:
                recording.spawn(default_blueprint=blueprint)
            except Exception as error:  # the viewer binary is missing or cannot start
                raise DmpctlError(f"--rerun: cannot start the Rerun viewer: {error}") from None
            return cls(recording, sink="spawn", **options)
        assert connect  # the one sink chosen
        _check_listening(connect)
        try:
            recording.connect_grpc(connect, default_blueprint=blueprint)
        except (RuntimeError, ValueError) as error:
            raise DmpctlError(f"--connect {connect}: {error}") from None
        return cls(recording, sink="connect", **options)

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.close("interrupted" if kind is KeyboardInterrupt else None)

    # -- static content ------------------------------------------------------------------------

    def log_model(self, model: mujoco.MjModel, data: mujoco.MjData | None = None, groups: tuple[int, ...] = VISUAL_GROUPS) -> None:
        """Log the model's geoms once (static) under ``world/bodies/BODY``; bodies that can move
        (a joint in their chain, or mocap) get a transform per scene sample, the others one static
        transform (from ``data``, or the model's default pose)."""
        if not self.enabled:
            return
        body_paths, bodies = log_scene(self.recording, model, data, groups)
        self._timestep = float(model.opt.timestep)
        series_rows = int(self._buffer_seconds * 1000.0 / self.series_stride) + 1
        scene_rows = int(self._buffer_seconds * 1000.0 / self.scene_stride) + 1
        self._series = SeriesBuffer(series_rows)
        self._poses = BodyPoses(scene_rows, bodies, [body_paths[b] for b in bodies])
        log_series_lines(self.recording)

    def log_demonstration(self, side: str, step: str, positions: np.ndarray) -> None:
        """A demonstrated TCP path (static line strip ``world/paths/ARM/demonstrated/STEP``)."""
        if not self.enabled:
            return
        rr = _rerun()
        self.recording.log(f"world/paths/{side}/demonstrated/{step}",
                           rr.LineStrips3D([np.asarray(positions, dtype=np.float32)], colors=[(40, 160, 40)], radii=[0.002]),
                           static=True)

    # -- per tick ------------------------------------------------------------------------------

    def tick(self, sim: Simulation) -> None:
        """Copy this tick's numbers into the buffers: the first tick, then every ``series_stride``
        (series) / ``scene_stride`` (scene) ticks, and a step's last tick (``step_finished``);
        flushes by itself when a buffer is full. Call after ``sim.step()``. The ticks in between
        cost one countdown (the loop calls this 1000 times a simulated second)."""
        countdown = self._countdown - 1
        if countdown:
            self._countdown = countdown
            return
        self._sample(sim)

    def _sample(self, sim: Simulation) -> None:
        self._countdown = self.series_stride
        if not self.enabled:
            self._countdown = 1 << 62  # a logger without a sink: never again
            return
        self._sample_series(sim)
        self._sim = sim
        scene = self._scene_countdown - 1
        if scene:
            self._scene_countdown = scene
        else:
            self._scene_countdown = self.scene_every
            self._sample_scene(sim)

    def _sample_last_tick(self) -> None:
        """Sample the latest tick if the strides skipped it: a step's data ends where the step does."""
        if self._sim is None:
            return
        if self._countdown != self.series_stride:  # the latest tick was not sampled
            self._sample_series(self._sim)
            self._sample_scene(self._sim)
        elif self._scene_countdown != self.scene_every:  # its series were, not its scene
            self._sample_scene(self._sim)
        self._countdown, self._scene_countdown = self.series_stride, self.scene_every  # both hold this tick now

    def _sample_series(self, sim: Simulation) -> None:
        if self._series.n == self._series.capacity:
            if self._series.capacity == 0:
                raise RuntimeError("RerunLogger.tick before log_model: log the model first")
            self.flush()
        self.last_time = self._series.add(sim, self._timestep)

    def _sample_scene(self, sim: Simulation) -> None:
        if self._poses.n == self._poses.capacity:
            if self._poses.capacity == 0:
                raise RuntimeError("RerunLogger.tick before log_model: log the model first")
            self.flush()
        self._poses.add(sim.data, self._timestep)

    # -- per step ------------------------------------------------------------------------------

    def flush(self) -> None:
        """Send what the buffers hold as columns (one ``send_columns`` per entity) and empty them."""
        if not self.enabled:
            return
        n, m = self._series.n, self._poses.n
        if n:
            self._collect_paths()
            self._series.send(self.recording)
            self.counts["series_samples"] += n
        if m:
            self._poses.send(self.recording)
            self.counts["scene_samples"] += m
        if n or m:
            self.counts["flushes"] += 1
        self._path_rows = 0

    def _collect_paths(self) -> None:
        """Add the buffered actual TCP positions not yet in the executed paths."""
        n, start = self._series.n, self._path_rows
        if n > start:
            actual = self._series.actual_positions(start)
            for a, side in enumerate(SIDES):
                self._executed[side].append(actual[:, a])
        self._path_rows = n

    def _log_paths(self, t: float, sides: tuple[str, ...] = SIDES) -> None:
        """The executed paths so far (``world/paths/ARM/executed``) as line strips at time ``t``."""
        self._collect_paths()
        rr = _rerun()
        self.recording.set_time(TIMELINE, duration=t)
        for side in sides:
            if self._executed[side]:
                if len(self._executed[side]) > 1:
                    self._executed[side] = [np.concatenate(self._executed[side])]
                self.recording.log(f"world/paths/{side}/executed",
                                   rr.LineStrips3D(self._executed[side], colors=[(40, 100, 220)], radii=[0.002]))

    def step_started(self, side: str, step: str, t: float, goal: tuple[np.ndarray, np.ndarray] | None = None,
                     frame: tuple[str, np.ndarray, np.ndarray] | None = None, repeat: int | None = None) -> None:
        """A step starts: an event, its goal frame (``world/goals/ARM``) and the object frame the
        goal was computed from (``world/frames/OBJECT``)."""
        if not self.enabled:
            return
        label = f"{side}.{step}" + ("" if repeat is None else f" (repeat {repeat})")
        self.event(t, f"{label} starts")
        rr = _rerun()
        rec = self.recording
        rec.set_time(TIMELINE, duration=t)
        if goal is not None:
            rec.log(f"world/goals/{side}", rr.Transform3D(translation=goal[0], quaternion=xyzw(goal[1])),
                    rr.TransformAxes3D(0.08))
        if frame is not None:
            name, position, quaternion = frame
            rec.log(f"world/frames/{name}", rr.Transform3D(translation=position, quaternion=xyzw(quaternion)),
                    rr.TransformAxes3D(0.12))

    def log_dmp(self, side: str, t0: float, t: np.ndarray, phase: np.ndarray, forcing: np.ndarray) -> None:
        """A planned execution's DMP phase (n,) and forcing term (n, 3) at times ``t0 + t``, as
        given (``dmp_terms(..., stride=logger.series_stride)`` computes them at the series rate)."""
        if not self.enabled:
            return
        rr = _rerun()
        times = [rr.TimeColumn(TIMELINE, duration=t0 + np.asarray(t, dtype=float))]
        send_scalars(self.recording, f"arms/{side}/dmp/phase", times, np.asarray(phase, dtype=float)[:, None])
        send_scalars(self.recording, f"arms/{side}/dmp/forcing", times, np.asarray(forcing, dtype=float))

    def step_finished(self, side: str, step: str, t: float, note: str = "") -> None:
        """A step ends: its arm's executed path so far, an event; the buffers are sent when
        ``flush_at_step_ends`` (a live viewer)."""
        if not self.enabled:
            return
        self._sample_last_tick()
        self._log_paths(t, (side,))
        if self.flush_at_step_ends:
            self.flush()
        self.event(t, f"{side}.{step} ends" + (f": {note}" if note else ""))

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        """A text event in ``events`` at simulated time ``t`` (starts, ends, waits, outcome)."""
        if not self.enabled:
            return
        rr = _rerun()
        self.recording.set_time(TIMELINE, duration=t)
        self.recording.log("events", rr.TextLog(text, level=level))

    def close(self, outcome: str | None = None, t: float | None = None) -> Path | None:
        """Flush, log the outcome, end the recording; an .rrd is renamed into place. Returns its path."""
        if not self.enabled or self._closed:
            return None
        self._closed = True
        self._sample_last_tick()
        self._collect_paths()
        if any(self._executed.values()):
            self._log_paths(self.last_time)
        self.flush()
        if outcome is not None:
            self.event(self.last_time if t is None else t, outcome, level="WARN" if "fail" in outcome or "interrupt" in outcome else "INFO")
        try:
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT)
        finally:
            self.recording.disconnect()
        if self.sink == "save" and self._temporary is not None:
            assert self.path is not None  # open gives a saving logger its path
            try:
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(self._temporary, 0o666 & ~umask)  # mkstemp made it private
                os.replace(self._temporary, self.path)
            except OSError as error:
                with contextlib.suppress(OSError):
                    os.unlink(self._temporary)
                raise DmpctlError(f"{self.path}: cannot write the Rerun recording: {error.strerror or error}") from None
            return self.path
        return None

    def discard(self) -> None:
        """End the recording without keeping it: nothing more is sent, an .rrd being written is
        removed (a file already at ``path`` stays as it was). For a run refused before it began."""
        if not self.enabled or self._closed:
            return
        self._closed = True
        self.recording.disconnect()
        if self.sink == "save" and self._temporary is not None:
            self._temporary.unlink(missing_ok=True)


RRD_MAGIC = b"RRF2"


def check_rrd_file(path: Path) -> None:
    """An existing file is replaced only when it is a Rerun recording (dmpctl or Rerun wrote it)."""
    if path.exists() or path.is_symlink():
        if path.is_symlink() or not path.is_file():
            raise DmpctlError(f"--rrd {path}: exists and is not a regular file")
        try:
            with open(path, "rb") as handle:
                magic = handle.read(len(RRD_MAGIC))
        except OSError as error:
            raise DmpctlError(f"--rrd {path}: cannot read the existing file: {error.strerror}") from None
        if magic != RRD_MAGIC:
            raise DmpctlError(f"--rrd {path}: exists and is not a Rerun recording: remove it or name another file")


def _check_listening(url: str, timeout: float = 2.0) -> None:
    """Refuse a viewer URL nothing listens at (streaming would otherwise block until the end)."""
    import socket
    from urllib.parse import urlsplit

    expected = f"--connect {url!r}: expected a Rerun gRPC URL like rerun+http://127.0.0.1:9876/proxy"
    try:
        parts = urlsplit(url.replace("rerun+", "", 1))
        if not parts.hostname or parts.scheme not in ("http", "https"):
            raise DmpctlError(expected)
        port = parts.port or (443 if parts.scheme == "https" else 9876)
    except ValueError as error:  # a malformed IPv6 address, a port out of range
        raise DmpctlError(f"{expected} ({error})") from None
    try:
        socket.create_connection((parts.hostname, port), timeout=timeout).close()
    except OSError as error:
        raise DmpctlError(
            f"--connect {url}: no Rerun viewer listens at {parts.hostname}:{port} ({error.strerror or error}): "
            "start one with `rerun` first, or use --rerun to spawn one"
        ) from None


def _rerun():
    import rerun

    return rerun
