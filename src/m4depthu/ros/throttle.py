"""At most one warning per cause per period (the node's skipped-frame warnings)."""

from __future__ import annotations

import time
from collections.abc import Callable


class Throttle:
    """``ready(cause)`` is True the first time and then once per ``period`` seconds for each cause."""

    def __init__(self, period: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = float(period)
        self._clock = clock
        self._last: dict[str, float] = {}

    def ready(self, cause: str) -> bool:
        now = self._clock()
        last = self._last.get(cause)
        if last is not None and now - last < self.period:
            return False
        self._last[cause] = now
        return True
