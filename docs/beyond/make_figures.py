"""The README's figures of two behaviours beyond the paper, made from real runs of the shipped task.

    python docs/beyond/make_figures.py        # about a minute: three runs in a scratch copy

- ``cut_strokes.png``: the cut repeated until it is through (``repeat: {until: cut through}``),
  its blade aiming 1 cm low instead of the shipped 3 cm: the cut's depth after each stroke.
- ``follow_nudge.png``: the board bumped by 3 cm at 13 s while the left hand carries the eggplant
  over it (``run --nudge board=0.03,0@13``): the hand's path with the place step's goal following
  the board (``goal.follow``) and without, the board where it was and where it went.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def scratch_task(root: Path, edit=lambda text: text) -> Path:
    """The shipped task, its demonstrations and primitives, in ``root`` (the runs go there)."""
    (root / "tasks").mkdir(parents=True)
    shutil.copytree(ROOT / "recordings" / "cut_eggplant", root / "recordings" / "cut_eggplant")
    shutil.copytree(ROOT / "tasks" / "cut_eggplant" / "primitives", root / "tasks" / "cut_eggplant" / "primitives")
    task = root / "tasks" / "cut_eggplant.yaml"
    task.write_text(edit((ROOT / "tasks" / "cut_eggplant.yaml").read_text()))
    return task


def run(task: Path, name: str, nudge: tuple[str, ...] = ()) -> Path:
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task

    out = task.parent / "cut_eggplant" / "runs" / name
    result = run_task(load_task(task), out=out, nudge=nudge)
    print(f"{name}: {'succeeded' if result.succeeded else 'FAILED'} ({result.simulated_seconds:.1f} s)")
    return out


def cut_strokes(scratch: Path) -> None:
    import matplotlib.pyplot as plt

    task = scratch_task(scratch / "strokes", lambda t: t.replace("offset: {position: [0.0, 0.0, -0.03]}",
                                                                 "offset: {position: [0.0, 0.0, -0.01]}"))
    summary = json.loads((run(task, "strokes") / "run.json").read_text())
    cuts = [e for e in summary["executions"] if e["step"] == "cut"]
    depth = [1e3 * e["until"]["figures"]["depth"] for e in cuts]
    fig, ax = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
    ax.plot(range(1, len(depth) + 1), depth, "o-", color="tab:blue")
    ax.axhline(40.0, color="0.5", linestyle="--", linewidth=1)
    ax.annotate("through (40 mm)", (1, 40.0), xytext=(0, 4), textcoords="offset points", color="0.4", fontsize=9)
    for k, (d, e) in enumerate(zip(depth, cuts), start=1):
        ax.annotate("holds" if e["until"]["held"] else "", (k, d), xytext=(4, -12), textcoords="offset points", fontsize=9)
    ax.set(xlabel="stroke", ylabel="cut depth after it (mm)", ylim=(0, 45),
           title=f"repeat until 'cut through': {len(cuts)} strokes (blade aimed 1 cm low)")
    fig.savefig(HERE / "cut_strokes.png", dpi=120)


def follow_nudge(scratch: Path) -> None:
    import matplotlib.pyplot as plt

    from dmpctl.task.recording import load

    following = scratch_task(scratch / "follow")
    still = scratch_task(scratch / "still", lambda t: t.replace("        follow: true", "        follow: false"))
    runs = {"goal follows the board": run(following, "nudged", ("board=0.03,0@13",)),
            "goal planned once": run(still, "nudged", ("board=0.03,0@13",))}
    fig, ax = plt.subplots(figsize=(7.0, 3.4), layout="constrained")
    colours = {"goal follows the board": "tab:blue", "goal planned once": "tab:red"}
    for label, directory in runs.items():
        rec = load(directory / "left-place_on_board.npz")
        board = rec.objects[:, rec.object_names.index("board")]
        ax.plot(rec.tcp_pos[:, 1], rec.tcp_pos[:, 0], color=colours[label], label=f"left hand, {label}")
        summary = json.loads((directory / "run.json").read_text())
        placed = next(c for c in summary["outcome"]["checks"] if c["name"] == "placed on the board")
        ax.plot(*rec.tcp_pos[-1, [1, 0]], "o", color=colours[label])
        ax.annotate(f"{1e3 * placed['figures']['position']:.0f} mm off", rec.tcp_pos[-1, [1, 0]], xytext=(6, -4),
                    textcoords="offset points", color=colours[label], fontsize=9)
        if label == "goal follows the board":
            for k, (name, colour) in enumerate(((0, "0.6"), (-1, "0.2"))):
                ax.plot(board[name, 1], board[name, 0], "s", color=colour, markersize=8,
                        label=("board before the bump" if k == 0 else "board after it"))
            for f in rec.extra.get("followed", []):
                t = int(round((f["time"] - rec.extra["sim_time_start"]) * rec.rate_hz))
                ax.plot(rec.tcp_pos[t, 1], rec.tcp_pos[t, 0], ".", color="k", markersize=3)
    ax.invert_xaxis()
    ax.set(xlabel="y (m), the robot's left to the left", ylabel="x (m), away from the robot", aspect="equal",
           title="the board bumped 3 cm (x) at 13 s during the place step\n(black dots: the replannings)")
    ax.legend(fontsize=8, loc="best")
    fig.savefig(HERE / "follow_nudge.png", dpi=120)


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    with tempfile.TemporaryDirectory(prefix="dmpctl-figures-") as scratch:
        cut_strokes(Path(scratch))
        follow_nudge(Path(scratch))
    print(f"wrote {HERE / 'cut_strokes.png'} and {HERE / 'follow_nudge.png'}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    np.set_printoptions(precision=3)
    main()
