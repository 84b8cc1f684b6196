"""--help shows every default, and each one is the config dataclass' default.

The expected values are read from the dataclasses (ScanConfig and ScanOptions via
config_file.KEYS, Selection, ExportConfig, ReportConfig, EvalConfig, TrainConfig) and from
segment_media's signature, and compared with what ``--help`` actually prints. A scan
option is declared once: every field of ScanConfig and ScanOptions is a settings key and a
``scan`` flag (and with it a row of docs/cli.md, which tests/test_cli_docs.py keeps current),
and every ``scan`` flag is a key.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest
from typer.testing import CliRunner

from cornermine import settings as config_file
from cornermine.cli.main import app
from cornermine.config import EXECUTOR_NAMES, ScanConfig, ScanOptions
from cornermine.corpus.events import Selection
from cornermine.evaluation.config import EvalConfig
from cornermine.export.config import ExportConfig
from cornermine.relevance.preview import segment_media
from cornermine.report.config import ReportConfig
from cornermine.training.config import TrainConfig

ROW = re.compile(r"^\W*(?P<opt>--[a-z][\w-]*)(?P<rest>.*)$")
DEFAULT = re.compile(r"\[default: (?P<value>[^\]]*)\]")


def help_defaults(*command: str) -> dict[str, str]:
    """``--option`` -> the text of its ``[default: ...]`` in the rendered help."""
    res = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "400", "TERM": "dumb"})
    assert res.exit_code == 0, res.output
    found = {}
    for line in res.output.splitlines():
        row = ROW.match(line.replace("│", " ").strip())
        if row:
            shown = DEFAULT.search(row["rest"])
            found[row["opt"]] = shown["value"] if shown else None
    assert found, res.output
    return found


def _fmt(value) -> str | None:
    if value is None:
        return None
    return config_file.format_value(value) if isinstance(value, tuple) else str(value)


def _flag(name: str, value: bool) -> str:
    return name if value else f"no-{name}"


def _fields(cls, rename: dict[str, str] | None = None) -> dict[str, object]:
    """``--option`` -> default, for every field of a dataclass that has one."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is dataclasses.MISSING:
            continue
        name = (rename or {}).get(f.name, f.name)
        out["--" + name.replace("_", "-")] = f.default
    return out


def _values(record) -> dict[str, object]:
    """``--option`` -> value, for every field of a dataclass instance (a config's default record)."""
    return {"--" + f.name.replace("_", "-"): getattr(record, f.name) for f in dataclasses.fields(record)}


def _expect(defaults: dict[str, object], flags_with_negation=()) -> dict[str, str | None]:
    out = {}
    for opt, value in defaults.items():
        if isinstance(value, bool):
            out[opt] = _flag(opt[2:], value) if opt in flags_with_negation else None
        else:
            out[opt] = _fmt(value)
    return out


def _check(command: tuple[str, ...], expected: dict[str, str | None]) -> None:
    shown = help_defaults(*command)
    compared = 0
    for opt, want in expected.items():
        if opt not in shown:
            continue  # a field that is not a flag of this command
        assert shown[opt] == want, f"cornermine {' '.join(command)} {opt}: help shows " \
                                   f"{shown[opt]!r}, the dataclass default is {want!r}"
        compared += 1
    assert compared >= 3, (command, shown)


NONE_WORDS = {"fps": "native", "smooth": "keep"}


def test_scan_help_defaults_are_the_settings_defaults():
    expected = {}
    for key, spec in config_file.KEYS.items():
        opt = config_file.flag_name(key)
        if isinstance(spec.default, bool):
            expected[opt] = _flag(key.replace("_", "-"), spec.default)
        elif key in NONE_WORDS:
            expected[opt] = NONE_WORDS[key]  # None, typed as a word the parser reads back as None
            assert spec.default is None and spec.parse(NONE_WORDS[key]) is None
        else:
            expected[opt] = _fmt(spec.default)
    assert config_file.KEYS["size"].default == ScanConfig().size  # the chain is ScanConfig's
    shown = help_defaults("scan")
    assert {o for o in shown if o in expected} == {config_file.flag_name(k) for k in config_file.KEYS
                                                   if k != "roots"}
    _check(("scan",), expected)


# scan's options that are not settings: they say how the command itself behaves.
SCAN_CLI_ONLY = {"--config", "--preset", "--quiet", "--json", "--help"}


def test_every_scan_field_is_a_setting_and_a_flag():
    fields = {f.name for cls in (ScanConfig, ScanOptions) for f in dataclasses.fields(cls)
              if f.name not in config_file.NOT_SETTINGS[cls]}
    for cls, names in config_file.NOT_SETTINGS.items():  # no stale exemption
        assert set(names) <= {f.name for f in dataclasses.fields(cls)}, (cls, names)
    keys = {k for k, key in config_file.KEYS.items() if key.feeds is not None}
    assert keys == fields, f"fields without a settings key: {fields - keys}; keys without a field: {keys - fields}"
    for key, spec in config_file.KEYS.items():
        if spec.feeds is not None:  # its default is the field's
            assert spec.default == getattr(spec.feeds(), key), key
    shown = set(help_defaults("scan"))
    flags = {config_file.flag_name(k) for k in config_file.KEYS if k != "roots"}
    assert flags <= shown, f"settings without a scan flag: {flags - shown}"
    assert shown - flags <= SCAN_CLI_ONLY, f"scan flags without a settings key: {shown - flags - SCAN_CLI_ONLY}"


def test_settings_make_the_scan_options_a_flag_gives(monkeypatch):
    """The CLI hands scan() the ScanOptions its settings give, ``wait`` in seconds."""
    from cornermine import api  # the command imports scan from the API when it runs

    seen = {}

    def fake_scan(roots, out, cfg, options):
        seen.update(roots=roots, cfg=cfg, options=options)
        raise SystemExit(0)

    monkeypatch.setattr(api, "scan", fake_scan)
    res = CliRunner().invoke(app, ["scan", "vids", "--out", "o", "--segmenter", "none", "--prune",
                                   "--wait", "--wait-timeout", "7", "--workers", "3",
                                   "--checkpoint-frames", "64", "--group-by", "folder",
                                   "--verify", "full", "--retry-failed", "--min-age", "5", "--quiet"],
                             env={})
    assert res.exit_code == 0, res.output
    assert tuple(seen["roots"]) == ("vids",) and seen["cfg"] == ScanConfig(segmenter="none")
    assert seen["options"] == ScanOptions(prune=True, wait=7.0, workers=3, checkpoint_frames=64,
                                          group_by="folder", verify="full", retry_failed=True,
                                          min_age=5.0, progress=False)


@pytest.mark.parametrize("typed,smooth", [((), None), (("--smooth", "keep"), None),
                                          (("--smooth", "0"), 0.0), (("--smooth", "0.5"), 0.5)])
def test_scan_smooth_0_is_off_as_in_normalize_and_keep_is_the_default(monkeypatch, typed, smooth):
    """``--smooth 0`` turns eps_smooth off in scan as in normalize and evaluate; the scan's
    default, ``keep`` (None), keeps the corpus' setting."""
    from cornermine import api

    seen = {}
    monkeypatch.setattr(api, "scan", lambda roots, out, cfg, options: seen.update(cfg=cfg) or 1 / 0)
    CliRunner().invoke(app, ["scan", "vids", "--out", "o", "--segmenter", "none", *typed], env={})
    assert seen["cfg"].smooth == smooth


def test_executor_names_are_the_executors():
    from cornermine.scanning.executors import EXECUTORS

    assert tuple(EXECUTORS) == EXECUTOR_NAMES


@pytest.mark.parametrize("command,defaults,negatable", [
    (("export",), {**_fields(Selection), **_fields(ExportConfig)}, ()),
    (("report",), {**_values(ReportConfig().selection), **_fields(ReportConfig, {"export_dir": "export"})}, ()),
    (("evaluate",), {**_fields(Selection), **_fields(EvalConfig)}, ()),
    (("train",), _fields(TrainConfig, {"batch": "batch_size"}), ("--residual",)),
    (("eval-predictor",),  # its --predictor and --arch are lists, not the configs' single values
     {k: v for k, v in {**_fields(TrainConfig), **_fields(ScanConfig)}.items()
      if k not in ("--predictor", "--arch")}, ("--residual",)),
])
def test_help_defaults_are_the_dataclass_defaults(command, defaults, negatable):
    _check(command, _expect(defaults, negatable))


def test_segment_help_defaults_are_scan_config_and_segment_media_defaults():
    expected = _expect({o: v for o, v in _fields(ScanConfig).items()
                        if o in ("--segmenter", "--seg-size", "--seg-scales", "--device")})
    for name in ("every", "max_frames", "alpha"):
        expected["--" + name.replace("_", "-")] = _fmt(
            inspect.signature(segment_media).parameters[name].default)
    _check(("segment",), expected)


@pytest.mark.parametrize("command", [("scan",), ("export",), ("train",), ("segment",),
                                     ("models", "download"), ()])
def test_placeholders_are_readable(command):
    res = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for ugly in ("<bool>", "<int>", "<float>", "<path>", "<str>", "list[Path]", "{"):
        assert ugly not in res.output, (command, ugly)


def test_shell_completion_is_offered(monkeypatch):
    res = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert "--install-completion" in res.output and "--show-completion" in res.output
    # Name the shell instead of detecting it from the parent processes, which finds none
    # under cron, nohup or a detached runner.
    monkeypatch.setenv("_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION", "1")
    res = CliRunner().invoke(app, ["--show-completion", "bash"])
    assert res.exit_code == 0 and "_CORNERMINE_COMPLETE" in res.output.upper()


@pytest.mark.parametrize("argv,old,new", [
    (["train", ".", "--out", "m.pt", "--epochs", "0"], "--out", "--model"),
    (["train", ".", "--model", "m.pt", "--batch", "2", "--epochs", "0"], "--batch", "--batch-size"),
])
def test_old_spellings_still_work_with_a_deprecation_warning(argv, old, new):
    res = CliRunner().invoke(app, argv)
    # The value reached the command (it then refuses --epochs 0 with a usage error).
    assert res.exit_code == 2 and "--epochs must be >= 1" in res.output, res.output
    assert f"{old} is deprecated" in res.output and new in res.output
