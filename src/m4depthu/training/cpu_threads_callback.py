"""Training steps under the :class:`~m4depthu.cpu_threads.ThreadGovernor` (``cpu_threads: auto``)."""

from __future__ import annotations

import logging
import time
from typing import Any

import lightning as L
import torch

from m4depthu.cpu_threads import ThreadGovernor

log = logging.getLogger(__name__)


class ThreadGovernorCallback(L.Callback):
    """Times every training step (forward, backward, optimizer) and lets the governor choose the
    thread count of the next one. Validation and test run at whatever count the governor holds.
    Created by train.py only for CPU training (on a GPU the host threads are not the cost)."""

    def __init__(self) -> None:
        self.governor: ThreadGovernor | None = None
        self._started: float | None = None
        self._threads_before: int | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # After Lightning's own thread setting (under DDP on CPU: the process's share of the CPUs).
        self._threads_before = torch.get_num_threads()
        self.governor = ThreadGovernor().start()

    def on_train_batch_start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        self._started = time.perf_counter()

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if self.governor is not None and self._started is not None:
            self.governor.observe(time.perf_counter() - self._started)
        self._started = None

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.governor is not None and self.governor.history:
            changes = ", ".join(f"step {unit}: {count} ({why})" for unit, count, why in self.governor.history[-6:])
            log.info(
                "cpu_threads=auto: %d change(s) of the thread count, last: %s", len(self.governor.history), changes
            )
        # The test after fit (and whatever runs next in this process) starts from the count fit began with.
        if self._threads_before is not None:
            torch.set_num_threads(self._threads_before)
