"""Objects held from the start, by either hand: the left hand's default grip mirrors the right's
(the knife held by the left hand is the mirror image of the right hand's hold), and a task file
in a scene of the Darias and a bar starts with the bar in the left hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from conftest import REPO_ROOT  # noqa: E402

from dmpctl.sim import Simulation  # noqa: E402
from dmpctl.sim.held_start import Grip, start_holding  # noqa: E402
from dmpctl.sim.scripted import move_tcp  # noqa: E402

DATA = REPO_ROOT / "tests" / "data"
MIRROR = np.diag([1.0, -1.0, 1.0])


def _in_hand(sim: Simulation, side: str, body: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation of a body in the side's TCP frame."""
    d = sim.data
    tcp = sim.index.tcp_site[sim.index.side_index(side)]
    rotation = d.site_xmat[tcp].reshape(3, 3)
    return rotation.T @ (d.body(body).xpos - d.site_xpos[tcp]), rotation.T @ d.body(body).xmat.reshape(3, 3)


def test_the_left_default_grip_is_the_mirror_of_the_right() -> None:
    right, left = Grip.default("right", "knife"), Grip.default("left", "knife")
    assert left.side == "left" and left.tcp_position == (0.45, 0.22, 0.95)
    assert left.tcp_quaternion == (0.5, 0.5, 0.5, -0.5) and left.closing == right.closing
    assert left.mirrored() == right
    with pytest.raises(ValueError, match="unit quaternion"):
        dataclasses.replace(right, tcp_quaternion=(1.0, 1.0, 0.0, 0.0))


def test_the_left_hand_holds_the_knife_from_the_start_as_the_mirror_of_the_right() -> None:
    right, left = Simulation.load(), Simulation.load()
    start_holding(right, [Grip.default("right", "knife")])
    start_holding(left, [Grip.default("left", "knife")])
    assert not left.events and not right.events
    p_right, r_right = _in_hand(right, "right", "knife")
    p_left, r_left = _in_hand(left, "left", "knife")
    np.testing.assert_allclose(p_left, MIRROR @ p_right, atol=1e-6)
    np.testing.assert_allclose(r_left, MIRROR @ r_right @ MIRROR, atol=1e-6)
    np.testing.assert_allclose(left.controller.finger_target[0], right.controller.finger_target[1], atol=1e-6)
    knife = left.data.body("knife")
    assert knife.xpos[2] > 0.85 and knife.xpos[1] > 0.1  # in the air, over the table's left half
    left.run(1.0)
    assert np.linalg.norm(_in_hand(left, "left", "knife")[0] - p_left) < 0.002
    assert not left.events


def test_a_task_starts_with_a_bar_in_the_left_hand_of_a_scene_without_the_shipped_objects(tmp_path) -> None:
    from dmpctl.task.initial_state import initial_simulation
    from dmpctl.task.loading import load_task

    text = (DATA / "box_task.yaml").read_text().replace("model: box_scene.xml", f"model: {DATA / 'box_scene.xml'}")
    text = text.replace("    box: {body: box", "    bar: {body: bar}\n    box: {body: box")
    text = text.replace("  left: {hand: open}", "  left:\n    holding: bar\n    grip: {squeeze: [0.30, 0.16]}")
    path = tmp_path / "bar_task.yaml"
    path.write_text(text)
    sim, targets = initial_simulation(load_task(path, check_scene=True))
    bar = sim.data.body("bar")
    assert bar.xpos[2] > 0.85, bar.xpos  # lifted off the table's corner, in the hand
    start, _ = _in_hand(sim, "left", "bar")
    assert np.linalg.norm(start) < 0.05
    np.testing.assert_array_equal(targets["left"], sim.controller.finger_target[0])  # the hold's squeeze
    p, q = sim.tcp_pose("left")
    for offset in ([0.08, 0.0, -0.05], [-0.08, 0.0, 0.05]):
        move_tcp(sim, "left", p + offset, q, 0.6, settle=0.1)
    assert np.linalg.norm(_in_hand(sim, "left", "bar")[0] - start) < 0.005
    assert not sim.events
