"""``cornermine config show``: the effective scan settings and where each came from."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from cornermine import settings
from cornermine.cli.common import handle_errors
from cornermine.cli.options import Command, Group

app = typer.Typer(help="Inspect the layered configuration (flags > env > file > defaults).",
                  no_args_is_help=True, cls=Group)


@app.command("show", cls=Command)
@handle_errors
def show_cli(
    config: Path | None = typer.Option(
        None, "--config", metavar="PATH", help="cornermine.toml to read; default: "
        "$CORNERMINE_CONFIG, else OUT/cornermine.toml if present", show_default=False),
    out: str | None = typer.Option(None, "--out", "-o", metavar="DIR", show_default=False,
                                      help="Output folder whose cornermine.toml applies."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead."),
) -> None:
    """Print every scan setting with its value and its source (default, file, env).

    Example: CORNERMINE_BATCH=32 cornermine config show --out /data/cm
    """
    st = settings.resolve({"out": out}, env=os.environ, config=config)
    if as_json:
        doc = {"config_file": str(st.config_file) if st.config_file else None,
               "settings": {k: {"value": settings.to_jsonable(v), "source": src}
                            for k, v, src in st.as_rows()}}
        typer.echo(json.dumps(doc, indent=2))
        return
    typer.echo(f"# config file: {st.config_file or 'none'}")
    width = max(len(k) for k in settings.KEYS)
    for k, v, src in st.as_rows():
        typer.echo(f"{k:<{width}}  {settings.format_value(v):<24}  {src}")
