"""Torch datasets producing the batch format of docs/conventions.md.

* :class:`TrainingWindowDataset` — docs/data.md: each trajectory is cut into
  non-overlapping chunks of ``db_seq_len`` rows (remainder dropped); each epoch, from every chunk
  a window of ``seq_len`` consecutive rows is taken at an offset drawn in
  {0, …, db_seq_len − seq_len}; ``new_traj = [True, False, …]``; camera of the first frame;
  augmentation drawn once per window. Offsets and augmentations are pure functions of
  ``(seed, epoch, chunk)``, so resuming and multi-process / multi-GPU loading are reproducible.
* :class:`WindowSampler` — shuffles all windows each epoch from ``(seed, epoch)`` and yields
  ``(epoch, index)`` pairs, so that the epoch reaches the dataset even in persistent workers.
  It is a ``DistributedSampler`` (Lightning then leaves it alone and calls its ``set_epoch``).
* :class:`StreamingDataset` — evaluation: every row of every CSV in order, ``T = 1``,
  ``new_traj = (id == 0)``.

A sample (one item, before collation by ``default_collate``):
``image`` (T, 3, H, W) float32, ``depth`` (T, 1, H, W) float32 m, ``rotation`` (T, 4),
``translation`` (T, 3) m, ``focal`` (2,) px, ``principal`` (2,) px, ``new_traj`` (T,) bool,
``sample_id`` str.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import Dataset, DistributedSampler

from m4depthu.data.augmentation import apply_augmentation, draw_augmentation
from m4depthu.data.base import AugmentationFlags, FrameSource

#: Salt separating the random streams (window offset, augmentation, shuffle).
_OFFSET_STREAM, _AUGMENT_STREAM, _SHUFFLE_STREAM = 0, 1, 2


def _assemble(
    source: FrameSource, trajectory: int, rows: list[int], new_traj: list[bool], evaluation: bool
) -> dict[str, torch.Tensor | str]:
    images, depths, rotations, translations = [], [], [], []
    for row in rows:
        image, depth = source.frame(trajectory, row, evaluation=evaluation)
        quat, trans = source.motion(trajectory, row)
        images.append(torch.from_numpy(image.transpose(2, 0, 1).copy()))
        depths.append(torch.from_numpy(depth.copy())[None])
        rotations.append(torch.from_numpy(quat.copy()))
        translations.append(torch.from_numpy(trans.copy()))
    focal, principal = source.camera(trajectory, rows[0])
    return {
        "image": torch.stack(images),
        "depth": torch.stack(depths),
        "rotation": torch.stack(rotations),
        "translation": torch.stack(translations),
        "focal": torch.from_numpy(focal.copy()),
        "principal": torch.from_numpy(principal.copy()),
        "new_traj": torch.tensor(new_traj, dtype=torch.bool),
        "sample_id": source.sample_id(trajectory, rows[0]),
    }


class TrainingWindowDataset(Dataset):
    """Random training windows of ``seq_len`` frames, one per ``db_seq_len`` chunk.

    Args:
        source: frames of the training split.
        seq_len: frames per window (4).
        db_seq_len: rows per chunk (8); the window offset is drawn in {0, …, db_seq_len − seq_len}.
        seed: base seed of the offsets and augmentations.
        augment: apply the augmentations allowed by ``source.augmentations`` (or ``augmentations``).
        augmentations: override of the allowed augmentations.
        evaluation: apply evaluation-only masks (KITTI Garg crop), for validation sequences.

    Index with an int (uses the epoch set by :meth:`set_epoch`) or an ``(epoch, index)`` pair
    (as yielded by :class:`WindowSampler`).
    """

    def __init__(
        self,
        source: FrameSource,
        *,
        seq_len: int = 4,
        db_seq_len: int = 8,
        seed: int = 0,
        augment: bool = True,
        augmentations: AugmentationFlags | None = None,
        evaluation: bool = False,
    ) -> None:
        if not 1 <= seq_len <= db_seq_len:
            raise ValueError(f"need 1 <= seq_len <= db_seq_len, got seq_len={seq_len}, db_seq_len={db_seq_len}")
        self.source = source
        self.seq_len = seq_len
        self.db_seq_len = db_seq_len
        self.seed = int(seed)
        self.augment = augment
        self.flags = augmentations if augmentations is not None else source.augmentations
        self.evaluation = evaluation
        self.epoch = 0
        self.chunks: list[tuple[int, int]] = [
            (t, c * db_seq_len)
            for t, trajectory in enumerate(source.trajectories)
            for c in range(len(trajectory) // db_seq_len)
        ]
        if not self.chunks:
            raise ValueError(
                f"no training window: every trajectory of split {source.split} has fewer than "
                f"db_seq_len={db_seq_len} rows"
            )

    def __len__(self) -> int:
        return len(self.chunks)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose offsets/augmentations integer indices use."""
        self.epoch = int(epoch)

    def window_rows(self, index: int, epoch: int | None = None) -> tuple[int, list[int]]:
        """(trajectory, rows) of window ``index`` at ``epoch``."""
        epoch = self.epoch if epoch is None else epoch
        trajectory, start = self.chunks[index]
        rng = np.random.default_rng([self.seed, epoch, _OFFSET_STREAM, index])
        offset = int(rng.integers(0, self.db_seq_len - self.seq_len + 1))
        return trajectory, list(range(start + offset, start + offset + self.seq_len))

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor | str]:
        epoch, index = (int(key[0]), int(key[1])) if isinstance(key, (tuple, list)) else (self.epoch, int(key))
        trajectory, rows = self.window_rows(index, epoch)
        sample = _assemble(self.source, trajectory, rows, [True] + [False] * (self.seq_len - 1), self.evaluation)
        if self.augment:
            height, width = self.source.size
            rng = np.random.default_rng([self.seed, epoch, _AUGMENT_STREAM, index])
            draw = draw_augmentation(self.flags, rng, square=height == width)
            sample = apply_augmentation(sample, draw)  # type: ignore[arg-type]
        return sample


class WindowSampler(DistributedSampler):
    """Shuffle of all windows per epoch from ``(seed, epoch)``; yields ``(epoch, index)`` pairs.

    Splits the permutation between DDP ranks (rank/world size from ``torch.distributed`` when it is
    initialised, else 1 process). With ``drop_last`` (default) every rank gets the same count.
    """

    def __init__(
        self,
        dataset: TrainingWindowDataset,
        *,
        shuffle: bool = True,
        seed: int = 0,
        num_replicas: int | None = None,
        rank: int | None = None,
        drop_last: bool = True,
    ) -> None:
        distributed = dist.is_available() and dist.is_initialized()
        if num_replicas is None:
            num_replicas = dist.get_world_size() if distributed else 1
        if rank is None:
            rank = dist.get_rank() if distributed else 0
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed, drop_last=drop_last)
        self._start = 0

    def skip_next(self, count: int) -> None:
        """The next iteration starts at this rank's ``count``-th window (a mid-epoch resume)."""
        if count < 0:
            raise ValueError(f"cannot skip {count} windows")
        self._start = int(count)

    def set_epoch(self, epoch: int) -> None:
        super().set_epoch(epoch)
        if isinstance(self.dataset, TrainingWindowDataset):
            self.dataset.set_epoch(epoch)

    def __iter__(self) -> Iterator[tuple[int, int]]:  # type: ignore[override]
        n = len(self.dataset)  # type: ignore[arg-type]
        if self.shuffle:
            order = np.random.default_rng([self.seed, self.epoch, _SHUFFLE_STREAM]).permutation(n)
        else:
            order = np.arange(n)
        per_rank = n // self.num_replicas if self.drop_last else math.ceil(n / self.num_replicas)
        total = per_rank * self.num_replicas
        if total > n:
            order = np.concatenate([order, order[: total - n]])
        mine = order[:total][self.rank :: self.num_replicas]
        start, self._start = self._start, 0
        return iter([(self.epoch, int(i)) for i in mine[start:]])

    def __len__(self) -> int:
        n = len(self.dataset)  # type: ignore[arg-type]
        return n // self.num_replicas if self.drop_last else math.ceil(n / self.num_replicas)


class StreamingDataset(Dataset):
    """Every row of every CSV, in order (trajectory after trajectory); one frame per item.

    Items have ``T = 1`` and ``new_traj = [id == 0]``; use ``batch_size=1``, no shuffle.
    ``evaluation=True`` applies evaluation-only masks (KITTI Garg crop).
    """

    def __init__(self, source: FrameSource, *, evaluation: bool = True) -> None:
        self.source = source
        self.evaluation = evaluation
        self.rows: list[tuple[int, int]] = [
            (t, r) for t, trajectory in enumerate(source.trajectories) for r in range(len(trajectory))
        ]

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor | str]:
        trajectory, row = self.rows[index]
        return _assemble(self.source, trajectory, [row], [self.source.new_traj(trajectory, row)], self.evaluation)
