"""The normalisation modes (``--normalize``): one entry each, read by the CLI's help and
choices, the API, the report and the docs.

Adding a mode is one entry here plus its arithmetic (:func:`cornermine.corpus.modes.normalize_by_group`
and :func:`cornermine.corpus.build.build_corpus` branch on the flags below, not on names).
This module imports nothing heavy (no numpy, pandas, pyarrow): ``--help`` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NormalizeMode:
    """One ``--normalize`` mode.

    help: one line for ``--help``; words: how the report names it (``{q:g}`` is the clip
    percentile); per_group: min-max (or the percentile) taken within each video or group;
    robust: each video or group standardised by median/MAD first; causal: by the frames
    before each frame; quantile: the ``--clip`` percentile maps to 1, clipped above;
    grouped: ``--group-by`` applies (derived: per-group or robust).
    """

    help: str
    words: str
    per_group: bool = False
    robust: bool = False
    causal: bool = False
    quantile: bool = False

    @property
    def grouped(self) -> bool:
        return self.per_group or self.robust


MODES: dict[str, NormalizeMode] = {
    "corpus": NormalizeMode("min-max over the whole corpus (the paper's offline mode)",
                            "min-max over the corpus"),
    "video": NormalizeMode("min-max within each video", "min-max within each video", per_group=True),
    "quantile": NormalizeMode("the --clip percentile of the corpus maps to 1, clipped above",
                              "corpus-wide, {q:g}th percentile -> 1, clipped above", quantile=True),
    "video-quantile": NormalizeMode("the --clip percentile of each video maps to 1, clipped above",
                                    "per video, {q:g}th percentile -> 1, clipped above",
                                    per_group=True, quantile=True),
    "robust": NormalizeMode("each video standardised by its median and MAD, then min-max over the "
                            "corpus (ranks mixed archives by surprise, not by scene)",
                            "robust", robust=True),
    "robust-causal": NormalizeMode("the same with the median and MAD of the 750 frames before each "
                                   "frame (online-safe)", "robust-causal", robust=True, causal=True),
}

NORMALIZE_MODES = tuple(MODES)
ROBUST_MODES = tuple(n for n, m in MODES.items() if m.robust)  # standardised per group, then min-max
QUANTILE_MODES = tuple(n for n, m in MODES.items() if m.quantile)
PER_GROUP_MODES = tuple(n for n, m in MODES.items() if m.per_group)  # scaled within each group
GROUPED_MODES = tuple(n for n, m in MODES.items() if m.grouped)  # where --group-by applies

PAPER_NORMALIZE = "corpus"  # eq. 7 of the paper
# A new corpus is normalised robust (docs/benchmarks.md, "Defaults"; the paper: corpus min-max).
DEFAULT_NORMALIZE = "robust"
# What a corpus whose metadata names no mode was normalised with. Every cornermine since the
# first wrote the key, and the first knew only corpus-wide min-max, so such a file (or a runs
# log line with no mode) is read, reported and rebuilt as "corpus".
LEGACY_NORMALIZE = "corpus"


def modes_help() -> str:
    """The ``--normalize`` help: each mode and its line."""
    return "; ".join(f"{name}: {m.help}" for name, m in MODES.items())
