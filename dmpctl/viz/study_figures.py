"""The pictures of a study (``dmpctl eval``): where on the table the task succeeds, its success
rate against each swept setting, and each check's figures against their limits."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl.task.loading import TaskFile
from dmpctl.task.study import SMOOTHING_CUTOFF_HZ, wilson

COLOURS = {"success": "#2a9d3a", "failed": "#d1342f", "refused": "#9a9a9a"}


def _rows(folder: Path) -> list[dict[str, Any]]:
    with open(folder / "trials.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def _outcome(row: dict[str, Any]) -> str:
    if row["refused"] == "True":
        return "refused"
    return "success" if row["success"] == "True" else "failed"


def _save(figure: Any, path: Path) -> Path:
    from dmpctl.fileio import atomic_open

    with atomic_open(path, "wb") as handle:
        figure.savefig(handle, format="png", dpi=110)
    return path


def draw_study(task_file: TaskFile, folder: Path) -> list[Path]:
    """success_map.png, success_by_setting.png (with --vary), checks.png; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _rows(folder)
    summary = json.loads((folder / "summary.json").read_text())
    task = task_file.task
    written = []
    randomized = [(name, obj) for name, obj in task.scene.objects.items() if obj.randomize is not None]
    figure, axes = plt.subplots(1, len(randomized), figsize=(5.2 * len(randomized), 4.8), squeeze=False)
    ws = task.scene.workspace
    for ax, (name, obj) in zip(axes[0], randomized):
        ax.add_patch(plt.Rectangle((ws.x[0], ws.y[0]), ws.x[1] - ws.x[0], ws.y[1] - ws.y[0], fill=False, lw=1.2,
                                   ec="black", label="workspace"))
        box = obj.randomize
        assert box is not None  # only randomized objects get a panel
        ax.add_patch(plt.Rectangle((box.x[0], box.y[0]), box.x[1] - box.x[0], box.y[1] - box.y[0], fill=False, lw=1.2,
                                   ls="--", ec="#3060c0", label="randomize bounds"))
        for kind, colour in COLOURS.items():
            points = [(float(r[f"{name}.x"]), float(r[f"{name}.y"])) for r in rows
                      if _outcome(r) == kind and r.get(f"{name}.x") not in (None, "")]
            if points:
                xs, ys = zip(*points)
                ax.scatter(xs, ys, s=22, c=colour, marker="o" if kind != "refused" else "x", label=f"{kind} ({len(points)})")
        refused = [r for r in rows if _outcome(r) == "refused" and r.get(f"{name}.x") not in (None, "")]
        reach = sum("reach" in r["reason"] for r in refused)
        note = f" ({len(refused)} refused, {reach} out of reach)" if refused else ""
        ax.set(title=f"{name}: where it was placed{note}", xlabel="x (m), away from the robot (leftwards)", ylabel="y (m), the robot's left",
               aspect="equal", xlim=(ws.x[0] - 0.05, ws.x[1] + 0.05), ylim=(ws.y[0] - 0.05, ws.y[1] + 0.05))
        ax.invert_xaxis()  # seen from above, the robot at the bottom: x away from it, y to its left
        ax.legend(fontsize=7, loc="best")
    rate = summary["success_rate"]
    figure.suptitle(f"{task.name}: {summary['succeeded']}/{summary['trials'] - summary['refused']} succeeded"
                    + ("" if rate is None else f" ({100 * rate:.0f} %)") + f", {summary['refused']} refused", fontsize=10)
    figure.tight_layout()
    written.append(_save(figure, folder / "success_map.png"))
    plt.close(figure)

    settings = summary["per_setting"]
    keys = list(settings[0]["settings"]) if settings else []
    if keys:
        smooth = any(r.get("smoothing") not in (None, "") for r in rows)
        figure, axes = plt.subplots(2 if smooth else 1, len(keys), figsize=(4.6 * len(keys), 3.6 * (2 if smooth else 1)), squeeze=False)
        for column, key in enumerate(keys):
            ax = axes[0, column]
            values = sorted({block["settings"][key] for block in settings})
            rates, lows, highs = [], [], []
            for value in values:
                ran = [r for r in rows if float(r[key]) == value and r["refused"] != "True"]
                k = sum(r["success"] == "True" for r in ran)
                low, high = wilson(k, len(ran))
                rate_k = k / len(ran) if ran else np.nan
                rates.append(rate_k)
                lows.append(rate_k - low)
                highs.append(high - rate_k)
            ax.errorbar(values, rates, yerr=[lows, highs], marker="o", capsize=4)
            ax.set(xlabel=key, ylabel="success rate", ylim=(-0.05, 1.05), title="with its 95 % Wilson interval")
            if smooth:  # the clean-up effect: the executions' jitter over the demonstrations'
                ax = axes[1, column]
                for value in values:
                    ratios = [float(r["smoothing"]) for r in rows if float(r[key]) == value and r.get("smoothing") not in (None, "")]
                    ax.scatter([value] * len(ratios), ratios, s=12, color="#9a9a9a")
                means = [np.mean([float(r["smoothing"]) for r in rows if float(r[key]) == value and r.get("smoothing") not in (None, "")] or [np.nan])
                         for value in values]
                ax.plot(values, means, marker="o", color="#4a78c2", label="mean")
                ax.set_ylim(bottom=0)
                ax.set(xlabel=key, ylabel="jitter executed / taught (1: as taught)",
                       title=f"velocity power above {SMOOTHING_CUTOFF_HZ:g} Hz (at the taught pace)")
                ax.legend(fontsize=7)
        figure.tight_layout()
        written.append(_save(figure, folder / "success_by_setting.png"))
        plt.close(figure)

    depth_columns = [c for c in (list(rows[0]) if rows else []) if c.startswith("cut_depth:")]
    repeated = {c.split(":", 1)[1].rsplit("#", 1)[0] for c in depth_columns if not c.endswith("#1")}
    depth_columns = [c for c in depth_columns if c.split(":", 1)[1].rsplit("#", 1)[0] in repeated]  # the repeated step's strokes
    if depth_columns and keys:
        figure, ax = plt.subplots(figsize=(6.0, 4.0))
        key = keys[0]
        for value in sorted({block["settings"][key] for block in settings}):
            chosen = [r for r in rows if float(r[key]) == value and r.get(depth_columns[0]) not in (None, "")]
            means = [1e3 * np.mean([float(r[c]) for r in chosen if r.get(c) not in (None, "")] or [np.nan]) for c in depth_columns]
            ax.plot(range(1, len(depth_columns) + 1), means, marker="o", label=f"{key} = {value:g}")
        ax.set(xlabel=f"stroke ({', '.join(sorted(repeated))})", ylabel="cut depth after it (mm)", xticks=range(1, len(depth_columns) + 1),
               title="the cut after each stroke, mean over the trials")
        ax.legend(fontsize=7)
        figure.tight_layout()
        written.append(_save(figure, folder / "cut_depth.png"))
        plt.close(figure)

    # each measured figure that has a limit beside it (``rise`` and ``rise_min``)
    columns_ = list(rows[0]) if rows else []
    pairs = [c[len("figure:"):] for c in columns_ if c.startswith("figure:") and not c.endswith(("_max", "_min"))
             and (f"{c}_max" in columns_ or f"{c}_min" in columns_)]
    if pairs:
        columns = 3
        lines = -(-len(pairs) // columns)
        figure, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 2.9 * lines), squeeze=False)
        for ax, pair in zip(axes.ravel(), pairs):
            measured = np.array([float(r[f"figure:{pair}"]) for r in rows if r.get(f"figure:{pair}") not in (None, "")])
            limit_key = f"figure:{pair}_max" if f"figure:{pair}_max" in rows[0] else f"figure:{pair}_min"
            limits = [float(r[limit_key]) for r in rows if r.get(limit_key) not in (None, "")]  # refused trials have none
            if not len(measured) or not limits:
                ax.axis("off")
                continue
            limit = limits[0]
            low, high = min(0.0, measured.min(), limit), max(measured.max(), limit) * 1.05 + 1e-12
            ax.hist(measured, bins=np.linspace(low, high, 31), color="#4a78c2")  # on the limit's scale
            ax.axvline(limit, color="#d1342f", ls="--", label=f"{'max' if limit_key.endswith('_max') else 'min'} {limit:g}")
            ax.set(title=pair.replace(":", ": "), xlabel="value", ylabel="trials")
            ax.legend(fontsize=7)
        for ax in axes.ravel()[len(pairs):]:
            ax.axis("off")
        figure.tight_layout()
        written.append(_save(figure, folder / "checks.png"))
        plt.close(figure)
    return written
