"""Which combination of the stored columns ranks the harder bench's corner cases best?

Usage: python bench/fusion_search.py --work DIR [--seeds 0,1,2] [--markdown]

Reads the scans that ``bench/synthetic_corner_cases.py --work DIR`` kept (no clip is rendered and
no model runs) and scores each seed with candidate combined scores built from the stored columns
by :func:`cornermine.cues.fuse.fuse` (the sum of each ingredient's positive robust z-score within
its video, the rule of the stored ``eps_fused``), beside the ingredients alone. For every candidate,
under ``robust`` normalisation, unsmoothed and smoothed 0.12 s, it prints the mean AUC over the
negative kinds, the worst kind, the pooled AUC (every positive kind against every negative frame)
and the event view: the share of positive events whose clip's best frame lies inside them, and
recall / precision of the top-k events (k = positive events of each seed), summed over the seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import corner_scenes as cs  # noqa: E402
import corner_tables as ct  # noqa: E402
from machine import machine_line  # noqa: E402

from cornermine.cues.fuse import fuse  # noqa: E402

PIXEL, OBJECT, SEMANTIC, EGO, FEATURE = "eps_prime_splat", "obj_max", "sem_js", "ego_shock", "feat_err"
CANDIDATES = {  # name -> weights of fuse()
    "pixel + objects": {PIXEL: 1.0, OBJECT: 1.0},
    "pixel + semantic": {PIXEL: 1.0, SEMANTIC: 1.0},
    "pixel + objects + semantic": {PIXEL: 1.0, OBJECT: 1.0, SEMANTIC: 1.0},
    "pixel + objects/2 + semantic/2": {PIXEL: 1.0, OBJECT: 0.5, SEMANTIC: 0.5},
    "pixel + 2 objects + semantic": {PIXEL: 1.0, OBJECT: 2.0, SEMANTIC: 1.0},
    "pixel + objects + semantic + ego": {PIXEL: 1.0, OBJECT: 1.0, SEMANTIC: 1.0, EGO: 1.0},
    "objects + semantic": {OBJECT: 1.0, SEMANTIC: 1.0},
    "pixel + features": {PIXEL: 1.0, FEATURE: 1.0},
    "pixel + objects + features": {PIXEL: 1.0, OBJECT: 1.0, FEATURE: 1.0},
    "pixel + objects + semantic + features": {PIXEL: 1.0, OBJECT: 1.0, SEMANTIC: 1.0, FEATURE: 1.0},
}
SHOWN = ("mse", "eps_prime", PIXEL, OBJECT, "obj_sum", SEMANTIC, FEATURE, EGO, "eps_fused")


def fused_per_video(weights: dict[str, float]):
    def compute(df) -> np.ndarray:
        out = np.full(len(df), np.nan)
        for _, idx in df.groupby("video_id", sort=False).indices.items():
            out[idx] = fuse({c: df[c].to_numpy(np.float64)[idx] for c in weights}, weights)
        return out
    return compute


def seed_records(work: Path) -> list[dict]:
    from synthetic_corner_cases import Inserted, frame_kinds

    from cornermine.corpus.read import corpus_columns

    data = json.loads((work / "result.json").read_text())
    events = [Inserted(**e) for e in data["events"]]
    stored = set(corpus_columns(work / "out"))
    derived = [(name, "fuse:" + name, fused_per_video(w)) for name, w in CANDIDATES.items()
               if all(c in stored for c in w)]
    return ct.auc_records(work / "out", lambda c, f: frame_kinds(c, f, events), data["seed"],
                          modes=("robust",), windows=(0.0, 0.12), positive_kinds=cs.POSITIVE_KINDS,
                          derived=derived)


def table(records: list[dict], markdown: bool) -> str:
    agg = ct.aggregate(records)
    kinds = ct.negative_kinds(records)
    sums = ct.event_sums(records)
    names = ct.names_of(records)
    cols = [c for c in SHOWN if c in names] + [c for c in names if c.startswith("fuse:")]
    head = ["score", "kinds mean", "worst kind", "pooled AUC", "best frame in event", "top-k recall / precision"]
    rows = []
    for col in cols:
        for s in (0.0, 0.12):
            if ("robust", col, s, "all") not in agg:
                continue
            w, wk = ct.worst_kind(agg, "robust", col, s, kinds)
            e = ct.event_shares(sums.get(("robust", col, s, ct.POOLED), {}))
            rows.append([ct.score_label(names[col], s), f"{ct.kinds_mean(agg, 'robust', col, s, kinds):.3f}",
                         f"{w:.3f} ({wk})", f"{agg[('robust', col, s, 'all')][0]:.3f}",
                         f"{e['best']:.2f}", f"{e['recall']:.2f} / {e['precision']:.2f}"])
    return ct._render(head, rows, markdown)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    missing = [s for s in seeds if not (args.work / f"seed{s}" / "result.json").is_file()]
    if missing:
        print(f"no bench run of seed(s) {missing} in {args.work}", file=sys.stderr)
        return 2
    records = [r for s in seeds for r in seed_records(args.work / f"seed{s}")]
    print(f"combined scores on the harder bench, seeds {', '.join(map(str, seeds))}, normalize robust")
    print(table(records, args.markdown))
    shown = [r for r in records if r["column"] in SHOWN or r["column"].startswith("fuse:")]
    print(ct.event_table(shown, args.markdown))
    print(machine_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
