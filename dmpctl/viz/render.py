"""Pictures of the simulated scene without a display: PNG snapshots and MP4 videos.

MuJoCo's offscreen renderer needs an OpenGL context; without a display ``MUJOCO_GL=egl`` gives
one (``osmesa`` after ``apt-get install libosmesa6``). MuJoCo reads ``MUJOCO_GL`` when it is
first imported, so :func:`configure_gl` must run before anything imports mujoco (``run
--snapshots`` / ``--video`` call it first). Images are encoded with ``imageio``; videos with
``imageio-ffmpeg``, which brings its own ffmpeg binary (no system ffmpeg needed).

    configure_gl()
    sim = Simulation.load()
    save_snapshot(sim.model, sim.data, "start.png")
    with SnapshotSeries("snapshots", sim.model) as snapshots:   # run --snapshots DIR
        snapshots.take(sim.data, "start")                          # ... and at every step's end:
        snapshots.take(sim.data, "left-grasp_eggplant-end")
    with VideoWriter("run.mp4", sim.model, fps=30) as video:
        for _ in range(ticks):
            sim.step()
            video.add(sim.data)          # renders only when a new frame is due

Every renderer is closed explicitly (MuJoCo's GL contexts otherwise outlive their owner), and
every file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.errors import DmpctlError
from dmpctl.fileio import atomic_open
from dmpctl.task.outputs import VIDEO_TAG

if TYPE_CHECKING:
    import mujoco

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def configure_gl() -> str:
    """Choose a headless OpenGL backend when there is no display: ``MUJOCO_GL=egl`` unless the
    user set one. Returns the backend ("" = MuJoCo's default, GLFW, with a display)."""
    backend = os.environ.get("MUJOCO_GL")
    if backend is not None:
        return backend
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform != "linux":
        return ""
    if "mujoco" in sys.modules:
        raise DmpctlError(
            "no display and MUJOCO_GL is not set, but MuJoCo is already imported (it reads MUJOCO_GL once): "
            "set MUJOCO_GL=egl (or osmesa) in the environment, or call dmpctl.viz.render.configure_gl() "
            "before anything imports mujoco"
        )
    os.environ["MUJOCO_GL"] = "egl"
    return "egl"


@dataclass(frozen=True)
class CameraView:
    """A fixed free camera: the point it looks at (m), its distance (m), azimuth and elevation (deg).

    The default looks at the table from the front, slightly to the robot's right and from above
    (the robot faces the camera, so its left arm is on the picture's right): both arms, the
    board, the eggplant and the knife are in view.
    """

    lookat: tuple[float, float, float] = (0.45, 0.0, 0.95)
    distance: float = 1.7
    azimuth: float = 205.0
    elevation: float = -32.0

    def camera(self) -> mujoco.MjvCamera:
        import mujoco

        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self.lookat
        camera.distance = self.distance
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation
        return camera


DEFAULT_VIEW = CameraView()


@dataclass(frozen=True)
class HandView:
    """A close-up that follows one hand (its body ``{side}_hand``): MuJoCo's tracking camera, at
    ``distance`` m, looking at the hand from ``azimuth`` / ``elevation`` (deg), near enough to
    see the fingers on what they grasp."""

    side: str
    distance: float = 0.40
    azimuth: float = 180.0
    elevation: float = -30.0

    def camera(self, model: mujoco.MjModel) -> mujoco.MjvCamera:
        import mujoco

        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.side}_hand")
        if body < 0:
            raise DmpctlError(f"the scene has no body '{self.side}_hand' for the close-up camera")
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = body
        camera.distance = self.distance
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation
        return camera


#: The views ``--camera`` names.
VIEWS: dict[str, CameraView | HandView] = {"overview": DEFAULT_VIEW, "left_hand": HandView("left"), "right_hand": HandView("right")}


def named_view(name: str) -> CameraView | HandView:
    """A view of :data:`VIEWS` by name, or a :class:`DmpctlError` listing them."""
    if name not in VIEWS:
        raise DmpctlError(f"--camera {name!r}: expected one of {', '.join(VIEWS)}")
    return VIEWS[name]


class SceneRenderer:
    """An offscreen ``mujoco.Renderer`` at a fixed camera; close it (or use ``with``)."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480,
                 view: CameraView | HandView | str = DEFAULT_VIEW) -> None:
        configure_gl()
        import mujoco

        offscreen = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if width > offscreen[0] or height > offscreen[1]:
            raise DmpctlError(
                f"a {width}x{height} picture is larger than the scene's offscreen buffer {offscreen[0]}x{offscreen[1]} "
                "(<visual><global offwidth=... offheight=.../></visual> in the scene)"
            )
        try:
            self.renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as error:  # no OpenGL context: name the fix
            raise DmpctlError(
                f"cannot create MuJoCo's offscreen renderer ({type(error).__name__}: {error}); without a display "
                "set MUJOCO_GL=egl, or MUJOCO_GL=osmesa after `apt-get install libosmesa6`"
            ) from None
        self.camera: mujoco.MjvCamera | str | int = (view if isinstance(view, str) else
                                                     view.camera(model) if isinstance(view, HandView) else view.camera())
        self.width, self.height = width, height

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The scene as an (height, width, 3) uint8 RGB image."""
        self.renderer.update_scene(data, camera=self.camera)
        return self.renderer.render()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def encode_image(image: np.ndarray, suffix: str = ".png") -> bytes:
    """An image file's bytes (PNG or JPEG by ``suffix``)."""
    iio = _imageio()
    return iio.imwrite("<bytes>", image, extension=suffix)


def write_image(image: np.ndarray, path: str | Path) -> Path:
    """Save an RGB image atomically (PNG or JPEG by the suffix)."""
    path = Path(path)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise DmpctlError(f"{path}: a snapshot is saved as .png or .jpg")
    data = encode_image(image, path.suffix.lower())
    try:
        with atomic_open(path, "wb") as handle:
            handle.write(data)
    except OSError as error:
        raise DmpctlError(f"{path}: cannot write the picture: {error.strerror or error}") from None
    return path


def save_snapshot(model: mujoco.MjModel, data: mujoco.MjData, path: str | Path, width: int = 640, height: int = 480,
                  view: CameraView | HandView | str = DEFAULT_VIEW) -> Path:
    """Render the scene once from a fixed camera and save it (opens and closes a renderer; for
    many pictures keep one :class:`SceneRenderer` and call :func:`write_image`)."""
    with SceneRenderer(model, width, height, view) as renderer:
        image = renderer.render(data)
    return write_image(image, path)


class SnapshotSeries:
    """Pictures of a run at its step boundaries (``run --snapshots DIR``), one renderer for all:
    ``DIR/00-start.png``, ``DIR/01-left-grasp_eggplant-end.png``, ... numbered in the order taken."""

    def __init__(self, directory: str | Path, model: mujoco.MjModel, width: int = 640, height: int = 480,
                 view: CameraView | HandView | str = DEFAULT_VIEW) -> None:
        self.directory = Path(directory)
        self.renderer = SceneRenderer(model, width, height, view)
        self.paths: list[Path] = []

    def take(self, data: mujoco.MjData, label: str) -> Path:
        """Save a picture of the scene now, named ``NN-label.png``."""
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
        path = self.directory / f"{len(self.paths):02d}-{safe}.png"
        write_image(self.renderer.render(data), path)
        self.paths.append(path)
        return path

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> SnapshotSeries:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VideoWriter:
    """An MP4 of a simulation at ``fps`` frames per simulated second (H.264 via imageio-ffmpeg).

    :meth:`add` is cheap to call every tick: it renders only when the simulated time has reached
    the next frame. The file appears under its name only when :meth:`close` has finished it.
    """

    def __init__(self, path: str | Path, model: mujoco.MjModel, fps: float = 30.0, width: int = 640, height: int = 480,
                 view: CameraView | HandView | str = DEFAULT_VIEW, speed: float = 1.0) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise DmpctlError(f"{self.path}: a video is saved as .mp4")
        if width % 16 or height % 16:
            raise DmpctlError(f"video size {width}x{height}: width and height must be multiples of 16 (H.264 blocks)")
        iio = _imageio(video=True)
        self.fps, self.speed = float(fps), float(speed)
        self.period = self.speed / self.fps  # simulated seconds between frames
        self.next_time: float | None = None
        self.frames = 0
        self.renderer = SceneRenderer(model, width, height, view)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, temporary = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent)
        except OSError as error:
            self.renderer.close()
            raise DmpctlError(f"--video {self.path}: cannot write there: {error.strerror or error}") from None
        os.close(fd)
        self._temporary = Path(temporary)
        try:
            self._writer = iio.get_writer(temporary, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                          quality=7, pixelformat="yuv420p", macro_block_size=16, ffmpeg_log_level="error",
                                          output_params=["-metadata", f"comment={VIDEO_TAG}"])
        except Exception:
            self.renderer.close()
            self._temporary.unlink(missing_ok=True)
            raise

    def add(self, data: mujoco.MjData) -> bool:
        """Add a frame if one is due at ``data.time``; True when a frame was added."""
        if self.next_time is not None and data.time < self.next_time - 1e-9:
            return False
        self._writer.append_data(self.renderer.render(data))
        self.frames += 1
        self.next_time = (data.time if self.next_time is None else self.next_time) + self.period
        return True

    def close(self) -> Path | None:
        """Finish the file and move it into place (nothing is kept when no frame was added)."""
        if self._writer is None:
            return self.path if self.path.exists() else None
        try:
            self._writer.close()
        finally:
            self._writer = None
            self.renderer.close()
        if self.frames == 0:
            self._temporary.unlink(missing_ok=True)
            return None
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self._temporary, 0o666 & ~umask)
        os.replace(self._temporary, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the video (e.g. after an error): close everything, remove the temporary file."""
        with contextlib.suppress(Exception):
            if self._writer is not None:
                self._writer.close()
        self._writer = None
        self.renderer.close()
        self._temporary.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None or kind is KeyboardInterrupt:
            self.close()  # the frames so far make a complete, shorter video
        else:
            self.abort()


def _imageio(video: bool = False):
    try:
        import imageio.v2 as iio2
        import imageio.v3 as iio3
    except ImportError:
        raise DmpctlError("pictures need the imageio package: pip install imageio imageio-ffmpeg") from None
    if video:
        try:
            import imageio_ffmpeg  # noqa: F401  (the plugin's ffmpeg binary)
        except ImportError:
            raise DmpctlError("videos need the imageio-ffmpeg package: pip install imageio-ffmpeg") from None
        return iio2
    return iio3
