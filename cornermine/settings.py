"""Layered settings for ``cornermine scan``: flags > env > file > defaults.

Every scan setting has one name, used as the flag (``--seg-size``), the key of
the ``[scan]`` table in ``cornermine.toml`` (``seg_size``) and the environment
variable (``CORNERMINE_SEG_SIZE``). The file is ``--config FILE``, else
``$CORNERMINE_CONFIG``, else ``OUT/cornermine.toml`` when it exists.

Values from every layer go through the same parser, so ``--batch abc``,
``CORNERMINE_BATCH=abc`` and ``batch = "abc"`` fail with the same one-line
message naming where the value came from. This module never reads the
environment itself: the CLI passes ``os.environ`` in.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cornermine.config import (
    EXECUTOR_NAMES,
    VERIFY_MODES,
    ScanConfig,
    ScanOptions,
    parse_group_by,
    parse_relevant,
    parse_scales,
    parse_size,
)
from cornermine.errors import UsageError

CONFIG_FILE = "cornermine.toml"
ENV_PREFIX = "CORNERMINE_"
ENV_CONFIG = "CORNERMINE_CONFIG"
SECTIONS = ("scan",)  # the file holds scan settings only

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        raise ValueError("an integer")
    try:
        return int(str(v).strip())
    except ValueError:
        raise ValueError("an integer") from None


def _float(v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError("a number")
    try:
        x = float(str(v).strip())
    except ValueError:
        raise ValueError("a number") from None
    if math.isnan(x):
        raise ValueError("a number")
    return x


def _opt_float(v: Any) -> float | None:
    if isinstance(v, str) and v.strip().lower() in ("", "native", "none"):
        return None
    return _float(v)


def _smooth(v: Any) -> float | None:
    """``--smooth``: seconds (0 = off), or ``keep`` (None): the corpus' setting."""
    if v is None or isinstance(v, str) and v.strip().lower() in ("", "keep"):
        return None
    return _float(v)


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    s = str(v).strip().lower()
    if s in _TRUE:
        return True
    if s in _FALSE:
        return False
    raise ValueError("true or false")


def _str(v: Any) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ValueError("a non-empty string")
    return v.strip()


def _opt_str(v: Any) -> str | None:
    return None if isinstance(v, str) and not v.strip() else _str(v)


def _joined(parse: Callable[[str], Any]) -> Callable[[Any], Any]:
    """Accept a TOML list as well as the flag's comma-separated text."""
    def inner(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            v = ",".join(str(x) for x in v)
        return parse(_str(v))
    return inner


def _group_by(v: Any) -> str | None:
    """``--group-by``: the spelling, checked (:func:`cornermine.config.parse_group_by`); None keeps the corpus'."""
    if isinstance(v, str) and not v.strip():
        return None
    return str(parse_group_by(v))


def _verify(v: Any) -> str:
    word = _str(v).lower()
    if word not in VERIFY_MODES:
        raise ValueError(" or ".join(VERIFY_MODES))
    return word


def _size(v: Any) -> tuple[int, int]:
    if isinstance(v, (list, tuple)) and len(v) == 2:
        v = f"{v[0]}x{v[1]}"
    return parse_size(_str(v))


def _paths(v: Any) -> tuple[str, ...]:
    items = v if isinstance(v, (list, tuple)) else str(v).split(",")
    out = tuple(str(x).strip() for x in items if str(x).strip())
    if not out:
        raise ValueError("one or more paths")
    return out


@dataclass(frozen=True)
class Key:
    """One setting: its parser, its default and the dataclass whose field of the same name it
    sets (None: the CLI's own, e.g. ``roots``)."""

    parse: Callable[[Any], Any]
    default: Any
    feeds: type | None = ScanConfig

    @property
    def scan_field(self) -> bool:
        return self.feeds is ScanConfig


# Each field's parser; its default is the field's. A field of ScanConfig or ScanOptions without
# a parser here fails at import (and tests/test_cli_defaults.py), so a new one cannot be missed.
_CONFIG_PARSERS: dict[str, Callable[[Any], Any]] = {
    "size": _size, "fps": _opt_float, "image_fps": _float, "batch": _int, "history": _int,
    "predictor": _str, "segmenter": _str, "relevant": _joined(parse_relevant), "blur": _int,
    "patch": _int, "smooth": _smooth, "seg_size": _size, "seg_scales": _joined(parse_scales),
    "seg_weights": _opt_str, "class_map": _opt_str, "device": _str, "runtime": _str,
    "precision": _opt_str, "seg_every": _int, "ignore_mask": _opt_str, "auto_mask": _bool,
    "detector": _opt_str, "detect_size": _int, "detect_every": _int,
}
# How the run is carried out; none of these change a score. ``group_by`` says how the corpus is
# normalised after the scan (stored in its metadata; no rescan to change it).
_OPTION_PARSERS: dict[str, Callable[[Any], Any]] = {
    "executor": _str, "address": _opt_str, "workers": _int, "checkpoint_frames": _int,
    "retry_failed": _bool, "min_age": _float, "group_by": _group_by, "verify": _verify,
    "prune": _bool,
}
# Fields that are not settings: filled in by the pipeline, or made from other settings.
NOT_SETTINGS = {ScanConfig: ("model_fingerprints",), ScanOptions: ("wait", "progress")}
# Settings of the CLI alone; ``wait`` and ``wait_timeout`` make ScanOptions.wait (wait_seconds).
_CLI_KEYS: dict[str, Key] = {
    "roots": Key(_paths, None, None),
    "out": Key(_opt_str, None, None),
    "wait": Key(_bool, False, None),
    "wait_timeout": Key(_float, math.inf, None),
}
# The order of `cornermine config show` and of the "known:" list in errors after ScanConfig's
# fields (a key not named here comes last).
_ORDER = ("group_by", "roots", "out", "executor", "address", "workers", "checkpoint_frames", "wait",
          "wait_timeout", "prune", "retry_failed", "min_age", "verify")


def _keys() -> dict[str, Key]:
    """Every setting, made from the fields of ScanConfig and ScanOptions and their parsers."""
    keys: dict[str, Key] = {}
    for cls, parsers in ((ScanConfig, _CONFIG_PARSERS), (ScanOptions, _OPTION_PARSERS)):
        names = [f.name for f in fields(cls) if f.name not in NOT_SETTINGS[cls]]
        if set(names) != set(parsers):
            raise AssertionError(f"settings: the fields of {cls.__name__} ({', '.join(sorted(names))}) "
                                 f"and their parsers ({', '.join(sorted(parsers))}) differ")
        default = cls()
        keys.update({n: Key(parsers[n], getattr(default, n), cls) for n in names})
    keys.update(_CLI_KEYS)
    order = [k for k, key in keys.items() if key.feeds is ScanConfig] + [k for k in _ORDER if k in keys]
    return {k: keys[k] for k in order + [k for k in keys if k not in order]}


KEYS: dict[str, Key] = _keys()

_RANGES: dict[str, tuple[float, float]] = {
    "workers": (0, 4096), "checkpoint_frames": (1, 10**9), "wait_timeout": (0, math.inf),
    "min_age": (0, math.inf),
}


def wait_seconds(wait: bool, timeout: float) -> float:
    """The CLI's ``--wait``/``--wait-timeout`` as seconds for the lock on OUT."""
    return (timeout if math.isfinite(timeout) else math.inf) if wait else 0.0


# ``--preset NAME``: flag values it stands for; flags the user gives still win.
# fast: keyframes every 3rd frame, at the default half-size segmentation and the auto runtime
# (named here so the preset stays what it is if a default moves; docs/benchmarks.md, Speed,
# gives its measured speed-up and detection cost).
PRESETS: dict[str, dict[str, str]] = {
    "fast": {"seg_every": "3", "seg_size": "512x256", "runtime": "auto"},
}


def apply_preset(name: str | None, flags: Mapping[str, Any]) -> dict[str, Any]:
    """``flags`` with the preset's values filled in where the user gave none."""
    out = dict(flags)
    if name is None:
        return out
    if name not in PRESETS:
        raise UsageError(f"--preset must be one of {', '.join(PRESETS)}, got {name!r}")
    for k, v in PRESETS[name].items():
        if out.get(k) is None:
            out[k] = v
    return out


def flag_name(key: str) -> str:
    return "--" + key.replace("_", "-")


def env_name(key: str) -> str:
    return ENV_PREFIX + key.upper()


@dataclass(frozen=True)
class Settings:
    """The effective value of every key and where it came from.

    origins[key] is ``default``, ``file:PATH``, ``env:CORNERMINE_X`` or ``flag:--x``.
    """

    values: dict[str, Any]
    origins: dict[str, str]
    config_file: Path | None

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def scan_config(self) -> ScanConfig:
        return ScanConfig(**{k: v for k, v in self.values.items() if KEYS[k].feeds is ScanConfig})

    def scan_options(self, progress: bool | None = None) -> ScanOptions:
        """The options of the scan these settings describe; ``progress``: show progress bars."""
        return ScanOptions(**{k: v for k, v in self.values.items() if KEYS[k].feeds is ScanOptions},
                           wait=wait_seconds(self.values["wait"], self.values["wait_timeout"]),
                           progress=progress)

    def as_rows(self) -> list[tuple[str, Any, str]]:
        return [(k, self.values[k], self.origins[k]) for k in KEYS]


def _parse(key: str, raw: Any, origin: str) -> Any:
    """Parse one raw value; errors name the flag, variable or file it came from."""
    kind, _, label = origin.partition(":")
    subject = {"flag": flag_name(key), "env": env_name(key)}.get(kind, f"{key} in {label}")
    suffix = "" if kind == "flag" else f" (from {env_name(key) if kind == 'env' else label})"
    try:
        value = KEYS[key].parse(raw)
    except ValueError as exc:
        raise UsageError(f"{subject} must be {exc}, got {raw!r}") from None
    except UsageError as exc:
        lead = "" if flag_name(key) in str(exc) else f"{subject}: "
        raise UsageError(f"{lead}{exc}{suffix}") from None
    lo_hi = _RANGES.get(key)
    if lo_hi and not (lo_hi[0] <= value <= lo_hi[1]):
        raise UsageError(f"{subject} must lie in {lo_hi[0]:g}..{lo_hi[1]:g}, got {raw!r}")
    if key == "executor" and value not in EXECUTOR_NAMES:
        raise UsageError(f"{subject} must be one of {', '.join(EXECUTOR_NAMES)}, got {raw!r}")
    if key == "patch" and value < 1:  # its upper bound depends on --size: checked later
        raise UsageError(f"{subject} must be at least 1 pixel, got {raw!r}")
    if KEYS[key].scan_field and key != "patch":
        try:  # the field's own range check, alone, so that the message names this layer
            ScanConfig(**{key: value})
        except UsageError as exc:
            raise UsageError(f"{exc}{suffix}") from None
    return value


def read_config_file(path: Path) -> dict[str, Any]:
    """The ``[scan]`` table of a cornermine.toml, keys normalised to snake_case."""
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise UsageError(f"config file {path} does not exist") from None
    except OSError as exc:
        raise UsageError(f"cannot read config file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"config file {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"config file {path} is not valid TOML: byte {exc.start} is not UTF-8") from None
    odd = [k for k in doc if k not in SECTIONS]
    if odd:
        raise UsageError(f"config file {path}: unknown section or key {odd[0]!r}; "
                         f"settings go in a [scan] table")
    scan = doc.get("scan", {})
    if not isinstance(scan, dict):
        raise UsageError(f"config file {path}: scan must be a table ([scan])")
    out = {}
    for k, v in scan.items():
        key = k.replace("-", "_")
        if key not in KEYS:
            raise UsageError(f"config file {path}: unknown key {k!r} in [scan]; "
                             f"known: {', '.join(KEYS)}")
        out[key] = v
    return out


PATH_KEYS = ("roots", "out", "seg_weights", "class_map", "ignore_mask")


def _relative_to(vals: dict[str, Any], base: Path) -> dict[str, Any]:
    """Relative paths in a config file are relative to the file's folder."""
    def fix(p: Any) -> Any:
        return str(base / p) if isinstance(p, str) and p and not Path(p).is_absolute() else p

    out = dict(vals)
    for k in PATH_KEYS:
        if k in out:
            out[k] = [fix(p) for p in out[k]] if isinstance(out[k], list) else fix(out[k])
    return out


def find_config_file(explicit: Path | None, env: Mapping[str, str],
                     out: Path | None) -> Path | None:
    """``--config`` > ``$CORNERMINE_CONFIG`` > ``OUT/cornermine.toml`` (if present)."""
    if explicit is not None:
        return Path(explicit)
    if env.get(ENV_CONFIG, "").strip():
        return Path(env[ENV_CONFIG].strip())
    if out is not None and (Path(out) / CONFIG_FILE).is_file():
        return Path(out) / CONFIG_FILE
    return None


def resolve(flags: Mapping[str, Any], env: Mapping[str, str], config: Path | None = None) -> Settings:
    """Layer defaults, the config file, ``CORNERMINE_*`` variables and the flags.

    flags: key -> value as typed (None = not given). The file is ``config``, or
    found via :func:`find_config_file` once ``out`` is known from the other layers.
    """
    unknown = [k for k in flags if k not in KEYS]
    if unknown:
        raise UsageError(f"unknown setting {unknown[0]!r}")
    values = {k: key.default for k, key in KEYS.items()}
    origins = {k: "default" for k in KEYS}
    layers: list[tuple[str, dict[str, Any]]] = []
    env_vals = {k: env[env_name(k)] for k in KEYS if env.get(env_name(k), "").strip()}
    flag_vals = {k: v for k, v in flags.items() if v is not None}
    out_hint = flag_vals.get("out") or env_vals.get("out")
    path = find_config_file(config, env, Path(out_hint) if out_hint else None)
    if path is not None:
        file_vals = _relative_to(read_config_file(path), path.parent)
        layers.append((f"file:{path}", file_vals))
    layers.append(("env", env_vals))
    layers.append(("flag", flag_vals))
    for layer, vals in layers:
        for k, raw in vals.items():
            origin = (f"env:{env_name(k)}" if layer == "env" else
                      f"flag:{flag_name(k)}" if layer == "flag" else layer)
            values[k] = _parse(k, raw, origin)
            origins[k] = origin
    settings = Settings(values, origins, path)
    settings.scan_config()  # cross-field checks (e.g. --patch against --size)
    return settings


def format_value(v: Any) -> str:
    """A value as it would be typed as a flag."""
    if v is None:
        return "-"
    if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}x{v[1]}"
    if isinstance(v, tuple):
        return ",".join(str(x) for x in v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return str(v)


def to_jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, float) and math.isinf(v):
        return None
    return v
