"""The ``dmpctl`` command line: a thin layer over the Python API.

Heavy libraries (mujoco, pinocchio, rerun, matplotlib) are imported inside the commands so that
``dmpctl --help`` stays fast.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

import typer

from dmpctl.errors import DmpctlError

app = typer.Typer(
    help="Teach a two-armed robot a multi-step task from short demonstrations (DMP sequences).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

F = TypeVar("F", bound=Callable)


def user_errors(func: F) -> F:
    """Turn the user's mistakes into a one-line message and exit code 2 (no traceback)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except DmpctlError as error:
            typer.echo(f"error: {error}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: files already written are complete; nothing was half-written.", err=True)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main() -> None:
    """dmpctl: record, learn and run sequences of dynamical movement primitives on a simulated Darias."""


@app.command()
def version() -> None:
    """Print the version of dmpctl."""
    from dmpctl import __version__

    typer.echo(__version__)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
