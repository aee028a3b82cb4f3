"""Robust MVD KITTI key frames (paper Table II) as a frame source: full-size frames, fitted by pad or crop.

The split is the folder of key-frame CSVs written by :mod:`m4depthu.data.kitti_rmvd_splits` (one
causal sequence per key frame; only its last row, the key frame, is scored). Frames are read at
their native size (≈370×1226 for the benchmark's drives) and *fitted* to ``size``, a multiple of
the network's coarsest level, without resampling:

* ``fit="pad"`` (default): the image is padded at the bottom and right (edge pixels repeated), the
  depth with 0 (invalid); the intrinsics are unchanged, and scoring the padded frame equals
  scoring the benchmark's ground truth at its own resolution (padded pixels have no ground truth).
* ``fit="crop"``: the bottom-centre ``size`` window of the frame (KITTI's top rows are sky without
  LiDAR); the principal point moves by the crop offset and only the cropped ground truth is scored.

The depth of the context rows is not read (zeros): no frame but the key frame has ground truth.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

import numpy as np

from m4depthu.data.base import FrameSource
from m4depthu.data.csv_split import SplitError
from m4depthu.data.decode import check_same_size, read_color, read_kitti_depth
from m4depthu.data.kitti_rmvd_splits import DOWNLOAD_HINT, NUM_KEYFRAMES, read_keyframes
from m4depthu.data.registry import register_source

#: Accepted values of ``fit``.
FIT_MODES: tuple[str, ...] = ("pad", "crop")


def fit_offset(native: tuple[int, int], size: tuple[int, int], mode: str) -> tuple[int, int]:
    """(top, left) of the ``size`` window in the native frame: ``(0, 0)`` for pad (the frame sits at the
    top left of the padded one), the bottom-centre window for crop.

    Raises:
        ValueError: unknown mode, a frame larger than ``size`` for pad or smaller for crop.
    """
    (height, width), (out_h, out_w) = native, size
    if mode == "pad":
        if height > out_h or width > out_w:
            raise ValueError(
                f"a {height}x{width} frame does not fit in data.image_size={[out_h, out_w]} with "
                f"data.fit=pad: choose a larger multiple of 2^levels or data.fit=crop"
            )
        return 0, 0
    if mode == "crop":
        if height < out_h or width < out_w:
            raise ValueError(
                f"a {height}x{width} frame is smaller than data.image_size={[out_h, out_w]} with "
                f"data.fit=crop: choose a smaller multiple of 2^levels or data.fit=pad"
            )
        return height - out_h, (width - out_w) // 2
    raise ValueError(f"data.fit={mode!r}: expected one of {list(FIT_MODES)}")


def fit_frame(image: np.ndarray, depth: np.ndarray, size: tuple[int, int], mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Fit an (H, W, 3) image and its (H, W) depth to ``size`` by padding or cropping (no resampling).

    Pad: the image repeats its last row/column, the depth is 0 (invalid) in the padding. Crop: the
    window of :func:`fit_offset`. Returns float32 copies.
    """
    top, left = fit_offset(depth.shape[:2], size, mode)
    out_h, out_w = size
    if mode == "crop":
        return (
            np.ascontiguousarray(image[top : top + out_h, left : left + out_w], dtype=np.float32),
            np.ascontiguousarray(depth[top : top + out_h, left : left + out_w], dtype=np.float32),
        )
    pad_h, pad_w = out_h - depth.shape[0], out_w - depth.shape[1]
    image = np.pad(image, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
    depth = np.pad(depth, ((0, pad_h), (0, pad_w)), mode="constant", constant_values=0.0)
    return image.astype(np.float32), depth.astype(np.float32)


@register_source("kitti_rmvd")
class KittiRMVDSource(FrameSource):
    """The key-frame sequences of the Robust MVD KITTI benchmark (columns of
    :data:`~m4depthu.data.kitti_rmvd_splits.COLUMNS`).

    Args:
        root, split, size, include, exclude: as :class:`~m4depthu.data.base.FrameSource`.
        fit: ``"pad"`` or ``"crop"`` (module docstring).
        context_frames, context_stride: what the split must hold (checked: every CSV ends at its key
            frame with ``context_frames`` earlier frames ``context_stride`` apart); None = whatever the
            first CSV holds, the same for all.
        require_all: the split must hold exactly the benchmark's 93 key frames (by name).
    """

    depth_is_sparse = True  # LiDAR ground truth of the key frame: the sparse rules
    # One scored frame per sequence (the key frame, its last row): the class default is the
    # default split's 4 rows; configure_protocol sets the split's own frames_per_sequence.
    scored_frame_stride = 4
    depth_column = "depth"
    extra_columns = ("fx", "fy", "cx", "cy", "width", "height", "frame")
    download_hint = DOWNLOAD_HINT + ", then write the key-frame CSVs with python -m m4depthu.data.kitti_rmvd_splits"
    default_size = (384, 1280)

    def __init__(
        self,
        root: str | Path,
        split: str | Path,
        size: tuple[int, int] | None = None,
        *,
        include: Collection[str] | None = None,
        exclude: Collection[str] | None = None,
        fit: str = "pad",
        context_frames: int | None = None,
        context_stride: int | None = None,
        require_all: bool = True,
    ) -> None:
        if fit not in FIT_MODES:
            raise ValueError(f"data.fit={fit!r}: expected one of {list(FIT_MODES)}")
        self.fit = fit
        super().__init__(root, split, size, include=include, exclude=exclude)
        self.frames_per_sequence = self._check_sequences(context_frames, context_stride)
        if require_all:
            self._check_keyframes()

    def _check_sequences(self, context_frames: int | None, context_stride: int | None) -> int:
        """Rows per sequence, after checking that every CSV is one causal sequence ending at its key frame."""
        regenerate = (
            "regenerate the split with python -m m4depthu.data.kitti_rmvd_splits --context-frames N --context-stride S"
        )
        first = self.trajectories[0].table
        rows = len(first) if context_frames is None else int(context_frames) + 1
        stride = context_stride
        if stride is None:
            stride = int(first["frame"].iloc[1] - first["frame"].iloc[0]) if len(first) > 1 else 1
        for trajectory in self.trajectories:
            table, path = trajectory.table, trajectory.csv_path
            frames = table["frame"].to_numpy(dtype=np.int64)
            expected = frames[-1] - stride * np.arange(rows - 1, -1, -1)
            if len(table) != rows or not np.array_equal(frames, expected):
                raise SplitError(
                    f"{path}: frames {frames.tolist()} are not {rows - 1} context frames at stride {stride} ending at "
                    f"the key frame (data.context_frames / data.context_stride differ from the split's; {regenerate})"
                )
            if table["id"].tolist() != list(range(rows)):
                raise SplitError(f"{path}: column id must be 0..{rows - 1} (one sequence per key-frame CSV)")
            if table["depth"].nunique() != 1:
                raise SplitError(f"{path}: every row's depth must be the key frame's ground truth")
        return rows

    def _check_keyframes(self) -> None:
        names = [str(t.table["sample_name"].iloc[-1]) if "sample_name" in t.table else "" for t in self.trajectories]
        wanted = [k.sample_name for k in read_keyframes()]
        missing, extra = sorted(set(wanted) - set(names)), sorted(set(names) - set(wanted))
        if missing or extra or len(names) != NUM_KEYFRAMES:
            raise SplitError(
                f"split {self.split!s} holds {len(names)} key-frame CSVs, the benchmark has {NUM_KEYFRAMES}: missing "
                f"{missing[:5]}{'…' if len(missing) > 5 else ''}, unknown {extra[:5]}{'…' if len(extra) > 5 else ''} "
                f"(regenerate it with python -m m4depthu.data.kitti_rmvd_splits)"
            )

    def is_key_row(self, trajectory: int, row: int) -> bool:
        """The row is its sequence's key frame (the last row)."""
        return row == len(self.trajectories[trajectory]) - 1

    def native_size(self, trajectory: int, row: int) -> tuple[int, int]:
        """(H, W) of the frame on disk, from the CSV."""
        record = self.trajectories[trajectory].table.iloc[row]
        return int(record["height"]), int(record["width"])

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image_path = self.path(table["camera_l"].iloc[row])
        image = read_color(image_path)
        if self.is_key_row(trajectory, row):
            depth_path = self.path(table["depth"].iloc[row])
            depth = read_kitti_depth(depth_path)
            check_same_size(image, image_path, depth, depth_path)
        else:
            depth = np.zeros(image.shape[:2], dtype=np.float32)
        try:
            return fit_frame(image, depth, self.size, self.fit)
        except ValueError as error:
            raise SplitError(f"{image_path}: {error}") from error

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        record = self.trajectories[trajectory].table.iloc[row]
        height, width = self.native_size(trajectory, row)
        top, left = fit_offset((height, width), self.size, self.fit)
        focal = np.array([record["fx"] * width, record["fy"] * height], dtype=np.float32)
        principal = np.array([record["cx"] * width - left, record["cy"] * height - top], dtype=np.float32)
        return focal, principal

    def configure_protocol(self, protocol) -> None:
        """Make an :class:`~m4depthu.evaluation.protocol.EvaluationProtocol` score exactly the key frames
        (KITTI rules with one evaluated frame per ``frames_per_sequence``) and add the benchmark's metrics."""
        protocol.kitti_like = True
        protocol.kitti_stride = self.frames_per_sequence
        protocol.enable_robustmvd_metrics()
