"""Matching a label's ``video_id`` or path to one scanned video (the rules are in
:mod:`cornermine.evaluation.labels`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import pandas as pd

from cornermine.corpus.meta import CorpusMeta
from cornermine.errors import LabelError

_MAX_LISTED = 5  # problems quoted in one error message


@dataclass(frozen=True)
class Video:
    """One scanned video, as the corpus metadata describes it (fps in frames/s)."""

    video_id: str
    path: str
    rel_path: str
    kind: str
    fps: float
    frame_count: int = 0  # as the container declares; 0 = unknown


def videos_from_meta(meta: CorpusMeta) -> list[Video]:
    """The videos of the corpus metadata as :class:`Video` records."""
    return [Video(v.video_id, v.path, v.rel_path, v.kind, float(v.source.fps), int(v.source.frame_count))
            for v in meta.videos]


def _parts(text: str) -> tuple[str, ...]:
    return tuple(p for p in PurePosixPath(text.replace("\\", "/")).parts if p not in ("/", "."))


class VideoMatcher:
    """Resolve a label's ``video_id`` or ``path`` to one scanned video.

    Order: an exact video_id; an exact absolute path (also after resolving a
    relative path against ``bases``); then a path suffix: the label's path
    components end the video's path or rel_path, or the video's rel_path ends
    the label's path (an archive that moved to another mount point).
    """

    def __init__(self, videos: list[Video], bases: list[Path]) -> None:
        self.videos = videos
        self.by_id = {v.video_id: v for v in videos}
        self.by_path = {str(Path(v.path)): v for v in videos}
        self.bases = bases

    def _exact(self, key: str) -> Video | None:
        p = Path(key)
        candidates = [p] if p.is_absolute() else [b / p for b in self.bases]
        for c in candidates:
            if str(c) in self.by_path:
                return self.by_path[str(c)]
            try:
                hit = self.by_path.get(str(c.resolve()))
            except OSError:
                hit = None
            if hit is not None:
                return hit
        return None

    def _suffix(self, key: str) -> list[Video]:
        kp = _parts(key)
        if not kp:
            return []
        hits = []
        for v in self.videos:
            vp, rp = _parts(v.path), _parts(v.rel_path)
            if vp[-len(kp):] == kp or rp[-len(kp):] == kp or (rp and kp[-len(rp):] == rp):
                hits.append(v)
        return hits

    def match(self, key: str) -> tuple[Video | None, list[Video]]:
        """(the video, []) on a unique match; (None, candidates) otherwise."""
        key = str(key).strip().rstrip("/\\")
        if key in self.by_id:
            return self.by_id[key], []
        exact = self._exact(key) if key else None
        if exact is not None:
            return exact, []
        hits = self._suffix(key)
        return (hits[0], []) if len(hits) == 1 else (None, hits)


def match_rows(df: pd.DataFrame, matcher: VideoMatcher, name: str) -> list[str]:
    """video_id per row; LabelError listing unknown and ambiguous references."""
    ids, unknown, ambiguous, cache = [], [], [], {}
    has_id, has_path = "video_id" in df.columns, "path" in df.columns
    for i, rec in enumerate(df.itertuples(index=False), start=1):
        vid = rec.video_id if has_id else None
        key = vid if isinstance(vid, str) and vid.strip() else (rec.path if has_path else None)
        if not isinstance(key, str) or not key.strip():
            raise LabelError(f"{name}: row {i} names no video (empty path/video_id)")
        if key not in cache:
            cache[key] = matcher.match(key)
        video, cands = cache[key]
        if video is None:
            (ambiguous if cands else unknown).append((i, key, cands))
            ids.append("")
        else:
            ids.append(video.video_id)
    if unknown or ambiguous:
        raise LabelError(_match_message(name, unknown, ambiguous, matcher.videos))
    return ids


def _match_message(name, unknown, ambiguous, videos) -> str:
    parts = []
    if unknown:
        keys = sorted({k for _, k, _ in unknown})
        rows = ", ".join(f"{k!r} (row {next(i for i, kk, _ in unknown if kk == k)})"
                         for k in keys[:_MAX_LISTED])
        more = f" and {len(keys) - _MAX_LISTED} more" if len(keys) > _MAX_LISTED else ""
        known = ", ".join(v.rel_path for v in videos[:3]) or "none"
        parts.append(f"{len(keys)} labelled video(s) are not in the scan: {rows}{more} "
                     f"(the scan has {len(videos)} video(s), e.g. {known})")
    if ambiguous:
        i, k, cands = ambiguous[0]
        parts.append(f"{k!r} (row {i}) matches {len(cands)} videos "
                     f"({', '.join(c.rel_path for c in cands[:3])}); give more of its path")
    return f"{name}: " + "; ".join(parts)
