"""KITTI raw frames with annotated depth (docs/data.md), 256×768, sparse ground truth.

Each KITTI CSV is a list of independent 4-frame sequences (``id`` 0..3, stride 2) whose four
rows all point to the annotated depth of the *last* frame: only the 4th frame's ground truth is
correct. This module returns the depth as stored; restricting the evaluation to the 4th frame is
the evaluation protocol's job, which the class declares (``depth_is_sparse``,
``scored_frame_stride = 4``: :meth:`~m4depthu.evaluation.protocol.EvaluationProtocol.for_source`).
"""

from __future__ import annotations

import numpy as np

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.decode import check_same_size, read_color, read_kitti_depth, resize_bilinear, resize_nearest
from m4depthu.data.registry import register_source


@register_source("kitti")
class KittiSource(FrameSource):
    """KITTI split (columns ``id camera_l depth qw qx qy qz tx ty tz fx fy cx cy``).

    Colour: raw PNG /255, bilinear resize of the whole image (no crop). Depth: uint16/256 metres
    (0 = no measurement), nearest resize. With ``evaluation=True`` the depth is multiplied by the
    Garg crop mask (``evaluation_crop``). Intrinsics: ``f = (fx·W, fy·H)``, ``c = (cx·W, cy·H)`` from the normalised
    CSV values. Training augmentation: colour only, no inversion.
    """

    depth_is_sparse = True  # velodyne points: the sparse rules
    scored_frame_stride = 4  # all four rows of a sequence hold the 4th frame's depth: only the 4th is scored
    evaluation_crop = "garg"
    depth_column = "depth"
    extra_columns = ("fx", "fy", "cx", "cy")
    augmentations = AugmentationFlags(color=True)
    download_hint = (
        "download KITTI raw (https://www.cvlibs.net/datasets/kitti/raw_data.php, synced+rectified drives "
        "and calibration) and 'annotated depth maps' (data_depth_annotated.zip, "
        "https://www.cvlibs.net/datasets/kitti/eval_depth.php?benchmark=depth_prediction) into one folder "
        "holding <date>/ and train/, val/, and point M4DEPTHU_KITTI_ROOT at it"
    )
    default_size = (256, 768)

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image_path, depth_path = self.path(table["camera_l"].iloc[row]), self.path(table["depth"].iloc[row])
        image, depth = read_color(image_path), read_kitti_depth(depth_path)
        check_same_size(image, image_path, depth, depth_path)
        image, depth = resize_bilinear(image, self.size), resize_nearest(depth, self.size)
        if evaluation:
            depth = self.evaluation_depth(depth)
        return image, depth

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        height, width = self.size
        record = self.trajectories[trajectory].table.iloc[row]
        focal = np.array([record["fx"] * width, record["fy"] * height], dtype=np.float32)
        principal = np.array([record["cx"] * width, record["cy"] * height], dtype=np.float32)
        return focal, principal
