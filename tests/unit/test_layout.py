"""The folder checks every command shares (store.layout.writable_folder)."""

from pathlib import Path

import pytest

from cornermine.errors import UsageError
from cornermine.scanning.run import check_out
from cornermine.store.layout import writable_folder


def test_creates_the_folder_and_its_parents(tmp_path: Path):
    got = writable_folder(tmp_path / "a" / "b", "--dest")
    assert got == tmp_path / "a" / "b" and got.is_dir()
    assert writable_folder(got, "--dest") == got  # an existing folder is fine


def test_a_file_in_the_way_is_a_one_line_usage_error(tmp_path: Path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(UsageError, match=r"^--out .*f exists and is not a folder$"):
        writable_folder(tmp_path / "f", "--out")
    with pytest.raises(UsageError, match=r"^cannot create --dest .*f/sub: Not a directory$"):
        writable_folder(tmp_path / "f" / "sub", "--dest")


def test_check_out_is_absolute_and_names_out(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_out("o") == tmp_path / "o"
    (tmp_path / "g").write_text("x")
    with pytest.raises(UsageError, match="^cannot create --out .*: Not a directory$"):
        check_out("g/o")
