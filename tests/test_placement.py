"""Placements for dmpctl run: parsing, workspace, overlap and reach refusals, seeded draws, moving objects."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import copy_shipped_task

from dmpctl.errors import DmpctlError
from dmpctl.task import placement as P
from dmpctl.task.footprints import footprints
from dmpctl.task.frames import Pose
from dmpctl.task.loading import load_task
from dmpctl.task.objects import simulated_poses
from dmpctl.task.reach import ArmReach, poses_at_steps

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "tasks" / "cut_eggplant.yaml"
RECORDINGS = REPO / "recordings" / "cut_eggplant"


@pytest.fixture(scope="module")
def task_file():
    return load_task(TASK)


@pytest.fixture(scope="module")
def scene(tmp_path_factory, task_file):
    """A simulation in the task's initial state and the learned steps (learned in a copy)."""
    if not RECORDINGS.is_dir():
        pytest.skip("no shipped recordings")
    from dmpctl.task.staleness import load_learned
    from dmpctl.task.teaching import initial_simulation

    copy = load_task(copy_shipped_task(tmp_path_factory.mktemp("task"), primitives=False))
    learned, _ = load_learned(copy)
    sim, _ = initial_simulation(copy)
    return copy, learned, sim


# -- parsing ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("eggplant=0.55,0.10,30deg", ("eggplant", 0.55, 0.10, None, 30.0)),
        ("board=0.5,-0.1", ("board", 0.5, -0.1, None, 0.0)),
        ("board=0.5,-0.1,0.77", ("board", 0.5, -0.1, 0.77, 0.0)),
        ("eggplant = 0.5, 0.2, 0.78, -45deg", ("eggplant", 0.5, 0.2, 0.78, -45.0)),
    ],
)
def test_parse_placement(task_file, text, expected) -> None:
    p = P.parse_placement(text, task_file.task.scene.objects)
    assert (p.name, p.x, p.y, p.z, p.yaw_deg) == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("egplant=0.5,0.2", "unknown object 'egplant' (known: eggplant, board, knife)"),
        ("eggplant", "expected OBJ=x,y[,z],YAWdeg"),
        ("eggplant=0.5", "expected OBJ=x,y[,z],YAWdeg"),
        ("eggplant=0.5,a,3deg", "expected OBJ=x,y[,z],YAWdeg"),
        ("eggplant=0.5,0.2,xdeg", "expected OBJ=x,y[,z],YAWdeg"),
        ("eggplant=0.5,0.2,0.7,0.1,3deg", "expected OBJ=x,y[,z],YAWdeg"),
        ("eggplant=nan,0.2", "finite"),
    ],
)
def test_parse_placement_refuses(task_file, text, message) -> None:
    with pytest.raises(DmpctlError, match=None) as error:
        P.parse_placement(text, task_file.task.scene.objects)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_an_object_placed_twice_is_refused(task_file) -> None:
    with pytest.raises(DmpctlError, match="given twice"):
        P.parse_placements(["board=0.5,0", "board=0.6,0"], task_file.task)


def test_outside_the_workspace_is_refused(task_file) -> None:
    placements = P.parse_placements(["eggplant=0.9,0.2,0deg"], task_file.task)
    with pytest.raises(DmpctlError) as error:
        P.check_workspace(task_file.task, placements)
    assert "placement refused: eggplant at x 0.900" in str(error.value)
    assert "outside the task's workspace (x 0.3..0.8, y -0.35..0.35 m)" in str(error.value)


def test_random_draws_are_seeded_and_within_bounds(task_file) -> None:
    task = task_file.task
    a = P.random_placements(task, 3)
    assert a == P.random_placements(task, 3)
    assert a != P.random_placements(task, 4)
    assert set(a) == {"eggplant", "board"}  # the knife has no randomize bounds
    for name, p in a.items():
        bounds = task.scene.objects[name].randomize
        assert bounds.x[0] <= p.x <= bounds.x[1] and bounds.y[0] <= p.y <= bounds.y[1]
        assert bounds.yaw_deg[0] <= p.yaw_deg <= bounds.yaw_deg[1]
    fixed = P.random_placements(task, 3, fixed={"board": P.ObjectPlacement("board", 0.5, 0.0)})
    assert fixed["board"] == P.ObjectPlacement("board", 0.5, 0.0)


def test_placed_pose_turns_about_the_vertical_from_the_scene_pose() -> None:
    scene = (np.array([0.5, 0.2, 0.772]), np.array([np.sqrt(0.5), 0, 0, -np.sqrt(0.5)]))  # yaw -90°
    pose = P.placed_pose(P.ObjectPlacement("eggplant", 0.6, 0.1, None, 30.0), scene)
    np.testing.assert_allclose(pose.position, [0.6, 0.1, 0.772])
    yaw = 2 * np.arctan2(pose.quaternion[3], pose.quaternion[0])
    assert np.degrees(yaw) == pytest.approx(-60.0)


# -- with the simulator ---------------------------------------------------------------------------


def test_footprints_of_the_objects_on_the_table(scene) -> None:
    task_file, _, sim = scene
    prints = footprints(task_file.task, sim)
    assert set(prints) == {"eggplant", "board"}  # the knife is in the hand, above the table
    np.testing.assert_allclose(prints["board"].high - prints["board"].low, [0.35, 0.25], atol=1e-6)
    assert 0.19 < prints["eggplant"].high[0] - prints["eggplant"].low[0] < 0.21  # along its long axis


def test_overlapping_placement_is_refused_before_anything_moves(scene) -> None:
    task_file, learned, sim = scene
    before = sim.get_state()
    with pytest.raises(DmpctlError) as error:
        P.prepare(task_file, learned, sim, P.parse_placements(["eggplant=0.55,-0.05,0deg"], task_file.task))
    assert str(error.value) == ("placement refused: eggplant at x 0.550, y -0.050, turned +0.0°: "
                                "eggplant and board would overlap on the table (less than 1 cm apart)")
    np.testing.assert_array_equal(sim.get_state(), before)


def test_unreachable_placement_is_refused_naming_object_and_step(scene) -> None:
    task_file, learned, sim = scene
    before = sim.get_state()
    with pytest.raises(DmpctlError) as error:
        P.prepare(task_file, learned, sim, P.parse_placements(["board=0.80,-0.35,0deg"], task_file.task))
    message = str(error.value)
    assert message.startswith("placement refused: board at x 0.800, y -0.350, turned +0.0°: the goal of left.place_on_board")
    assert "out of the left arm's reach" in message
    np.testing.assert_array_equal(sim.get_state(), before)


def test_reach_of_the_arm(scene) -> None:
    _, _, sim = scene
    from dmpctl.task.frames import Pose

    reach = ArmReach(sim, "left")
    here = Pose(*sim.tcp_pose("left"))
    home = sim.data.qpos[reach.qpos].copy()
    assert reach.solve(here, [home]).reachable
    far = Pose(np.array([1.4, 0.2, 0.9]), here.quaternion)
    result = reach.solve(far, [home, *reach.random_seeds(3)])
    assert not result.reachable and result.position_error > 0.2
    shifted = Pose(here.position + [0.05, -0.05, -0.05], here.quaternion)
    assert reach.solve(shifted, [home]).reachable


def test_apply_moves_both_halves_and_they_rest_on_the_table(scene) -> None:
    task_file, learned, sim = scene
    state = sim.get_state()
    fingers = sim.controller.finger_target.copy()
    try:
        poses = P.prepare(task_file, learned, sim, P.parse_placements(["eggplant=0.55,0.28,20deg"], task_file.task))
        egg = poses["eggplant"]
        np.testing.assert_allclose(egg.position[:2], [0.55, 0.28], atol=2e-3)
        assert abs(egg.position[2] - 0.772) < 2e-3  # still resting on the table
        yaw = np.degrees(2 * np.arctan2(egg.quaternion[3], egg.quaternion[0]))
        assert yaw == pytest.approx(-70.0, abs=1.0)
        end = sim.model.body("eggplant_end").id
        np.testing.assert_allclose(sim.data.xpos[end], egg.position, atol=1e-3)  # the welded half came along
        assert sim.events == []
    finally:
        sim.set_state(state, finger_targets=fingers)


def test_a_height_inside_the_table_is_refused(scene) -> None:
    task_file, learned, sim = scene
    with pytest.raises(DmpctlError, match=r"placement refused: board at x 0\.600, y -0\.100, z 0\.700.*would sink into it"):
        P.prepare(task_file, learned, sim, P.parse_placements(["board=0.6,-0.1,0.70,0deg"], task_file.task))


def test_a_step_relative_to_a_carried_object_is_checked_where_it_will_lie(scene) -> None:
    """The cut's goal is relative to the eggplant, which the place step carries onto the board:
    its reach is checked at the eggplant's expected pose on the (moved) board, not on the table."""
    task_file, learned, sim = scene
    now = simulated_poses(task_file.task, sim)
    board = P.placed_pose(P.ObjectPlacement("board", 0.65, -0.10, None, 10.0), now["board"])
    poses = {**now, "board": board}
    expected = poses_at_steps(task_file, learned, poses)
    grasp, cut = expected[("left", "grasp_eggplant")]["eggplant"], expected[("right", "cut")]["eggplant"]
    np.testing.assert_allclose(grasp.position, now["eggplant"].position)  # before anything carried it
    assert np.linalg.norm(cut.position[:2] - board.position[:2]) < 0.15  # on the board, wherever it is
    assert abs(cut.position[2] - (board.position[2] + 0.032)) < 0.01  # resting on it (board top + radius)
    np.testing.assert_allclose(expected[("right", "cut")]["board"].position, board.position)


def _draws(task, n: int, **kwargs) -> dict[str, np.ndarray]:
    """n seeded draws: name -> (n, 3) of x, y, yaw_deg."""
    draws = [P.random_placements(task, seed, **kwargs) for seed in range(n)]
    return {name: np.array([[d[name].x, d[name].y, d[name].yaw_deg] for d in draws]) for name in draws[0]}


def test_random_draws_cover_their_bounds_uniformly_and_independently(task_file) -> None:
    """Each of x, y and yaw is drawn over its whole interval: the extremes come within 3 % of the
    bounds, the mean sits in the middle and the spread is a uniform one's; the coordinates and
    the objects are drawn independently (no coordinate tied to another)."""
    task = task_file.task
    draws = _draws(task, 600)
    columns = {}
    for name, values in draws.items():
        bounds = task.scene.objects[name].randomize
        for k, (low, high) in enumerate((bounds.x, bounds.y, bounds.yaw_deg)):
            column, span = values[:, k], high - low
            assert span > 0, f"{name}: a randomized coordinate with no range"
            assert low <= column.min() <= low + 0.03 * span and high - 0.03 * span <= column.max() <= high, (name, k)
            assert abs(column.mean() - (low + high) / 2) < 0.05 * span, (name, k)
            assert abs(column.std() - span / np.sqrt(12)) < 0.06 * span, (name, k)  # a uniform draw's spread
            columns[(name, k)] = column
    keys = list(columns)
    correlation = np.corrcoef(np.array([columns[k] for k in keys]))
    off = correlation[~np.eye(len(keys), dtype=bool)]
    assert np.abs(off).max() < 0.15, dict(zip(keys, correlation.round(2)))


def test_an_overlapping_draw_is_drawn_again(task_file, monkeypatch) -> None:
    """With footprints the objects never overlap: a draw that would is drawn again (here two
    40 cm squares in bounds where most draws overlap), and the draws differ from the ones
    without the check, where overlaps are left in."""
    from dmpctl.task.footprints import Footprint, overlaps

    task = task_file.task
    square = Footprint(np.array([-0.2, -0.2]), np.array([0.2, 0.2]))
    prints = {name: square for name in ("eggplant", "board")}
    poses = {name: Pose(np.array([0.5, 0.0, 0.77]), np.array([1.0, 0.0, 0.0, 0.0])) for name in prints}

    def placed(draw):
        return {name: P.placed_pose(p, poses[name]) for name, p in draw.items()}

    free = [P.random_placements(task, seed) for seed in range(40)]
    assert sum(overlaps(placed(d), prints) is not None for d in free) > 5  # the bounds make overlaps likely
    checked = [P.random_placements(task, seed, footprints=prints, scene_poses=poses) for seed in range(40)]
    assert all(overlaps(placed(d), prints) is None for d in checked)
    assert checked != free
