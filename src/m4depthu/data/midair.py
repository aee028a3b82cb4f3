"""Mid-Air frames (docs/data.md): JPEG colour + float16-in-PNG stereo disparity, 384×384."""

from __future__ import annotations

import numpy as np

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.decode import check_same_size, read_color, read_midair_depth, resize_bilinear
from m4depthu.data.registry import register_source


@register_source("midair")
class MidAirSource(FrameSource):
    """Mid-Air split (CSV columns ``id camera_l disp qw qx qy qz tx ty tz``).

    Colour: JPEG /255, bilinear resize. Depth: ``512 / disp`` (float16 bits in a 16-bit PNG;
    invalid/zero disparity → 1000 m, see :data:`m4depthu.data.decode.MIDAIR_MAX_DEPTH`), then
    bilinear resize. Intrinsics: 90° field of view, fx = fy = W/2, cx = W/2, cy = H/2 (192 at
    384×384). All training augmentations apply.
    """

    depth_is_sparse = False  # dense rules; the 80 m cap of FrameSource
    depth_column = "disp"
    augmentations = AugmentationFlags(
        vertical_flip=True, horizontal_flip=True, transpose=True, color=True, color_inversion=True
    )
    download_hint = (
        "download 'Left RGB' + 'Stereo Disparity' + sensor records of Kite_training and PLE_training "
        "from https://midair.ulg.ac.be and point M4DEPTHU_MIDAIR_ROOT at the folder holding Kite_training/"
    )
    default_size = (384, 384)

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image_path, depth_path = self.path(table["camera_l"].iloc[row]), self.path(table["disp"].iloc[row])
        image, depth = read_color(image_path), read_midair_depth(depth_path)
        check_same_size(image, image_path, depth, depth_path)
        return resize_bilinear(image, self.size), resize_bilinear(depth, self.size)

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        height, width = self.size
        focal = np.array([0.5 * width, 0.5 * height], dtype=np.float32)
        principal = np.array([0.5 * width, 0.5 * height], dtype=np.float32)
        return focal, principal
