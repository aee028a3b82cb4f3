"""How many CPU threads torch uses, chosen from what the machine can give now.

Why: torch's intra-op parallel regions (OpenMP) end at a barrier. When other processes keep the
cores busy, one of our threads is often descheduled and the others wait for it at every barrier,
hundreds of times per frame; a frame beside two busy processes on 2 cores then takes many times its
quiet time, where one thread only loses its fair share (docs/performance.md, "Beside other
processes"). The best count therefore depends on the load, which changes while a robot runs.

:class:`ThreadGovernor` measures instead of guessing: it times the units of work it is told about
(streamed frames, training steps), tries the other thread counts now and then, and keeps the
fastest. Quiet, it settles on all CPUs and its probes cost under 2 % (a probe is ``window``
units at another count every ``probe_every`` units); under load it moves to fewer threads within a
few units. Only the thread count changes: results are the same up to floating-point summation order.

``cpu_threads`` option of train.py, eval.py, predict.py and the Predictor: ``auto`` (this governor),
an integer (``torch.set_num_threads``, fixed), or ``torch`` (leave torch's own default alone).
"""

from __future__ import annotations

import statistics
from collections import deque
from collections.abc import Callable

import torch

from m4depthu.errors import UserError

#: The ``cpu_threads`` of train.py, eval.py, predict.py, the Predictor and the ROS node where none
#: is given (conf/*.yaml state the same value: tests/test_option_defaults.py).
DEFAULT_CPU_THREADS: str = "auto"


def candidate_counts(cpus: int) -> tuple[int, ...]:
    """Thread counts worth trying on ``cpus`` CPUs, largest first: all, half, one (deduplicated)."""
    return tuple(sorted({cpus, max(1, cpus // 2), 1}, reverse=True))


class ThreadGovernor:
    """Keeps torch's intra-op thread count at the fastest of :func:`candidate_counts` for the load now.

    Call :meth:`observe` with the wall time (seconds) of each unit of comparable work (every unit
    the same kind: frames of one resolution, training steps of one batch shape).

    Policy: settled at one count, it compares the median of its last ``window`` units with a
    reference (the median when that count was chosen, then a slow moving average of the medians).
    It probes the other counts (``window`` units each) after the warm-up, when the median grows
    beyond ``slowdown`` x the reference (the load came), and every ``probe_every`` units (the load
    may have gone). A probed count whose first unit takes
    over ``abort_ratio`` x the settled median is dropped at once, so that trying a collapsing count
    costs one unit, not ``window``. After a probe it settles at the count with the lowest median,
    except that a count below the largest must be at least ``switch_margin`` faster than the
    largest: on a quiet VM the unit times of two counts overlap (64x64 training steps: 2 threads
    0.47-0.62 s, 1 thread 0.53-0.81 s), and a lucky window of the slower count kept it for the
    next ``probe_every`` units (a default run lost 3 minutes so); a load that makes fewer threads
    worth it makes them far faster than that, and once it has gone the largest count is back at
    the next probe even where the two are about equal.

    Args:
        counts: thread counts to choose from (default: torch's current count, half of it, one; so an
            ``OMP_NUM_THREADS`` the user set, or Lightning's per-process share under DDP, is the most).
        warmup: first units ignored (allocation, caches).
        window: units per median.
        probe_every: settled units between two periodic probes.
        slowdown: median / reference ratio that starts a probe at once.
        abort_ratio: see above.
        switch_margin: relative gain over the largest count a smaller one needs (0.1 = 10 %).
        set_threads: how to apply a count (default ``torch.set_num_threads``; tests pass a recorder).
    """

    def __init__(
        self,
        counts: tuple[int, ...] | None = None,
        *,
        warmup: int = 2,
        window: int = 3,
        probe_every: int = 150,
        slowdown: float = 1.6,
        abort_ratio: float = 2.0,
        switch_margin: float = 0.1,
        set_threads: Callable[[int], None] = torch.set_num_threads,
    ) -> None:
        self.counts = tuple(int(c) for c in counts) if counts else candidate_counts(torch.get_num_threads())
        if not self.counts or any(c < 1 for c in self.counts):
            raise ValueError(f"thread counts must be positive integers, got {counts!r}")
        if warmup < 0 or window < 1 or probe_every < 1 or slowdown <= 1.0 or abort_ratio <= 1.0:
            raise ValueError("need warmup >= 0, window >= 1, probe_every >= 1, slowdown > 1 and abort_ratio > 1")
        if not 0.0 <= switch_margin < 1.0:
            raise ValueError(f"switch_margin must lie in [0, 1), got {switch_margin}")
        self.warmup, self.window, self.probe_every = warmup, window, probe_every
        self.slowdown, self.abort_ratio, self.switch_margin = slowdown, abort_ratio, switch_margin
        self._set_threads = set_threads
        self.current = self.counts[0]
        self._recent: dict[int, deque[float]] = {c: deque(maxlen=window) for c in self.counts}
        self._reference: float | None = None  # see the policy above
        self._seen = 0
        self._since_probe = 0
        self._to_probe: list[int] = []
        self._home: int | None = None  # count the running probe started from (None: settled)
        self._probed = False
        #: (unit index, new count, reason) of every change of count, for logs and benches.
        self.history: list[tuple[int, int, str]] = []

    def start(self) -> "ThreadGovernor":
        """Apply the first count (the largest)."""
        self._set_threads(self.current)
        return self

    @property
    def probing(self) -> bool:
        return self._home is not None

    def _apply(self, count: int, reason: str) -> None:
        if count != self.current:
            self.current = count
            self._set_threads(count)
            self.history.append((self._seen, count, reason))

    def _median(self, count: int) -> float | None:
        values = self._recent[count]
        return statistics.median(values) if len(values) == self.window else None

    def _begin_probe(self, reason: str) -> None:
        self._probed = True
        self._home = self.current
        self._to_probe = [c for c in self.counts if c != self.current]
        self._next_probe(reason)

    def _next_probe(self, reason: str) -> None:
        if not self._to_probe:
            self._settle()
            return
        count = self._to_probe.pop(0)
        self._recent[count].clear()
        self._apply(count, reason)

    def _settle(self) -> None:
        medians = {c: m for c in self.counts if (m := self._median(c)) is not None}
        best = min(medians, key=medians.__getitem__) if medians else self._home
        largest = max(self.counts)
        if largest in medians and best != largest and medians[best] > (1.0 - self.switch_margin) * medians[largest]:
            best = largest  # not clearly faster: the counts' noise, not a load
        self._home = None
        self._apply(best, "fastest in probe")
        self._reference = medians.get(best)
        self._since_probe = 0

    def observe(self, seconds: float) -> None:
        """Record one unit of work done at the current count; may change the count for the next unit."""
        self._seen += 1
        if self._seen <= self.warmup:
            return
        seconds = float(seconds)
        self._recent[self.current].append(seconds)
        if self.probing:
            home_median = self._median(self._home)
            if (
                home_median is not None
                and len(self._recent[self.current]) == 1
                and seconds > self.abort_ratio * home_median
            ):
                self._recent[self.current].clear()  # clearly worse: not worth a full window
                self._next_probe("probe")
            elif self._median(self.current) is not None:
                self._next_probe("probe")
            return
        median = self._median(self.current)
        if median is None:
            return
        self._since_probe += 1
        if not self._probed and len(self.counts) > 1:
            self._begin_probe("first probe")
        elif self._reference is None:
            self._reference = median
        elif median > self.slowdown * self._reference:
            self._begin_probe("slowdown")
        elif self._since_probe >= self.probe_every:
            self._begin_probe("periodic probe")
        else:
            # Follow slow drifts; a sudden collapse (the load came) still stands out. A minimum
            # here would ratchet down to the luckiest window and turn noise into probes.
            self._reference += 0.1 * (median - self._reference)


class CpuThreadsError(UserError, ValueError):
    """A ``cpu_threads`` value that is none of auto, torch or a positive integer."""


def parse_cpu_threads(option: str | int | None) -> str | int:
    """``"auto"``, ``"torch"`` (also for None) or a positive ``int``; raises :class:`CpuThreadsError`."""
    if option is None or option in ("auto", "torch"):
        return option or "torch"
    try:
        count = int(option)
    except (TypeError, ValueError):
        count = 0
    if count < 1 or str(option).strip() != str(count):
        raise CpuThreadsError(f"cpu_threads={option!r}: use auto, torch, or a positive number of threads")
    return count


def configure_cpu_threads(option: str | int | None) -> ThreadGovernor | None:
    """Apply a ``cpu_threads`` option: ``"auto"`` → a started :class:`ThreadGovernor` (returned),
    an integer → ``torch.set_num_threads`` (None returned), ``"torch"``/None → nothing.

    Raises:
        CpuThreadsError: any other value (the message names it).
    """
    option = parse_cpu_threads(option)
    if option == "torch":
        return None
    if option == "auto":
        return ThreadGovernor().start()
    torch.set_num_threads(option)
    return None


def threads_for_device(option: str | int | None, device: torch.device | str) -> ThreadGovernor | None:
    """:func:`configure_cpu_threads` where the network runs on the CPU; on a GPU only a fixed count
    is applied (the host threads only feed the GPU there, and no governor is needed)."""
    option = parse_cpu_threads(option)
    if torch.device(device).type == "cpu":
        return configure_cpu_threads(option)
    if isinstance(option, int):
        torch.set_num_threads(option)
    return None
