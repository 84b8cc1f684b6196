"""File names as the OS holds them: bytes, carried losslessly through text files.

A POSIX file name is any bytes but ``/`` and NUL; Python holds one as ``str`` with
each byte that is not UTF-8 as a lone surrogate (U+DC80..U+DCFF, :func:`os.fsdecode`).
Such a ``str`` cannot be written as UTF-8, so Parquet and HTML cannot hold it as it is:

* Parquet tables keep a ``*_bytes`` column beside each name column: the exact bytes
  (:func:`os.fsencode`) where the name is not UTF-8, null where the text column already
  says it exactly. The text column holds :func:`display_name`.
* JSON (table footers, the runs log, ``manifest.json``) holds the ``str`` itself: Python's
  JSON writes a lone surrogate as ``\\udcXX``, which reads back as the same byte.
* Views for people and other tools (HTML, Label Studio, CVAT, log lines) get
  :func:`display_name`.
"""

from __future__ import annotations

import os


def is_text(name: str) -> bool:
    """Whether ``name`` is valid Unicode text (its bytes were UTF-8)."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def display_name(name: str) -> str:
    """``name`` as valid UTF-8 text: each byte that is not UTF-8 as ``\\xNN``
    (``b"a\\xffb"`` reads ``a\\xffb``). For people; :func:`name_bytes` is the exact form."""
    if is_text(name):
        return name
    return os.fsencode(name).decode("utf-8", "backslashreplace")


def name_bytes(name: str) -> bytes | None:
    """The exact bytes of ``name`` for a ``*_bytes`` column; None where the name is
    UTF-8 text (its text column already says it exactly)."""
    return None if is_text(name) else os.fsencode(name)


def stored_name(text: str | None, raw: bytes | None) -> str:
    """The name a text column and its ``*_bytes`` column hold, as Python's ``str``
    of the OS name (the inverse of :func:`display_name` and :func:`name_bytes`)."""
    if raw is not None:
        return os.fsdecode(raw)
    return text or ""


def one_line(name: str) -> str:
    """:func:`display_name` with line breaks and other control characters escaped,
    for a one-line message."""
    shown = display_name(name)
    if shown.isprintable():
        return shown
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in shown)
