"""The Rerun viewer's default layout for dmpctl's recordings: the 3-D scene beside each arm's
time series (in tabs) and the task's numbers with the event log."""

from __future__ import annotations

from typing import Any


def default_blueprint() -> Any:
    """A 3-D view of the scene, per-arm time series (tabs) and the task's numbers with the event log."""
    import rerun.blueprint as rrb

    def arm_tabs(side: str) -> Any:
        base = f"arms/{side}"
        return rrb.Tabs(
            rrb.TimeSeriesView(origin=f"{base}/tracking_error", name=f"{side}: tracking error"),
            rrb.TimeSeriesView(origin=f"{base}/position", name=f"{side}: TCP position (m)"),
            rrb.TimeSeriesView(origin=f"{base}/orientation", name=f"{side}: TCP quaternion"),
            rrb.TimeSeriesView(origin=f"{base}/fingers", name=f"{side}: fingers (rad)"),
            rrb.TimeSeriesView(origin=f"{base}/dmp", name=f"{side}: DMP phase, forcing"),
            rrb.TimeSeriesView(origin=f"{base}/contact_force", name=f"{side}: contact force (N)"),
        )

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(
                arm_tabs("left"),
                arm_tabs("right"),
                rrb.Horizontal(rrb.TimeSeriesView(origin="task", name="cut"), rrb.TextLogView(origin="events", name="events")),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
