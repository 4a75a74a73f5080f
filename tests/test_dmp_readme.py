"""The README's DMP example runs as written (documentation that cannot rot silently)."""

from __future__ import annotations

import os
import re
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def test_readme_dmp_example_runs(tmp_path) -> None:
    text = (REPO_ROOT / "README.md").read_text()
    section = text.split("## The DMP library", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    cwd = os.getcwd()
    os.chdir(tmp_path)  # the example saves reach.npz in the working directory
    try:
        exec(compile(code, "README.md (The DMP library)", "exec"), {})
    finally:
        os.chdir(cwd)
    assert (tmp_path / "reach.npz").is_file()
