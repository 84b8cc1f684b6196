"""The docs document every command: docs/cli.md matches --help, every command has an example,
the README stays a landing page, and the docs' links to files hold."""

import re
from pathlib import Path

from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.cli.reference import END, START, reference

# "Example: [VAR=value ...] cornermine <command> ..." in a command's help.
EXAMPLE = re.compile(r"Example: (?:[A-Z_]+=\S+ )*cornermine (?P<words>.*)$")
REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
CLI_DOCS = REPO / "docs" / "cli.md"
README_MAX_LINES = 400


def test_cli_reference_is_current():
    text = CLI_DOCS.read_text()
    assert START in text and END in text, f"docs/cli.md has no {START} ... {END} block"
    block = text[text.index(START):text.index(END) + len(END)]
    assert block == reference(app), (
        "docs/cli.md is stale: run `python -m cornermine.cli.reference --write docs/cli.md`")


def test_readme_has_no_cli_reference():
    text = README.read_text()
    assert START not in text and END not in text, "the CLI reference lives in docs/cli.md"


def _commands() -> list[list[str]]:
    """Every command of the reference, as the words to type (``["models", "list"]``)."""
    found = []
    for line in reference(app).splitlines():
        if line.startswith("### `cornermine "):
            words = line.split("`")[1].split()[1:]
            found.append([w for w in words if not w.isupper() and not w.endswith("...")
                          and not w.startswith("[")])
    return found


def test_every_command_has_help_and_an_example():
    runner = CliRunner()
    commands = _commands()
    assert len(commands) >= 10, commands
    for cmd in commands:
        res = runner.invoke(app, [*cmd, "--help"], env={"COLUMNS": "400", "TERM": "dumb"})
        assert res.exit_code == 0, (cmd, res.output)
        assert "Usage" in res.output
        if cmd in (["models"], ["config"]):
            continue  # groups: their subcommands carry the examples
        examples = [EXAMPLE.search(ln) for ln in res.output.splitlines()]
        examples = [m["words"].split() for m in examples if m]
        assert examples, f"`cornermine {' '.join(cmd)} --help` gives no 'Example: cornermine ...' line"
        assert all(e[: len(cmd)] == cmd for e in examples), (cmd, examples)


def test_quick_start_has_exactly_two_commands():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert quick.count("```bash") == 2
    assert "python -m pytest -q" in quick


def test_readme_is_a_landing_page():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines (at most {README_MAX_LINES}): move the detail into docs/")


# [text](target) and ![alt](target); a target may carry a "title" after a space.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
CODE = re.compile(r"(`+).+?\1", re.S)


def _links(text: str) -> list[str]:
    """Link targets outside code blocks and code spans."""
    text = CODE.sub("", FENCE.sub("", text))
    return LINK.findall(text)


def _doc_pages() -> list[Path]:
    return [README, *sorted((REPO / "docs").glob("*.md"))]


def test_relative_links_point_to_files_that_exist():
    broken = []
    for page in _doc_pages():
        for target in _links(page.read_text()):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
                continue  # a URL (https:, mailto:) or an anchor within the page
            path = target.split("#", 1)[0].split("?", 1)[0]
            if not (page.parent / path).exists():
                broken.append(f"{page.relative_to(REPO)}: {target}")
    assert not broken, "links to files that do not exist:\n" + "\n".join(broken)


def test_link_check_sees_links():
    """The link test is not vacuous: it finds the README's links into docs/ and its picture."""
    targets = _links(README.read_text())
    assert "docs/report.png" in targets
    assert any(t.startswith("docs/cli.md") for t in targets)
    assert _links("`[not](a-link.md)` [yes](b.md)\n```\n[no](c.md)\n```\n") == ["b.md"]


# --- defaults the docs state ---------------------------------------------------------------

def _prose_pages() -> list[Path]:
    """The manual and the README; not docs/cli.md (generated from --help, checked above) nor
    docs/benchmarks.md (figures of earlier defaults, each with its date)."""
    return [README, *(p for p in sorted((REPO / "docs").glob("*.md"))
                      if p.name not in ("cli.md", "benchmarks.md"))]


def test_defaults_in_the_docs_prose_are_the_codes():
    """Every "`--flag ...` (default X)" of the manual and the README names a default that the
    code has for that flag (some command's, or what a new corpus gets)."""
    from tests.test_cli_defaults import flag_defaults, stated_defaults, wrong_defaults

    known = flag_defaults()
    bad, seen = [], 0
    for page in _prose_pages():
        text = page.read_text()
        seen += sum(1 for flag, _, _ in stated_defaults(text) if flag in known)
        bad += wrong_defaults(text, str(page.relative_to(REPO)), known)
    assert not bad, "\n".join(bad)
    assert seen >= 12, seen  # --size, --blur, --patch, --clip, --smooth, --min-gap, ...


# The README's table of defaults: "| what `--flag`, `--flag` | value, value (...) | ... |".
README_DEFAULTS = "| setting | default | note |"
TOKEN = re.compile(r"`([^`]+)`|(\d+x\d+)|(\d+(?:\.\d+)?)|([a-z]+(?:, [a-z]+)+)")
# Where a row states a default as words, the value those words mean.
WORDS = {"one scale": "1", "every frame": "1"}


def _readme_defaults_rows() -> list[tuple[list[str], list[str], str]]:
    text = README.read_text()
    assert README_DEFAULTS in text, "the README's table of defaults moved; update this test"
    table = text.split(README_DEFAULTS, 1)[1].split("\n\n", 1)[0]
    rows = []
    for line in table.strip().splitlines()[1:]:
        what, default = [c.strip() for c in line.strip("|").split("|")[:2]]
        flags = re.findall(r"`(--[a-z-]+)`", what)
        values = []
        for m in TOKEN.finditer(default):
            backticked, size, number, words = m.groups()
            values.append(backticked or size or number or words.replace(", ", ","))
        for words, value in WORDS.items():
            if words in default:
                values.append(value)
        rows.append((flags, values, what))
    return rows


def test_the_readme_table_of_defaults_is_the_codes():
    """Each row's values, in order, are its flags' defaults (``--before``/``--after`` 2 s / 2 s,
    ``report --top`` 12): the command the row names first, else any command's, else what a new
    corpus gets."""
    import typer

    from tests.test_cli_defaults import _walk, canonical, flag_defaults

    commands = {path[0]: cmd for path, cmd in _walk(typer.main.get_command(app)) if len(path) == 1}
    known = flag_defaults()
    checked = 0
    for flags, values, what in _readme_defaults_rows():
        command = next((c for c in commands if what.startswith(c + " ")), None)
        assert len(values) >= len(flags), f"README defaults row {what!r} states {values}"
        for flag, value in zip(flags, values):  # the i-th value is the i-th flag's
            own = {canonical(p.default) for p in commands[command].params
                   if flag in getattr(p, "opts", ())} if command else set()
            allowed = own or known.get(flag, set())
            assert allowed, f"README defaults row {what!r}: no command has {flag}"
            assert canonical(value) in allowed, \
                f"README defaults row {what!r}: states {value!r}, the code's {flag} default is {sorted(allowed)}"
            checked += 1
    assert checked >= 20, checked
