"""The README's figures of the behaviours beyond the paper, made from real runs of the shipped task.

    python docs/beyond/make_figures.py [NAME ...]   # about three minutes: twelve runs in a scratch copy

NAME: taught_forces, cut_strokes, knife_frame, follow_nudge (none: all four).

- ``taught_forces.png``: what the hand pressed with at the end of the grasp, the place and during
  the cut, as taught (the demonstration's ``hand_wrench``) and as executed with the forces
  learned (``dmp.forces: path``, the shipped task) and without them (``forces: none``).
- ``cut_strokes.png``: the cut repeated until it is through (``repeat: {until: cut through}``):
  the cut's depth after each stroke with the taught press, without it (the grasp and the place
  pressing by the hand-tuned offsets of before) and without it aiming 4 mm higher.
- ``knife_frame.png``: the knife started elsewhere in the hand (``--shift-held``): 1 cm toward
  the wrist (``right=0,0,-0.01``, the fingers then turn it by about 80°) and 1 cm toward the
  fingertips turned 10° (``right=0,0,0.01,10deg``, turned back by the cut): the cut's depth per
  stroke and the edge's path in the eggplant's frame, with the stroke relative to the knife
  (``tool: knife``) and relative to the palm.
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


def run(task: Path, name: str, nudge: tuple[str, ...] = (), shift_held: tuple[str, ...] = ()) -> Path:
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task

    out = task.parent / "cut_eggplant" / "runs" / name
    result = run_task(load_task(task), out=out, nudge=nudge, shift_held=shift_held)
    print(f"{name}: {'succeeded' if result.succeeded else 'FAILED'} ({result.simulated_seconds:.1f} s)")
    return out


def without_forces(cut_offset: float = 0.0):
    """An edit of the task file: ``forces: none``, the grasp and the place pressing by the 1 cm
    offsets the task had before forces were learned, the blade aiming ``cut_offset`` lower."""

    def edit(text: str) -> str:
        text = text.replace("\n    forces: path", "\n    forces: none")
        for step, z in (("grasp_eggplant", -0.01), ("place_on_board", -0.01), ("cut", cut_offset)):
            start = text.index(f"    - name: {step}\n")
            goal = text.index("      goal:\n", start) + len("      goal:\n")
            text = text[:goal] + f"        offset: {{position: [0.0, 0.0, {z}]}}\n" + text[goal:]
        return text

    return edit


def cut_strokes(scratch: Path) -> None:
    import matplotlib.pyplot as plt

    variants = {"taught press (forces learned)": (scratch_task(scratch / "taught"), "tab:blue"),
                "no taught press": (scratch_task(scratch / "none", without_forces()), "tab:orange"),
                "no taught press, blade 4 mm higher": (scratch_task(scratch / "higher", without_forces(0.004)), "tab:red")}
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    for label, (task, colour) in variants.items():
        summary = json.loads((run(task, "strokes") / "run.json").read_text())
        cuts = [e for e in summary["executions"] if e["step"] == "cut"]
        depth = [1e3 * e["until"]["figures"]["depth"] for e in cuts]
        through = cuts[-1]["until"]["held"]
        ax.plot(range(1, len(depth) + 1), depth, "o-", color=colour,
                label=f"{label}: {len(cuts)} stroke(s), {'through' if through else 'not through'}")
    ax.axhline(40.0, color="0.5", linestyle="--", linewidth=1)
    ax.annotate("through (40 mm)", (1, 40.0), xytext=(0, 4), textcoords="offset points", color="0.4", fontsize=9)
    ax.set(xlabel="stroke", ylabel="cut depth after it (mm)", ylim=(20, 45), xticks=range(1, 9),
           title="repeat until 'cut through' (at most 8 strokes)")
    ax.legend(fontsize=8, loc="lower right")
    fig.savefig(HERE / "cut_strokes.png", dpi=120)


def taught_forces(scratch: Path) -> None:
    import matplotlib.pyplot as plt

    from dmpctl.task.recording import load
    from dmpctl.task.taught_forces import smoothed_wrench

    runs = {"executed, forces learned": (run(scratch_task(scratch / "forces"), "forces"), "tab:blue"),
            "executed, forces not learned (no offsets)": (run(scratch_task(scratch / "no_forces", lambda t: t.replace(
                "\n    forces: path", "\n    forces: none")), "no_forces"), "tab:red")}
    steps = (("left-grasp_eggplant", "left: grasp"), ("left-place_on_board", "left: place"), ("right-cut", "right: cut stroke"))
    fig, axes = plt.subplots(1, 3, figsize=(11.0, 3.4), layout="constrained", sharey=True)
    for ax, (step, title) in zip(axes, steps):
        taught = load(ROOT / "recordings" / "cut_eggplant" / f"{step}.npz")
        s = taught.t / taught.t[-1]
        ax.plot(s, taught.hand_wrench[:, 2], color="0.8", linewidth=0.6, label="taught (raw contact force)")
        ax.plot(s, smoothed_wrench(taught.hand_wrench, taught.rate_hz)[:, 2], color="k", linewidth=1.6, label="taught (learned, 1 Hz)")
        for label, (directory, colour) in runs.items():
            executed = load(sorted(directory.glob(f"{step}*.npz"))[0])
            ax.plot(executed.t / executed.t[-1], smoothed_wrench(executed.hand_wrench, executed.rate_hz)[:, 2], color=colour, label=label)
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.set(title=title, xlabel="fraction of the step")
    axes[0].set_ylabel("vertical force the hand applies (N)\n(< 0: presses down)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.savefig(HERE / "taught_forces.png", dpi=120)


TOOL_LINE = "      tool: knife"


def knife_frame(scratch: Path) -> None:
    """The knife started elsewhere in the hand (``--shift-held``): the cut with the stroke relative
    to the knife (``tool: knife``, shipped) and relative to the palm."""
    import matplotlib.pyplot as plt

    from dmpctl.task.frames import as_pose, to_frame
    from dmpctl.task.recording import load

    wrist, turned = ("right=0,0,-0.01",), ("right=0,0,0.01,10deg",)
    palm_only = lambda text: "\n".join(line for line in text.split("\n") if not line.startswith(TOOL_LINE))  # noqa: E731
    knife, palm = scratch_task(scratch / "knife"), scratch_task(scratch / "palm", palm_only)
    runs = {"knife as taught, relative to the knife": (run(knife, "taught"), "k", "-"),
            "1 cm toward the fingertips, 10°: relative to the knife": (run(knife, "turned", shift_held=turned), "tab:green", "-"),
            "1 cm toward the fingertips, 10°: relative to the palm": (run(palm, "turned", shift_held=turned), "tab:olive", "--"),
            "1 cm toward the wrist: relative to the knife": (run(knife, "wrist", shift_held=wrist), "tab:blue", "-"),
            "1 cm toward the wrist: relative to the palm": (run(palm, "wrist", shift_held=wrist), "tab:red", "--")}
    import mujoco

    from dmpctl.sim import SCENE_PATH
    from dmpctl.task.frames import Pose, compose, gravity_aligned

    model = mujoco.MjModel.from_xml_path(str(SCENE_PATH))
    on_edge = Pose(model.site("knife_edge").pos.copy(), np.array([1.0, 0.0, 0.0, 0.0]))  # the edge's middle, in the knife's frame

    def edge_path(recording) -> np.ndarray:
        """The edge's path in the eggplant's gravity-aligned frame at the stroke's start (mm)."""
        edge = compose(as_pose(recording.object_pose("knife")), on_edge)
        return 1e3 * to_frame(edge, gravity_aligned(as_pose(recording.object_pose("eggplant")[0]))).position

    taught = load(ROOT / "recordings" / "cut_eggplant" / "right-cut.npz")
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.0, 4.4), layout="constrained")
    path = edge_path(taught)
    right.plot(path[:, 1], path[:, 2], color="0.6", linewidth=3, label="taught")
    for label, (directory, colour, style) in runs.items():
        summary = json.loads((directory / "run.json").read_text())
        cuts = [e for e in summary["executions"] if e["step"] == "cut"]
        depth = [1e3 * e["until"]["figures"]["depth"] for e in cuts]
        through = cuts[-1]["until"]["held"]
        left.plot(range(1, len(depth) + 1), depth, "o", linestyle=style, color=colour,
                  label=f"{label}: {'through' if through else 'not through'}")
        edge = edge_path(load(directory / "right-cut.npz"))
        right.plot(edge[:, 1], edge[:, 2], color=colour, linestyle=style, linewidth=1.2, label=label)
    left.axhline(40.0, color="0.5", linestyle="--", linewidth=1)
    left.set(xlabel="stroke", ylabel="cut depth after it (mm)", ylim=(-2, 45), xticks=range(1, 9),
             title="cut depth per stroke (at most 8)")
    left.legend(fontsize=7, loc="center right", framealpha=0.9)
    right.set(xlabel="along the blade: y in the eggplant frame (mm)", ylabel="height: z in the eggplant frame (mm)",
              title="the blade edge's path in the first stroke")
    fig.suptitle("the knife started elsewhere in the hand (run --shift-held)", fontsize=10)
    right.legend(fontsize=7, loc="upper right")
    fig.savefig(HERE / "knife_frame.png", dpi=120)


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
    figures = {"taught_forces": taught_forces, "cut_strokes": cut_strokes, "knife_frame": knife_frame, "follow_nudge": follow_nudge}
    names = sys.argv[1:] or list(figures)
    unknown = [name for name in names if name not in figures]
    if unknown:
        raise SystemExit(f"no figure {unknown[0]!r}: one of {', '.join(figures)}")
    with tempfile.TemporaryDirectory(prefix="dmpctl-figures-") as scratch:
        for name in names:
            figures[name](Path(scratch) / name)
    print(f"wrote {', '.join(str(HERE / f'{name}.png') for name in names)}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    np.set_printoptions(precision=3)
    main()
