"""Evaluation sharding under DDP that keeps streams intact.

Streaming evaluation carries a temporal state from frame to frame, so a rank must receive whole
trajectories, in order. ``StreamShardSampler`` gives each rank a contiguous run of whole groups
(trajectories for the test stream, windows for validation) and never pads or repeats an item, so
metrics reduced across ranks count every frame exactly once.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch.distributed as dist
from torch.utils.data import Sampler


def contiguous_shards(group_sizes: Sequence[int], num_replicas: int) -> list[range]:
    """Split items (grouped, in order) into ``num_replicas`` contiguous ranges of whole groups,
    balanced by item count. Returns one ``range`` of item indices per rank (possibly empty)."""
    total = sum(group_sizes)
    bounds, start, taken, rank = [], 0, 0, 0
    for size in group_sizes:
        taken += size
        # Close the current shard once it reaches its fair share of the items.
        if rank < num_replicas - 1 and taken >= total * (rank + 1) / num_replicas:
            bounds.append(range(start, taken))
            start, rank = taken, rank + 1
    bounds.append(range(start, total))
    bounds.extend(range(total, total) for _ in range(num_replicas - len(bounds)))
    return bounds


class StreamShardSampler(Sampler[int]):
    """This rank's contiguous share of whole groups (rank/world size from torch.distributed)."""

    def __init__(
        self,
        group_sizes: Sequence[int],
        num_replicas: int | None = None,
        rank: int | None = None,
        frames_per_item: int = 1,
    ) -> None:
        distributed = dist.is_available() and dist.is_initialized()
        self.num_replicas = num_replicas if num_replicas is not None else (dist.get_world_size() if distributed else 1)
        self.rank = rank if rank is not None else (dist.get_rank() if distributed else 0)
        self.indices = contiguous_shards(list(group_sizes), self.num_replicas)[self.rank]
        #: Stream position of this rank's first frame (items of ``frames_per_item`` frames), so
        #: that every-n-th-frame rules (the AuSE stride) pick the same frames as one process.
        self.first_frame = self.indices.start * frames_per_item

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)
