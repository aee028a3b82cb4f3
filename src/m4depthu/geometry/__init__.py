"""The project's single geometry module: every other module uses these pure functions.

Conventions (see docs/conventions.md): maps (B, C, H, W); quaternions (w, x, y, z) from the
current to the previous camera; ``X_prev = R X_curr + t``; intrinsics in pixels with pixel centres
at +0.5; depth in metres.
"""

from m4depthu.geometry.camera import level_intrinsics, pixel_offsets, scale_intrinsics
from m4depthu.geometry.padding import pad_tf_same, tf_same_padding_amounts
from m4depthu.geometry.parallax import (
    UNCERTAINTY_MODES,
    DepthEstimate,
    ParallaxEstimate,
    VirtualCamera,
    depth_to_parallax,
    parallax_to_depth,
    previous_depth_to_parallax,
    virtual_camera,
)
from m4depthu.geometry.resize import downscale_sparse, resize_bilinear, resize_nearest, upsample_legacy_bilinear
from m4depthu.geometry.rotation import (
    as_rotation_matrix,
    quaternion_conjugate,
    quaternion_from_euler_zyx,
    quaternion_multiply,
    quaternion_rotate,
    quaternion_to_rotation_matrix,
    rotation_matrix_to_quaternion,
)
from m4depthu.geometry.warp import bilinear_sample, dense_image_warp, reproject, reprojection_flow

__all__ = [
    "UNCERTAINTY_MODES",
    "DepthEstimate",
    "ParallaxEstimate",
    "VirtualCamera",
    "as_rotation_matrix",
    "bilinear_sample",
    "dense_image_warp",
    "depth_to_parallax",
    "downscale_sparse",
    "level_intrinsics",
    "pad_tf_same",
    "parallax_to_depth",
    "pixel_offsets",
    "previous_depth_to_parallax",
    "quaternion_conjugate",
    "quaternion_from_euler_zyx",
    "quaternion_multiply",
    "quaternion_rotate",
    "quaternion_to_rotation_matrix",
    "reproject",
    "reprojection_flow",
    "resize_bilinear",
    "resize_nearest",
    "rotation_matrix_to_quaternion",
    "scale_intrinsics",
    "tf_same_padding_amounts",
    "upsample_legacy_bilinear",
    "virtual_camera",
]
