"""docs/writing-a-task.md works as written: its commands, run on a copy of docs/tutorial/ (the scene and
the task file, nothing recorded), validate, record, learn and run the tutorial's task, and the run
succeeds by the task's own checks. The copy keeps the tutorial's layout, so the scene's relative
include of robots/darias/darias.xml resolves exactly as in the project."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

pytestmark = pytest.mark.slow  # records, learns and runs a whole task (deselect: -m 'not slow')

TUTORIAL = REPO_ROOT / "docs" / "writing-a-task.md"
FILES = REPO_ROOT / "docs" / "tutorial"
TASK = "docs/tutorial/lift_box.yaml"  # as the tutorial's commands name it, from the project's top

# The tutorial's main sequence, in its order; each must appear in the tutorial exactly so.
COMMANDS = [
    f"dmpctl validate {TASK}",
    f"dmpctl record {TASK} --all",
    f"dmpctl learn {TASK}",
    f"dmpctl run {TASK}",
]


def tutorial_copy(root: Path) -> Path:
    """The tutorial's files under ``root`` as they lie in the project: docs/tutorial/ and the robot."""
    (root / "docs" / "tutorial").mkdir(parents=True)
    for name in ("scene.xml", "lift_box.yaml"):  # its recordings, primitives and runs are not copied
        shutil.copy2(FILES / name, root / "docs" / "tutorial" / name)
    shutil.copytree(REPO_ROOT / "robots" / "darias", root / "robots" / "darias")  # whatever darias.xml includes comes along
    return root


def dmpctl(command: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    args = [sys.executable, "-m", "dmpctl.cli", *command.split()[1:]]
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=600)


def test_the_tutorial_names_its_commands_in_order() -> None:
    text = TUTORIAL.read_text()
    found = [text.find(f"\n{command}\n") for command in COMMANDS]
    assert all(i >= 0 for i in found), [c for c, i in zip(COMMANDS, found, strict=True) if i < 0]
    assert found == sorted(found), "the tutorial gives its commands in another order"
    # the scene the tutorial shows is the file it ships (its include line, its objects)
    scene = (FILES / "scene.xml").read_text()
    assert re.search(r'<include file="\.\./\.\./robots/darias/darias\.xml"/>', scene)
    for body in ('<body name="box"', '<body name="pad"'):
        assert body in scene and body in text


def test_the_tutorials_commands_teach_and_run_its_task(tmp_path: Path) -> None:
    root = tutorial_copy(tmp_path)
    outputs = {}
    for command in COMMANDS:
        result = dmpctl(command, root)
        outputs[command] = result.stdout + result.stderr
        assert result.returncode == 0, f"{command} exited {result.returncode}:\n{outputs[command]}"

    data = root / "docs" / "tutorial" / "lift_box"
    assert sorted(p.name for p in (data / "recordings").iterdir()) == ["left-grasp.npz", "left-place.npz", "left-release.npz"]
    # what record says after the carry step: the demonstration lifted the box
    assert re.search(r"check 'lifted': rose \d+ mm", outputs[COMMANDS[1]]), outputs[COMMANDS[1]]
    summary = json.loads((data / "runs" / "latest" / "run.json").read_text())
    assert summary["succeeded"] is True
    checks = {c["name"]: c["passed"] for c in summary["outcome"]["checks"]}
    assert checks == {"lifted": True, "on the pad": True, "placed where taught": True, "let go": True,
                      "hand up": True, "no safety stop": True}, outputs[COMMANDS[3]]
    assert "task succeeded" in outputs[COMMANDS[3]]
