"""Which frames of a recording train, validate and test, and how far apart they are.

* **Parts in time** (:func:`cut_in_time`): ``split_fractions = [train, val, test]`` cuts a
  recording's frames contiguously, in that order (``[0.7, 0.1, 0.2]``: the first 70 % train, the
  next 10 % validate, the last 20 % test). Each part is its own trajectory, so no training window
  reaches into the validation or test part.
* **Frame spacing** (:func:`space_frames`): the network was trained on frames about a metre apart
  (Mid-Air subsampled), a hand-held camera moves centimetres between frames. Inside a part, frames
  are kept by the keyframe rule of predict.py (:func:`m4depthu.poses.keyframes.select_keyframes`):
  every ``frame_stride``-th frame, or a frame whose camera centre is at least ``min_baseline``
  metres from the last kept one.
* **Training offsets**: the spaced training part leaves most frames unused; ``train_offsets`` > 1
  starts the keyframe rule again at each of the first ``train_offsets`` frames, giving as many
  interleaved training trajectories (a stride-4 part gives 4 different sequences).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from m4depthu.errors import UserError
from m4depthu.poses.keyframes import select_keyframes

#: The parts of a recording, in time order.
STAGES: tuple[str, ...] = ("train", "val", "test")


class RecordingPartError(UserError, ValueError):
    """A bad ``data.split_fractions``, ``data.frame_stride``, ``data.min_baseline`` or ``data.train_offsets``."""


def check_fractions(fractions: Sequence[float]) -> tuple[float, float, float]:
    """``[train, val, test]``: three numbers >= 0 summing to 1.

    Raises:
        RecordingPartError: naming ``data.split_fractions``.
    """
    try:
        values = tuple(float(f) for f in fractions)
    except (TypeError, ValueError):
        raise RecordingPartError(
            f"data.split_fractions={fractions!r}: expected three numbers [train, val, test]"
        ) from None
    if len(values) != 3 or not all(np.isfinite(values)) or min(values) < 0 or abs(sum(values) - 1.0) > 1e-6:
        raise RecordingPartError(
            f"data.split_fractions={list(fractions)}: expected three numbers >= 0 summing to 1 "
            "([train, val, test], e.g. [0.7, 0.1, 0.2]; [0, 0, 1] tests on the whole recording)"
        )
    return values  # type: ignore[return-value]


def cut_in_time(count: int, fractions: Sequence[float]) -> dict[str, range]:
    """Frame ranges of the parts of a recording of ``count`` frames, contiguous and in order.

    The boundaries are ``round(count * cumulative fraction)``: ``cut_in_time(10, [0.7, 0.1, 0.2])``
    is ``{"train": range(0, 7), "val": range(7, 8), "test": range(8, 10)}``.
    """
    train, val, _ = check_fractions(fractions)
    first = int(round(count * train))
    second = int(round(count * (train + val)))
    return {"train": range(0, first), "val": range(first, second), "test": range(second, count)}


def check_spacing(frame_stride: int | None, min_baseline: float, train_offsets: int) -> None:
    """Refuse spacing keys that select nothing sensible, naming the key."""
    if frame_stride is not None and (
        isinstance(frame_stride, bool) or not isinstance(frame_stride, int) or frame_stride < 1
    ):
        raise RecordingPartError(f"data.frame_stride={frame_stride!r}: expected an integer >= 1 or null")
    if not (isinstance(min_baseline, (int, float)) and np.isfinite(min_baseline) and min_baseline >= 0):
        raise RecordingPartError(f"data.min_baseline={min_baseline!r}: expected metres >= 0")
    if isinstance(train_offsets, bool) or not isinstance(train_offsets, int) or train_offsets < 1:
        raise RecordingPartError(f"data.train_offsets={train_offsets!r}: expected an integer >= 1")


def space_frames(
    poses: np.ndarray, frames: range | Sequence[int], frame_stride: int | None, min_baseline: float, start: int = 0
) -> list[int]:
    """The frames of ``frames`` kept by the keyframe rule, starting at its ``start``-th frame.

    Args:
        poses: (N, 4, 4) world-from-camera of the whole recording.
        frames: indices of one part.
        frame_stride: keep every ``frame_stride``-th frame (wins over ``min_baseline``); None = by baseline.
        min_baseline: metres between the camera centres of consecutive kept frames (0 = every frame).
        start: skip the part's first ``start`` frames (a training offset).
    """
    frames = list(frames)[start:]
    if not frames:
        return []
    centres = np.asarray(poses, dtype=np.float64)[frames, :3, 3]
    keep = select_keyframes(centres, np.ones(len(frames), dtype=bool), float(min_baseline), frame_stride)
    return [frames[i] for i in np.flatnonzero(keep)]


def part_trajectories(
    poses: np.ndarray,
    frames: range,
    stage: str,
    frame_stride: int | None,
    min_baseline: float,
    train_offsets: int = 1,
) -> list[list[int]]:
    """The trajectories (lists of frame indices) one part of a recording gives.

    Validation and test parts give one; the training part gives one per offset ``0 .. train_offsets - 1``
    (offsets that leave fewer than 2 frames are dropped).
    """
    check_spacing(frame_stride, min_baseline, train_offsets)
    offsets = range(train_offsets) if stage == "train" else range(1)
    trajectories = [space_frames(poses, frames, frame_stride, min_baseline, start) for start in offsets]
    return [t for t in trajectories if len(t) >= 2] or trajectories[:1]
