"""Task files, recordings and (later) teaching, learning and execution of a task's steps.

- :mod:`dmpctl.task.schema`: the task file's pydantic models and their cross-field checks.
- :mod:`dmpctl.task.loading`: ``load_task(path) -> TaskFile``; mistakes as ``file:line: key: ...``.
- :mod:`dmpctl.task.recording`: ``Recording``, ``save``, ``load`` (``docs/recording-format.md``).
- :mod:`dmpctl.task.importing`: a real robot's CSV demonstration -> ``Recording``.

Nothing here imports MuJoCo: validating a task needs no simulator.
"""
