"""A scene is the Darias plus whatever the user puts in it: a task in a scene of the robot, a
table and a box (tests/data/box_scene.xml, no cutting, nothing held) validates, records, learns
and runs; the names a task file gives its scene's features (``scene.cutting``,
``initial_posture.SIDE.holding``) are checked against the compiled scene before anything moves."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

from dmpctl.cli import app
from dmpctl.errors import TaskFileError
from dmpctl.task.loading import load_task

pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')

DATA = REPO_ROOT / "tests" / "data"
BOX_TASK = DATA / "box_task.yaml"
SHIPPED = REPO_ROOT / "tasks" / "cut_eggplant.yaml"


def run(*args) -> object:
    return CliRunner().invoke(app, [str(a) for a in args])


def box_task(folder: Path, edit=lambda text: text) -> Path:
    """The box task in ``folder`` (its recordings go there), its scene still tests/data's."""
    text = BOX_TASK.read_text().replace("model: box_scene.xml", f"model: {DATA / 'box_scene.xml'}")
    path = folder / BOX_TASK.name
    path.write_text(edit(text))
    return path


def line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


def test_a_task_in_a_scene_of_the_darias_and_a_box_records_learns_and_runs(tmp_path: Path) -> None:
    path = box_task(tmp_path)
    for args in (("validate", path), ("record", path, "--all"), ("learn", path), ("run", path, "--out", tmp_path / "run")):
        result = run(*args)
        assert result.exit_code == 0, result.output
    assert (tmp_path / "box_reach" / "recordings" / "left-over_box.npz").is_file()
    assert (tmp_path / "run" / "left-over_box.npz").is_file()
    summary = json.loads((tmp_path / "run" / "run.json").read_text())
    assert [(e["arm"], e["step"]) for e in summary["executions"]] == [("left", "over_box")]


def test_the_box_scene_has_no_cutting_model_and_tracks_the_task_objects(tmp_path: Path) -> None:
    from dmpctl.task.initial_state import initial_simulation

    sim, targets = initial_simulation(load_task(box_task(tmp_path), check_scene=True))
    assert sim.cutting is None and sim.model.nuserdata == 0
    assert sim.mocap.bodies == ("box",)
    sim.run(0.1)
    assert not sim.events and set(targets) == {"left", "right"}


def test_validate_checks_the_cutting_models_names_against_the_scene(tmp_path: Path) -> None:
    """The shipped task's cutting parts named in the box scene: each missing name at its key."""
    parts = {"end_piece": ("body", "eggplant_end"), "weld": ("equality", "eggplant_cut"), "kerf": ("geom", "eggplant_kerf"),
             "sensor": ("sensor", "blade_on_kerf"), "edge": ("site", "knife_edge"), "section": ("geom", "eggplant_neck")}
    cutting = "  cutting:\n    object: box\n    tool: bar\n" + "".join(f"    {key}: {name}\n" for key, (_, name) in parts.items())
    path = box_task(tmp_path, lambda text: text.replace("\ninitial_posture:", f"    bar: {{body: bar}}\n{cutting}\ninitial_posture:"))
    with pytest.raises(TaskFileError) as error:
        load_task(path, check_scene=True)
    message = str(error.value)
    for key, (kind, name) in parts.items():
        assert f"{path}:{line_of(path, f'{key}: {name}')}: scene.cutting.{key}: the scene has no {kind} '{name}'" in message, message
    assert re.search(rf"{re.escape(str(path))}:{line_of(path, 'cutting:')}: scene.cutting: the cutting model keeps its state in "
                     r"userdata\[0:2\]: the scene needs <size nuserdata=\"2\"/> or more \(it has 0\)", message), message


def test_validate_checks_what_the_cutting_parts_are(tmp_path: Path) -> None:
    text = SHIPPED.read_text()
    for old, new, key, words in (
        ("kerf: eggplant_kerf ", "kerf: eggplant_body ", "kerf", "must be a box geom in a body of its own"),
        ("sensor: blade_on_kerf", "sensor: right_tcp_pos", "sensor", "must be a contact sensor"),
        ("edge: knife_edge", "edge: eggplant_cut_plane", "edge", "is not on the body of 'knife'"),
        ("end_piece: eggplant_end", "end_piece: cutting_board", "weld", "must be a weld between the bodies of 'eggplant' and 'cutting_board'"),
        ("tool: knife", "tool: fork", "tool", "unknown object 'fork'"),
    ):
        path = tmp_path / SHIPPED.name
        path.write_text(text.replace(old, new, 1))
        result = run("validate", path)
        assert result.exit_code == 2, result.output
        assert f"scene.cutting.{key}: " in result.stderr and words in result.stderr, result.stderr
        assert re.search(rf"{re.escape(str(path))}:\d+: scene\.cutting\.{key}: ", result.stderr), result.stderr


def test_validate_refuses_holding_what_is_not_loose_and_a_grip_without_holding(tmp_path: Path) -> None:
    def edit(text: str) -> str:
        text = text.replace("    box: {body: box", "    table: {body: table}\n    box: {body: box")
        return text.replace("  left: {hand: open}", "  left: {hand: open, holding: table}\n"
                                                     "  right: {grip: {squeeze: [0.3, 0.2]}}")
    path = box_task(tmp_path, edit)
    result = run("validate", path)
    assert result.exit_code == 2
    assert (f"{path}:{line_of(path, 'right: {grip')}: initial_posture.right.grip: a grip needs an object to hold: give holding too"
            in result.stderr), result.stderr
    path = box_task(tmp_path, lambda text: edit(text).replace("  right: {grip: {squeeze: [0.3, 0.2]}}\n", ""))
    result = run("validate", path)
    assert result.exit_code == 2
    assert (f"{path}:{line_of(path, 'holding: table')}: initial_posture.left.holding: 'table' (body 'table') has no free joint: "
            "a hand can hold only a loose object") in result.stderr, result.stderr


def test_a_grips_closing_may_reach_past_the_range_by_the_target_margin_only(tmp_path: Path) -> None:
    text = SHIPPED.read_text()
    path = tmp_path / SHIPPED.name
    path.write_text(text.replace("index: [0, 1.8, 1.5]", "index: [0, 2.1, 1.5]", 1))
    result = run("validate", path)
    assert result.exit_code == 2
    assert ("initial_posture.right.grip.closing.index: index_j1 = 2.1 rad is outside the proximal flexion range "
            "[0.000, 1.484] rad (0..85 deg) by more than 0.5 rad") in result.stderr, result.stderr
