"""Scale-out on Ray: one actor per worker holds the models, videos are handed
out one at a time to whichever actor is free.

``address`` None starts a private local Ray instance for this run (or reuses
one this process already started); ``auto`` or ``ray://HOST:10001`` /
``HOST:6379`` joins an existing cluster. Each actor asks for one CPU, and for
one GPU when the cluster has GPUs and the segmenter is a network. OUT and the
videos must be visible under the same paths on every node (a shared
filesystem): actors write their tables straight into OUT with the store's
atomic writes, and only references and outcomes travel through Ray.

Faults. A video that fails on an actor comes back as an ordinary failed Outcome.
An actor that dies under its video (its process killed, its node lost) puts the
video back at the head of the queue, for any live actor, up to ``RETRIES`` more
times (it resumes from its committed parts); after that the video is recorded as
failed at stage ``worker``. The dead actor is replaced by a new one, whose CPU (and
GPU) must be reserved, as a placement group, within ``PLACEMENT_TIMEOUT_S``: one
that is not (its CPU went with a lost node) is given up and the scan goes on with a
smaller pool; with no actor left it stops with a :class:`~cornermine.errors.ClusterError`. The retries are the
executor's, not Ray's ``max_restarts``/``max_task_retries`` (both 0 here): Ray
restarts an actor where it was and retries the task on that same actor, which
after a lost node waits for a CPU that no longer exists, while a video put back
in the queue runs on whichever actor is still alive. An actor that cannot load the
models stops the run with that error.
"""

from __future__ import annotations

import logging
import os
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from cornermine.config import ScanOptions
from cornermine.errors import ClusterError, CornermineError, ModelError, UsageError
from cornermine.scanning.jobs import Job, Outcome, Task
from cornermine.scanning.worker import VideoWorker

log = logging.getLogger(__name__)

# Environment a worker needs to find the same models as the driver.
FORWARD_ENV = ("CORNERMINE_MODELS", "CORNERMINE_OFFLINE", "XDG_CACHE_HOME")
RETRIES = 2  # a video whose actor dies is run at most 1 + RETRIES times
PLACEMENT_TIMEOUT_S = 60.0  # seconds a new worker may wait for its CPU (and GPU) on the cluster
_POLL_S = 1.0  # how often the driver looks at actors still waiting to be placed


def _import_ray():
    try:
        import ray
    except ImportError:
        raise UsageError("--executor ray needs Ray: pip install 'cornermine[ray]'") from None
    return ray


class RayWorker:
    """The actor: a VideoWorker built once on its node, by ``load`` (so that a model that
    does not load comes back as that error, not as a dead actor)."""

    def __init__(self) -> None:
        self.worker: VideoWorker | None = None

    def load(self, job: Job, name: str, threads: int) -> str:
        self.worker = VideoWorker(job, threads=threads, name=name)
        return name

    def run(self, task: Task) -> Outcome:
        if self.worker is None:  # the driver calls load() first; this is a bug if it did not
            raise RuntimeError("RayWorker.run() before load()")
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
    # No restarts by Ray: the executor replaces a dead actor where there is room (see above).
    opts: dict = {"num_cpus": 1, "max_restarts": 0, "max_task_retries": 0}
    if wants_gpu:
        opts["num_gpus"] = 1
    if env:
        opts["runtime_env"] = {"env_vars": env}
    return opts


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else repr(exc)


def _start_error(exc: BaseException) -> ModelError:
    lines = str(exc).strip().splitlines()
    cause = next((ln for ln in reversed(lines) if "Error" in ln), lines[-1] if lines else "")
    return ModelError(f"Ray workers could not start: {cause.strip()}")


@dataclass(eq=False)
class _Slot:
    """One worker of the pool: its placement group (the CPU, and GPU, reserved for it), then
    its actor. ``deadline`` (monotonic seconds) until the group is placed, then None;
    ``ready`` once the actor's models are loaded; ``task`` the video it runs."""

    group: Any
    name: str
    deadline: float | None
    actor: Any = None
    ready: bool = False
    task: Task | None = None


class _Pool:
    """The scan's workers and the Ray calls in flight on them, keyed by object ref.

    Each worker's resources are reserved first, as a placement group of one bundle: its
    ``ready()`` tells a placement that does not come (no node has room) apart from an actor
    process that is slow to start or to load its models, which are not timed."""

    def __init__(self, ray, job: Job, opts: dict) -> None:
        from ray.util import placement_group, remove_placement_group
        from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

        self.ray, self.job, self.opts = ray, job, opts
        self.reserve, self.release = placement_group, remove_placement_group
        self.in_group = PlacementGroupSchedulingStrategy
        self.bundle = {"CPU": opts["num_cpus"], **({"GPU": opts["num_gpus"]} if "num_gpus" in opts else {})}
        self.cls = ray.remote(RayWorker)
        self.slots: list[_Slot] = []
        self.calls: dict[Any, tuple[str, _Slot]] = {}
        self.started = 0

    def start(self) -> None:
        group = self.reserve([self.bundle])
        slot = _Slot(group, f"ray-{self.started}", time.monotonic() + PLACEMENT_TIMEOUT_S)
        self.started += 1
        self.slots.append(slot)
        self.calls[group.ready()] = ("placed", slot)

    def load(self, slot: _Slot) -> None:
        slot.deadline = None
        strategy = self.in_group(slot.group, placement_group_bundle_index=0)
        slot.actor = self.cls.options(**self.opts, scheduling_strategy=strategy).remote()
        self.calls[slot.actor.load.remote(self.job, slot.name, 1)] = ("loaded", slot)

    def give(self, slot: _Slot, task: Task) -> None:
        slot.task = task
        self.calls[slot.actor.run.remote(task)] = ("ran", slot)

    def drop(self, slot: _Slot) -> None:
        for ref in [r for r, (_, s) in self.calls.items() if s is slot]:
            del self.calls[ref]
        if slot.actor is not None:
            self.ray.kill(slot.actor)
        self.release(slot.group)
        self.slots.remove(slot)

    def idle(self) -> list[_Slot]:
        return [s for s in self.slots if s.ready and s.task is None]

    def busy(self) -> bool:
        return any(s.task is not None for s in self.slots)

    def unplaced(self, now: float) -> list[_Slot]:
        """Workers whose resources are still not reserved past their deadline."""
        return [s for s in self.slots if s.deadline is not None and now > s.deadline]

    def close(self) -> None:
        for slot in list(self.slots):
            self.drop(slot)


def run(job: Job, tasks: Sequence[Task], on_result: Callable[[Outcome], None],
        options: ScanOptions, *, models: tuple | None = None) -> None:
    """Process ``tasks`` on Ray actors at ``options.address``; ``options.workers`` 0 means
    one per GPU, else one per CPU. ``models`` (the driver's) are not shipped: every actor
    loads its own."""
    if not tasks:
        return
    ray = _import_ray()
    started = _connect(ray, options.address)
    pool = None
    try:
        resources = ray.cluster_resources()
        opts = _actor_options(job, resources)
        auto = int(resources.get("GPU", 0)) if "num_gpus" in opts else int(resources.get("CPU", 1))
        n = max(1, min(options.workers or auto, len(tasks)))
        log.info("ray: %d worker(s) on %s", n, {k: v for k, v in resources.items()
                                               if k in ("CPU", "GPU")})
        pool = _Pool(ray, job, opts)
        for _ in range(n):
            pool.start()
        with tqdm(total=len(tasks), desc="videos", unit="video",
                  disable=not options.progress) as bar:
            _Dispatch(pool, tasks, on_result, bar.update).loop()
    finally:
        if pool is not None:
            pool.close()
        if started:
            ray.shutdown()


class _Dispatch:
    """Hands the queue's videos to free actors and books what comes back."""

    def __init__(self, pool: _Pool, tasks: Sequence[Task], on_result: Callable[[Outcome], None],
                 advance: Callable[[], object]) -> None:
        self.pool, self.ray = pool, pool.ray
        self.queue: deque[Task] = deque(tasks)
        self.tries: Counter[str] = Counter()
        self.on_result, self.advance = on_result, advance
        self.done = 0

    def loop(self) -> None:
        pool = self.pool
        while self.queue or pool.busy():
            if not pool.slots or not pool.calls:
                raise self._stranded()
            ready, _ = self.ray.wait(list(pool.calls), num_returns=1, timeout=_POLL_S)
            for ref in ready:
                if ref in pool.calls:  # not dropped with its actor meanwhile
                    kind, slot = pool.calls.pop(ref)
                    getattr(self, f"_{kind}")(ref, slot)
            for slot in pool.unplaced(time.monotonic()):
                pool.drop(slot)
                log.warning("a Ray worker could not be placed within %.0f s (free: %s); going "
                            "on with %d worker(s)", PLACEMENT_TIMEOUT_S, self._free(),
                            len(pool.slots), extra={"event": "worker_unplaced"})
            for slot in pool.idle():
                if self.queue:
                    pool.give(slot, self.queue.popleft())

    def _placed(self, ref, slot: _Slot) -> None:
        self.ray.get(ref)
        self.pool.load(slot)

    def _loaded(self, ref, slot: _Slot) -> None:
        try:
            self.ray.get(ref)
        except self.ray.exceptions.RayActorError as exc:
            log.warning("a Ray worker died before it started: %s", _first_line(exc))
            self.pool.drop(slot)
            return
        except Exception as exc:  # noqa: BLE001 - models that do not load stop the run
            raise _start_error(exc) from None
        slot.ready = True

    def _ran(self, ref, slot: _Slot) -> None:
        task, slot.task = slot.task, None
        if task is None:
            raise RuntimeError("a Ray call came back from an actor that had no video")
        try:
            outcome = self.ray.get(ref)
        except CornermineError:
            raise
        except self.ray.exceptions.RayActorError as exc:
            self._lost(slot, task, _first_line(exc))
            return
        except Exception as exc:  # noqa: BLE001 - an unexpected error fails only its video
            outcome = self._failed(task, f"Ray worker failed: {_first_line(exc)}")
            self.pool.drop(slot)  # its state is unknown after that: a fresh one takes its place
            if self.queue:
                self.pool.start()
        self._book(outcome)

    def _lost(self, slot: _Slot, task: Task, reason: str) -> None:
        """The actor under ``task`` died: the video goes back to the queue (or, out of
        retries, is booked as failed) and a new actor takes the dead one's place."""
        vid = task.ref.video_id
        self.tries[vid] += 1
        self.pool.drop(slot)
        if self.tries[vid] <= RETRIES:
            log.warning("Ray worker %s died under %s (%s); retry %d of %d", slot.name,
                        task.ref.path, reason, self.tries[vid], RETRIES,
                        extra={"event": "video_retried", "video_id": vid})
            self.queue.appendleft(task)
        else:
            self._book(self._failed(task, f"Ray worker died {self.tries[vid]} times under it: "
                                          f"{reason}"))
        if self.queue:
            self.pool.start()

    def _failed(self, task: Task, reason: str) -> Outcome:
        return Outcome(task.ref.video_id, False, stage="worker", reason=reason)

    def _book(self, outcome: Outcome) -> None:
        self.on_result(outcome)
        self.done += 1
        self.advance()

    def _free(self) -> str:
        free = self.ray.available_resources()
        return ", ".join(f"{k} {free.get(k, 0):g}" for k in ("CPU", "GPU"))

    def _stranded(self) -> ClusterError:
        return ClusterError(
            f"no Ray worker left and none could be placed within {PLACEMENT_TIMEOUT_S:.0f} s "
            f"(free: {self._free()}; a node lost?): {len(self.queue)} video(s) not scanned; "
            f"the {self.done} done are kept, run the scan again when the cluster has room")
