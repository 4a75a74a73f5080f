"""Errors that are the user's to fix: the CLI prints them without a traceback."""


class DmpctlError(Exception):
    """A mistake in the user's input (a file, an option, a recording): shown as a one-line message."""
