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
