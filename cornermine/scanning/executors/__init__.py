"""Executors: run a scan's tasks somewhere and report each outcome.

Every executor is a function with one signature::

    run(job, tasks, on_result, *, models=None, progress=False, address=None, workers=0)

job: a :class:`cornermine.scanning.worker.Job` (OUT, config, config hash, checkpoint
size); tasks: :class:`cornermine.scanning.worker.Task` s, one per video; on_result is
called in the driver process with each :class:`cornermine.scanning.worker.Outcome`,
in completion order, and may raise to stop the run (a full disk does).
Workers write their tables straight into OUT with the store's atomic writes;
only references and outcomes cross process boundaries, never frames or rows.

``local`` runs one worker in this process and reuses the driver's models;
``ray`` runs one actor per worker on a Ray cluster (``pip install cornermine[ray]``).
"""

from __future__ import annotations

from cornermine.scanning.executors import local, ray

EXECUTORS = {"local": local.run, "ray": ray.run}

__all__ = ["EXECUTORS"]
