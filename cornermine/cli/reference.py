"""Generate the CLI reference (``docs/cli.md``) from the Typer app itself.

``python -m cornermine.cli.reference`` prints it; ``--write docs/cli.md`` replaces
the block between the markers. ``tests/test_cli_docs.py`` fails when docs/cli.md
is out of date, so the reference cannot drift from ``--help``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

START = "<!-- cli-reference:start -->"
END = "<!-- cli-reference:end -->"


def _commands(group, prefix: str = "") -> list[tuple[str, object]]:
    """(full name, click command) of every leaf command, depth first."""
    out = []
    for name in group.list_commands(None):
        cmd = group.get_command(None, name)
        full = f"{prefix}{name}"
        if hasattr(cmd, "list_commands"):  # a sub-app such as ``models``
            out.extend(_commands(cmd, full + " "))
        else:
            out.append((full, cmd))
    return out


def shown_default(p) -> str | None:
    """The default that ``--help`` shows for option ``p`` (as ``[default: X]``), or None."""
    if p.show_default is False or p.default is None or p.required:
        return None
    if isinstance(p.show_default, str):
        return p.show_default
    if p.is_flag:
        if not p.secondary_opts:
            return None
        return (p.opts if p.default else p.secondary_opts)[0].lstrip("-")
    value = getattr(p.default, "value", p.default)  # an Enum's value
    if isinstance(value, (list, tuple)):
        return None if not value else ",".join(map(str, value))
    return str(value)


def _option_row(p) -> str:
    names = ", ".join(f"`{o}`" for o in p.opts)
    if getattr(p, "secondary_opts", None):
        names += " / " + ", ".join(f"`{o}`" for o in p.secondary_opts)
    if p.metavar:
        names += f" {p.metavar}"
    text = (getattr(p, "help", None) or "").replace("\n", " ")
    default = shown_default(p)
    if default is not None:
        text += f" [default: {default}]"
    def cell(t: str) -> str:
        return t.replace("|", "\\|")

    return f"| {cell(names)} | {cell(text)} |"


def settings_table(scan) -> list[str]:
    """The settings of ``cornermine scan`` (one row per key of :data:`cornermine.settings.KEYS`,
    which are made from the fields of ``ScanConfig`` and ``ScanOptions``): key, variable, flag,
    default and what it sets, with the flag's help."""
    from cornermine.config import NON_SCORING_FIELDS, ScanConfig, ScanOptions
    from cornermine.settings import KEYS, env_name, flag_name, format_value

    params = {o: p for p in scan.params for o in getattr(p, "opts", ())}
    params.update({p.name: p for p in scan.params if p.param_type_name == "argument"})
    sets = {ScanConfig: "`ScanConfig`", ScanOptions: "`ScanOptions`", None: "the command"}
    lines = ["### Settings of `cornermine scan`", "",
             "Each is a key of `cornermine.toml`'s `[scan]` table, a variable and a flag (flags > "
             "variables > file > defaults). The keys are the fields of `ScanConfig` (what a scan "
             "computes; a change is another configuration) and of `ScanOptions` (how the run goes), "
             "so this table is made from those dataclasses.", "",
             "`ScanConfig` fields marked * change no score and are left out of the config hash "
             "(keyframes of `seg_every` > 1 count from the video's start, so `batch` never counts; "
             "tables scanned when they restarted at each chunk keep `batch` in their hash; "
             "`detect_size` and `detect_every` count only with a `detector`).", "",
             "| key | variable | flag | default | sets | meaning |", "|---|---|---|---|---|---|"]
    for name, key in KEYS.items():
        p = params.get(flag_name(name)) or params.get(name)
        flag = (f"`{flag_name(name)}`" if p is not None and p.param_type_name == "option"
                else name.upper() if p is not None else "–")
        text = (getattr(p, "help", None) or "").replace("\n", " ").replace("|", "\\|")
        unhashed = " *" if key.feeds is ScanConfig and name in NON_SCORING_FIELDS else ""
        # the default as the flag takes it (``native``, ``keep``: words for None)
        typed = p.default if p is not None and isinstance(p.default, str) else None
        default = typed if typed is not None else format_value(key.default)
        lines.append(f"| `{name}` | `{env_name(name)}` | {flag} | {default} | "
                     f"{sets[key.feeds]}{unhashed} | {text} |")
    return lines + [""]


def reference(app: typer.Typer) -> str:
    """The Markdown reference of every command: usage line, summary, options."""
    root = typer.main.get_command(app)
    lines = [START, ""]
    for name, cmd in sorted(_commands(root)):
        args = " ".join(p.name.upper() + ("..." if p.nargs == -1 else "")
                        for p in cmd.params if p.param_type_name == "argument")
        summary = (cmd.help or "").strip().split("\n\n")[0].replace("\n", " ")
        lines += [f"### `cornermine {name}{' ' + args if args else ''}`", "", summary, ""]
        opts = [p for p in cmd.params
                if p.param_type_name == "option" and p.name != "help" and not p.hidden]
        if opts:
            lines += ["| option | meaning |", "|---|---|"] + [_option_row(p) for p in opts] + [""]
    lines += settings_table(root.get_command(None, "scan"))
    lines.append(END)
    return "\n".join(lines)


def replace_block(text: str, block: str, name: str = "the file") -> str:
    if START not in text or END not in text:
        raise SystemExit(f"{name} has no {START} ... {END} block")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return head + block + tail


def main(argv: list[str]) -> None:
    from cornermine.cli.main import app

    block = reference(app)
    if argv and argv[0] == "--write":
        if len(argv) != 2:
            raise SystemExit("usage: python -m cornermine.cli.reference [--write docs/cli.md]")
        path = Path(argv[1])
        path.write_text(replace_block(path.read_text(), block, str(path)))
    else:
        print(block)


if __name__ == "__main__":
    main(sys.argv[1:])
