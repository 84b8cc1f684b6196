"""The ``cornermine`` Typer app: global options, and one line per command.

Each command lives in its own file as a thin layer over ``cornermine.api``.
"""

from __future__ import annotations

from enum import Enum

import typer

from cornermine.cli import config as config_cmd
from cornermine.cli import eval_predictor as eval_predictor_cmd
from cornermine.cli import evaluate as evaluate_cmd
from cornermine.cli import export as export_cmd
from cornermine.cli import migrate as migrate_cmd
from cornermine.cli import models as models_cmd
from cornermine.cli import normalize as normalize_cmd
from cornermine.cli import report as report_cmd
from cornermine.cli import scan as scan_cmd
from cornermine.cli import segment as segment_cmd
from cornermine.cli import status as status_cmd
from cornermine.cli import train as train_cmd
from cornermine.cli.common import setup_logging
from cornermine.cli.options import Command, Group
from cornermine.version import __version__

app = typer.Typer(
    name="cornermine",
    help="Mine corner cases out of driving-video archives (Bolte et al., IV 2019).",
    no_args_is_help=True,
    cls=Group,
    pretty_exceptions_enable=False,
)


class LogFormat(str, Enum):
    text = "text"
    json = "json"


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cornermine {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks instead of one-line errors."),
    log_format: LogFormat = typer.Option(LogFormat.text, "--log-format",
                                         help="Log lines as text or json (for log shippers)."),
) -> None:
    setup_logging(verbose, quiet=False, fmt=log_format.value)


# One line per command; keep them in pipeline order.
app.command("scan", cls=Command)(scan_cmd.scan_cli)
app.command("status", cls=Command)(status_cmd.status_cli)
app.command("normalize", cls=Command)(normalize_cmd.normalize_cli)
app.command("migrate", cls=Command)(migrate_cmd.migrate_cli)
app.command("export", cls=Command)(export_cmd.export_cli)
app.command("report", cls=Command)(report_cmd.report_cli)
app.command("evaluate", cls=Command)(evaluate_cmd.evaluate_cli)
app.command("segment", cls=Command)(segment_cmd.segment_cli)
app.command("train", cls=Command)(train_cmd.train_cli)
app.command("eval-predictor", cls=Command)(eval_predictor_cmd.eval_predictor_cli)
app.add_typer(models_cmd.app, name="models")
app.add_typer(config_cmd.app, name="config")


def run() -> None:
    app()
