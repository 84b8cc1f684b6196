"""The default executor: one worker in this process, videos one after another."""

from __future__ import annotations

from typing import Callable, Sequence

from tqdm import tqdm

from cornermine.scanning.worker import Job, Outcome, Task, VideoWorker


def run(job: Job, tasks: Sequence[Task], on_result: Callable[[Outcome], None], *,
        models: tuple | None = None, progress: bool = False, address: str | None = None,
        workers: int = 0) -> None:
    """Process ``tasks`` in order with the driver's ``models``; ``address`` and
    ``workers`` are accepted for the common signature and ignored."""
    if not tasks:
        return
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
