"""Where the robot's model files live (one home; nothing imported: the CLI reads these cheaply)."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
ROBOT_DIR = REPO_ROOT / "robots" / "darias"
#: The MJCF of Darias alone (both arms and hands), generated from ``dmpctl.robot.darias``.
DEFAULT_ROBOT_XML = ROBOT_DIR / "darias.xml"
#: The shipped scene around it (table, the paper's objects).
DEFAULT_SCENE_XML = ROBOT_DIR / "scene.xml"
