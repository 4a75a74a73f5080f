"""dmpctl.viz.render: a headless snapshot of the real scene has the asked size and shows something
(not one flat colour); a video holds one frame per 1/fps simulated seconds; files appear only when
complete. Rendering runs in a child process with MUJOCO_GL=egl: MuJoCo reads MUJOCO_GL once, when
first imported, and other tests may have imported it already."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

from dmpctl.errors import DmpctlError
from dmpctl.viz import render

iio = pytest.importorskip("imageio.v3")
pytest.importorskip("imageio_ffmpeg")

CHILD = """
import json, sys
from dmpctl.viz.render import configure_gl, save_snapshot, VideoWriter, SceneRenderer, SnapshotSeries
backend = configure_gl()
from dmpctl.sim import Simulation
out = sys.argv[1]
sim = Simulation.load()
save_snapshot(sim.model, sim.data, out + "/start.png", width=320, height=240)
with SceneRenderer(sim.model, 160, 120) as renderer:
    first = renderer.render(sim.data).copy()
    sim.submit(__import__("dmpctl.sim", fromlist=["SetFingers"]).SetFingers("left", [1.2] * 15, duration=0.3))
    with VideoWriter(out + "/run.mp4", sim.model, fps=20, width=160, height=112) as video:
        seen = []
        for _ in range(500):
            sim.step()
            if video.add(sim.data):
                seen.append(sim.data.time)
    moved = renderer.render(sim.data)
with SnapshotSeries(out + "/snapshots", sim.model, 160, 120) as snapshots:
    names = [snapshots.take(sim.data, label).name for label in ("start", "left grasp/end")]
import mujoco
from dmpctl.viz.render import DEFAULT_VIEW, HandView
m = sim.model
hand = m.body("left_hand").id
def in_hand(body):
    while body > 0 and body != hand:
        body = m.body_parentid[body]
    return body == hand
hand_geoms = [g for g in range(m.ngeom) if in_hand(m.geom_bodyid[g])]
shares = {}
for name, view in (("overview", DEFAULT_VIEW), ("close-up", HandView("left"))):
    with SceneRenderer(m, 160, 120, view) as renderer:  # which geom each pixel shows
        renderer.renderer.enable_segmentation_rendering()
        renderer.renderer.update_scene(sim.data, camera=renderer.camera)
        segments = renderer.renderer.render()
    shown = (segments[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & __import__("numpy").isin(segments[..., 0], hand_geoms)
    shares[name] = float(shown.mean())
print(json.dumps({"backend": backend, "frames": video.frames, "times": seen, "snapshots": names,
                  "changed": float(abs(moved.astype(int) - first.astype(int)).mean()), "hand_share": shares}))
"""


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("render")
    env = {key: value for key, value in os.environ.items() if key != "DISPLAY"}
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), env.get("PYTHONPATH", "")])
    result = subprocess.run([sys.executable, "-c", CHILD, str(out)], capture_output=True, text=True, env=env, timeout=300)
    if result.returncode != 0 and ("EGL" in result.stderr or "OpenGL" in result.stderr or "gladLoadGL" in result.stderr):
        pytest.skip(f"no headless OpenGL on this machine: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0, result.stderr
    return out, json.loads(result.stdout.strip().splitlines()[-1])


def test_snapshot_has_the_size_and_is_not_blank(rendered) -> None:
    out, _ = rendered
    image = iio.imread(out / "start.png")
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert image.std() > 20  # not one flat colour
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 100
    # the orange arms are in the picture (Darias's LWR links)
    orange = (image[..., 0] > 180) & (image[..., 1] > 60) & (image[..., 1] < 160) & (image[..., 2] < 80)
    assert orange.mean() > 0.02


def test_video_has_one_frame_per_period_of_simulated_time(rendered) -> None:
    out, info = rendered
    assert info["frames"] == 10  # 0.5 s at 20 frames per simulated second
    np.testing.assert_allclose(np.diff(info["times"]), 0.05, atol=1.5e-3)
    frames = iio.imread(out / "run.mp4", index=None, plugin="pyav") if _has_pyav() else _ffmpeg_frames(out / "run.mp4")
    assert len(frames) == 10 and frames[0].shape == (112, 160, 3)
    assert info["changed"] > 0.1  # the fingers closed between the first and the last picture
    assert sorted(p.name for p in out.iterdir()) == ["run.mp4", "snapshots", "start.png"]  # no temporary files


def test_snapshot_series_numbers_its_pictures(rendered) -> None:
    out, info = rendered
    assert info["snapshots"] == ["00-start.png", "01-left_grasp_end.png"]
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == info["snapshots"]
    assert iio.imread(out / "snapshots" / "01-left_grasp_end.png").shape == (120, 160, 3)


def _has_pyav() -> bool:
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def _ffmpeg_frames(path: Path) -> list[np.ndarray]:
    import imageio.v2 as iio2

    with iio2.get_reader(path, format="FFMPEG") as reader:
        return [frame for frame in reader]


def test_configure_gl_respects_the_user_and_displays(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert render.configure_gl() == "osmesa"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setenv("DISPLAY", ":0")
    assert render.configure_gl() == "" and "MUJOCO_GL" not in os.environ
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco", sys.modules.get("mujoco", object()))
    if sys.platform == "linux":
        with pytest.raises(DmpctlError, match="MUJOCO_GL=egl"):
            render.configure_gl()


def test_wrong_suffixes_and_sizes_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DmpctlError, match=r"\.png or \.jpg"):
        render.write_image(np.zeros((4, 4, 3), np.uint8), tmp_path / "a.gif")
    with pytest.raises(DmpctlError, match=r"\.mp4"):
        render.VideoWriter(tmp_path / "a.avi", None)
    with pytest.raises(DmpctlError, match="multiples of 16"):
        render.VideoWriter(tmp_path / "a.mp4", None, width=100, height=100)
    path = render.write_image(np.full((8, 12, 3), 200, np.uint8), tmp_path / "a.png")
    assert iio.imread(path).shape == (8, 12, 3)


def test_the_close_up_camera_shows_the_hand_large_enough_to_see_its_fingers(rendered) -> None:
    _, info = rendered
    share = info["hand_share"]
    assert share["overview"] < 0.03  # the whole scene: the hand is a small part of it
    assert share["close-up"] > 0.08 and share["close-up"] > 5 * share["overview"]


def test_named_views() -> None:
    assert render.named_view("left_hand") == render.HandView("left")
    with pytest.raises(DmpctlError, match="--camera 'top': expected one of overview, left_hand, right_hand"):
        render.named_view("top")

pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')
