"""Ground truth as the losses see it: clipped depth, gt parallax, per-level downscaling."""

from __future__ import annotations

import torch

from m4depthu.geometry.parallax import depth_to_parallax
from m4depthu.geometry.resize import downscale_sparse, resize_bilinear


def ground_truth_parallax(
    depth: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
    min_depth: float = 0.01,
    max_depth: float = 200.0,
) -> torch.Tensor:
    """Parallax (full-resolution pixels) of the ground-truth depth (B, 1, H, W) clipped to the range."""
    return depth_to_parallax(torch.clamp(depth, min_depth, max_depth), rotation, translation, focal, principal)


def downscale_map(x: torch.Tensor, size: tuple[int, int], sparse: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground truth (B, 1, H, W) at a level's size, with its validity mask.

    Dense maps: TF2 bilinear (half-pixel, no antialias), mask all ones. Sparse maps (LiDAR): block
    mean of the positive entries, mask where a block has one.
    """
    if sparse:
        return downscale_sparse(x, size)
    resized = resize_bilinear(x, size)
    return resized, torch.ones_like(resized)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum(x * mask) / (sum(mask) + 1e-12) over the whole batch; masked-out values must be finite."""
    return (x * mask).sum() / (mask.sum() + 1e-12)
