"""dmpctl schema | validate | import: what a user sees, and that mistakes exit 2 with one line each."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO_ROOT
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.task.recording import load

EXAMPLE = REPO_ROOT / "tasks" / "cut_eggplant.yaml"


def run(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


def _schema() -> dict:
    result = run("schema")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _refs(node) -> list[str]:
    if isinstance(node, dict):
        own = [node["$ref"]] if "$ref" in node else []
        return own + [r for value in node.values() for r in _refs(value)]
    if isinstance(node, list):
        return [r for value in node for r in _refs(value)]
    return []


# -- schema ---------------------------------------------------------------------------------


def test_schema_is_json_schema_of_task_files() -> None:
    schema = _schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    assert {"version", "name", "scene", "arms"} <= set(schema["required"])
    assert len(_refs(schema)) > 10
    for ref in _refs(schema):  # every reference resolves
        assert ref.startswith("#/$defs/") and ref.removeprefix("#/$defs/") in schema["$defs"], ref
    step = schema["$defs"]["Step"]
    assert {"name", "goal", "wait_for", "repeat", "teach", "dmp"} <= set(step["properties"])
    assert schema["$defs"]["DmpSettings"]["properties"]["orientation"]["enum"] == ["so3", "components"]


def test_schema_validates_the_example_and_catches_a_typo() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = _schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    data = yaml.safe_load(EXAMPLE.read_text())
    assert list(validator.iter_errors(data)) == []
    data["arms"]["right"][1]["rpeat"] = 3
    data["arms"]["left"][0]["goal"]["offset"] = {"fingers": {"index": [0.1, 0.2]}}
    assert len(list(validator.iter_errors(data))) == 2


# -- validate -------------------------------------------------------------------------------


def test_validate_prints_a_summary() -> None:
    result = run("validate", EXAMPLE)
    assert result.exit_code == 0, result.output
    assert "task 'cut_eggplant' is valid" in result.stdout
    assert ("cut: goal in eggplant (the path turns with it); speed 2x; the knife's path, not the hand's; repeat until 'cut through' (at most 8); "
            "waits for left.place_on_board") in result.stdout
    assert "grasp_eggplant: goal in eggplant (follows it until the hand touches it); speed 2x" in result.stdout
    assert "release: goal in board; speed 2x; waits for right.cut" in result.stdout


def test_validate_reports_mistakes_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "x.yaml"
    text = EXAMPLE.read_text().replace("frame: eggplant       # wherever", "frame: egplant        # wherever")
    bad.write_text(text)
    line = text[: text.index("frame: egplant")].count("\n") + 1
    result = run("validate", bad)
    assert result.exit_code == 2
    assert result.stderr.strip() == (
        f"error: {bad}:{line}: arms.left[0].goal.frame: unknown object 'egplant' (known: world, eggplant, board, knife)"
    )
    assert "Traceback" not in result.output


def test_validate_needs_no_simulator() -> None:
    # validate compiles the scene with MuJoCo (to check the names the task uses), nothing more
    code = (
        "import sys; from typer.testing import CliRunner; from dmpctl.cli import app; "
        f"result = CliRunner().invoke(app, ['validate', {str(EXAMPLE)!r}]); assert result.exit_code == 0; "
        "print(','.join(m for m in ('dmpctl.sim', 'pinocchio', 'rerun', 'matplotlib', 'numba') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.strip() == ""


def test_importing_the_task_loader_does_not_import_mujoco() -> None:
    code = "import sys, dmpctl.task.loading, dmpctl.task.schema; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.strip() == "False"


def test_validate_missing_file() -> None:
    result = run("validate", "tasks/nothing.yaml")
    assert result.exit_code == 2 and result.stderr.strip() == "error: tasks/nothing.yaml: no such task file"


# -- import ---------------------------------------------------------------------------------


def write_csv(path: Path, rows: list[str], header: str = "t,x,y,z,vx,vy,vz") -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def smooth_rows(n: int = 50, dt: float = 0.01) -> list[str]:
    t = np.arange(n) * dt
    x = 0.1 * np.sin(t)
    v = 0.1 * np.cos(t)
    return [f"{ti:.6f},{xi:.6f},0.0,0.5,{vi:.6f},0.0,0.0" for ti, xi, vi in zip(t, x, v)]


def test_import_writes_a_recording_that_says_what_was_filled(tmp_path: Path) -> None:
    csv = write_csv(tmp_path / "demo.csv", smooth_rows())
    out = tmp_path / "left-final.npz"
    result = run("import", csv, "--task", EXAMPLE, "--arm", "left", "--step", "final", "-o", out,
                 "--origin", "0.5,0.1,0.75", "--quat", "0,1,0,0", "--hand", "preshape")
    assert result.exit_code == 0, result.output
    assert "50 samples" in result.stdout and "100.0 Hz" in result.stdout
    rec = load(out, expect_task="cut_eggplant", expect_arm="left", expect_step="final")
    assert rec.source == "imported" and rec.unknown == ("arm_q",) and np.isnan(rec.arm_q).all()
    assert set(rec.filled) == {"tcp_quat", "hand_q"} and "preshape" in rec.filled["hand_q"]
    assert np.array_equal(rec.tcp_quat, np.tile([0.0, 1.0, 0.0, 0.0], (50, 1)))
    assert np.allclose(rec.tcp_pos[:, 1:], [0.1, 1.25])
    assert rec.hand_q[0, 4] == 0.30  # index_j1 of the task's preshape
    again = run("import", csv, "--task", EXAMPLE, "--arm", "left", "--step", "final", "-o", out)
    assert again.exit_code == 2 and "exists already (pass --force" in again.stderr


def test_import_of_a_real_demonstration(shared: Path, tmp_path: Path) -> None:
    csv = shared / "datasets" / "kinesthetic-3d" / "pick-box" / "demo_01.csv"
    base = ["import", csv, "--task", EXAMPLE, "--arm", "left", "--step", "grasp_eggplant", "--object", "eggplant=0.5,0.25,0.78,30deg"]
    refused = run(*base, "-o", tmp_path / "r.npz")
    assert refused.exit_code == 2
    assert f"{csv}:88: the position jumps 10 mm" in refused.stderr and "samples are missing" in refused.stderr
    assert not (tmp_path / "r.npz").exists()

    result = run(*base, "-o", tmp_path / "r.npz", "--gaps", "trim")
    assert result.exit_code == 0, result.output
    rec = load(tmp_path / "r.npz", expect_task="cut_eggplant", expect_arm="left", expect_step="grasp_eggplant")
    values = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert rec.n_samples == len(values) - 86  # lines 2..87 precede the jump
    assert np.array_equal(rec.tcp_pos, values[86:, 1:4])  # positions unchanged (identity frame)
    assert 90.0 < rec.rate_hz < 95.0 and rec.extra["gaps"]["details"][0]["kept_lines"] == [88, 664]
    assert rec.object_names == ("eggplant",) and np.allclose(rec.object_pose("eggplant")[0, 3:], [np.cos(np.pi / 12), 0, 0, np.sin(np.pi / 12)])

    retimed = run(*base, "-o", tmp_path / "q.npz", "--gaps", "retime")
    assert retimed.exit_code == 0, retimed.output
    rec = load(tmp_path / "q.npz")
    assert rec.n_samples == len(values) and rec.duration > values[-1, 0]
    assert rec.extra["gaps"]["details"][0]["line"] == 88


@pytest.mark.parametrize(
    ("rows", "header", "message"),
    [
        (["0.0,0,0,0.5,0,0,0", "0.01,0,abc,0.5,0,0,0"], "t,x,y,z,vx,vy,vz", "demo.csv:3: column 'y': 'abc' is not a number"),
        (["0.0,0,0,0.5,0,0,0", "0.01,0,0,0.5,0,0"], "t,x,y,z,vx,vy,vz", "demo.csv:3: 6 fields, the header has 7"),
        (["0.0,0,0,0.5", "0.0,0,0,0.5"], "t,x,y,z", "demo.csv:3: time does not increase"),
        (["0.0,0,0,0.5", "0.01,0,nan,0.5"], "t,x,y,z", "demo.csv:3: column 'y': nan is not a finite number"),
        (["0.0,0,0", "0.01,0,0"], "t,x,y", "demo.csv:1: the header names no column 'z'"),
        (["0.0,0,0,0.5"], "t,x,y,z", "only 1 sample(s)"),
        ([], "", "demo.csv:1: the CSV is empty"),
    ],
)
def test_import_refuses_malformed_csv_by_line(tmp_path: Path, rows: list[str], header: str, message: str) -> None:
    csv = write_csv(tmp_path / "demo.csv", rows, header)
    result = run("import", csv, "--task", EXAMPLE, "--arm", "right", "--step", "final", "-o", tmp_path / "r.npz")
    assert result.exit_code == 2, result.output
    assert message in result.stderr and result.stderr.count("\n") == 1
    assert not (tmp_path / "r.npz").exists()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--arm", "middle", "--step", "final"], "--arm 'middle': expected left or right"),
        (["--arm", "left", "--step", "cut"], "--step: no step 'cut' in arm left (known: grasp_eggplant, place_on_board, release, final)"),
        (["--arm", "right", "--step", "position_knife"], "relative to 'board': give where it was during the demonstration with --object board="),
        (["--arm", "right", "--step", "final", "--quat", "1,0,0"], "--quat '1,0,0': expected 4 numbers"),
        (["--arm", "right", "--step", "final", "--hand", "fist"], "--hand 'fist': unknown hand shape"),
        (["--arm", "right", "--step", "final", "--object", "plate=1,2,3"], "unknown object 'plate'"),
    ],
)
def test_import_refuses_bad_options(tmp_path: Path, options: list[str], message: str) -> None:
    csv = write_csv(tmp_path / "demo.csv", smooth_rows())
    result = run("import", csv, "--task", EXAMPLE, *options, "-o", tmp_path / "r.npz")
    assert result.exit_code == 2 and message in result.stderr, result.output


def test_import_checks_the_task_file_first(tmp_path: Path) -> None:
    csv = write_csv(tmp_path / "demo.csv", smooth_rows())
    result = run("import", csv, "--task", tmp_path / "none.yaml", "--arm", "left", "--step", "final")
    assert result.exit_code == 2 and "none.yaml: no such task file" in result.stderr
