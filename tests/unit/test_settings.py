"""Layered settings: flags > env > file > defaults, one parser and one-line errors for all."""

from __future__ import annotations

import math

import pytest

from cornermine.config import ScanConfig
from cornermine.errors import UsageError
from cornermine.settings import KEYS, format_value, resolve


def _toml(tmp_path, text, name="cornermine.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_defaults_are_scanconfigs_defaults(tmp_path):
    st = resolve({}, env={})
    assert st.scan_config() == ScanConfig()
    assert set(st.origins.values()) == {"default"}
    assert st["executor"] == "local" and st["checkpoint_frames"] == 512
    assert st["wait"] is False and math.isinf(st["wait_timeout"])


def test_precedence_flag_over_env_over_file(tmp_path):
    cfg = _toml(tmp_path, '[scan]\nbatch = 4\nsize = "128x64"\nsegmenter = "none"\n'
                          'seg-scales = [0.5, 1]\n')
    env = {"CORNERMINE_BATCH": "8", "CORNERMINE_HISTORY": "3"}
    st = resolve({"batch": "16"}, env=env, config=cfg)
    assert (st["batch"], st.origins["batch"]) == (16, "flag:--batch")
    assert (st["history"], st.origins["history"]) == (3, "env:CORNERMINE_HISTORY")
    assert (st["size"], st.origins["size"]) == ((128, 64), f"file:{cfg}")
    assert st["seg_scales"] == (0.5, 1.0)
    assert resolve({}, env=env, config=cfg)["batch"] == 8
    assert resolve({}, env={}, config=cfg)["batch"] == 4


def test_out_folder_config_is_found_and_env_names_another(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _toml(out, "[scan]\nblur = 0\n")
    other = _toml(tmp_path, "[scan]\nblur = 3\n", "other.toml")
    assert resolve({"out": str(out)}, env={})["blur"] == 0
    assert resolve({"out": str(out)}, env={"CORNERMINE_CONFIG": str(other)})["blur"] == 3
    assert resolve({"out": str(out)}, env={}, config=other)["blur"] == 3


def test_relative_paths_in_a_file_are_relative_to_it(tmp_path):
    cfg = _toml(tmp_path, '[scan]\nroots = ["drives", "/abs"]\nout = "cm"\n')
    st = resolve({}, env={}, config=cfg)
    assert st["roots"] == (str(tmp_path / "drives"), "/abs")
    assert st["out"] == str(tmp_path / "cm")


@pytest.mark.parametrize("flags,env,text,words", [
    ({"batch": "x"}, {}, None, "--batch must be an integer, got 'x'"),
    ({}, {"CORNERMINE_BATCH": "0"}, None, "--batch must lie in 1..4096, got 0 (from CORNERMINE_BATCH)"),
    ({}, {"CORNERMINE_WAIT": "maybe"}, None, "CORNERMINE_WAIT must be true or false"),
    ({}, {}, "[scan]\nbacth = 3\n", "unknown key 'bacth' in [scan]"),
    ({}, {}, "[scan]\nhistory = \"many\"\n", "history in "),
    ({}, {}, "batch = 3\n", "settings go in a [scan] table"),
    ({}, {}, "[scan\n", "is not valid TOML"),
    ({"size": "64x32", "patch": "40"}, {}, None, "--patch must lie in 1..32 for size 64x32"),
    ({"relevant": "car,unicorn"}, {}, None, "unknown class name(s) unicorn"),
])
def test_errors_are_one_line_and_name_their_source(tmp_path, flags, env, text, words):
    cfg = _toml(tmp_path, text) if text else None
    with pytest.raises(UsageError) as err:
        resolve(flags, env=env, config=cfg)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_a_missing_explicit_file_is_an_error(tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        resolve({}, env={}, config=tmp_path / "nope.toml")


def test_unrelated_cornermine_variables_are_ignored():
    st = resolve({}, env={"CORNERMINE_MODELS": "/models", "CORNERMINE_OFFLINE": "1"})
    assert st.scan_config() == ScanConfig()


def test_every_key_has_a_printable_default():
    st = resolve({}, env={})
    for k in KEYS:
        assert isinstance(format_value(st[k]), str)
    assert format_value((512, 256)) == "512x256" and format_value(math.inf) == "inf"
