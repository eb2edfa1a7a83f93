"""Shared CLI helpers: one-line domain errors with exit code 2."""

from __future__ import annotations

import functools
import sys

import typer

#: Exit code for bad input (malformed files, unknown plugins, invalid values).
EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """Raised by command code for a user-facing one-line error."""


def fail(message: str, code: int = EXIT_BAD_INPUT) -> "typer.Exit":
    """Print ``error: message`` on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def domain_errors(fn):
    """Turn the project's domain exceptions into a one-line message and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from physmodpo_core.params import SpecError
        from physmodpo_core.types import MotionError

        try:
            return fn(*args, **kwargs)
        except (CLIError, SpecError, MotionError, FileNotFoundError, ValueError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise fail(msg) from None
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            sys.exit(130)

    return wrapper
