"""What crosses from a scan's driver to its workers and back: plain frozen dataclasses,
small enough for Ray to pickle (only references and outcomes travel, never frames or rows).

A :class:`Job` is what every worker of one scan shares, a :class:`Task` one video to
process, an :class:`Outcome` what came of it.
"""

from __future__ import annotations

from dataclasses import dataclass

from cornermine.config import FLUSH_FRAMES, ScanConfig
from cornermine.video.discover import VideoRef

# Stages whose failures depend only on the file's bytes and the config: an
# unchanged file that failed there is not retried (unless --retry-failed).
# A video with no more frames than --history: not a failure, an outcome of its own.
TOO_SHORT_STAGE = "too_short"
INPUT_STAGES = frozenset({"open", "decode", TOO_SHORT_STAGE})


@dataclass(frozen=True)
class Job:
    """What every worker of one scan shares: OUT, the configuration (which carries its hash
    and the model fingerprints the driver resolved; a worker whose models differ refuses)
    and the frames per committed part (``--checkpoint-frames``)."""

    out: str
    cfg: ScanConfig
    flush_frames: int = FLUSH_FRAMES


@dataclass(frozen=True)
class Task:
    """One video to process: only its reference and fingerprint cross processes."""

    ref: VideoRef
    fingerprint: dict


@dataclass(frozen=True)
class Outcome:
    """The result of one task. ``ok`` False: ``stage``/``reason`` say why.
    ``disk_full`` True: the output device is full and the scan must stop.
    ``seconds`` is wall time."""

    video_id: str
    ok: bool
    frames: int = 0
    scored_frames: int = 0
    seconds: float = 0.0
    stage: str = ""
    reason: str = ""
    disk_full: bool = False
    worker: str = ""
