"""Shared CLI plumbing: one console, one way to refuse bad input.

Every command turns the project's refusals (ValueError subclasses such as DesignError, SpecError,
PrintabilityError, TaskError, BundleError) into one red line on stderr and exit code 2, so bad input
never ends in a traceback. Heavy libraries are imported inside the commands, never here.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator, NoReturn

import typer
from rich.console import Console

console = Console(stderr=False, highlight=False)
err_console = Console(stderr=True, highlight=False)


def fail(message: str, code: int = 2) -> NoReturn:
    from rich.markup import escape

    err_console.print(f"[bold red]error:[/] {escape(message)}")
    raise typer.Exit(code)


@contextlib.contextmanager
def refusals() -> Iterator[None]:
    """Print a ValueError / OSError as a one-line refusal with exit 2 instead of a traceback."""
    try:
        yield
    except typer.Exit:
        raise
    except (ValueError, OSError, KeyError) as exc:  # our error types all derive from ValueError
        if os.environ.get("DOGGER_TRACEBACK"):
            raise
        message = str(exc) or exc.__class__.__name__
        fail(message)


def quiet_mjx_import() -> None:
    """`from mujoco import mjx` prints 'Failed to import warp' on stdout; keep stdout clean."""
    if "mujoco.mjx" in sys.modules:
        return
    import io

    saved = sys.stdout
    sys.stdout = io.StringIO()
    try:
        from mujoco import mjx  # noqa: F401
    finally:
        sys.stdout = saved


def require_backend(backend: str) -> None:
    """Refuse a physics backend that cannot run here (one line: what is missing, how to get it)."""
    from codesign.env.backend import require

    require(backend)
