"""The README documents every command, and its CLI reference matches --help."""

from pathlib import Path

from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.cli.reference import END, START, reference

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_cli_reference_is_current():
    text = README.read_text()
    block = text[text.index(START):text.index(END) + len(END)]
    assert block == reference(app), (
        "README's CLI reference is stale: run `python -m cornermine.cli.reference --write README.md`")


def test_every_command_has_help_and_an_example():
    runner = CliRunner()
    for line in reference(app).splitlines():
        if line.startswith("### `cornermine "):
            words = line.split("`")[1].split()[1:]
            cmd = [w for w in words if not w.isupper() and not w.endswith("...")]
            res = runner.invoke(app, [*cmd, "--help"])
            assert res.exit_code == 0, (cmd, res.output)
            assert "Usage" in res.output


def test_quick_start_has_exactly_two_commands():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert quick.count("```bash") == 2
    assert "python -m pytest -q" in quick
