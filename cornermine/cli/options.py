"""How every command declares its options: defaults read from the config dataclasses,
readable placeholders, deprecated spellings, and click-style usage lines.

Naming rule for outputs: ``OUT`` (``scan --out``) is always a scan's output folder;
any other folder a command writes is ``--dest DIR``; a single file is named for what
it holds (``train --model PATH``). Old spellings stay as hidden, deprecated aliases for
one release and log a warning when used.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
from collections.abc import Callable
from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

try:  # recent Typer vendors its own click
    from typer._click.core import ParameterSource
    from typer._click.exceptions import UsageError as ClickUsageError
except ImportError:  # pragma: no cover - Typer on the external click
    from click.core import ParameterSource
    from click.exceptions import UsageError as ClickUsageError

log = logging.getLogger("cornermine")

# Placeholders by value type, for options that do not name their own.
_PLACEHOLDERS = {"int": "N", "float": "X", "path": "PATH", "str": "TEXT"}


def field_default(cls: type, name: str) -> Any:
    """The default of dataclass field ``name`` of ``cls`` (its factory called if it has one)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise KeyError(f"{cls.__name__}.{name} has no default")
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def arg_default(fn: Callable, name: str) -> Any:
    """The default of keyword ``name`` in the signature of ``fn``."""
    return inspect.signature(fn).parameters[name].default


def given(ctx: typer.Context, name: str) -> bool:
    """True when parameter ``name`` was typed on the command line (not its default)."""
    return ctx.get_parameter_source(name) not in (None, ParameterSource.DEFAULT,
                                                  ParameterSource.DEFAULT_MAP)


def out_argument() -> Any:
    """OUT, the output folder of a scan, as the first argument of a command that reads it."""
    return typer.Argument(..., help="Output folder of a scan (holds corpus.parquet).")


def dest_option(holds: str) -> Any:
    """``--dest DIR`` (required): the folder a command writes, saying what it ``holds``."""
    return typer.Option(..., "--dest", "-d", metavar="DIR", help=f"Folder for {holds}.")


def quiet_option(what: str = "no progress bars, no summary") -> Any:
    """``--quiet``/``-q``: print nothing but errors."""
    return typer.Option(False, "--quiet", "-q", help=f"Print nothing but errors ({what}).")


def json_option() -> Any:
    """``--json``: the summary as one JSON object on stdout."""
    return typer.Option(False, "--json", help="Print the summary as one JSON object.")


def deprecated_alias(*names: str, instead: str) -> Any:
    """A hidden option for an old spelling; :func:`prefer` folds it into the new one."""
    return typer.Option(None, *names, hidden=True, help=f"Deprecated: use {instead}.")


def prefer(new: Any, old: Any, old_name: str, new_name: str) -> Any:
    """``new`` unless only the deprecated ``old`` spelling was given (then warn and use it)."""
    if old is None:
        return new
    log.warning("%s is deprecated and will be removed in the next release; use %s",
                old_name, new_name)
    return old if new is None or new == old else new


def _placeholder(param) -> str | None:
    if getattr(param, "is_flag", False) or getattr(param, "count", False):
        return ""
    kind = param.display_type(None).strip("<>")  # Typer's "<int>", "<path>", "<a|b>"
    return kind if "|" in kind else _PLACEHOLDERS.get(kind.lower(), "VALUE")


def _tidy(params) -> None:
    """Give every parameter a readable placeholder (see :class:`Command`)."""
    for p in params:
        if p.param_type_name == "argument":
            if p.metavar is None:
                p.metavar = p.name.upper() + ("..." if p.nargs != 1 else "")
            # The name already is the placeholder: no "<path>" or "<list[Path]>" beside it.
            p.display_type_rich = lambda ctx: None
        elif p.metavar is None:
            p.metavar = _placeholder(p)


class _Placeholders:
    """Mixin: readable placeholders on a command's or group's own parameters."""

    def get_params(self, ctx):
        params = super().get_params(ctx)  # includes --help and the completion options
        _tidy(params)
        return params


class Command(_Placeholders, TyperCommand):
    """Typer's command with usage lines such as ``cornermine scan [OPTIONS] [ROOTS]...``
    and a placeholder (``N``, ``X``, ``PATH``, ``WxH``) on every option instead of
    ``<int>``, ``<bool>`` or ``{out}``."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for p in self.get_params(ctx):
            if p.param_type_name == "argument":
                name = p.name.upper()
                name = name if p.required else f"[{name}]"
                pieces.append(name + ("..." if p.nargs != 1 else ""))
        return pieces


class Group(_Placeholders, TyperGroup):
    """The same placeholders for a group's own options (``cornermine --log-format``).

    Under ``--log-format json`` a bad flag or command is reported as one JSON line too.
    """

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ClickUsageError as exc:
            fmt = ctx.params.get("log_format")
            if getattr(fmt, "value", fmt) != "json":
                raise
            from cornermine.cli.logfmt import json_record

            typer.echo(json_record("error", exc.format_message(), event="usage_error",
                                   exit_code=exc.exit_code), err=True)
            raise typer.Exit(exc.exit_code) from None
