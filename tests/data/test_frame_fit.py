"""m4depthu.data.frame_fit: centre crop to the target aspect, resize, intrinsics that follow."""

from __future__ import annotations

import numpy as np

from m4depthu.data.frame_fit import FrameFit


def test_crop_keeps_the_target_aspect_and_is_centred():
    assert FrameFit((480, 640), (128, 192)).crop == (26, 0, 427, 640)  # 640 * 128 / 192 = 426.7 rows
    assert FrameFit((480, 640), (192, 256)).crop == (0, 0, 480, 640)  # same aspect: no crop
    assert FrameFit((480, 640), (64, 64)).crop == (0, 80, 480, 480)


def test_a_point_projects_where_the_fitted_intrinsics_say():
    fit = FrameFit((480, 640), (128, 192))
    fx, fy, cx, cy = 517.3, 516.5, 318.6, 255.3
    focal, principal = fit.intrinsics((fx, fy, cx, cy))
    point = np.array([0.3, -0.2, 2.0])
    u, v = fx * point[0] / point[2] + cx, fy * point[1] / point[2] + cy  # stored pixels
    top, left, height, width = fit.crop
    expected = ((u - left) * 192 / width, (v - top) * 128 / height)
    got = (focal[0] * point[0] / point[2] + principal[0], focal[1] * point[1] / point[2] + principal[1])
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    assert abs(focal[0] / focal[1] - fx / fy) < 1e-3  # square pixels stay square (up to the crop's whole rows)


def test_depth_is_resized_without_blending_holes():
    depth = np.zeros((4, 8), dtype=np.float32)
    depth[:, 4:] = 3.0
    depth[1, 5] = 0.0
    fitted = FrameFit((4, 8), (2, 4)).depth(depth)
    assert set(np.unique(fitted)) <= {0.0, 3.0}
    image = np.ones((4, 8, 3), dtype=np.float32)
    assert FrameFit((4, 8), (2, 4)).image(image).shape == (2, 4, 3)
