"""Whether a step's primitives still belong to the task: :func:`staleness` says why they must be
learned again (None: up to date), :func:`load_learned` gives ``run`` every step's primitives,
learning again (and writing) those that are stale.

The recording's SHA-256 decides whether primitives still belong to it (modification times are
kept for information only: a git checkout rewrites them); the task file's DMP settings, goal
frame and ``rotate_with_frame`` whether they still belong to the step.
"""

from __future__ import annotations

from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.fileio import MAX_PRIMITIVES_BYTES, MAX_RECORDING_BYTES, regular_file
from dmpctl.task.learned import LearnedStep, file_sha256
from dmpctl.task.learning import dmp_settings, learn_step, select_steps
from dmpctl.task.loading import TaskFile
from dmpctl.task.primitives_file import load, primitives_path, save

#: why a step is learned for the first time (the other reasons say why it is learned again)
NO_PRIMITIVES_YET = "no primitives yet"


def learning_note(reason: str) -> str:
    """What ``run`` says when it learns a step first: learned for the first time, or again."""
    return f"{'learned' if reason.endswith(NO_PRIMITIVES_YET) else 'learned again'}: {reason}"


def _load_if_current(task_file: TaskFile, arm: str, step_name: str) -> tuple[LearnedStep | None, str | None]:
    """The step's primitives when they are up to date, else None and why they must be learned
    again (one read of the file serves both the check and ``run``).

    Stale when the file is missing or unreadable, of another format version, learned from
    another recording than the step's current one (content hash), or with other DMP settings,
    goal frame or ``rotate_with_frame`` than the task file now says. Offsets, speed, duration
    and repeats are applied when running, so changing them needs no learning. A primitives path
    that holds something else than a regular file (a FIFO, a device, a directory) or a file too
    large for primitives is refused (:class:`DataFileError`), not learned again over.
    """
    path = primitives_path(task_file, arm, step_name)
    if not path.exists():
        return None, f"{path}: {NO_PRIMITIVES_YET}"
    # Not a regular file (a FIFO, a device, a directory): refused, not learned again and replaced.
    regular_file(path, "primitives file", MAX_PRIMITIVES_BYTES)
    try:
        learned = load(path, expect_task=task_file.task.name, expect_arm=arm, expect_step=step_name)
    except DmpctlError as error:
        return None, str(error)
    recording = task_file.recording_path(arm, step_name)
    if not recording.exists():
        return None, f"{recording}: the recording the primitives came from is gone"
    try:
        regular_file(recording, "recording", MAX_RECORDING_BYTES)  # before hashing it
    except DataFileError as error:
        return None, str(error)  # learning it again refuses it by name
    stored = (path.parent / learned.recording.path).resolve()
    if stored != recording.resolve():
        return None, f"{path}: learned from {stored}, the step's recording is {recording}"
    if file_sha256(recording) != learned.recording.sha256:
        return None, f"{path}: the recording {recording} changed since it was learned"
    step = task_file.task.step(arm, step_name)
    if learned.settings != dmp_settings(step):
        return None, f"{path}: learned with DMP settings {learned.settings}, the task now says {dmp_settings(step)}"
    if (learned.goal_frame, learned.rotate_with_frame) != (step.goal.frame, step.goal.rotate_with_frame):
        return None, (
            f"{path}: learned with goal frame {learned.goal_frame!r} (rotate_with_frame {learned.rotate_with_frame}), "
            f"the task now says {step.goal.frame!r} ({step.goal.rotate_with_frame})"
        )
    return learned, None


def staleness(task_file: TaskFile, arm: str, step_name: str) -> str | None:
    """Why a step's primitives must be learned again (None: they are up to date); see
    :func:`_load_if_current` for what makes them stale."""
    return _load_if_current(task_file, arm, step_name)[1]


def load_learned(task_file: TaskFile, relearn: bool = True) -> tuple[dict[tuple[str, str], LearnedStep], list[str]]:
    """Every step's primitives for ``run``: loaded when up to date, else (with ``relearn``) learned
    again and written. Returns ``{(arm, step): LearnedStep}`` and the reasons for re-learning."""
    learned: dict[tuple[str, str], LearnedStep] = {}
    stale: list[tuple[str, str]] = []
    reasons: list[str] = []
    for arm, name in select_steps(task_file):
        current, reason = _load_if_current(task_file, arm, name)
        if current is not None:
            learned[(arm, name)] = current
        elif not relearn:
            raise DmpctlError(f"{reason} (run dmpctl learn {task_file.path})")
        else:
            assert reason is not None  # _load_if_current says why it gives none
            stale.append((arm, name))
            reasons.append(reason)
    from dmpctl.task.outputs import check_replaceable_npz
    from dmpctl.task.primitives_file import FORMAT

    for arm, name in stale:  # re-learning replaces only primitives files, never another file at their place
        check_replaceable_npz(primitives_path(task_file, arm, name), FORMAT, "dmpctl primitives file")
    problems = []
    fresh = []
    for arm, name in stale:
        try:
            fresh.append(learn_step(task_file, arm, name))
        except DmpctlError as error:
            problems.append(str(error))
    if problems:
        raise DmpctlError("\n".join(problems))
    for item in fresh:
        save(item, primitives_path(task_file, item.arm, item.step))
        learned[(item.arm, item.step)] = item
    return {pair: learned[pair] for pair in select_steps(task_file)}, reasons
