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
import functools
import inspect
import re

import pytest
from typer.testing import CliRunner

from cornermine import settings as config_file
from cornermine.cli.main import app
from cornermine.config import DEFAULT_DETECTOR, EXECUTOR_NAMES, ScanConfig, ScanOptions
from cornermine.corpus.events import Selection
from cornermine.corpus.groups import DEFAULT_GROUP_BY
from cornermine.corpus.modes import DEFAULT_CLIP, DEFAULT_SMOOTH, DEFAULT_SOURCE
from cornermine.corpus.registry import DEFAULT_NORMALIZE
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


# --- defaults stated in prose -------------------------------------------------------------

# What a new corpus gets where a flag's default is "the corpus' setting" (normalize, scan):
# the code's constants, so that the prose of --help and of the docs is compared with them.
NEW_CORPUS = {"--normalize": DEFAULT_NORMALIZE, "--smooth": DEFAULT_SMOOTH,
              "--eps-source": DEFAULT_SOURCE, "--clip": DEFAULT_CLIP, "--group-by": DEFAULT_GROUP_BY,
              "--detector": DEFAULT_DETECTOR}  # a new OUT; an older one keeps what its tables record
# Words after "default" that begin a phrase, not a value ("default: the corpus' setting").
PHRASE_WORDS = {"the", "a", "an", "its", "all", "every", "each", "one", "none", "no", "start",
                "it", "is", "on", "off", "when", "this", "that", "from", "to", "of", "as", "in",
                "by", "with", "what"}
VALUE = r"(?P<tick>`)?(?P<value>[A-Za-z0-9_][\w.-]*?)`?(?=[\s,;:)\]|]|\.(?:\s|$)|$)"
DEFAULT_VALUE = re.compile(r"\bdefault:?\s+" + VALUE)
# the value a "default: the corpus' setting, else (a new corpus) robust" clause ends on
FALLBACK_VALUE = re.compile(r"(?:\belse(?: \(a new corpus\))?|\bfor a new OUT)\s+" + VALUE)
CLAUSE = re.compile(r"[^;|]+?(?=;|\||\.\s|\n\s*\n|$)", re.S)
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")


@functools.cache
def value_words() -> frozenset[str]:
    """The words that can be a default: every option's default and choices."""
    import typer

    words = set()
    for _, cmd in _walk(typer.main.get_command(app)):
        for p in getattr(cmd, "params", ()):
            words |= {canonical(c) for c in getattr(getattr(p, "type", None), "choices", ()) or ()}
    for values in flag_defaults().values():
        words |= values
    return frozenset(words)


def clause_defaults(text: str) -> list[tuple[str, int]]:
    """(value, offset) of each default that a clause of ``text`` states: the value after
    "default", or, in a clause that says "default" and then "else X" or "for a new OUT X", that
    X (what a new corpus gets). A value is a number, a size, something in backticks or a word
    that some option takes; a phrase ("default: the corpus' setting", "a default scan") or a
    name being defined ("default: k = ...") states none."""
    words = value_words()
    found = []
    for clause in CLAUSE.finditer(text):
        c = clause.group(0)
        fallbacks = list(FALLBACK_VALUE.finditer(c))
        if fallbacks and ("default" in c or "for a new OUT" in c):
            m = fallbacks[-1]
        else:
            m = DEFAULT_VALUE.search(c)
        if m is None or m["value"].lower() in PHRASE_WORDS or c[m.end():].lstrip().startswith("="):
            continue
        if not (m["tick"] or re.fullmatch(r"[\d.]+(x\d+)?", m["value"]) or canonical(m["value"]) in words):
            continue
        found.append((m["value"], clause.start() + m.start("value")))
    return found


def canonical(value) -> str:
    """A default as text that compares across spellings: 2 == 2.0, `robust` == robust."""
    text = str(getattr(value, "value", value)).strip("`").strip()
    try:
        return f"{float(text):g}"
    except ValueError:
        return text.lower()


def _walk(cmd, path=()):
    yield path, cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from _walk(sub, (*path, name))


@functools.cache
def flag_defaults() -> dict[str, set[str]]:
    """``--flag`` -> every default it has: each command's, as --help shows it (booleans left
    out), and, for a flag whose default is the corpus' setting, what a new corpus gets."""
    import typer

    found: dict[str, set[str]] = {}
    for _, cmd in _walk(typer.main.get_command(app)):
        for p in getattr(cmd, "params", ()):
            if p.param_type_name != "option" or getattr(p, "is_flag", False):
                continue
            if p.default is None or callable(p.default) or isinstance(p.default, (list, tuple)):
                continue
            for opt in p.opts:
                found.setdefault(opt, set()).add(canonical(p.default))
    for flag, value in NEW_CORPUS.items():
        found.setdefault(flag, set()).add(canonical(value))
    return found


def stated_defaults(text: str) -> list[tuple[str, str, int]]:
    """(flag, value, offset) for each default that ``text`` states (:func:`clause_defaults`),
    credited to the last ``--flag`` named before it in the same paragraph and sentence."""
    found = []
    for value, at in clause_defaults(text):
        before = text[max(0, at - 160):at]
        before = re.split(r"\n\s*\n|\.\s|\|", before)[-1]  # this paragraph, sentence, table cell
        flags = FLAG.findall(before)
        if flags:
            found.append((flags[-1], value, at))
    return found


def wrong_defaults(text: str, where: str, known: dict[str, set[str]]) -> list[str]:
    """Each default ``text`` states that is not a default the code has for that flag."""
    bad = []
    for flag, value, at in stated_defaults(text):
        allowed = known.get(flag)
        if allowed and canonical(value) not in allowed:
            line = text[:at].count("\n") + 1
            bad.append(f"{where}:{line}: {flag} default {value!r}; the code's: {sorted(allowed)}")
    return bad


def test_the_prose_check_finds_a_stated_default_and_a_wrong_one():
    known = {"--blur": {"10"}, "--normalize": {"robust"}}
    text = ("blurred (`--blur k`, default 10). Modes: `--normalize` (default `corpus`), "
            "by default the corpus' setting.\n\n`--blur` default: 12")
    assert [(f, v) for f, v, _ in stated_defaults(text)] == [
        ("--blur", "10"), ("--normalize", "corpus"), ("--blur", "12")]
    assert len(wrong_defaults(text, "t", known)) == 2


def test_defaults_in_the_prose_of_help_are_the_codes():
    """Each default an option's help states in words ("default: ..., else (a new corpus)
    robust", "for a new OUT 0.12") is one that the code has for that flag."""
    import typer

    known = flag_defaults()
    bad, seen = [], 0
    for path, cmd in _walk(typer.main.get_command(app)):
        for p in getattr(cmd, "params", ()):
            help_text = getattr(p, "help", None) or ""
            flag = next((o for o in getattr(p, "opts", ()) if o.startswith("--")), None)
            if not flag:
                continue
            for value, _ in clause_defaults(help_text):
                allowed = known.get(flag)
                if allowed:
                    seen += 1
                    if canonical(value) not in allowed:
                        bad.append(f"cornermine {' '.join(path)} {flag}: help says default "
                                   f"{value!r}; the code's: {sorted(allowed)}")
    assert not bad, "\n".join(bad)
    assert seen >= 6  # normalize's --smooth, --normalize, --clip, --group-by, --eps-source; scan's
