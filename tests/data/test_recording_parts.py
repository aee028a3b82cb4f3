"""m4depthu.data.recording_parts: contiguous parts in time, frame spacing, training offsets."""

from __future__ import annotations

import numpy as np
import pytest

from m4depthu.data.recording_parts import (
    RecordingPartError,
    check_fractions,
    cut_in_time,
    part_trajectories,
    space_frames,
)


def _line_poses(steps):
    """World-from-camera poses moving along x by the given steps (metres)."""
    poses = np.tile(np.eye(4), (len(steps) + 1, 1, 1))
    poses[1:, 0, 3] = np.cumsum(steps)
    return poses


def test_parts_are_contiguous_in_time_and_in_order():
    assert cut_in_time(10, [0.7, 0.1, 0.2]) == {"train": range(0, 7), "val": range(7, 8), "test": range(8, 10)}
    assert cut_in_time(7, [0, 0, 1]) == {"train": range(0, 0), "val": range(0, 0), "test": range(0, 7)}
    parts = cut_in_time(101, [0.5, 0.25, 0.25])
    assert [len(r) for r in parts.values()] == [50, 26, 25]  # boundaries round(50.5) = 50, round(75.75) = 76
    assert parts["train"].stop == parts["val"].start and parts["val"].stop == parts["test"].start


@pytest.mark.parametrize("bad", [[0.7, 0.3], [0.5, 0.5, 0.5], [-0.1, 0.6, 0.5], ["a", 0, 1], None])
def test_bad_fractions_are_refused_naming_the_key(bad):
    with pytest.raises(RecordingPartError, match="data.split_fractions"):
        check_fractions(bad)


def test_the_spacing_rule_is_predicts_keyframe_rule():
    poses = _line_poses([0.02] * 20)  # 21 frames, 2 cm apart
    assert space_frames(poses, range(21), None, 0.0) == list(range(21))
    assert space_frames(poses, range(21), 5, 0.0) == [0, 5, 10, 15, 20]
    assert space_frames(poses, range(21), None, 0.07) == [0, 4, 8, 12, 16, 20]  # 8 cm >= 7 cm
    assert space_frames(poses, range(3, 12), 4, 0.0, start=1) == [4, 8]


def test_training_offsets_interleave_and_other_parts_get_one_trajectory():
    poses = _line_poses([0.01] * 40)
    train = part_trajectories(poses, range(0, 28), "train", 4, 0.0, train_offsets=4)
    assert [t[:2] for t in train] == [[0, 4], [1, 5], [2, 6], [3, 7]]
    assert len(part_trajectories(poses, range(28, 41), "test", 4, 0.0, train_offsets=4)) == 1
    with pytest.raises(RecordingPartError, match="data.train_offsets"):
        part_trajectories(poses, range(10), "train", None, 0.0, train_offsets=0)
    with pytest.raises(RecordingPartError, match="data.frame_stride"):
        part_trajectories(poses, range(10), "train", 0, 0.0)
    with pytest.raises(RecordingPartError, match="data.min_baseline"):
        part_trajectories(poses, range(10), "train", None, -1.0)
