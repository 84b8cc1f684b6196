"""``cornermine status``: what an output folder holds and what its last run did."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from cornermine.api import groups_phrase
from cornermine.cli.common import emit_summary, handle_errors, json_logs
from cornermine.cli.logfmt import json_record
from cornermine.cli.options import out_argument


def format_status(st: dict) -> str:
    """The human-readable report of :func:`cornermine.status.status`."""
    pending = "unknown (no run recorded)" if st["pending"] is None else str(st["pending"])
    lines = [f"{st['out']}: {st['scanned']} video(s) scanned, {pending} pending, "
             f"{st['failed']} failed; corpus {st['frames']} frames ({st['scored_frames']} scored)"]
    run = st["last_run"]
    if run:
        line = f"last run {run['run_id']}: {run['status']}, started {run['started']}"
        if run.get("finished"):
            line += (f", {run['seconds']:.1f} s, {run['frames_scanned']} frames at "
                     f"{run['fps']:.1f} frames/s ({run['videos_scanned']} scanned, "
                     f"{run['videos_skipped']} unchanged, {run['videos_failed']} failed)")
        lines.append(line)
    busy = st.get("last_busy_run")
    if busy and run and busy["finished"] != run.get("finished"):
        lines.append(f"last run that scanned frames: finished {busy['finished']}, "
                     f"{busy['frames_scanned']} frames in {busy['seconds']:.1f} s "
                     f"({busy['fps']:.1f} frames/s)")
    if st["running"]:
        h = st["running"]
        lines.append(f"running now: pid {h.get('pid')} on {h.get('host')} ({h.get('command')})")
    norm = st.get("normalization")
    if norm:
        groups = f" ({groups_phrase(norm['n_groups'])})" if norm.get("n_groups") else ""
        smooth = f", eps_smooth over {norm['smooth']:g} s" if norm.get("smooth") else ""
        lines.append(f"corpus normalised {norm['name']}{groups}, eps from {norm['eps_source']}{smooth}")
    if st["roots"]:
        lines.append("roots: " + " ".join(st["roots"]))
    for f in st["failed_videos"]:
        lines.append(f"FAILED {f['path']} ({f['stage']}): {f['reason']}")
    for p in st["pending_videos"]:
        lines.append(f"pending {p}")
    return "\n".join(lines)


@handle_errors
def status_cli(
    out: Path = out_argument(),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead."),
) -> None:
    """Videos scanned, pending and failed in OUT, and the last run's time and fps.

    Pending videos are those below the last run's roots that the next run would scan.
    Reads only; needs no lock. Example: cornermine status /data/cm --json
    """
    from cornermine.api import status  # here: --help reads no OUT code

    st = status(out)
    for w in st["warnings"]:
        typer.echo(json_record("warning", w, event="status_warning") if json_logs()
                   else f"cornermine: warning: {w}", err=True)
    if as_json:
        typer.echo(json.dumps(st, indent=2, default=str))
    else:
        emit_summary("status", format_status(st), st)
