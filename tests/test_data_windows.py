"""Training windows, sampler and streaming datasets (m4depthu.data.windows)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import DataLoader

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.csv_split import COMMON_COLUMNS, Trajectory, read_split
from m4depthu.data.windows import StreamingDataset, TrainingWindowDataset, WindowSampler


class StubSource(FrameSource):
    """Frames whose pixels encode (trajectory, row); no files."""

    kind = "stub"
    augmentations = AugmentationFlags(vertical_flip=True, horizontal_flip=True, transpose=True, color=True)

    def __init__(self, lengths, size=(6, 6), ids=None):
        self.size = size
        self.split = "stub"
        self.trajectories = []
        for t, n in enumerate(lengths):
            table = pd.DataFrame(
                dict(
                    id=ids[t] if ids else np.arange(n),
                    camera_l=["x"] * n,
                    qw=1.0,
                    qx=0.0,
                    qy=0.0,
                    qz=0.0,
                    tx=np.arange(n) + 100.0 * t,
                    ty=0.0,
                    tz=1.0,
                )
            )
            self.trajectories.append(Trajectory(csv_path=f"traj{t}.csv", table=table))
        self._motion = [self._motion_arrays(t) for t in self.trajectories]

    def load_frame(self, trajectory, row, *, evaluation=False):
        image = np.full(self.size + (3,), 0.0, np.float32)
        depth = np.full(self.size, 1000 * trajectory + row, np.float32)
        return image, depth

    def camera(self, trajectory, row):
        return np.array([3.0, 3.0], np.float32), np.array([float(row), 3.0], np.float32)


def _rows(sample):
    return [int(v) for v in sample["depth"][:, 0, 0, 0] % 1000]


def test_chunks_and_window_offsets():
    source = StubSource([19, 8, 7])  # 2 + 1 + 0 chunks (remainders dropped)
    ds = TrainingWindowDataset(source, seq_len=4, db_seq_len=8, seed=1, augment=False)
    assert len(ds) == 3
    offsets = set()
    for epoch in range(30):
        ds.set_epoch(epoch)
        for i, (traj, start) in enumerate([(0, 0), (0, 8), (1, 0)]):
            sample = ds[i]
            rows = _rows(sample)
            assert rows == list(range(rows[0], rows[0] + 4))
            assert start <= rows[0] <= start + 4
            assert int(sample["depth"][0, 0, 0, 0]) // 1000 == traj
            offsets.add(rows[0] - start)
            assert sample["new_traj"].tolist() == [True, False, False, False]
            # camera of the first frame of the window, motion of every frame
            assert float(sample["principal"][0]) == rows[0]
            assert sample["translation"][:, 0].tolist() == [r + 100.0 * traj for r in rows]
    assert offsets == {0, 1, 2, 3, 4}


def test_shipped_midair_train_has_8708_windows():
    class CsvOnly(StubSource):
        def __init__(self):
            self.size, self.split = (4, 4), "midair/train_data"
            self.trajectories = read_split("midair/train_data", COMMON_COLUMNS + ("disp",))
            self._motion = [self._motion_arrays(t) for t in self.trajectories]

    assert len(TrainingWindowDataset(CsvOnly(), augment=False)) == 8_708


def test_offsets_are_a_function_of_seed_and_epoch():
    ds_a = TrainingWindowDataset(StubSource([80]), seed=5, augment=True)
    ds_b = TrainingWindowDataset(StubSource([80]), seed=5, augment=True)
    ds_a.set_epoch(3)
    a = [ds_a.window_rows(i) for i in range(len(ds_a))]
    b = [ds_b.window_rows(i, epoch=3) for i in range(len(ds_b))]
    assert a == b
    assert a != [ds_a.window_rows(i, epoch=4) for i in range(len(ds_a))]
    assert torch.equal(ds_a[(3, 2)]["depth"], ds_b[(3, 2)]["depth"])
    other_seed = TrainingWindowDataset(StubSource([80]), seed=6)
    assert a != [other_seed.window_rows(i, epoch=3) for i in range(len(other_seed))]


def test_sampler_covers_every_window_once_and_reshuffles():
    ds = TrainingWindowDataset(StubSource([8 * 10]), augment=False)
    sampler = WindowSampler(ds, seed=0)
    sampler.set_epoch(0)
    epoch0 = list(sampler)
    assert sorted(i for _, i in epoch0) == list(range(10)) and all(e == 0 for e, _ in epoch0)
    sampler.set_epoch(1)
    epoch1 = list(sampler)
    assert all(e == 1 for e, _ in epoch1) and ds.epoch == 1
    assert [i for _, i in epoch0] != [i for _, i in epoch1]
    sampler.set_epoch(0)
    assert list(sampler) == epoch0  # resume reproduces the order
    ranks = [list(WindowSampler(ds, seed=0, num_replicas=3, rank=r)) for r in range(3)]
    assert all(len(r) == 3 for r in ranks)
    flat = [i for r in ranks for _, i in r]
    assert len(set(flat)) == 9  # disjoint, drop_last


def test_batches_have_the_convention_format():
    ds = TrainingWindowDataset(StubSource([24, 16]), augment=True, seed=0)
    loader = DataLoader(ds, batch_size=3, sampler=WindowSampler(ds), drop_last=True)
    batches = list(loader)
    assert len(batches) == 1
    batch = batches[0]
    assert batch["image"].shape == (3, 4, 3, 6, 6) and batch["image"].dtype == torch.float32
    assert batch["depth"].shape == (3, 4, 1, 6, 6)
    assert batch["rotation"].shape == (3, 4, 4) and batch["translation"].shape == (3, 4, 3)
    assert batch["focal"].shape == (3, 2) and batch["principal"].shape == (3, 2)
    assert batch["new_traj"].dtype == torch.bool and batch["new_traj"].shape == (3, 4)
    assert isinstance(batch["sample_id"], list) and len(batch["sample_id"]) == 3
    assert all(s.startswith("traj") and ":" in s for s in batch["sample_id"])


def test_workers_see_the_epoch():
    ds = TrainingWindowDataset(StubSource([80]), augment=False, seed=2)
    sampler = WindowSampler(ds, shuffle=False)
    loader = DataLoader(ds, batch_size=10, sampler=sampler, num_workers=1, persistent_workers=True)
    seen = []
    for epoch in (0, 1):
        sampler.set_epoch(epoch)
        batch = next(iter(loader))
        seen.append((batch["depth"][:, 0, 0, 0, 0] % 1000).int().tolist())
    expected = [[ds.window_rows(i, epoch=e)[1][0] for i in range(10)] for e in (0, 1)]
    assert seen == expected and seen[0] != seen[1]


def test_streaming_order_and_new_traj_from_ids():
    source = StubSource([3, 8], ids=[[0, 1, 2], [0, 1, 2, 3, 0, 1, 2, 3]])  # KITTI-like 4-frame sequences
    ds = StreamingDataset(source)
    assert len(ds) == 11
    items = [ds[i] for i in range(len(ds))]
    assert all(it["image"].shape == (1, 3, 6, 6) for it in items)
    assert [bool(it["new_traj"][0]) for it in items] == [
        True,
        False,
        False,
        True,
        False,
        False,
        False,
        True,
        False,
        False,
        False,
    ]
    assert [int(it["depth"][0, 0, 0, 0]) for it in items] == [0, 1, 2] + [1000 + r for r in range(8)]
    assert items[4]["sample_id"] == "traj1.csv:1"


def test_invalid_lengths():
    with pytest.raises(ValueError, match="seq_len"):
        TrainingWindowDataset(StubSource([20]), seq_len=9, db_seq_len=8)
    with pytest.raises(ValueError, match="fewer than"):
        TrainingWindowDataset(StubSource([5, 7]))
