"""Backward warping: bilinear sampling with border clamping, flow warping and reprojection.

Coordinates are pixel indices (row, column) of the sampled map; a flow has channel 0 = row (y)
displacement and channel 1 = column (x) displacement, and is *added* to the pixel grid.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from m4depthu.geometry.camera import pixel_offsets
from m4depthu.geometry.rotation import as_rotation_matrix


def _normalise(coordinate: torch.Tensor, size: int) -> torch.Tensor:
    if size == 1:
        return torch.zeros_like(coordinate)
    return coordinate * (2.0 / (size - 1)) - 1.0


def bilinear_sample(image: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """Sample ``image`` at arbitrary (row, column) positions, clamped to the border.

    Args:
        image: (B, C, H, W).
        rows, cols: (B, Ho, Wo) positions in pixel-index units (0 = centre of the first pixel).

    Returns:
        (B, C, Ho, Wo). Positions outside [0, H-1] x [0, W-1] take the border value; the gradient
        w.r.t. the positions is zero there.
    """
    height, width = image.shape[-2:]
    # Non-finite positions (from a diverged estimate) would index out of bounds inside grid_sample
    # and crash the process: map them into the image first (the result is garbage, not a segfault).
    rows = torch.nan_to_num(rows, nan=0.0, posinf=height - 1.0, neginf=0.0).clamp(0.0, height - 1.0)
    cols = torch.nan_to_num(cols, nan=0.0, posinf=width - 1.0, neginf=0.0).clamp(0.0, width - 1.0)
    grid = torch.stack([_normalise(cols, width), _normalise(rows, height)], dim=-1)
    return F.grid_sample(image, grid, mode="bilinear", padding_mode="border", align_corners=True)


def pixel_index_grid(height: int, width: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Row and column indices, each (1, H, W), dtype/device of ``like``."""
    rows = torch.arange(height, device=like.device, dtype=like.dtype).view(1, height, 1).expand(1, height, width)
    cols = torch.arange(width, device=like.device, dtype=like.dtype).view(1, 1, width).expand(1, height, width)
    return rows, cols


def dense_image_warp(image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Backward-warp ``image`` (B, C, H, W) by ``flow`` (B, 2, H, W) = (dy, dx) in pixels.

    ``out[b, :, i, j] = image[b, :, i + dy, j + dx]`` (bilinear, border-clamped).
    """
    rows, cols = pixel_index_grid(image.shape[-2], image.shape[-1], flow)
    return bilinear_sample(image, rows + flow[:, 0], cols + flow[:, 1])


def reprojection_flow(
    depth: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
) -> torch.Tensor:
    """Flow (B, 2, H, W) = (dy, dx) from current pixels to their position in the previous image.

    Args:
        depth: (B, 1, H, W) depth of the current pixels in metres.
        rotation: (B, 4) quaternion (w, x, y, z) current -> previous, or its (B, 3, 3) matrix;
            translation (B, 3) metres;
        focal, principal: (B, 2) in pixels of the map. ``X_prev = R X_curr + t``; points behind
        the previous camera are not masked.
    """
    u, v = pixel_offsets(depth.shape[-2], depth.shape[-1], principal, dtype=depth.dtype)
    fx = focal[:, 0].view(-1, 1, 1, 1)
    fy = focal[:, 1].view(-1, 1, 1, 1)
    x, y = u / fx * depth, v / fy * depth
    rmat = as_rotation_matrix(rotation).reshape(-1, 3, 3, 1, 1, 1)
    t = translation.view(-1, 3, 1, 1, 1)
    xp = rmat[:, 0, 0] * x + rmat[:, 0, 1] * y + rmat[:, 0, 2] * depth + t[:, 0]
    yp = rmat[:, 1, 0] * x + rmat[:, 1, 1] * y + rmat[:, 1, 2] * depth + t[:, 1]
    zp = rmat[:, 2, 0] * x + rmat[:, 2, 1] * y + rmat[:, 2, 2] * depth + t[:, 2]
    return torch.cat([fy * yp / zp - v, fx * xp / zp - u], dim=1)


def reproject(
    values: torch.Tensor,
    depth: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
) -> torch.Tensor:
    """Bring previous-frame data onto the current pixel grid using the current depth.

    Args:
        values: (B, C, H, W) map on the previous frame's grid (e.g. the previous image).
        depth: (B, 1, H, W) depth of the current frame's pixels, metres.

    Returns:
        (B, C, H, W): ``values`` sampled where each current pixel lands in the previous image.
    """
    return dense_image_warp(values, reprojection_flow(depth, rotation, translation, focal, principal))
