"""How much of the table a task's randomized placements cover."""

from __future__ import annotations

from dmpctl.task.schema import Task


def randomized_area(task: Task) -> dict[str, float]:
    """Each randomized object's placement area (its ``randomize`` x-y box) as a fraction of the
    workspace's area (``scene.workspace``)."""
    ws = task.scene.workspace
    total = (ws.x[1] - ws.x[0]) * (ws.y[1] - ws.y[0])
    return {name: (obj.randomize.x[1] - obj.randomize.x[0]) * (obj.randomize.y[1] - obj.randomize.y[0]) / total
            for name, obj in task.scene.objects.items() if obj.randomize is not None}
