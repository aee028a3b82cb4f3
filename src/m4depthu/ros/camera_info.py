"""The intrinsics of a ``sensor_msgs/CameraInfo`` for one image."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class CameraInfoError(ValueError):
    """A camera_info that does not describe the image; ``cause`` is its diagnostics key."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


def intrinsics_for_image(info: Any, width: int, height: int) -> np.ndarray:
    """``(fx, fy, cx, cy)`` float64 from ``info.k`` for an image of ``width`` x ``height`` pixels.

    Raises:
        CameraInfoError: ``camera_info_size`` (the camera_info is for another resolution), or
            ``bad_camera_info`` (K not finite, fx or fy not positive).
    """
    if (int(info.width), int(info.height)) != (int(width), int(height)):
        raise CameraInfoError(
            "camera_info_size", f"camera_info is for {info.width}x{info.height} images, the image is {width}x{height}"
        )
    k = [float(v) for v in info.k]
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise CameraInfoError("bad_camera_info", f"camera_info K = {k} has no finite fx, fy > 0, cx, cy")
    return np.array([fx, fy, cx, cy], dtype=np.float64)
