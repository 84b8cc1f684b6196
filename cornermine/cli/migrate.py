"""``cornermine migrate``: bring an OUT folder of an older cornermine up to date."""

from __future__ import annotations

from pathlib import Path

import typer

from cornermine.cli.common import handle_errors


@handle_errors
def migrate_cli(
    out: Path = typer.Argument(..., help="Output folder of an earlier scan."),
    wait: bool = typer.Option(False, "--wait", help="If a scan holds OUT, wait for it instead of "
                                                    "exiting with code 4."),
) -> None:
    """Rename the tables of an OUT written by cornermine 0.1 by video content.

    Runs no model and keeps every row; safe to repeat.

    Example: cornermine migrate /data/cm
    """
    from cornermine.api import migrate  # pyarrow: only once a migration runs

    s = migrate(out, wait=float("inf") if wait else 0.0)
    typer.echo(f"migrated {out}: {s.renamed} table(s) renamed by content, {s.unchanged} already "
               f"current, {len(s.merged)} duplicate(s) of one video merged, {s.restarted} "
               "unfinished video(s) will be scanned again")
    for path in s.merged:
        typer.echo(f"merged: {path} was stored twice (one file reached through two roots)")
