"""Task files from a fuzzer: whatever the file holds, a clear one-line error per problem naming
the file (and the key path and line where there is one), exit code 2, no traceback, no hang.

Mutations of the frozen example (``tests/data/validation_task.yaml``) through the real CLI
(typer's CliRunner) or ``load_task``; the two FIFO cases run the CLI in a child process with a
timeout, so that a regression fails instead of hanging the suite.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ROOT
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.errors import DmpctlError, TaskFileError, UsageError
from dmpctl.task.loading import DEFAULT_SCENE, MAX_NESTING, load_task
from dmpctl.task.placement import parse_placements, random_placements
from dmpctl.task.schema import Placement

EXAMPLE = REPO_ROOT / "tests" / "data" / "validation_task.yaml"
EXAMPLE_TEXT = EXAMPLE.read_text()
SCENE_LINE = "  # model: ../robots/darias/scene.xml   # relative to this file; absent: the scene dmpctl ships"
MODEL_LINE = EXAMPLE_TEXT[: EXAMPLE_TEXT.index(SCENE_LINE)].count("\n") + 1


def line_of(text: str, fragment: str) -> int:
    assert fragment in text, f"test is stale: {fragment!r} not in the example"
    return text[: text.index(fragment)].count("\n") + 1


def write_task(tmp_path: Path, old: str = "", new: str = "", name: str = "task.yaml") -> Path:
    assert old in EXAMPLE_TEXT, f"test is stale: {old!r} not in the example"
    path = tmp_path / name
    path.write_text(EXAMPLE_TEXT.replace(old, new, 1) if old else EXAMPLE_TEXT)
    return path


def with_scene(tmp_path: Path, model: str) -> Path:
    """The example with ``scene.model: MODEL`` (a YAML scalar, written as given)."""
    return write_task(tmp_path, SCENE_LINE, f"  model: {model}")


def validate(*paths: Path | str) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["validate", *map(str, paths)])
    return result.exit_code, result.output


def refused(*paths: Path | str) -> list[str]:
    """``dmpctl validate``'s error lines (checked: exit 2, no traceback, ``error:`` first)."""
    code, output = validate(*paths)
    assert code == 2, output
    assert "Traceback" not in output, output
    assert output.startswith("error: "), output
    return output.removeprefix("error: ").strip().splitlines()


def assert_line(lines: list[str], path: Path, line: int | None, key: str | None, *fragments: str) -> str:
    prefix = f"{path}:" + (f"{line}: " if line is not None else "") + (f"{key}: " if key is not None else "")
    own = [text for text in lines if text.startswith(prefix)]
    assert own, f"expected a line starting {prefix!r} in {lines}"
    for fragment in fragments:
        assert fragment in own[0], f"expected {fragment!r} in {own[0]!r}"
    return own[0]


# -- 1. what is not a task file ------------------------------------------------------------


@pytest.mark.parametrize("depth", [3000, 20000])
def test_deep_flow_nesting_is_refused(tmp_path: Path, depth: int) -> None:
    path = write_task(tmp_path)
    path.write_text(EXAMPLE_TEXT + "deep: " + "[" * depth + "]" * depth + "\n")
    [line] = refused(path)
    assert_line([line], path, EXAMPLE_TEXT.count("\n") + 1, None, f"nested deeper than {MAX_NESTING} levels")


def test_deep_block_nesting_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "task.yaml"
    path.write_text("version: 1\n" + "".join(" " * i + f"k{i}:\n" for i in range(300)) + " " * 300 + "x: 1\n")  # 45 kB
    [line] = refused(path)
    assert_line([line], path, MAX_NESTING + 1, None, "nested deeper than")


def test_nesting_up_to_the_limit_is_only_an_unknown_key(tmp_path: Path) -> None:
    depth = MAX_NESTING - 2  # the top-level mapping and the key's value are two levels
    path = write_task(tmp_path)
    path.write_text(EXAMPLE_TEXT + "deep: " + "[" * depth + "]" * depth + "\n")
    assert_line(refused(path), path, EXAMPLE_TEXT.count("\n") + 1, "deep", "unknown key 'deep'")


def test_dev_zero_and_a_directory_are_not_read() -> None:
    lines = refused("/dev/zero", REPO_ROOT / "tasks")
    assert lines == [
        "/dev/zero: not a regular file (a device, pipe or socket), not a task file",
        f"{REPO_ROOT / 'tasks'}: is a directory, not a task file",
    ]
    with pytest.raises(TaskFileError, match="not a regular file"):
        load_task("/dev/zero")


def test_oversize_task_file(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text(EXAMPLE_TEXT + "#" * (5 * 2**20) + "\n")
    [line] = refused(path)
    assert line.startswith(f"{path}: ") and "too large for a task file" in line


def test_task_file_problems_are_task_file_errors(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError):
        load_task(tmp_path / "absent.yaml")
    with pytest.raises(TaskFileError):
        load_task(write_task(tmp_path, "repeat: 3", "repeat: 0"))


@pytest.mark.parametrize(
    ("tail", "line_offset", "fragment"),
    [
        # an alias bomb: six lines that expand to a million values
        ("bomb:\n  - &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
            f"  - &{b} [{', '.join([f'*{a}'] * 10)}]\n" for a, b in zip("abcde", "bcdef")), 7, "expands to more than 200,000 values"),
        ("loop: &l\n  - 1\n  - *l\n", 1, "contains itself through an alias"),
        ("big: " + "9" * 5000 + "\n", 1, "cannot read the number"),
        ("nul: a\x00b\n", 1, "character #x0000 is not allowed"),
    ],
    ids=["alias-bomb", "alias-cycle", "huge-integer", "nul-character"],
)
def test_yaml_that_would_hang_or_crash(tmp_path: Path, tail: str, line_offset: int, fragment: str) -> None:
    path = tmp_path / "task.yaml"
    path.write_text(EXAMPLE_TEXT + tail)
    [line] = refused(path)
    reported = int(re.match(rf"{re.escape(str(path))}:(\d+): ", line).group(1))
    assert EXAMPLE_TEXT.count("\n") + 1 <= reported <= EXAMPLE_TEXT.count("\n") + line_offset, line
    assert fragment in line


# -- 2. the scene ----------------------------------------------------------------------------


def scene_error(tmp_path: Path, model: str, *fragments: str, key: str = "scene.model", line: int = MODEL_LINE) -> str:
    path = with_scene(tmp_path, model)
    lines = refused(path)
    assert len(lines) == 1, lines
    return assert_line(lines, path, line, key, *fragments)


def test_scene_that_is_not_mjcf(tmp_path: Path) -> None:
    text = tmp_path / "passwd"
    text.write_text("root:x:0:0:root:/root:/bin/bash\n")
    scene_error(tmp_path, str(text), "the scene does not load: XML parse error", "not an MJCF (XML) file?")
    png = tmp_path / "picture.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    scene_error(tmp_path, str(png), "the scene does not load: XML parse error", str(png))
    empty = tmp_path / "empty.xml"
    empty.write_text("")
    scene_error(tmp_path, str(empty), "the scene does not load: ParseXML: empty file")
    scene_error(tmp_path, "task.yaml", "the scene does not load: XML parse error")  # the task file itself


def test_scene_that_includes_a_file_that_is_not_mjcf(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("just text\n")
    (tmp_path / "scene.xml").write_text('<mujoco><include file="notes.txt"/></mujoco>\n')
    scene_error(tmp_path, "scene.xml", "the scene does not load: XML Error: Include error", "Element 'include'")


def test_scene_path_with_a_nul_byte(tmp_path: Path) -> None:
    scene_error(tmp_path, '"scene\\0.xml"', "'scene\\x00.xml' is not a file name")


@pytest.mark.parametrize(("model", "fragment"), [("/dev/zero", "/dev/zero: not a regular file"), (".", "is a directory, not a scene file"),
                                                 ("nowhere.xml", "nowhere.xml: no such scene file")])
def test_scene_that_is_no_regular_file(tmp_path: Path, model: str, fragment: str) -> None:
    scene_error(tmp_path, model, fragment)


def test_robot_alone_is_not_a_scene(tmp_path: Path) -> None:
    path = with_scene(tmp_path, str(REPO_ROOT / "robots" / "darias" / "darias.xml"))
    lines = refused(path)
    assert len(lines) == 3
    for name, body in [("eggplant", "eggplant"), ("board", "cutting_board"), ("knife", "knife")]:
        key = f"scene.objects.{name}.body"
        assert_line(lines, path, line_of(EXAMPLE_TEXT, f"body: {body} "), key, f"the scene has no body {body!r}")


def test_names_the_task_uses_must_be_in_the_scene(tmp_path: Path) -> None:
    path = write_task(tmp_path, "body: cutting_board ", "body: cutting_bord  ")
    path.write_text(path.read_text().replace("keyframe: home", "keyframe: start"))
    lines = refused(path)
    assert len(lines) == 2
    assert_line(lines, path, line_of(EXAMPLE_TEXT, "body: cutting_board"), "scene.objects.board.body",
                "the scene has no body 'cutting_bord'; did you mean 'cutting_board'?")
    assert_line(lines, path, line_of(EXAMPLE_TEXT, "keyframe: home"), "initial_posture.keyframe",
                "the scene has no keyframe 'start' (known: home)")


def test_scene_without_the_robot(tmp_path: Path) -> None:
    bodies = "".join(f'<body name="{b}"><freejoint/><geom size="0.01"/></body>' for b in ("eggplant", "cutting_board", "knife"))
    (tmp_path / "objects.xml").write_text(f'<mujoco><worldbody>{bodies}</worldbody><keyframe><key name="home"/></keyframe></mujoco>')
    scene_error(tmp_path, "objects.xml", "the scene lacks what dmpctl drives Darias by: joints left_a1, left_a2, left_a3 and",
                "actuators", "sites", "sensors")


def test_scene_with_another_timestep(tmp_path: Path) -> None:
    scene_dir = tmp_path / "darias"
    shutil.copytree(REPO_ROOT / "robots" / "darias", scene_dir, ignore=shutil.ignore_patterns("*.py", "*.md"))
    scene = (scene_dir / "scene.xml").read_text()
    assert 'timestep="0.001"' in scene, "test is stale: the scene's timestep is written otherwise"
    (scene_dir / "scene.xml").write_text(scene.replace('timestep="0.001"', 'timestep="0.002"'))
    scene_error(tmp_path, "darias/scene.xml", "the scene's timestep is 0.002 s; the 1 kHz controller needs 0.001 s")


def test_run_checks_the_scene_before_anything_moves(tmp_path: Path) -> None:
    path = with_scene(tmp_path, str(REPO_ROOT / "robots" / "darias" / "darias.xml"))
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "run")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"{path}:{line_of(EXAMPLE_TEXT, 'body: eggplant ')}: scene.objects.eggplant.body: the scene has no body" in result.output
    assert not (tmp_path / "run").exists()


def test_the_scene_is_compiled_once_and_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    import mujoco

    calls = []
    original = mujoco.MjModel.from_xml_path

    def counting(path, *args, **kwargs):
        calls.append(path)
        return original(path, *args, **kwargs)

    monkeypatch.setattr(mujoco.MjModel, "from_xml_path", counting)
    code, output = validate(EXAMPLE)
    assert code == 0, output
    assert calls == [str(DEFAULT_SCENE)]
    task_file = load_task(EXAMPLE)
    assert task_file.scene_model is task_file.scene_model and len(calls) == 2
    assert task_file.scene_model.body("knife").id > 0


def test_loading_mirrors_the_simulators_constants() -> None:
    from dmpctl.sim import SCENE_PATH
    from dmpctl.sim.commands import CONTROL_PERIOD
    from dmpctl.task import loading

    assert SCENE_PATH.resolve() == DEFAULT_SCENE and loading.CONTROL_PERIOD == CONTROL_PERIOD


FIFO_SCRIPT = """
import sys
from typer.testing import CliRunner
from dmpctl.cli import app
result = CliRunner().invoke(app, ["validate", *sys.argv[1:]])
print(result.exit_code)
print(result.output, end="")
"""


def test_fifos_are_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "scene.xml").write_text('<mujoco><include file="pipe"/></mujoco>\n')
    task = with_scene(tmp_path, "scene.xml")
    try:
        out = subprocess.run([sys.executable, "-c", FIFO_SCRIPT, str(fifo), str(task)], capture_output=True, text=True,
                             timeout=20, cwd=REPO_ROOT)
    except subprocess.TimeoutExpired:
        pytest.fail("dmpctl validate blocked on a named pipe")
    code, *lines = out.stdout.splitlines()
    assert code == "2" and "Traceback" not in out.stdout + out.stderr, out
    assert lines == [
        f"error: {fifo}: not a regular file (a device, pipe or socket), not a task file",
        f"{task}:{MODEL_LINE}: scene.model: {fifo}: not a regular file (a device, pipe or socket), not a scene file",
    ]


# -- 3. booleans are not numbers ---------------------------------------------------------------

BOOL_HINT = "(YAML reads yes/no/on/off/true/false as booleans: quote it)"


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        ("version: 1", "version: true", "version", f"expected 1, got True {BOOL_HINT}"),
        ("version: 1", "version: 1.0", "version", "expected 1, got 1.0"),
        ("  speed: 2.0 ", "  speed: true ", "defaults.speed", f"expected a number, got True {BOOL_HINT}"),
        ("repeat: 3", "repeat: true", "arms.right[1].repeat", f"expected a whole number, got True {BOOL_HINT}"),
        ("repeat: 3", "repeat: 3.0", "arms.right[1].repeat", "expected a whole number, got 3.0"),
        ("{seed: 7,", "{seed: true,", "teacher.seed", f"expected a whole number, got True {BOOL_HINT}"),
        ("table_height: 0.75", "table_height: false", "scene.table_height", f"expected a number, got False {BOOL_HINT}"),
        ("n_basis: 30 ", "n_basis: on ", "defaults.dmp.n_basis", "expected a whole number, got True"),
        ("tremor: 0.0005", "tremor: yes", "teacher.tremor", "expected a number, got True"),
        ("tremor: 0.0005", 'tremor: "0.0005"', "teacher.tremor", "expected a number, got '0.0005' (text, not a number: remove the quotes)"),
        ("position: [0.0, 0.0, -0.02]", "position: [0.0, true, -0.02]", "arms.right[1].goal.offset.position.1", "expected a number, got True"),
        ("x: [0.40, 0.60]", "x: [false, 0.60]", "scene.objects.eggplant.randomize.x.0", "expected a number, got False"),
        ("workspace: {x: [0.30, 0.80]", "workspace: {x: [0.30, true]", "scene.workspace.x.1", "expected a number, got True"),
        ("left: {hand: open}", "left: {hand: open, joints: {a2: true}}", "initial_posture.left.joints.a2", "expected a number, got True"),
        ("duration: 3.5, dwell: 0.5}                                         # palm",
         "duration: 3.5, dwell: no}                                          # palm",
         "arms.left[0].teach.waypoints[1].dwell", "expected a number, got False"),
        ("frame: board\n        offset:\n          position: [0.0, 0.0, -0.01]",
         "frame: board\n        rotate_with_frame: 1\n        offset:\n          position: [0.0, 0.0, -0.01]",
         "arms.left[1].goal.rotate_with_frame", "expected true or false, got 1"),
    ],
)
def test_booleans_are_not_numbers(tmp_path: Path, old: str, new: str, key: str, message: str) -> None:
    path = write_task(tmp_path, old, new)
    lines = refused(path)
    assert len(lines) == 1, lines
    key_shown = re.sub(r"\.(\d+)$", r"[\1]", key)  # a tuple's item is shown as its index
    line = line_of(path.read_text(), new.splitlines()[1] if "rotate_with_frame" in new else new)
    assert_line(lines, path, line, key_shown, message)


def test_numbers_that_are_numbers_stay_accepted(tmp_path: Path) -> None:
    path = write_task(tmp_path, "table_height: 0.75", "table_height: 1")
    path.write_text(path.read_text().replace("tremor: 0.0005", "tremor: 5e-4").replace("drift: 0.003", "drift: 3.0e-3"))
    task = load_task(path).task
    assert task.scene.table_height == 1.0 and isinstance(task.scene.table_height, float)
    assert task.teacher.tremor == 0.0005 and task.teacher.drift == 0.003
    assert task.version == 1 and task.teacher.seed == 7


def test_json_schema_refuses_booleans_too() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    import json

    import yaml

    result = CliRunner().invoke(app, ["schema"])
    validator = jsonschema.Draft202012Validator(json.loads(result.stdout))
    data = yaml.safe_load(EXAMPLE_TEXT)
    assert list(validator.iter_errors(data)) == []
    data["defaults"]["speed"] = True
    data["arms"]["right"][1]["repeat"] = True
    data["version"] = True
    paths = {tuple(error.path) for error in validator.iter_errors(data)}
    assert paths == {("defaults", "speed"), ("arms", "right", 1, "repeat"), ("version",)}


# -- 4. an object held at the start is not placed ----------------------------------------------


def test_place_refuses_the_held_knife() -> None:
    result = CliRunner().invoke(app, ["run", str(EXAMPLE), "--place", "knife=0.5,0.0,10deg"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.output.strip() == (
        "error: --place 'knife=0.5,0.0,10deg': knife starts in the right hand (initial_posture.right.holding): "
        "a held object cannot be placed"
    )
    task = load_task(EXAMPLE).task
    with pytest.raises(UsageError, match="knife starts in the right hand"):
        parse_placements(["eggplant=0.5,0.25", "knife=0.5,0.0"], task)
    assert set(parse_placements(["eggplant=0.5,0.25"], task)) == {"eggplant"}


def test_held_object_has_no_randomize_bounds(tmp_path: Path) -> None:
    path = write_task(tmp_path, "      # never randomized: it starts in the right hand",
                      "      randomize: {x: [0.40, 0.50], y: [-0.10, 0.00]}")
    lines = refused(path)
    assert len(lines) == 1
    assert_line(lines, path, line_of(path.read_text(), "randomize: {x: [0.40, 0.50]"), "scene.objects.knife.randomize",
                "'knife' starts in the right hand (initial_posture.right.holding)", "remove its randomize bounds")


def test_an_object_is_held_by_one_hand(tmp_path: Path) -> None:
    path = write_task(tmp_path, "left: {hand: open}", "left: {hand: open, holding: knife}")
    assert_line(refused(path), path, line_of(EXAMPLE_TEXT, "right: {hand: knife_grip, holding: knife}"),
                "initial_posture.right.holding", "'knife' is already held by the left hand")


def test_randomize_never_draws_a_held_object() -> None:
    task = load_task(EXAMPLE, check_scene=False).task
    assert "knife" not in random_placements(task, seed=3)
    task.scene.objects["knife"].randomize = Placement(x=(0.4, 0.5), y=(-0.1, 0.0))  # what validation refuses
    with pytest.raises(DmpctlError, match="--randomize: knife starts in the right hand"):
        random_placements(task, seed=3)


def test_the_shipped_tasks_validate() -> None:
    code, output = validate(REPO_ROOT / "tasks" / "cut_eggplant.yaml", EXAMPLE)
    assert code == 0, output
    assert output.count("is valid") == 2


def test_a_task_file_over_its_size_limit_is_refused_before_it_is_read(tmp_path: Path) -> None:
    from dmpctl.errors import DmpctlError
    from dmpctl.fileio import MAX_TASK_FILE_BYTES

    path = tmp_path / "task.yaml"
    path.write_text(EXAMPLE_TEXT + "#" * (MAX_TASK_FILE_BYTES - len(EXAMPLE_TEXT.encode())))
    assert path.stat().st_size == MAX_TASK_FILE_BYTES
    load_task(path)  # at the limit: read and valid
    path.write_text(EXAMPLE_TEXT + "#" * (MAX_TASK_FILE_BYTES + 1 - len(EXAMPLE_TEXT.encode())))
    with pytest.raises(DmpctlError, match=r"task.yaml: 256 KiB is too large for a task file \(at most 256 KiB\)$"):
        load_task(path)
