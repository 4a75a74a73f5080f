"""Errors that are the user's to fix: the CLI prints them as one line, without a traceback.

One base class, :class:`DmpctlError`, so a caller can catch all of them; a subclass per kind so a
caller can catch one kind (a script that sweeps placements keeps going on a :class:`ReachError`
but not on a :class:`TaskFileError`).
"""


class DmpctlError(Exception):
    """A mistake in the user's input (a file, an option, a recording): shown as a one-line message."""


class TaskFileError(DmpctlError):
    """A task file (or the scene it names) is malformed: ``file:line: key.path: message``."""


class DataFileError(DmpctlError):
    """A recording, primitives or run file is missing, not a regular file, too large or malformed."""


class UsageError(DmpctlError):
    """A command-line option is wrong or two options contradict each other."""


class OutputError(DmpctlError):
    """An output path that dmpctl refuses to write: it would delete or overwrite what it did not write."""


class PlacementRefused(DmpctlError):
    """Where the objects are to be placed, the task cannot run: outside the workspace, objects
    overlapping, or a step's goal out of an arm's reach. Refused before anything moves."""


class SafetyStop(DmpctlError):
    """A safety limit stopped an arm (a joint or TCP speed, a torque, a tracking error): the arm
    holds where it is."""


class SimulationDiverged(DmpctlError):
    """The physics state holds NaN or inf: nothing can be held any more, and nothing is reset."""
