"""Task files: every mistake names the file, the key path and the line, and says what was expected."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

from dmpctl.errors import DmpctlError
from dmpctl.robot.contract import FINGERS, HAND_JOINTS
from dmpctl.task.loading import format_loc, load_task
from dmpctl.task.schema import rpy_to_quat

# A frozen task file whose exact text the tests mutate (the shipped example is re-tuned).
EXAMPLE = REPO_ROOT / "tests" / "data" / "validation_task.yaml"
EXAMPLE_TEXT = EXAMPLE.read_text()
SHIPPED = REPO_ROOT / "tasks" / "cut_eggplant.yaml"


def mutated(tmp_path: Path, old: str, new: str, count: int = 1) -> tuple[Path, int]:
    """The example with ``old`` replaced by ``new``; also the line where ``old`` was."""
    assert EXAMPLE_TEXT.count(old) >= count, f"test is stale: {old!r} not in the example"
    line = EXAMPLE_TEXT[: EXAMPLE_TEXT.index(old)].count("\n") + 1
    path = tmp_path / "task.yaml"
    path.write_text(EXAMPLE_TEXT.replace(old, new, count))
    return path, line


def error_of(path: Path) -> str:
    with pytest.raises(DmpctlError) as caught:
        load_task(path)
    return str(caught.value)


def assert_reports(message: str, path: Path, line: int, key: str, *fragments: str) -> None:
    expected = f"{path}:{line}: {key}: "
    assert expected in message, f"expected {expected!r} in:\n{message}"
    own_line = next(text for text in message.splitlines() if text.startswith(expected))
    for fragment in fragments:
        assert fragment in own_line, f"expected {fragment!r} in {own_line!r}"


# -- the shipped example --------------------------------------------------------------------


@pytest.mark.parametrize("path", [SHIPPED, EXAMPLE], ids=["shipped", "frozen"])
def test_example_task_is_valid_and_resolves_defaults(path: Path) -> None:
    task = load_task(path).task
    assert [s.name for s in task.steps("left")] == ["grasp_eggplant", "place_on_board", "release", "final"]
    assert [s.name for s in task.steps("right")] == ["position_knife", "cut", "final"]
    cut = task.step("right", "cut")
    assert cut.wait_for == ["place_on_board"]
    # the shipped cut repeats until its check holds (at most 8 strokes); the frozen example, three times
    assert (cut.until, cut.repeats) == (("cut through", 8) if path == SHIPPED else (None, 3))
    assert cut.dmp.forcing_scaling == "none" and cut.dmp.n_basis == 30  # own setting + inherited one
    assert task.step("left", "release").wait_for == ["cut"]
    assert all(step.speed == 2.0 for side in ("left", "right") for step in task.steps(side))
    for side in ("left", "right"):
        for step in task.steps(side):
            assert 10.0 <= step.teach.duration <= 18.0
    assert task.finger_offset("left", "grasp_eggplant").shape == (15,)
    if path == EXAMPLE:  # the frozen file's numbers; the shipped ones are tuned in the simulator
        offset = task.finger_offset("left", "grasp_eggplant")
        assert np.allclose(offset.reshape(5, 3), [[0.0, 0.2, 0.2]] * 5)  # a finger name sets j1 and j2
        grip = task.hand_shape("knife_grip").reshape(5, 3)
        assert np.allclose(grip[0], [0.15, 0.95, 0.75]) and np.allclose(grip[1], [0.0, 1.2, 0.95])
    assert np.array_equal(task.hand_shape("open"), np.zeros(15))
    assert task.initial_posture.right.holding == "knife"


def test_paths_of_recordings_and_messages_about_keys() -> None:
    task_file = load_task(EXAMPLE)
    # a task file without `recordings:` keeps the version-1 layout: NAME/recordings next to it
    assert task_file.recording_path("right", "cut") == EXAMPLE.parent / "cut_eggplant" / "recordings" / "right-cut.npz"
    assert task_file.paths.primitive("right", "cut") == EXAMPLE.parent / "cut_eggplant" / "primitives" / "right-cut.npz"
    shipped = load_task(REPO_ROOT / "tasks" / "cut_eggplant.yaml")  # the shipped one: recordings/ at the top
    assert shipped.recording_path("right", "cut").resolve() == REPO_ROOT / "recordings" / "cut_eggplant" / "right-cut.npz"
    assert shipped.recording_path("right", "cut").is_file()
    line = EXAMPLE_TEXT[: EXAMPLE_TEXT.index("    - name: cut")].count("\n") + 1
    assert task_file.where(("arms", "right", 1)) == f"{EXAMPLE}:{line}: arms.right[1]"


def test_rpy_convention_is_fixed_axis_roll_pitch_yaw() -> None:
    def rotation(q: np.ndarray) -> np.ndarray:
        w, x, y, z = q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    r, p, y = np.radians([20.0, -35.0, 110.0])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    assert np.allclose(rotation(rpy_to_quat((20.0, -35.0, 110.0))), rz @ ry @ rx)
    # palm down (TCP x, the palm normal, toward -z) with the fingers (TCP z) forward, as documented
    assert np.allclose(rotation(rpy_to_quat((0, 90, 0)))[:, [0, 2]], [[0, 1], [0, 0], [-1, 0]])


def test_finger_names_follow_the_robot_contract() -> None:
    darias = pytest.importorskip("dmpctl.robot.darias")
    assert tuple(darias.FINGERS) == FINGERS
    assert [f"left_{j}" for j in HAND_JOINTS] == darias.finger_joint_names("left")


def test_format_loc() -> None:
    assert format_loc(("arms", "left", 2, "goal", "frame")) == "arms.left[2].goal.frame"
    assert format_loc(("hand_shapes", "wrap", "idx", "[key]")) == "hand_shapes.wrap.idx"
    assert format_loc(()) == "(top level)"


# -- cross-field checks ---------------------------------------------------------------------


def test_unknown_object_in_goal_frame(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "frame: eggplant       # wherever", "frame: egplant        # wherever")
    assert_reports(
        error_of(path), path, line, "arms.left[0].goal.frame", "unknown object 'egplant' (known: world, eggplant, board, knife)"
    )


def test_unknown_object_in_waypoint_frame(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "{frame: eggplant, position: [-0.04, 0.0, 0.15]", "{frame: plate, position: [-0.04, 0.0, 0.15]")
    assert_reports(error_of(path), path, line, "arms.left[1].teach.waypoints[0].frame", "unknown object 'plate'")


def test_unknown_object_held_at_start(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "holding: knife}", "holding: fork}")
    assert_reports(error_of(path), path, line, "initial_posture.right.holding", "unknown object 'fork'")


def test_unknown_step_in_wait_for(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "wait_for: [place_on_board]", "wait_for: [place]")
    assert_reports(
        error_of(path),
        path,
        line,
        "arms.right[1].wait_for[0]",
        "unknown step 'place' of the left arm (known: grasp_eggplant, place_on_board, release, final)",
    )


def test_wait_for_a_step_of_the_same_arm_is_explained(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "wait_for: [place_on_board]", "wait_for: [position_knife]")
    assert_reports(error_of(path), path, line, "arms.right[1].wait_for[0]", "'position_knife' is a step of this arm")


def test_wait_cycle_between_the_arms_is_a_deadlock(tmp_path: Path) -> None:
    # position_knife waits for release, release waits for cut, cut comes after position_knife
    path, _ = mutated(tmp_path, "    - name: position_knife\n", "    - name: position_knife\n      wait_for: [release]\n")
    message = error_of(path)
    line = EXAMPLE_TEXT[: EXAMPLE_TEXT.index("wait_for: [cut]")].count("\n") + 1  # one of the cycle's waits
    assert_reports(
        message,
        path,
        line,
        "arms.left[2].wait_for[0]",
        "deadlock: left.release waits for right.cut, which comes after right.position_knife, "
        "which waits for left.release",
    )


def test_duplicate_step_names(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "    - name: release\n", "    - name: place_on_board\n")
    assert_reports(error_of(path), path, line, "arms.left[2].name", "duplicate step name 'place_on_board' (also arms.left[1])")


def test_unknown_finger_name(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}\n      teach", "fingers: {thumb: 0.2, idx: 0.2}\n      teach")
    assert_reports(error_of(path), path, line, "arms.left[0].goal.offset.fingers.idx", "unknown finger joint 'idx'", "thumb, index")


def test_distal_finger_joint_is_coupled(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "wrap:       {thumb: [0.25, 0.80, 0.55]", "wrap:       {index_j3: 0.4, thumb: [0.25, 0.80, 0.55]")
    assert_reports(error_of(path), path, line, "hand_shapes.wrap.index_j3", "coupled 1:1 to j2: set index_j2")


def test_finger_joint_of_the_other_hand(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}\n      teach", "fingers: {right_index_j1: 0.2}\n      teach")
    assert_reports(error_of(path), path, line, "arms.left[0].goal.offset.fingers.right_index_j1", "joint of the right hand", "write 'index_j1'")


def test_full_contract_joint_name_is_accepted_on_its_side(tmp_path: Path) -> None:
    path, _ = mutated(tmp_path, "fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}\n      teach", "fingers: {index: 0.1, left_index_j1: 0.3}\n      teach")
    offset = load_task(path).task.finger_offset("left", "grasp_eggplant")
    assert offset[HAND_JOINTS.index("index_j1")] == 0.3 and offset[HAND_JOINTS.index("index_j2")] == 0.1


@pytest.mark.parametrize("key", ["index_j12", "index_j01", "pinky", "thumb_j"])
def test_malformed_finger_joint_names(tmp_path: Path, key: str) -> None:
    path, line = mutated(tmp_path, "wrap:       {thumb: [0.25, 0.80, 0.55]", f"wrap:       {{{key}: 0.4, thumb: [0.25, 0.80, 0.55]")
    assert_reports(error_of(path), path, line, f"hand_shapes.wrap.{key}", f"unknown finger joint {key!r}")


def test_initial_arm_joints_are_checked(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "left: {hand: open}", "left: {hand: open, joints: {a2: 2.5, right_a1: 0.1}}")
    message = error_of(path)
    assert_reports(message, path, line, "initial_posture.left.joints.a2", "beyond the LWR's ±120 deg of a2")
    assert_reports(message, path, line, "initial_posture.left.joints.right_a1", "unknown arm joint 'right_a1'")


def test_unknown_hand_shape(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "hand: wrap, duration: 2.0", "hand: fist, duration: 2.0")
    assert_reports(error_of(path), path, line, "arms.left[0].teach.waypoints[2].hand", "unknown hand shape 'fist' (known: open, preshape, wrap, knife_grip)")


# -- out-of-range values --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "key", "fragment"),
    [
        ("fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}\n      teach", "fingers: {thumb: 0.8}\n      teach", "arms.left[0].goal.offset.fingers.thumb", "exceeds ±0.5 rad"),
        ("index: 0.90, middle: 0.90", "index: 1.90, middle: 0.90", "hand_shapes.wrap.index", "index_j1 = 1.9 rad is outside the proximal flexion range"),
        ("n_basis: 30 ", "n_basis: 0 ", "defaults.dmp.n_basis", "must be >= 3, got 0"),
        ("repeat: 3", "repeat: 0", "arms.right[1].repeat", "must be >= 1, got 0"),
        ("speed: 2.0 ", "speed: 50 ", "defaults.speed", "must be <= 5.0, got 50"),
        ("position: [0.0, 0.0, -0.02]", "position: [0.0, 0.0, -0.5]", "arms.right[1].goal.offset.position", "z offset -0.5 m exceeds ±0.1 m"),
        ("yaw_deg: [-45, 45]", "yaw_deg: [45, -45]", "scene.objects.eggplant.randomize.yaw_deg", "lower bound 45 is above upper bound -45"),
        ("x: [0.40, 0.60], y: [0.20, 0.33]", "x: [0.40, 0.90], y: [0.20, 0.33]", "scene.objects.eggplant.randomize.x", "leaves the workspace's x range [0.3, 0.8]"),
        ("position: [0.45, 0.28, 1.00]", "position: [0.45, 0.28, 0.60]", "arms.left[3].teach.waypoints[0].position", "below the table top"),
        ("position: [0.45, 0.28, 1.00], rpy_deg: [0, 90, 0]", "position: [0.45, 0.28, 1.00], quat: [1, 0, 0, 0.5]", "arms.left[3].teach.waypoints[0].quat", "not a unit quaternion"),
        ("rpy_deg: [0, 90, 0], hand: open", "rpy_deg: [0, 90, 0], quat: [1, 0, 0, 0], hand: open", "arms.left[3].teach.waypoints[0].quat", "either as rpy_deg or as quat"),
        ("repeat: 3", "duration: 4.0\n      speed: 1.0\n      repeat: 3", "arms.right[1].duration", "either speed or duration"),
        ("orientation: so3 ", "orientation: quaternion ", "defaults.dmp.orientation", "expected 'so3' or 'components', got 'quaternion'"),
        ("version: 1", "version: 2", "version", "expected 1, got 2"),
        ("position: [0.03, -0.25, 0.30]", "position: [0.03, -0.25]", "arms.right[0].teach.waypoints[0].position", "expected 3 numbers, got 2"),
        ("tremor: 0.0005", "tremor: .nan", "teacher.tremor", "finite number"),
    ],
)
def test_out_of_range_and_malformed_values(tmp_path: Path, old: str, new: str, key: str, fragment: str) -> None:
    path, line = mutated(tmp_path, old, new)
    assert_reports(error_of(path), path, line, key, fragment)


def test_demonstration_must_last_like_a_human_one(tmp_path: Path) -> None:
    path, _ = mutated(tmp_path, "hand: preshape, duration: 5.0", "hand: preshape, duration: 15.0")
    line = EXAMPLE_TEXT[: EXAMPLE_TEXT.index("      teach:                  # the waypoints")].count("\n") + 1
    assert_reports(error_of(path), path, line, "arms.left[0].teach", "would last 23 s", "10-18 s")


# -- structure and YAML ---------------------------------------------------------------------


def test_misspelled_key_suggests_the_right_one(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "repeat: 3", "rpeat: 3")
    assert_reports(error_of(path), path, line, "arms.right[1].rpeat", "unknown key 'rpeat'", "did you mean 'repeat'?", "wait_for")


def test_missing_key_is_reported_at_its_parent(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "    - name: release\n      wait_for: [cut]", "    - wait_for: [cut]")
    assert_reports(error_of(path), path, line, "arms.left[2]", "missing required key 'name'")


def test_wrong_type(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "repeat: 3", "repeat: three")
    assert_reports(error_of(path), path, line, "arms.right[1].repeat", "expected a whole number, got 'three'")


def test_yaml_boolean_for_text_is_explained(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "left: {hand: open}", "left: {hand: no}")
    assert_reports(error_of(path), path, line, "initial_posture.left.hand", "expected text, got False", "quote it")


def test_every_problem_is_reported_in_line_order(tmp_path: Path) -> None:
    text = EXAMPLE_TEXT.replace("repeat: 3", "repeat: 0").replace("n_basis: 30 ", "n_basis: 1 ")
    path = tmp_path / "task.yaml"
    path.write_text(text)
    lines = error_of(path).splitlines()
    assert len(lines) == 2
    numbers = [int(re.match(rf"{re.escape(str(path))}:(\d+):", entry).group(1)) for entry in lines]
    assert numbers == sorted(numbers)


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "  table_height: 0.75", "  table_height: [0.75")
    message = error_of(path)
    assert message.startswith(f"{path}:") and "YAML syntax error" in message
    reported = int(message.split(":")[1])
    assert line <= reported <= line + 3


def test_duplicate_yaml_key_is_refused(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "  table_height: 0.75\n", "  table_height: 0.75\n  table_height: 0.80\n")
    assert_reports(error_of(path), path, line + 1, "scene.table_height", f"duplicate key 'table_height' (first given at line {line})")


def test_duplicate_step_key_in_flow_mapping(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "{position: [-0.04, 0.0, 0.005], duration: 3.5, dwell: 0.5}", "{position: [-0.04, 0.0, 0.005], duration: 3.5, dwell: 0.5, duration: 1}")
    assert_reports(error_of(path), path, line, "arms.left[0].teach.waypoints[1].duration", "duplicate key 'duration'")


def test_key_that_yaml_reads_as_boolean(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "  table_height: 0.75\n", "  table_height: 0.75\n  on: 1\n")
    assert_reports(error_of(path), path, line + 1, "scene", "key 'on' is read by YAML as a bool")


def test_missing_empty_and_non_mapping_files(tmp_path: Path) -> None:
    assert error_of(tmp_path / "absent.yaml") == f"{tmp_path / 'absent.yaml'}: no such task file"
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing\n")
    assert error_of(empty).startswith(f"{empty}:1: the file is empty")
    listing = tmp_path / "list.yaml"
    listing.write_text("- a\n- b\n")
    assert error_of(listing).startswith(f"{listing}:1: expected a mapping")
    assert error_of(tmp_path).endswith("is a directory, not a task file")


def test_a_task_needs_steps(tmp_path: Path) -> None:
    text = EXAMPLE_TEXT[: EXAMPLE_TEXT.index("arms:\n")] + "arms: {}\n"
    path = tmp_path / "task.yaml"
    path.write_text(text)
    line = text.count("\n")
    assert_reports(error_of(path), path, line, "arms", "no steps")


def test_missing_scene_model_file(tmp_path: Path) -> None:
    path, line = mutated(tmp_path, "  # model: ../robots/darias/scene.xml ", "  model: nowhere.xml #")
    assert_reports(error_of(path), path, line, "scene.model", "no such scene file")
