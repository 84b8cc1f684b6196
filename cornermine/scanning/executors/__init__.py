"""Executors: run a scan's tasks somewhere and report each outcome.

Every executor is a function with one signature::

    run(job, tasks, on_result, options, *, models=None)

job: a :class:`cornermine.scanning.jobs.Job` (OUT, the config that carries its hash,
checkpoint size); tasks: :class:`cornermine.scanning.jobs.Task` s, one per video; on_result
is called in the driver process with each :class:`cornermine.scanning.jobs.Outcome`,
in completion order, and may raise to stop the run (a full disk does); options: the
scan's :class:`cornermine.config.ScanOptions` (``progress`` resolved to a bool; ``address``
and ``workers`` are Ray's).
Workers write their tables straight into OUT with the store's atomic writes;
only references and outcomes cross process boundaries, never frames or rows.

``local`` runs one worker in this process and reuses the driver's models;
``ray`` runs one actor per worker on a Ray cluster (``pip install cornermine[ray]``).
"""

from __future__ import annotations

from cornermine.scanning.executors import local, ray

EXECUTORS = {"local": local.run, "ray": ray.run}  # keys: cornermine.config.EXECUTOR_NAMES

__all__ = ["EXECUTORS"]
