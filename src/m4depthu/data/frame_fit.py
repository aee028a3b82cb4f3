"""Fitting frames of any stored size to the network's input size, the intrinsics following.

A frame is centre-cropped to the aspect ratio of the target size (so that pixels stay square: a
640x480 image fitted to 128x192 loses 53 rows, 26 at the top and 27 at the bottom), then resized:
colour with TF2 bilinear, depth with TF2 nearest (a depth is never blended with its neighbours, nor
with an invalid 0). Intrinsics are in pixels of the stored image, with the convention predict.py
takes; the crop shifts the principal point, the resize scales focal length and principal point
by the same factors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from m4depthu.data.decode import resize_bilinear, resize_nearest


@dataclass(frozen=True)
class FrameFit:
    """How a stored frame of size ``stored`` (H, W) becomes ``target`` (h, w): crop, then resize."""

    stored: tuple[int, int]
    target: tuple[int, int]

    @property
    def crop(self) -> tuple[int, int, int, int]:
        """``(top, left, height, width)`` of the centred crop with the target's aspect ratio."""
        height, width = self.stored
        h, w = self.target
        if width * h > height * w:  # stored is wider: crop columns
            keep = int(round(height * w / h))
            left = (width - keep) // 2
            return 0, left, height, keep
        keep = int(round(width * h / w))
        top = (height - keep) // 2
        return top, 0, keep, width

    def intrinsics(self, intrinsics: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Stored ``(fx, fy, cx, cy)`` -> focal (2,) and principal point (2,) at the target size, float32."""
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        top, left, height, width = self.crop
        sy, sx = self.target[0] / height, self.target[1] / width
        return (
            np.array([fx * sx, fy * sy], dtype=np.float32),
            np.array([(cx - left) * sx, (cy - top) * sy], dtype=np.float32),
        )

    def image(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) colour -> (h, w, 3), bilinear."""
        top, left, height, width = self.crop
        return resize_bilinear(image[top : top + height, left : left + width], self.target)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        """(H, W) depth in metres (0 = invalid) -> (h, w), nearest."""
        top, left, height, width = self.crop
        return resize_nearest(depth[top : top + height, left : left + width], self.target)
