"""A flight too short for its split (no training window, nothing to score) is refused, named."""

from __future__ import annotations

import shutil

import pytest

from m4depthu.data.csv_split import SplitError
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.data.midair_splits import generate_training_splits
from tests.fake_datasets import write_fake_midair


@pytest.fixture(scope="module")
def midair(tmp_path_factory):
    root = write_fake_midair(tmp_path_factory.mktemp("midair"), size=32, trajectories=6, rows=17)
    generate_training_splits(root, root / "splits")
    return root


def _cut(midair, tmp_path, split: str, name: str, rows: int):
    """A copy of the splits whose flight ``name`` of ``split`` keeps only its first ``rows`` rows."""
    splits = tmp_path / "splits"
    shutil.copytree(midair / "splits", splits)
    csv = next((splits / split).rglob(f"{name}.csv"))
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(lines[: 1 + rows]))
    return splits, csv


def _module(midair, splits, **kwargs):
    return M4DepthDataModule(
        kind="midair",
        root=midair,
        train_split=splits / "train_data",
        val_split=splits / "train_data",
        val_trajectories=["traj_0004"],
        test_split=splits / "test_data",
        image_size=(16, 16),
        **kwargs,
    )


def test_a_one_frame_validation_flight_is_refused(midair, tmp_path):
    splits, csv = _cut(midair, tmp_path, "train_data", "traj_0004", 1)
    with pytest.raises(
        SplitError, match=rf"val split .*none of its flights can be used, so flight {csv} has 1 frame, fewer than the 2"
    ):
        _module(midair, splits).setup("fit")


def test_a_training_flight_without_a_window_is_refused(midair, tmp_path):
    splits, csv = _cut(midair, tmp_path, "train_data", "traj_0002", 5)
    with pytest.raises(
        SplitError, match=rf"train split .*: flight {csv} has 5 frames, fewer than the 8 .*data.db_seq_len=8"
    ):
        _module(midair, splits).setup("fit")


def test_a_one_frame_test_flight_is_refused(midair, tmp_path):
    splits, csv = _cut(midair, tmp_path, "test_data", "traj_0000", 1)
    with pytest.raises(SplitError, match=rf"test split .*flight {csv} has 1 frame"):
        _module(midair, splits).setup("test")


def test_validation_windows_need_val_seq_len_rows(midair, tmp_path):
    splits, csv = _cut(midair, tmp_path, "train_data", "traj_0004", 3)
    with pytest.raises(
        SplitError, match=rf"flight {csv} has 3 frames, fewer than the 4 of a validation window \(data.val_seq_len=4\)"
    ):
        _module(midair, splits, val_seq_len=4).setup("fit")
    _module(midair, splits).setup("fit")  # streamed whole, 3 frames are enough
