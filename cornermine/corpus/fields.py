"""Typed reads of the JSON objects of cornermine's metadata files: every read names the file
and the key when a value is of the wrong type (the storage edge of :mod:`cornermine.corpus.meta`
and :mod:`cornermine.corpus.table_meta`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from cornermine.errors import MetadataError

T = TypeVar("T")


class MetadataFields:
    """Typed reads of one JSON object of a metadata file: each read names the file and
    the key when the value is of the wrong type; :meth:`rest` gives the keys not read."""

    def __init__(self, d: Any, where: str | Path, prefix: str = "",
                 fix: str = "; rebuild it with `cornermine normalize`") -> None:
        if not isinstance(d, dict):
            raise MetadataError(f"{where}: metadata {prefix.rstrip('.') or 'footer'} is not an object: {d!r}")
        self.d, self.where, self.prefix, self.fix = d, str(where), prefix, fix
        self.read: set[str] = set()

    def bad(self, key: str, value: Any, wanted: str) -> MetadataError:
        """The error for ``key`` holding ``value`` where ``wanted`` was expected (a caller's own
        check of a value the typed reads cannot express raises it too)."""
        return MetadataError(f"{self.where}: metadata key '{self.prefix}{key}' is {value!r}, not {wanted}{self.fix}")

    def get(self, key: str, kind: type[T] | tuple[type, ...], default: Any = None,
            wanted: str = "") -> Any:
        """The value at ``key`` if it has type ``kind`` (None allowed where the default
        is None), else ``default`` when absent; MetadataError otherwise."""
        self.read.add(key)
        if key not in self.d:
            return default
        value = self.d[key]
        if value is None:  # written as null: as if absent
            return default
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            raise self.bad(key, value, wanted or " or ".join(k.__name__ for k in kinds))
        return value

    def text(self, key: str, default: Any = None) -> Any:
        return self.get(key, str, default, "a string")

    def number(self, key: str, default: Any = None) -> Any:
        return self.get(key, float, default, "a number")

    def count(self, key: str, default: Any = 0) -> Any:
        return self.get(key, int, default, "an integer")

    def obj(self, key: str, default: Any = None) -> Any:
        return self.get(key, dict, default, "an object")

    def items(self, key: str) -> list:
        return self.get(key, list, [], "a list") or []

    def choice(self, key: str, choices: tuple[str, ...], default: str) -> str:
        value = self.text(key, default)
        if value not in choices:
            raise self.bad(key, value, f"one of {', '.join(choices)}")
        return value

    def rest(self) -> dict[str, Any]:
        return {k: v for k, v in self.d.items() if k not in self.read}


def drop_none(d: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """``d`` without the keys in ``keys`` whose value is None (written only when known)."""
    return {k: v for k, v in d.items() if not (k in keys and v is None)}
