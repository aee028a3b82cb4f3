"""Common interface of the per-dataset frame sources (Mid-Air, KITTI, TartanAir).

A :class:`FrameSource` owns a dataset root and the trajectories of one split, and knows how to
decode one frame (colour + depth at the network resolution), its camera and its motion. The
torch datasets of :mod:`m4depthu.data.windows` assemble frames into the batch format of
docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from m4depthu.data.csv_split import COMMON_COLUMNS, Trajectory, read_split
from m4depthu.errors import UserError


class DatasetRootError(UserError, FileNotFoundError):
    """A dataset root folder or a file below it is missing (the message says how to get it)."""


class SourceOptionError(UserError, ValueError):
    """A ``data.*`` key that the dataset kind does not take, or a value of one it takes that is wrong."""


@dataclass(frozen=True)
class AugmentationFlags:
    """Which training augmentations (docs/data.md, augmentation) a dataset allows."""

    vertical_flip: bool = False
    horizontal_flip: bool = False
    transpose: bool = False
    color: bool = False
    color_inversion: bool = False


class FrameSource:
    """Frames of one split of one dataset.

    Subclasses set the class attributes and implement :meth:`load_frame` and :meth:`camera`.
    ``include`` / ``exclude`` select trajectories by file name (:func:`~m4depthu.data.csv_split.read_split`).

    A subclass registers as a dataset kind with
    :func:`~m4depthu.data.registry.register_source` (which sets ``kind``) and declares its
    evaluation rules as class attributes, which
    :meth:`~m4depthu.evaluation.protocol.EvaluationProtocol.for_source` reads (docs/data.md,
    "Adding a dataset").

    Attributes:
        kind: dataset kind ("midair", "kitti", "tartanair", ...), set by ``register_source``.
        depth_is_sparse: ground truth is sparse (LiDAR) rather than a dense map: the protocol's
            sparse rules (only every ``scored_frame_stride``-th streamed frame is scored, each
            scored frame feeds the AuSE at full resolution, ``new_traj`` is not consulted);
            dense sets skip ``new_traj`` frames and feed the AuSE every 4th frame at half
            resolution.
        scored_frame_stride: sparse sets: only frames with ``(i + 1) % scored_frame_stride == 0``
            are scored (``i``: the running index of streamed frames). 1 = every frame; KITTI: 4.
        ause_frame_stride: dense sets: every N-th streamed frame feeds the AuSE (None: the
            protocol's 4, the paper's Mid-Air rule; a short recording: 1, every frame).
        max_eval_depth, min_eval_depth: metres; ground truth outside (min, max) is not scored,
            estimates and ground truth are clipped to [min, max] (80 m and 1e-3 m: the paper's).
        evaluation_crop: a mask applied to the depth of evaluation frames by :meth:`evaluation_depth`
            (``"garg"``: the Garg crop of KITTI; None = the whole frame).
        augmentations: augmentations allowed for training on this dataset.
        options: the extra ``data.*`` keys this kind takes, with their defaults (e.g. a recording's
            ``intrinsics``); the data module passes them as keyword arguments, and any other key is
            refused (:class:`SourceOptionError`). The values are ``self.option_values``.
        reads_split_csvs: the split is a folder of split CSVs (the datamodule checks by their file
            names that no trajectory is in two splits); False for a source that builds its
            trajectories itself (:meth:`read_trajectories`) and keeps them apart by construction.
        trajectories: the split's CSV files, sorted.
        size: (H, W) of the decoded frames.
    """

    kind: str = ""
    depth_is_sparse: bool = False
    scored_frame_stride: int = 1
    ause_frame_stride: int | None = None
    max_eval_depth: float = 80.0
    min_eval_depth: float = 1e-3
    evaluation_crop: str | None = None
    depth_column: str = "depth"
    extra_columns: tuple[str, ...] = ()
    augmentations: AugmentationFlags = AugmentationFlags()
    download_hint: str = ""
    default_size: tuple[int, int] = (384, 384)
    options: Mapping[str, Any] = {}
    reads_split_csvs: bool = True
    #: What to do about a trajectory too short for its split (the error of data/flight_lengths.py).
    short_trajectory_hint: str = "remove it from the split (or join it to a longer one)"

    @classmethod
    def check_options(cls, options: Mapping[str, Any]) -> dict[str, Any]:
        """``options`` completed with the kind's defaults; a key the kind does not take is refused."""
        unknown = sorted(set(options) - set(cls.options))
        if unknown:
            takes = f"it takes {sorted(cls.options)}" if cls.options else "it takes no extra key"
            raise SourceOptionError(
                f"data.{unknown[0]}: not a key of data.kind={cls.kind!r} ({takes}; the keys every data option "
                "shares: conf/data/_base/dataset.yaml)"
            )
        return {**dict(cls.options), **dict(options)}

    def __init__(
        self,
        root: str | Path,
        split: str | Path,
        size: tuple[int, int] | None = None,
        *,
        include: Collection[str] | None = None,
        exclude: Collection[str] | None = None,
        **options: Any,
    ) -> None:
        self.option_values = self.check_options(options)
        self.root = Path(root).expanduser()
        self.size: tuple[int, int] = tuple(int(s) for s in (size or self.default_size))  # type: ignore[assignment]
        if not self.root.is_dir():
            raise DatasetRootError(
                f"{self.kind} dataset root not found: {self.root} "
                f"(set it in conf/paths or the environment variable; {self.download_hint})"
            )
        self.split = split
        self.trajectories: list[Trajectory] = self.read_trajectories(split, include, exclude)
        self._motion = [self._motion_arrays(t) for t in self.trajectories]
        first = self.trajectories[0]
        probe = self.root / first.table["camera_l"].iloc[0]
        if not probe.is_file():
            raise DatasetRootError(
                f"{self.kind}: the first image of split {split!s} ({first.csv_path}) is missing: {probe} "
                f"(wrong root {self.root}, or the dataset is not downloaded/extracted; {self.download_hint})"
            )

    def read_trajectories(
        self, split: str | Path, include: Collection[str] | None, exclude: Collection[str] | None
    ) -> list[Trajectory]:
        """The split's trajectories: its CSV files (:func:`~m4depthu.data.csv_split.read_split`).

        A source that builds its trajectories otherwise (a recording cut in time) overrides this; each
        table needs the columns ``id camera_l qw qx qy qz tx ty tz`` and ``depth_column``.
        """
        columns = COMMON_COLUMNS + (self.depth_column,) + self.extra_columns
        return read_split(split, columns, include=include, exclude=exclude)

    @staticmethod
    def _motion_arrays(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        table = trajectory.table
        quat = table[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64)
        quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        trans = table[["tx", "ty", "tz"]].to_numpy(dtype=np.float64)
        return quat.astype(np.float32), trans.astype(np.float32)

    def path(self, relative: str) -> Path:
        """Absolute path of a CSV path column value."""
        return self.root / relative

    def motion(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (4,) (w, x, y, z) current→previous and translation (3,) metres of a row."""
        quat, trans = self._motion[trajectory]
        return quat[row], trans[row]

    def new_traj(self, trajectory: int, row: int) -> bool:
        """``id == 0`` of a row."""
        return int(self.trajectories[trajectory].table["id"].iloc[row]) == 0

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Colour (H, W, 3) float32 [0, 1] and depth (H, W) float32 metres (0 = invalid); with
        ``evaluation=True`` the depth of an evaluation frame (:meth:`evaluation_depth`)."""
        raise NotImplementedError

    def evaluation_depth(self, depth: np.ndarray) -> np.ndarray:
        """``depth`` (H, W) metres with the ``evaluation_crop`` applied (pixels outside it = 0, invalid)."""
        if self.evaluation_crop is None:
            return depth
        if self.evaluation_crop == "garg":
            from m4depthu.data.decode import garg_crop_mask

            return depth * garg_crop_mask(*depth.shape[:2])
        raise ValueError(f"{type(self).__name__}.evaluation_crop={self.evaluation_crop!r}: expected None or 'garg'")

    #: Bytes of decoded frames :meth:`frame` may keep in memory (0 = none); the data module sets it
    #: from ``data.frame_cache_mb``.
    frame_cache_bytes: int = 0

    def frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`load_frame`, kept in memory while the cached frames fit in ``frame_cache_bytes``.

        What is cached is the decoded, resized frame (augmentations come after it), so a cached
        frame is the same array a new decode would give. Cached arrays are read-only: callers copy
        before they modify. For small data sets read many times (the synthetic default's 8 training
        flights are read ~44 times in 800 steps); frames beyond the budget are decoded every time.
        """
        if self.frame_cache_bytes <= 0:
            return self.load_frame(trajectory, row, evaluation=evaluation)
        cache: dict[tuple[int, int, bool], tuple[np.ndarray, np.ndarray]] = self.__dict__.setdefault("_frame_cache", {})
        key = (trajectory, row, evaluation)
        if key in cache:
            return cache[key]
        image, depth = self.load_frame(trajectory, row, evaluation=evaluation)
        used = self.__dict__.get("_frame_cache_used", 0)
        if used + image.nbytes + depth.nbytes <= self.frame_cache_bytes:
            image.flags.writeable = False
            depth.flags.writeable = False
            cache[key] = (image, depth)
            self._frame_cache_used = used + image.nbytes + depth.nbytes
        return image, depth

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Focal (fx, fy) and principal point (cx, cy) in pixels at ``self.size``, float32 (2,)."""
        raise NotImplementedError

    def sample_id(self, trajectory: int, row: int) -> str:
        """``"<csv path>:<row>"``."""
        return f"{self.trajectories[trajectory].csv_path}:{row}"
