"""A step in the frame of a held tool (issue 14, item 3): ``tool: knife`` learns the knife's path,
not the TCP's, and executes it wherever the knife sits in the hand (tracked, replanned when it
moves there)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO_ROOT, SHIPPED_RECORDINGS, copy_shipped_task

from dmpctl.errors import DmpctlError, TaskFileError
from dmpctl.maths import quat_angle
from dmpctl.task.frames import Pose, as_pose, compose, inverse, to_frame
from dmpctl.task.learning import demo_samples, learn_step
from dmpctl.task.loading import load_task
from dmpctl.task.planning import ArmState, ExecutionSettings, continue_step, plan_step
from dmpctl.task.recording import load as load_recording

TOOL_LINE = "      tool: knife                     # the blade follows the taught stroke, wherever the knife sits in the hand\n"
REPEAT = "      repeat: {until: cut through, max: 8}   # stroke after stroke until the halves part\n"


def _tool_task(root, repeat: str | None = None, tool: bool = True):
    """The shipped task (its cut follows the knife), with the cut's ``max`` repeats changed or its
    ``tool`` left out (the palm-relative cut)."""
    task = copy_shipped_task(root)
    text = task.read_text()
    assert REPEAT + TOOL_LINE in text
    line = REPEAT if repeat is None else REPEAT.replace("max: 8", f"max: {repeat}")
    task.write_text(text.replace(REPEAT + TOOL_LINE, line + (TOOL_LINE if tool else "")))
    return load_task(task)


@pytest.fixture(scope="module")
def tool_cut(tmp_path_factory):
    task = _tool_task(tmp_path_factory.mktemp("tool"))
    return task, learn_step(task, "right", "cut")


def test_the_tools_path_is_learned(tool_cut):
    """The samples are the knife's recorded poses (forces none), or the knife carried by the
    TCP's equilibrium pose (forces path): the press moves the blade as it moves the hand."""
    task, learned = tool_cut
    assert learned.tool == "knife" and learned.settings["tool"] == "knife"
    recording = load_recording(SHIPPED_RECORDINGS / "right-cut.npz")
    knife = recording.object_pose("knife")
    plain = demo_samples(recording, {"forces": "none", "tool": "knife"})
    np.testing.assert_allclose(plain[:, :3], knife[:, :3], atol=1e-9)
    assert quat_angle(plain[:, 3:7], knife[:, 3:]).max() < 1e-6
    pressed = demo_samples(recording, {"forces": "path", "stiffness": [800.0, 50.0], "tool": "knife"})
    tcp = demo_samples(recording, {"forces": "path", "stiffness": [800.0, 50.0]})
    in_hand = compose(inverse(Pose(recording.tcp_pos, recording.tcp_quat)), as_pose(knife))
    carried = compose(Pose(tcp[:, :3], tcp[:, 3:7]), in_hand)
    np.testing.assert_allclose(pressed[:, :3], carried.position, atol=1e-9)
    # the goal is the knife's, in the eggplant frame: the blade ends near the cut plane x = 0.05
    assert abs(learned.relative_goal.position[0] - 0.05) < 0.02


def test_a_tool_step_carries_the_tool_along_its_path(tool_cut):
    """The TCP reference carries the tool, as it sits in the hand, along the tool's rollout; a
    tool sitting elsewhere moves the hand, not the blade's path."""
    task, learned = tool_cut
    recording = load_recording(SHIPPED_RECORDINGS / "right-cut.npz")
    objects = {name: recording.objects[0, k] for k, name in enumerate(recording.object_names)}
    settings = ExecutionSettings.of_step(task.task, "right", "cut")
    start = ArmState(recording.tcp_pos[0], recording.tcp_quat[0], recording.hand_target[0])
    as_taught = compose(inverse(Pose(recording.tcp_pos[0], recording.tcp_quat[0])), as_pose(recording.objects[0, 2]))
    shifted = compose(as_taught, Pose(np.array([0.0, 0.0, -0.01]), np.array([1.0, 0.0, 0.0, 0.0])))
    motions = {name: plan_step(learned, start, objects, settings, held=held) for name, held in (("taught", as_taught), ("shifted", shifted))}
    for name, held in (("taught", as_taught), ("shifted", shifted)):
        motion = motions[name]
        assert motion.held is not None and np.allclose(motion.held.position, held.position)
        np.testing.assert_allclose(motion.position[0], start.position, atol=1e-12)  # from where the hand is
        tool = compose(Pose(motion.position, motion.quaternion), held)
        # the TCP's velocity is the tool's carried back: finite differences of the TCP path agree
        fd = np.gradient(motion.position, motion.t, axis=0)
        assert np.abs(fd[5:-5] - motion.velocity[5:-5, :3]).max() < 2e-3
        np.testing.assert_allclose(compose(motion.goal, held).position, tool.position[-1], atol=1e-4)
    # the blades end at the same goal; the hands 1 cm apart along the TCP's z
    blades = [compose(motions[n].goal, h).position for n, h in (("taught", as_taught), ("shifted", shifted))]
    assert np.linalg.norm(blades[0] - blades[1]) < 1e-9
    assert np.linalg.norm(motions["taught"].goal.position - motions["shifted"].goal.position) == pytest.approx(0.01, abs=1e-9)
    with pytest.raises(DmpctlError, match="follows its tool 'knife'"):
        plan_step(learned, start, objects, settings)
    # continued with the tool moved in the hand: continuous at the sample, the rest carried by the new grip
    k = 2000
    later = continue_step(learned, motions["taught"], k, objects, settings, held=shifted)
    np.testing.assert_allclose(later.position[: k + 1], motions["taught"].position[: k + 1], atol=1e-9)
    assert np.linalg.norm(later.position[k + 1] - later.position[k]) < 1e-3
    assert np.linalg.norm(later.goal.position - motions["shifted"].goal.position) < 1e-9


def test_a_tool_must_be_a_tracked_object(tmp_path):
    task = copy_shipped_task(tmp_path)
    text = task.read_text()
    line = text[:text.index(TOOL_LINE)].count("\n") + 1
    task.write_text(text.replace(TOOL_LINE, "      tool: spoon\n"))
    with pytest.raises(TaskFileError, match=rf"{re.escape(str(task))}:{line}: arms\.right\[1\]\.tool: unknown object 'spoon'"):
        load_task(task)


def _cut(task, *args: str) -> dict:
    done = subprocess.run([sys.executable, "-m", "dmpctl.cli", "run", str(task.path), *args], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=600)
    assert "Traceback" not in done.stderr, done.stderr
    summary = json.loads((task.path.parent / "cut_eggplant" / "runs" / "latest" / "run.json").read_text())
    cut = next(c for c in summary["outcome"]["checks"] if c["name"] == "cut through")
    return {"done": done, "summary": summary, "depth": cut["figures"]["depth"]}


@pytest.mark.slow
def test_a_knife_lower_in_the_hand_still_meets_the_cut_in_the_knife_frame(tmp_path):
    """The knife started 1 cm toward the wrist (the TCP's -z): the closing fingers push the handle
    out of the palm and turn the knife by about 80 degrees in the hand. The palm-relative stroke
    then misses the flesh (0 mm in two strokes); the knife-relative one turns the hand to hold the
    blade as taught and cuts (measured: 29 mm). Neither gets through: with that grip the hand's
    little finger meets the board before the edge does (docs/cut_eggplant.md)."""
    palm = _cut(_tool_task(tmp_path / "palm", repeat="2", tool=False), "--shift-held", "right=0,0,-0.01")
    knife = _cut(_tool_task(tmp_path / "knife", repeat="2"), "--shift-held", "right=0,0,-0.01")
    assert palm["depth"] < 0.005, palm["depth"]
    assert knife["depth"] > 0.02, knife["depth"]
    cuts = [e for e in knife["summary"]["executions"] if e["step"] == "cut"]
    assert len(cuts) == 2
    # the knife turning in the hand was tracked: the stroke replanned for where it sits now
    runs = tmp_path / "knife" / "tasks" / "cut_eggplant" / "runs" / "latest"
    followed = [f for name in ("right-cut.npz", "right-cut-2.npz") for f in load_recording(runs / name).extra.get("followed", [])]
    assert any(f["tool_slipped"] >= 0.002 or f["tool_turned_deg"] >= 1.0 for f in followed), followed
    assert "the tool had moved in the hand by up to" in knife["done"].stdout, knife["done"].stdout
    moves = [e["largest_moves"] for e in cuts if e["replans"]]
    assert moves and all(set(m) == {"tool_mm", "tool_deg"} for m in moves), moves  # the cut's goal does not follow


def _knife_in_hand_at_the_start(recording) -> Pose:
    return to_frame(as_pose(recording.object_pose("knife")[0]), as_pose((recording.tcp_pos[0], recording.tcp_quat[0])))


@pytest.mark.slow
def test_what_the_grip_keeps_the_palm_relative_cut_survives(tmp_path):
    """Asked 1 cm along the blade (the TCP's -y) and 10°: when the cut begins the knife still sits
    14 mm along the blade, but turned under 1° (the fingers square the handle up); the stroke
    relative to the palm cuts through in one stroke all the same (docs/cut_eggplant.md's table:
    the model has no shift the grip keeps that the palm-relative cut does not survive)."""
    palm = _cut(_tool_task(tmp_path / "palm", repeat="2", tool=False), "--shift-held", "right=0,-0.01,0,10deg")
    runs = tmp_path / "palm" / "tasks" / "cut_eggplant" / "runs" / "latest"
    taught = _knife_in_hand_at_the_start(load_recording(SHIPPED_RECORDINGS / "right-cut.npz"))
    now = _knife_in_hand_at_the_start(load_recording(runs / "right-cut.npz"))
    along, across = (now.position - taught.position)[1], np.delete(now.position - taught.position, 1)
    assert -0.016 < along < -0.010 and np.abs(across).max() < 0.008, now.position - taught.position
    assert np.degrees(quat_angle(now.quaternion, taught.quaternion)) < 2.0
    assert palm["done"].returncode == 0 and palm["depth"] >= 0.0399, palm["done"].stdout
    assert len([e for e in palm["summary"]["executions"] if e["step"] == "cut"]) == 1


@pytest.mark.parametrize(("side", "index", "tool"), [("right", 1, "eggplant"), ("left", 0, "knife")])
def test_a_tool_must_be_what_the_arm_holds(tmp_path, side, index, tool):
    """The right arm never takes the eggplant; the left hand holds no knife before its grasp."""
    task = copy_shipped_task(tmp_path, recordings=False, primitives=False)
    text = task.read_text()
    if side == "right":
        text = text.replace(TOOL_LINE, f"      tool: {tool}\n")
    else:
        anchor = "    - name: grasp_eggplant\n"
        text = text.replace(anchor, anchor + f"      tool: {tool}\n")
    task.write_text(text)
    with pytest.raises(TaskFileError, match=rf"arms\.{side}\[{index}\]\.tool: the {side} hand does not hold '{tool}' here"):
        load_task(task)
