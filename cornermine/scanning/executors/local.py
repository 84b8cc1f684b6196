"""The default executor: one worker in this process, videos one after another."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from tqdm import tqdm

from cornermine.config import ScanOptions
from cornermine.scanning.jobs import Job, Outcome, Task
from cornermine.scanning.worker import VideoWorker


def run(job: Job, tasks: Sequence[Task], on_result: Callable[[Outcome], None],
        options: ScanOptions, *, models: tuple | None = None) -> None:
    """Process ``tasks`` in order with the driver's ``models``; of ``options`` only
    ``progress`` counts here (``address`` and ``workers`` are Ray's)."""
    if not tasks:
        return
    progress = bool(options.progress)
    worker = VideoWorker(job, models=models)
    with tqdm(total=len(tasks), desc="videos", unit="video", disable=not progress,
              position=0) as vbar:
        for task in tasks:
            vbar.set_postfix_str(task.ref.rel_path[-40:])
            with tqdm(desc=task.ref.rel_path[-30:], unit="frame", disable=not progress,
                      position=1, leave=False) as fbar:
                outcome = worker.run(task, on_frames=fbar.update)
            on_result(outcome)
            vbar.update()
