"""Progress of a long step: a tqdm bar on a terminal, else one log line per finished item.

Cron and CI runs have no terminal; there the same progress reaches the log (INFO, or a
JSON line under ``--log-format json``) instead of a bar nobody sees.
"""

from __future__ import annotations

import logging

from tqdm import tqdm

log = logging.getLogger("cornermine")


class Progress:
    """Count finished items of one step.

    ``bar`` True draws a tqdm bar on stderr; False logs ``"<desc> i/total: <item>"`` at
    INFO for each finished item (``event`` names it in JSON logs).
    """

    def __init__(self, total: int, desc: str, unit: str, *, bar: bool, event: str) -> None:
        self.total, self.desc, self.event, self.count = total, desc, event, 0
        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False) if bar else None

    def done(self, item: str, n: int = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)
        else:
            log.info("%s %d/%d: %s", self.desc, self.count, self.total, item,
                     extra={"event": self.event, "item": item, "done": self.count,
                            "total": self.total})

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
