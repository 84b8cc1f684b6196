"""What every command shares: error mapping, option parsing, output helpers."""

from __future__ import annotations

import errno
import functools
import json
import logging
import sys
from collections.abc import Callable
from enum import Enum
from typing import Any

import typer

try:  # recent Typer vendors its own click
    from typer._click.globals import get_current_context
except ImportError:  # pragma: no cover - Typer on the external click
    from click import get_current_context

from cornermine.api import NORMALIZE_MODES
from cornermine.errors import CornermineError, UsageError, disk_full_error, is_disk_full

# One choice type for every command's --normalize, generated from the library's modes.
NormalizeMode = Enum("NormalizeMode", {m.replace("-", "_"): m for m in NORMALIZE_MODES}, type=str)

log = logging.getLogger("cornermine")


def _root_param(name: str) -> Any:
    ctx = get_current_context(silent=True)
    return ctx.find_root().params.get(name) if ctx else None


def _debug_enabled() -> bool:
    return bool(_root_param("debug"))


def json_logs() -> bool:
    """True under ``cornermine --log-format json``: stdout and stderr carry only JSON lines."""
    fmt = _root_param("log_format")
    return getattr(fmt, "value", fmt) == "json"


def _error_line(exc: CornermineError) -> str:
    """One line for ``exc``; an exit-0 stop (e.g. an empty corpus) is not called an error."""
    if json_logs():
        from cornermine.cli.logfmt import json_record

        level, event = ("info", "stopped") if exc.exit_code == 0 else ("error", "error")
        return json_record(level, str(exc), event=event, error=type(exc).__name__,
                           exit_code=exc.exit_code)
    kind = "" if exc.exit_code == 0 else "error: "
    return f"cornermine: {kind}{exc}"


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
            typer.echo(_error_line(exc), err=True)
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:  # a last guard: what the library did not name, in one line
            if _debug_enabled():
                raise
            wrapped = os_error(exc)
            typer.echo(_error_line(wrapped), err=True)
            raise typer.Exit(wrapped.exit_code) from None
        except KeyboardInterrupt:
            message = "interrupted; committed results are kept"
            if json_logs():
                from cornermine.cli.logfmt import json_record

                message = json_record("error", message, event="interrupted", exit_code=130)
            else:
                message = f"cornermine: {message}"
            typer.echo(message, err=True)
            raise typer.Exit(130) from None

    return wrapper


def os_error(exc: OSError) -> CornermineError:
    """An OSError no command turned into a message, as one: the file it names, what went
    wrong, and the exit code of its kind (6 disk full, 2 a path that cannot be written or
    read, else 1)."""
    where = f"{exc.filename}: " if exc.filename else ""
    text = f"{where}{exc.strerror or exc}"
    if is_disk_full(exc):
        return disk_full_error(exc.filename or "the output")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOENT, errno.ENOTDIR):
        return UsageError(text)
    return CornermineError(text)


def setup_logging(verbose: bool, quiet: bool, fmt: str = "text") -> None:
    """Send library logs to stderr; ``fmt`` is ``text`` or ``json``.

    Without a terminal on stderr (cron, CI, a log shipper) INFO lines are shown, e.g. one
    per finished video or event; on a terminal the progress bars say the same, so only
    warnings are. ``quiet`` leaves errors only; ``verbose`` adds debug lines.
    """
    from cornermine.cli.logfmt import make_handler

    root = logging.getLogger("cornermine")
    root.handlers[:] = [make_handler(fmt)]
    level = logging.INFO if not stderr_is_terminal() else logging.WARNING
    root.setLevel(logging.DEBUG if verbose else logging.ERROR if quiet else level)
    root.propagate = False


def stderr_is_terminal() -> bool:
    return sys.stderr.isatty()


def set_quiet(quiet: bool) -> None:
    """A command's ``--quiet``: from now on only errors are logged."""
    if quiet and not _root_param("verbose"):
        logging.getLogger("cornermine").setLevel(logging.ERROR)


def show_progress(quiet: bool) -> bool:
    """Progress bars only on a terminal, never with ``--quiet`` or JSON logs."""
    return not quiet and stderr_is_terminal() and not json_logs()


def emit_summary(event: str, text: str, data: dict, *, quiet: bool = False,
                 as_json: bool = False) -> None:
    """A command's end-of-run report on stdout.

    ``--json``: ``data`` as one JSON object. ``--log-format json``: one JSON log line
    (``event``, the first line of ``text`` as message, and ``data``). ``--quiet``: nothing.
    Otherwise ``text``.
    """
    if as_json:
        typer.echo(json.dumps(data, default=str))
    elif json_logs():
        if not quiet:
            from cornermine.cli.logfmt import json_record

            typer.echo(json_record("info", text.splitlines()[-1] if text else event,
                                   event=event, **data))
    elif not quiet:
        typer.echo(text)
