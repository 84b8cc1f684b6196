"""Run an iterator in a background thread, a bounded number of items ahead.

Decoding (FFmpeg, OpenCV resize) and inference (torch, OpenVINO, DIS) release the GIL, so a
decode thread that stays ``depth`` chunks ahead overlaps the two on a multi-core machine
while memory stays flat: at most ``depth`` items wait in the queue (plus one being made).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import TypeVar

T = TypeVar("T")
_DONE = object()


class _Raised:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def prefetch(items: Iterator[T], depth: int = 2) -> Iterator[T]:
    """Yield what ``items`` yields, produced ahead in a daemon thread.

    An exception raised by ``items`` is re-raised here, at the position where it
    happened. Closing the generator early (break, error) stops the thread after
    at most the item it is making.
    """
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def put(obj) -> bool:
        while not stop.is_set():
            try:
                q.put(obj, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in items:
                if not put(item):
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            put(_Raised(exc))
            return
        put(_DONE)

    thread = threading.Thread(target=work, name="cornermine-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            obj = q.get()
            if obj is _DONE:
                return
            if isinstance(obj, _Raised):
                raise obj.exc
            yield obj
    finally:
        stop.set()
        thread.join(timeout=5)
