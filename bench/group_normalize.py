"""What does ``normalize --group-by`` cost over a large archive, against per video?

Builds N synthetic score tables (``incremental_rerun.build``: 100 folders of 100
drives by default, 20 frames each) and times ``cornermine.api.normalize``:

1. robust per video (the default), a full build;
2. robust grouped by folder, cold: every group's median/MAD streamed from its tables;
3. the same rebuilt with nothing changed (``force``): groups from the cache, the
   corpus rewritten;
4. after one table of one folder is rewritten (new mtime): that group only is re-read;
5. robust-causal grouped by folder (one pass over each group in order), and per video.

Usage: python bench/group_normalize.py [--videos 2000] [--frames 20] [--dir DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from incremental_rerun import build, machine  # noqa: E402

from cornermine.api import normalize
from cornermine.corpus import extremes as group_corpus
from cornermine.store.tables import video_tables


def timed(label: str, fn) -> float:
    t0 = time.perf_counter()
    meta = fn()
    dt = time.perf_counter() - t0
    groups = f"{len(meta.groups)} groups" if meta.groups is not None else "per video"
    print(f"{label:<58} {dt:7.2f} s   {meta.n_videos} videos, {groups}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    args = ap.parse_args()
    work = Path(args.dir or tempfile.mkdtemp(prefix="cm_group_"))
    root, out = work / "archive", work / "out"
    print(machine())
    t0 = time.perf_counter()
    build(root, out, args.videos, args.frames)
    print(f"built {args.videos} tables of {args.frames} frames in {time.perf_counter() - t0:.1f} s")
    reads = []
    real = group_corpus.one_group
    group_corpus.one_group = lambda mode, paths, *a: reads.append(len(paths)) or real(mode, paths, *a)
    try:
        timed("robust per video (full build)", lambda: normalize(out, force=True, mode="robust", group_by="video"))
        timed("robust grouped by folder, cold", lambda: normalize(out, force=True, group_by="folder"))
        print(f"  groups computed: {len(reads)}, tables read for them: {sum(reads)}")
        reads.clear()
        timed("same, nothing changed (force: corpus rewritten)", lambda: normalize(out, force=True))
        print(f"  groups computed: {len(reads)}")
        reads.clear()
        one = video_tables(out)[0]
        st = one.stat()
        os.utime(one, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
        timed("one table rewritten (new mtime)", lambda: normalize(out))
        print(f"  groups computed: {len(reads)}, tables read for them: {sum(reads)}")
        timed("robust-causal grouped by folder", lambda: normalize(out, force=True, mode="robust-causal"))
        timed("robust-causal per video", lambda: normalize(out, force=True, group_by="video"))
    finally:
        group_corpus.one_group = real
        if args.dir is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
