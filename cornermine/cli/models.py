"""``cornermine models list|import|download``: which pretrained weights exist, where they
are, and how to bring them onto an air-gapped machine."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from cornermine.api import download_model, import_model, list_models, pretrained_names
from cornermine.cli.common import emit_summary, handle_errors
from cornermine.cli.options import Command, Group

app = typer.Typer(name="models", help="Pretrained segmentation weights: list, import, download.",
                  no_args_is_help=True, cls=Group)


def format_rows(rows: list[dict[str, str]]) -> str:
    """One block per model: name, its --segmenter names, location, sha256, licence."""
    lines = []
    for r in rows:
        where = f" ({r['where']})" if r["location"] not in ("missing", "corrupt") else ""
        if r["location"] == "missing":
            where = " (downloaded on first use, or 'cornermine models import FILE')"
        if r["location"] == "corrupt":
            where = f": {r['where']}"
        lines += [r["name"], f"  --segmenter: {r['segmenter']}", f"  location: {r['location']}{where}",
                  f"  sha256:   {r['sha256']}", f"  licence:  {r['licence']}", f"  url:      {r['url']}"]
    return "\n".join(lines)


@app.command("list", cls=Command)
@handle_errors
def list_cli(as_json: bool = typer.Option(False, "--json", help="One JSON object per line.")) -> None:
    """Show every known model, where its weights were found, its sha256 and licence.

    Example: CORNERMINE_MODELS=/opt/models cornermine models list
    """
    rows = list_models()
    if as_json:
        for r in rows:
            typer.echo(json.dumps(r))
    else:
        emit_summary("models", format_rows(rows), {"models": rows})


@app.command("import", cls=Command)
@handle_errors
def import_cli(
    file: Path = typer.Argument(..., help="A weights file copied from a machine with internet."),
    name: str | None = typer.Option(None, help="Model name; default: the one whose sha256 matches."),
) -> None:
    """Verify FILE's sha256 against the known models and copy it into the user cache.

    Example: cornermine models import ./espnetv2_s_2.0_city_1024x512.pth
    """
    imported, sha256, dest = import_model(file, name=name)
    emit_summary("model_imported", f"imported {imported} (sha256 {sha256[:12]}) -> {dest}",
                 {"name": imported, "path": str(dest)})


@app.command("download", cls=Command)
@handle_errors
def download_cli(
    name: str = typer.Argument("espnetv2", help=f"Model name or alias: {' | '.join(pretrained_names())} "
                              "or a name that 'cornermine models list' shows."),
) -> None:
    """Fetch a model's weights into the user cache (verified) unless a copy is already found.

    Copies are looked for in CORNERMINE_MODELS, the package and the cache; with
    CORNERMINE_OFFLINE=1 nothing is fetched.

    Example: cornermine models download espnetv2
    """
    ready, path = download_model(name)
    emit_summary("model_ready", f"{ready}: {path}", {"name": ready, "path": str(path)})
