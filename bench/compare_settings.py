"""Scan settings side by side on the harder benchmark: which is the fastest within 0.01 of the best?

Usage: python bench/compare_settings.py LABEL=WORK [LABEL=WORK ...] [--fps LABEL=F,...] [--markdown]

Each WORK is the ``--work`` folder of a ``bench/synthetic_corner_cases.py`` run (its
``seed*/result.json``), for one setting: a segmentation size, a keyframe step. For cornermine's
default score (the normalisation, source column and smoothing of ``cornermine.corpus.modes``)
it prints, per setting: the seeds, the mean AUC over the negative kinds (± its sd over seeds),
the pooled AUC, the worst kind, and the event view (the share of positive events whose clip's
best frame lies in them; recall / precision of the top-k events). With ``--fps`` (frames/s of
each setting, e.g. from ``bench/scan_throughput.py``) it names the fastest setting within 0.01
mean AUC of the best, the rule the default segmentation size and keyframe step were chosen by.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import corner_tables as ct  # noqa: E402

from cornermine.corpus.modes import DEFAULT_SMOOTH, DEFAULT_SOURCE  # noqa: E402
from cornermine.corpus.registry import DEFAULT_NORMALIZE  # noqa: E402

TOLERANCE = 0.01  # mean AUC a faster setting may lose and still be chosen


def load_records(work: Path) -> tuple[list[dict], list[int]]:
    """All AUC records of the seeds kept in ``work``, and those seeds."""
    records, seeds = [], []
    for path in sorted(work.glob("seed*/result.json")):
        data = json.loads(path.read_text())
        records += data["records"]
        seeds.append(int(data["seed"]))
    if not records:
        raise SystemExit(f"no seed*/result.json in {work}")
    return records, seeds


def setting_row(records: list[dict], seeds: list[int], setting=None) -> dict:
    """The default score's figures over ``seeds``: kinds mean and its sd, pooled, worst, events."""
    mode, column, smooth = setting or (DEFAULT_NORMALIZE, DEFAULT_SOURCE, float(DEFAULT_SMOOTH))
    kinds = ct.negative_kinds(records)
    agg = ct.aggregate(records)
    per_seed = []
    for s in seeds:
        one = ct.aggregate([r for r in records if r["seed"] == s])
        per_seed.append(ct.kinds_mean(one, mode, column, smooth, kinds))
    worst, worst_kind = ct.worst_kind(agg, mode, column, smooth, kinds)
    events = ct.event_shares(ct.event_sums(records).get((mode, column, smooth, ct.POOLED), {}))
    return {"seeds": seeds, "kinds_mean": ct.kinds_mean(agg, mode, column, smooth, kinds),
            "kinds_sd": float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else 0.0,
            "pooled": agg.get((mode, column, smooth, "all"), (np.nan,))[0], "worst": worst,
            "worst_kind": worst_kind, **events}


def fastest_within(rows: dict[str, dict], fps: dict[str, float], tolerance: float = TOLERANCE) -> str | None:
    """The label with the highest frames/s among those within ``tolerance`` of the best kinds mean."""
    best = max(r["kinds_mean"] for r in rows.values())
    ok = [label for label, r in rows.items() if r["kinds_mean"] >= best - tolerance and label in fps]
    return max(ok, key=lambda label: fps[label]) if ok else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("settings", nargs="+", metavar="LABEL=WORK")
    ap.add_argument("--fps", default="", help="LABEL=frames/s,... of each setting")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    rows = {}
    for spec in args.settings:
        label, _, work = spec.rpartition("=")  # a label may hold "=" (K=2), a folder seldom does
        rows[label] = setting_row(*load_records(Path(work)))
    fps = {k: float(v) for k, _, v in (kv.rpartition("=") for kv in args.fps.split(",") if kv)}
    head = ["setting", "seeds", "kinds mean", "pooled", "worst kind", "best frame in event",
            "top-k recall / precision"] + (["frames/s"] if fps else [])
    table = []
    for label, r in rows.items():
        table.append([label, ",".join(map(str, r["seeds"])), f"{r['kinds_mean']:.3f} ± {r['kinds_sd']:.3f}",
                      f"{r['pooled']:.3f}", f"{r['worst']:.3f} ({r['worst_kind']})", f"{r['best']:.2f}",
                      f"{r['recall']:.2f} / {r['precision']:.2f}"] + ([f"{fps[label]:.2f}" if label in fps else "-"]
                                                                    if fps else []))
    print(f"default score: {DEFAULT_SOURCE}, normalize {DEFAULT_NORMALIZE}, smoothed {DEFAULT_SMOOTH:g} s")
    print(ct._render(head, table, args.markdown))
    if fps:
        pick = fastest_within(rows, fps)
        print(f"fastest within {TOLERANCE} mean AUC of the best: {pick or 'none has a frames/s figure'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
