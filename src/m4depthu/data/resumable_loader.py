"""A training DataLoader that Lightning can resume in the middle of an epoch.

Everything random about a training batch is a pure function of ``(seed, epoch, index)``
(``WindowSampler`` order, window offsets, augmentations), so the only state to keep is how far
into the epoch the loader got. Lightning stores ``state_dict()`` in every checkpoint of a loader
that has one and hands it back through ``load_state_dict()`` on resume; the next iteration of the
same epoch then starts at the following batch, and a run killed at any step continues as if it
had never stopped.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from torch.utils.data import DataLoader

from m4depthu.data.windows import WindowSampler


class ResumableDataLoader(DataLoader):
    """``DataLoader`` with Lightning's ``state_dict`` / ``load_state_dict`` (exact over a ``WindowSampler``).

    The state is ``{"epoch": e, "batches": n}``: n batches of epoch e were handed out. Lightning
    iterates its training loader without prefetching when the length is known (here), so handed
    out means trained on.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._epoch = -1
        self._batches = 0
        self._resume: dict[str, int] | None = None

    def state_dict(self) -> dict[str, int]:
        return {"epoch": int(self._epoch), "batches": int(self._batches)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not {"epoch", "batches"} <= set(state):
            raise ValueError(f"not a ResumableDataLoader state: keys {sorted(state)}")
        self._resume = {"epoch": int(state["epoch"]), "batches": int(state["batches"])}

    def __iter__(self) -> Iterator[Any]:
        return self._batches_of_epoch()

    def _batches_of_epoch(self) -> Iterator[Any]:
        # A generator: nothing below runs before the first batch is asked for, so an iterator that
        # Lightning creates and drops does not consume the resume point.
        sampler = self.sampler
        # Another sampler (Lightning swaps in a sequential one for overfit_batches) has no epoch
        # to resume in: it restarts from its first batch.
        resumable = isinstance(sampler, WindowSampler) and self.batch_size is not None
        epoch, skip = (int(sampler.epoch), 0) if resumable else (-1, 0)
        if resumable and self._resume is not None and self._resume["epoch"] == epoch:
            skip = min(self._resume["batches"], len(self))
            sampler.skip_next(skip * int(self.batch_size))
        self._resume = None
        self._epoch, self._batches = epoch, skip
        for batch in super().__iter__():
            self._batches += 1
            yield batch
