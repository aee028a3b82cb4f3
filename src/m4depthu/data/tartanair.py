"""TartanAir frames (docs/data.md): PNG colour + .npy depth, 384×512, black pixels masked."""

from __future__ import annotations

import numpy as np

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.decode import check_same_size, read_color, read_tartanair_depth, resize_bilinear, resize_nearest
from m4depthu.data.registry import register_source

#: Native TartanAir resolution (H, W) and intrinsics (fx, fy, cx, cy) in native pixels.
TARTANAIR_NATIVE_SIZE: tuple[int, int] = (480, 640)
TARTANAIR_NATIVE_INTRINSICS: tuple[float, float, float, float] = (320.0, 320.0, 320.0, 240.0)


@register_source("tartanair")
class TartanAirSource(FrameSource):
    """TartanAir split (columns ``id camera_l depth qw qx qy qz tx ty tz``).

    Colour: PNG /255, bilinear resize 480×640 → size. Depth: last 480·640 float32 of the raw .npy
    file, nearest resize, times the mask "resized colour is not pure black" (0 = invalid).
    Intrinsics: native 320/320/320/240 scaled to the output size (256/256/256/192 at 384×512).
    Training augmentation: flips + colour.
    """

    depth_is_sparse = False  # dense rules; the 80 m cap of FrameSource
    depth_column = "depth"
    augmentations = AugmentationFlags(vertical_flip=True, horizontal_flip=True, color=True, color_inversion=True)
    download_hint = (
        "download TartanAir (https://theairlab.org/tartanair-dataset/) environments gascola, "
        "seasonsforest_winter, neighborhood, oldtown (Easy+Hard, image_left + depth_left) and point "
        "M4DEPTHU_TARTANAIR_ROOT at the folder holding gascola/, neighborhood/, ..."
    )
    default_size = (384, 512)

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image_path, depth_path = self.path(table["camera_l"].iloc[row]), self.path(table["depth"].iloc[row])
        image = read_color(image_path)
        depth = read_tartanair_depth(depth_path, TARTANAIR_NATIVE_SIZE)  # its size is TartanAir's, by construction
        check_same_size(image, image_path, depth, depth_path)
        image, depth = resize_bilinear(image, self.size), resize_nearest(depth, self.size)
        mask = np.linalg.norm(image, axis=-1) > 0
        return image, (depth * mask).astype(np.float32)

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        height, width = self.size
        sy, sx = height / TARTANAIR_NATIVE_SIZE[0], width / TARTANAIR_NATIVE_SIZE[1]
        fx, fy, cx, cy = TARTANAIR_NATIVE_INTRINSICS
        return (
            np.array([fx * sx, fy * sy], dtype=np.float32),
            np.array([cx * sx, cy * sy], dtype=np.float32),
        )
