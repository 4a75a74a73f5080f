"""Tasks: task files, demonstrations, learning, and executing a task's steps in the simulator.

- :mod:`dmpctl.task.schema`: the task file's pydantic models and their cross-field checks.
- :mod:`dmpctl.task.loading`: ``load_task(path) -> TaskFile``; mistakes as ``file:line: key: ...``;
  with ``check_scene`` the scene is compiled and every name the task uses is looked up in it.
- :mod:`dmpctl.task.paths`: ``TaskPaths``, where a task's recordings, primitives and runs live.
- :mod:`dmpctl.task.recording`: ``Recording``, ``save``, ``load`` (``docs/recording-format.md``).
- :mod:`dmpctl.task.importing`: a real robot's CSV demonstration -> ``Recording``.
- :mod:`dmpctl.task.teaching`: ``dmpctl record``, kinesthetic teaching (scripted teacher or viewer).
- :mod:`dmpctl.task.learning`: ``dmpctl learn``, one primitive per step and arm, and staleness.
- :mod:`dmpctl.task.frames`, :mod:`dmpctl.task.planning`: goal frames; the 1 kHz reference of
  one execution (pure numpy).
- :mod:`dmpctl.task.placement`: ``--place`` and ``--randomize``, checked before anything moves.
- :mod:`dmpctl.task.execution`: ``dmpctl run``, both arms' steps on one simulation.
- :mod:`dmpctl.task.scheduler`: which step each arm executes next (order, repeats, waits).
- :mod:`dmpctl.task.runlog`: what a run did (``ExecutionLog``, ``RunStop`` and its kind).
- :mod:`dmpctl.task.outcome`: the run's outcome, judged from its physics.
- :mod:`dmpctl.task.outputs`: what a command may write where.

Importing any of these imports neither MuJoCo nor :mod:`dmpctl.sim`: the functions that need
them import them when called (compiling the scene to validate a task file, teaching, placing,
running, judging the outcome).
"""
