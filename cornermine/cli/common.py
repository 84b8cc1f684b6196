"""What every command shares: error mapping, option parsing, output helpers."""

from __future__ import annotations

import functools
import logging
from enum import Enum
from typing import Callable

import typer

try:  # recent Typer vendors its own click
    from typer._click.globals import get_current_context
except ImportError:  # pragma: no cover - Typer on the external click
    from click import get_current_context

from ..errors import CornermineError
from ..normalize import NORMALIZE_MODES

# One choice type for every command's --normalize, generated from the library's modes.
NormalizeMode = Enum("NormalizeMode", {m.replace("-", "_"): m for m in NORMALIZE_MODES}, type=str)

log = logging.getLogger("cornermine")


def _debug_enabled() -> bool:
    ctx = get_current_context(silent=True)
    return bool(ctx and ctx.find_root().params.get("debug"))


def handle_errors(fn: Callable) -> Callable:
    """Turn a CornermineError into one stderr line and its exit code.

    With ``cornermine --debug`` the traceback is shown instead.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except CornermineError as exc:
            if _debug_enabled():
                raise
            kind = "" if exc.exit_code == 0 else "error: "
            typer.echo(f"cornermine: {kind}{exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("cornermine: interrupted; committed results are kept", err=True)
            raise typer.Exit(130) from None

    return wrapper


def setup_logging(verbose: bool, quiet: bool, fmt: str = "text") -> None:
    """Send library logs to stderr; ``fmt`` is ``text`` or ``json``."""
    from .logfmt import make_handler

    root = logging.getLogger("cornermine")
    root.handlers[:] = [make_handler(fmt)]
    root.setLevel(logging.DEBUG if verbose else logging.ERROR if quiet else logging.WARNING)
    root.propagate = False
