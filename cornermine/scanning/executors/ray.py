"""Scale-out on Ray: one actor per worker holds the models, videos are handed
out one at a time to whichever actor is free.

``address`` None starts a private local Ray instance for this run (or reuses
one this process already started); ``auto`` or ``ray://HOST:10001`` /
``HOST:6379`` joins an existing cluster. Each actor asks for one CPU, and for
one GPU when the cluster has GPUs and the segmenter is a network. OUT and the
videos must be visible under the same paths on every node (a shared
filesystem): actors write their tables straight into OUT with the store's
atomic writes, and only references and outcomes travel through Ray.

A video that fails on an actor comes back as an ordinary failed Outcome; an
actor that dies (e.g. killed by the OOM killer) fails its current video with
stage ``worker`` and is replaced. An actor that cannot even load the models
stops the run with that error.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence

from tqdm import tqdm

from cornermine.config import ScanOptions
from cornermine.errors import CornermineError, ModelError, UsageError
from cornermine.scanning.jobs import Job, Outcome, Task
from cornermine.scanning.worker import VideoWorker

log = logging.getLogger(__name__)

# Environment a worker needs to find the same models as the driver.
FORWARD_ENV = ("CORNERMINE_MODELS", "CORNERMINE_OFFLINE", "XDG_CACHE_HOME")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise UsageError("--executor ray needs Ray: pip install 'cornermine[ray]'") from None
    return ray


class RayWorker:
    """The actor: a VideoWorker built once on its node."""

    def __init__(self, job: Job, name: str, threads: int) -> None:
        self.worker = VideoWorker(job, threads=threads, name=name)

    def ready(self) -> str:
        return self.worker.name

    def run(self, task: Task) -> Outcome:
        return self.worker.run(task)


def _connect(ray, address: str | None) -> bool:
    """Join or start Ray; True if this call started it (and must shut it down)."""
    if ray.is_initialized():
        return False
    kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(**kw)
    except ConnectionError as exc:
        raise UsageError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    return True


def _actor_options(job: Job, resources: dict) -> dict:
    gpus = int(resources.get("GPU", 0))
    wants_gpu = gpus > 0 and job.cfg.segmenter != "none" and job.cfg.device != "cpu"
    env = {k: os.environ[k] for k in FORWARD_ENV if k in os.environ}
    opts: dict = {"num_cpus": 1, "max_restarts": 0}
    if wants_gpu:
        opts["num_gpus"] = 1
    if env:
        opts["runtime_env"] = {"env_vars": env}
    return opts


def _start_actors(ray, job: Job, n: int, opts: dict) -> list:
    cls = ray.remote(RayWorker)
    actors = [cls.options(**opts).remote(job, f"ray-{i}", 1) for i in range(n)]
    try:
        ray.get([a.ready.remote() for a in actors])
    except Exception as exc:  # noqa: BLE001 - any start failure is fatal for the run
        for a in actors:
            ray.kill(a)
        first = str(exc).strip().splitlines()
        cause = next((ln for ln in reversed(first) if "Error" in ln), first[-1] if first else "")
        raise ModelError(f"Ray workers could not start: {cause.strip()}") from None
    return actors


def run(job: Job, tasks: Sequence[Task], on_result: Callable[[Outcome], None],
        options: ScanOptions, *, models: tuple | None = None) -> None:
    """Process ``tasks`` on Ray actors at ``options.address``; ``options.workers`` 0 means
    one per GPU, else one per CPU. ``models`` (the driver's) are not shipped: every actor
    loads its own."""
    if not tasks:
        return
    ray = _import_ray()
    started = _connect(ray, options.address)
    workers, progress = options.workers, bool(options.progress)
    actors: list = []
    try:
        resources = ray.cluster_resources()
        opts = _actor_options(job, resources)
        auto = int(resources.get("GPU", 0)) if "num_gpus" in opts else int(resources.get("CPU", 1))
        n = max(1, min(workers or auto, len(tasks)))
        log.info("ray: %d worker(s) on %s", n, {k: v for k, v in resources.items()
                                               if k in ("CPU", "GPU")})
        actors = _start_actors(ray, job, n, opts)
        _dispatch(ray, actors, list(tasks), on_result, progress, job, opts)
    finally:
        for a in actors:
            ray.kill(a)
        if started:
            ray.shutdown()


def _dispatch(ray, actors: list, tasks: list[Task], on_result, progress: bool, job: Job,
              opts: dict) -> None:
    queue = iter(tasks)
    pending: dict = {}

    def submit(actor) -> None:
        task = next(queue, None)
        if task is not None:
            pending[actor.run.remote(task)] = (actor, task)

    for a in actors:
        submit(a)
    with tqdm(total=len(tasks), desc="videos", unit="video", disable=not progress) as bar:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                actor, task = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except CornermineError:
                    raise
                except Exception as exc:  # noqa: BLE001 - a dead actor fails only its video
                    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
                    outcome = Outcome(task.ref.video_id, False, stage="worker",
                                      reason=f"Ray worker failed: {reason}")
                    ray.kill(actor)
                    actors.remove(actor)
                    actor = _start_actors(ray, job, 1, opts)[0]
                    actors.append(actor)
                on_result(outcome)
                bar.update()
                submit(actor)
