"""The event-selection options of ``export``, ``report`` and ``evaluate``, declared once.

A command names the :class:`~cornermine.events.Selection` fields it offers and the
``Selection`` its config defaults to; the options' defaults are read from that record, so
``--help``, the CLI reference (docs/cli.md) and the dataclasses cannot drift apart. The command
receives one ``selection`` argument: a ``Selection`` (or ``None`` where selecting events is
optional and neither ``--top`` nor ``--threshold`` was given).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import types
import typing
from collections.abc import Callable
from typing import Any, Optional

import typer

from cornermine.api import SCORE_COLUMNS, Selection

# field -> (flags, placeholder, help). The help of --top may be reworded per command.
OPTIONS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "top": (("--top", "-k"), "K", "Select the K highest events."),
    "threshold": (("--threshold", "-t"), "THETA", "Select every event with eps > THETA, 0 < THETA < 1."),
    "min_gap": (("--min-gap",), "SECONDS", "Seconds that separate two events of one video (NMS)."),
    "per_video_max": (("--per-video-max",), "M", "At most M events per video."),
    "extent": (("--extent",), "EXTENT", "--top: an event spans the frames >= EXTENT x its peak."),
    "score": (("--score",), "COLUMN", f"Corpus column to select on: {' | '.join(SCORE_COLUMNS)} "
              "(auto: eps_ego, eps plus the ego vehicle's sudden stop, where the corpus has it, else "
              "eps_smooth, else eps)."),
}


def _typer_type(hint: Any) -> Any:
    """``int | None`` as ``Optional[int]``, the spelling every Typer version reads."""
    if isinstance(hint, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return Optional[args[0]]  # noqa: UP045 (the spelling this function exists to make)
    return hint


def selection_options(default: Selection | None, fields: tuple[str, ...], *,
                      optional: bool = False, top_help: str | None = None,
                      spacing: bool = False) -> Callable:
    """Decorator: replace a command's ``selection`` parameter by one option per field.

    ``default`` gives each option's default and the fields a command does not offer;
    ``None`` means the dataclass defaults. With ``optional``, no ``--top`` and no
    ``--threshold`` gives ``selection=None`` instead of an error. With ``spacing``, the
    command's ``spacing`` parameter also receives the other options (``--min-gap`` ...) as
    a top-k ``Selection`` with ``top=1``, for a k that the command finds itself.
    """
    hints = typing.get_type_hints(Selection)

    def default_of(name: str) -> Any:
        if default is not None:
            return getattr(default, name)
        return next(f.default for f in dataclasses.fields(Selection) if f.name == name)

    def decorate(fn: Callable) -> Callable:
        sig = inspect.signature(fn)
        params = list(sig.parameters.values())
        at = [p.name for p in params].index("selection")
        added = []
        for name in fields:
            flags, placeholder, text = OPTIONS[name]
            text = top_help if (name == "top" and top_help) else text
            added.append(inspect.Parameter(
                name, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=_typer_type(hints[name]),
                default=typer.Option(default_of(name), *flags, metavar=placeholder, help=text)))
        params[at:at + 1] = added
        if spacing:
            params = [p for p in params if p.name != "spacing"]

        @functools.wraps(fn)
        def command(*args, **kwargs):
            given = {name: kwargs.pop(name) for name in fields}
            if spacing:
                rest = {k: v for k, v in given.items() if k not in ("top", "threshold")}
                kwargs["spacing"] = (Selection(top=1, **rest) if default is None else
                                     dataclasses.replace(default, top=1, threshold=None, **rest))
            if optional and given.get("top") is None and given.get("threshold") is None:
                kwargs["selection"] = None
            elif default is None:
                kwargs["selection"] = Selection(**given)
            else:
                kwargs["selection"] = dataclasses.replace(default, **given)
            return fn(*args, **kwargs)

        command.__signature__ = sig.replace(parameters=params)
        return command

    return decorate
