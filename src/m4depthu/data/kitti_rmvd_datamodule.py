"""Data module of ``data=kitti_rmvd``: the 93 Robust MVD KITTI key frames, streamed causally.

An :class:`~m4depthu.data.datamodule.M4DepthDataModule` whose test split is read by
:class:`~m4depthu.data.kitti_rmvd.KittiRMVDSource` with the ``fit``, ``context_frames`` and
``context_stride`` of the config. With ``generate_split=True`` a test split folder without CSVs is
written first from the KITTI root (:func:`~m4depthu.data.kitti_rmvd_splits.generate_rmvd_splits`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from m4depthu.data.base import FrameSource
from m4depthu.data.csv_split import SplitError, list_split_files
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.data.kitti_rmvd import FIT_MODES, KittiRMVDSource
from m4depthu.data.kitti_rmvd_splits import DEFAULT_CONTEXT_FRAMES, DEFAULT_CONTEXT_STRIDE, generate_rmvd_splits


class KittiRMVDDataModule(M4DepthDataModule):
    """Test-only data module of the Robust MVD KITTI key frames.

    Args:
        context_frames: frames streamed before each key frame (memory reset at the first).
        context_stride: frame step between them (and to the key frame).
        fit: ``"pad"`` or ``"crop"`` to ``image_size`` (:mod:`m4depthu.data.kitti_rmvd`).
        generate_split: write the key-frame CSVs into ``test_split`` from ``root`` when it holds none.
        **kwargs: :class:`M4DepthDataModule` arguments (``kind`` must be ``"kitti_rmvd"``).
    """

    def __init__(
        self,
        context_frames: int = DEFAULT_CONTEXT_FRAMES,
        context_stride: int = DEFAULT_CONTEXT_STRIDE,
        fit: str = "pad",
        generate_split: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("kind", KittiRMVDSource.kind)
        super().__init__(**kwargs)
        self.context_frames, self.context_stride, self.fit = context_frames, context_stride, fit
        self.generate_split = generate_split

    def check_options(self) -> None:
        """Raise ValueError naming the key of a bad ``context_frames``, ``context_stride`` or ``fit``
        (at setup, so that eval.py reports it as an invalid data configuration)."""
        if isinstance(self.context_frames, bool) or not isinstance(self.context_frames, int) or self.context_frames < 1:
            raise ValueError(
                f"data.context_frames={self.context_frames!r}: expected an integer >= 1 (a sequence's "
                f"first frame has no estimate: the network needs a frame before the key frame)"
            )
        if isinstance(self.context_stride, bool) or not isinstance(self.context_stride, int) or self.context_stride < 1:
            raise ValueError(f"data.context_stride={self.context_stride!r}: expected an integer >= 1")
        if self.fit not in FIT_MODES:
            raise ValueError(f"data.fit={self.fit!r}: expected one of {list(FIT_MODES)}")

    def _split_has_csvs(self, split: str | Path) -> bool:
        try:
            list_split_files(split)
        except SplitError:
            return False
        return True

    def setup(self, stage: str | None = None) -> None:
        self.check_options()
        if (
            self.generate_split
            and self.test_split is not None
            and stage in ("test", "predict", None)
            and not self._split_has_csvs(self.test_split)
        ):
            generate_rmvd_splits(self.root, self.test_split, self.context_frames, self.context_stride)
        super().setup(stage)

    def _source(
        self, kind: str, root: Path, split: str | Path, size: tuple[int, int] | None, **select: Any
    ) -> FrameSource:
        if kind != KittiRMVDSource.kind:
            return super()._source(kind, root, split, size, **select)
        source = KittiRMVDSource(
            root,
            split,
            size,
            fit=self.fit,
            context_frames=self.context_frames,
            context_stride=self.context_stride,
            **select,
        )
        source.frame_cache_bytes = self.frame_cache_bytes
        return source
