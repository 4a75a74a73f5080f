"""``run --shift-held SIDE=DX,DY,DZ[,ANGLEdeg]``: the task starts with the object that hand holds
elsewhere in it (the paper: the knife's pose in the hand varies between demonstration and
execution). The grip is built with the object moved in the open hand, then closed by friction as
always, so the object ends where the fingers put it, near the asked shift."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import SHIPPED_RECORDINGS, copy_shipped_task

from dmpctl.task.frames import as_pose, to_frame
from dmpctl.task.recording import load

DMPCTL = [sys.executable, "-m", "dmpctl.cli"]


@pytest.mark.parametrize(("shift", "message"), [
    ("middle=0,0,0", "the side is left or right"),
    ("right=0.01,0", "expected --shift-held SIDE=DX,DY,DZ[,ANGLEdeg]"),
    ("right=0.05,0,0", "at most 3 cm and 30 degrees"),
    ("right=0,0,0,45deg", "at most 3 cm and 30 degrees"),
    ("left=0.01,0,0", "the left hand holds nothing at the start"),
])
def test_a_wrong_shift_is_one_line(tmp_path, shift, message) -> None:
    task = copy_shipped_task(tmp_path, recordings=False, primitives=False)
    done = subprocess.run([*DMPCTL, "run", str(task), "--shift-held", shift], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


def _knife_in_hand(directory) -> tuple[np.ndarray, np.ndarray]:
    rec = load(directory / "right-position_knife.npz")
    knife = rec.objects[0, rec.object_names.index("knife")]
    pose = to_frame(as_pose(knife), as_pose((rec.tcp_pos[0], rec.tcp_quat[0])))
    return pose.position, pose.quaternion


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_RECORDINGS.is_dir(), reason="no shipped recordings")
def test_the_knife_starts_elsewhere_in_the_hand(tmp_path) -> None:
    task = copy_shipped_task(tmp_path)
    runs = task.parent / "cut_eggplant" / "runs"
    plain = subprocess.run([*DMPCTL, "run", str(task), "--out", str(runs / "plain")], capture_output=True, text=True, timeout=600)
    moved = subprocess.run([*DMPCTL, "run", str(task), "--shift-held", "right=0,0.01,0,10deg", "--out", str(runs / "moved")],
                           capture_output=True, text=True, timeout=600)
    assert plain.returncode == 0 and "Traceback" not in moved.stderr, plain.stdout + moved.stderr
    (p0, _), (p1, _) = _knife_in_hand(runs / "plain"), _knife_in_hand(runs / "moved")
    assert 0.005 < p1[1] - p0[1] < 0.012  # moved along the TCP's y by about the centimetre asked
    assert np.linalg.norm(p1 - p0) < 0.015
    # run.json says what was asked and where the knife sat when the run began
    held = json.loads((runs / "moved" / "run.json").read_text())["held"]["right"]
    assert held["object"] == "knife" and held["shift"] == {"position": [0.0, 0.01, 0.0], "angle_deg": pytest.approx(10.0)}
    np.testing.assert_allclose(held["in_hand"]["position"], p1, atol=1e-4)
    assert json.loads((runs / "plain" / "run.json").read_text())["held"]["right"]["shift"] is None
    # (the 10 degrees about the blade do not survive the grip: the closing fingers square the
    # handle up again, measured 0.4 degrees; docs/cut_eggplant.md)
