"""Ground truth as the losses see it: clipped depth, gt parallax, per-level downscaling."""

from __future__ import annotations

import torch

from m4depthu.geometry.parallax import depth_to_parallax
from m4depthu.geometry.resize import downscale_sparse, downscale_valid_bilinear, resize_bilinear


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


def downscale_map(
    x: torch.Tensor, size: tuple[int, int], sparse: bool, valid: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground truth (B, 1, H, W) at a level's size, with its validity mask.

    Dense maps: TF2 bilinear (half-pixel, no antialias), mask all ones, where every pixel is valid
    (the reference; Mid-Air has no hole); with holes (``valid`` 0 somewhere: an RGB-D camera's
    missing measurements), the bilinear weighting of the valid pixels only, mask where a level
    pixel has a valid tap (:func:`~m4depthu.geometry.resize.downscale_valid_bilinear`). Sparse maps
    (LiDAR): block mean of the valid entries (``valid``; None = the positive entries, the
    reference's rule), mask where a block has one. So a pixel without ground truth never reaches a
    loss term, whatever ``sparse`` says.

    Args:
        valid: (B, 1, H, W) 1 where the ground truth is a measurement (depth > 0); None = all valid.
    """
    if sparse:
        return downscale_sparse(x, size, valid)
    if valid is not None and not bool(valid.all()):
        return downscale_valid_bilinear(x, valid, size)
    resized = resize_bilinear(x, size)
    return resized, torch.ones_like(resized)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum(x * mask) / (sum(mask) + 1e-12) over the whole batch; masked-out values must be finite."""
    return (x * mask).sum() / (mask.sum() + 1e-12)
