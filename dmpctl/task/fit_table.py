"""The fit-error table ``dmpctl learn`` prints: one row per learned step, how closely its
primitive's own rollout follows its demonstration (:class:`~dmpctl.task.learned.FitErrors`).

:func:`fit_table` builds it once (cells as text, each column's alignment, a title and the
footnote its marks need), so that every rendering shows the same table: :func:`format_fit_table`
as plain aligned text for logs and pipes, the CLI as a rich table on a terminal.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from dmpctl.task.learned import LearnedStep

#: position, orientation and finger RMSE; goal errors at the end; the fit's time (without loading).
#: ``press N``: the length of the force the demonstration held over its last 0.3 s, learned
#: (``dmp.forces``); "-": ``forces: none``; ``NO_WRENCH_MARK``: the recording has no wrench.
TABLE_COLUMNS = ("step", "frame", "demo s", "pos mm", "rot deg", "finger deg", "goal mm", "goal deg", "press N", "fit ms")
#: What marks a value measured on filled (not measured) data, and the footnote that says so.
FILLED_MARK = "*"
FILLED_NOTE = f"{FILLED_MARK} measured on values the recording filled in (not measured), e.g. a constant orientation"
NO_WRENCH_MARK = "?"
NO_WRENCH_NOTE = (f"{NO_WRENCH_MARK} the recording holds no hand_wrench (imported, or recorded before dmpctl recorded "
                  "forces): learned without a press; record it again to learn one")


@dataclass(frozen=True)
class FitTable:
    """A fit-error table ready to render: ``rows`` of text cells under ``columns``, each column
    justified ``"left"`` (names) or ``"right"`` (numbers); ``footnote`` explains the marks (None:
    nothing is marked)."""

    title: str
    columns: tuple[str, ...]
    justify: tuple[Literal["left", "right"], ...]
    rows: list[tuple[str, ...]]
    footnote: str | None


def fit_table(learned: Iterable[LearnedStep], task: str) -> FitTable:
    """The table of the learned steps of ``task`` (its name, for the title), one row each in the
    given order; values measured on filled (not measured) data are marked ``*``."""
    learned = list(learned)
    rows: list[tuple[str, ...]] = []
    for item in learned:
        e = item.errors
        orientation_mark = FILLED_MARK if "tcp_quat" in item.filled else ""
        finger_mark = FILLED_MARK if "hand_q" in item.filled else ""
        rows.append(
            (
                item.name,
                item.goal_frame,
                f"{item.demo_duration:.2f}",
                f"{e.position_rmse_mm:.3f}",
                f"{e.orientation_rmse_deg:.3f}{orientation_mark}",
                f"{e.finger_rmse_deg:.3f}{finger_mark}",
                f"{e.goal_position_mm:.3f}",
                f"{e.goal_orientation_deg:.3f}{orientation_mark}",
                _press(item),
                "-" if math.isnan(item.fit_seconds) else f"{item.fit_seconds * 1e3:.0f}",
            )
        )
    return FitTable(
        title=f"{task}: fit errors (RMSE over each demo; goal: at its end)",
        columns=TABLE_COLUMNS,
        justify=tuple("left" if k < 2 else "right" for k in range(len(TABLE_COLUMNS))),
        rows=rows,
        footnote="\n".join(note for note, used in ((FILLED_NOTE, any(item.filled for item in learned)),
                                                    (NO_WRENCH_NOTE, any(_press(item) == NO_WRENCH_MARK for item in learned))) if used) or None,
    )


def _press(item: LearnedStep) -> str:
    """The press cell: the learned force (N), "-" when forces are not learned, the mark when they
    would be but the recording has none."""
    if not math.isnan(item.taught_press):
        return f"{item.taught_press:.1f}"
    return NO_WRENCH_MARK if item.settings.get("forces", "none") != "none" else "-"


def format_fit_table(table: FitTable) -> str:
    """The table as plain text (aligned columns, the footnote below; no title), for logs and pipes."""
    rows = [table.columns, *table.rows]
    widths = [max(len(row[k]) for row in rows) for k in range(len(table.columns))]
    lines = ["  ".join(cell.ljust(w) if side == "left" else cell.rjust(w) for cell, w, side in zip(row, widths, table.justify))
             for row in rows]
    if table.footnote is not None:
        lines.append(table.footnote)
    return "\n".join(lines)
