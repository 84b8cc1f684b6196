"""The object event kinds are named once (cues.objects.EVENTS): the schema's `objects` row and
the architecture's `cues/` row list exactly those, in that order."""

from __future__ import annotations

import re
from pathlib import Path

from cornermine.cues.objects import EVENTS

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_schema_lists_the_event_kinds():
    row = next(line for line in (DOCS / "schema.md").read_text().splitlines() if line.startswith("| `objects` |"))
    listed = re.search(r"`event` \(([^)]*)\)", row).group(1)
    assert re.findall(r"`([a-z]+)`", listed) == list(EVENTS)


def test_architecture_lists_the_event_kinds():
    row = next(line for line in (DOCS / "architecture.md").read_text().splitlines() if line.startswith("| `cues/` |"))
    listed = re.search(r"own recent track: ([a-z, ]+)\)", row).group(1)
    assert [w.strip() for w in listed.split(",")] == list(EVENTS)
