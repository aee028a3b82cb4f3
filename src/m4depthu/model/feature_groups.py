"""Feature-group normalisation used before the cost volumes."""

from __future__ import annotations

import torch


def feature_groups_for_level(level: int, subdivide: bool = True) -> int:
    """Number of channel groups at decoder level ``level`` (1-based): 2^floor(l/2), or 1."""
    return 2 ** (level // 2) if subdivide else 1


def normalize_feature_groups(features: torch.Tensor, groups: int) -> torch.Tensor:
    """L2-normalise each contiguous chunk of channels independently at every pixel.

    Args:
        features: (B, C, H, W) with C divisible by ``groups``.

    Returns:
        (B, C, H, W), each chunk of C/groups channels of unit norm. No epsilon (as the reference):
        an all-zero chunk gives NaN.
    """
    batch, channels, height, width = features.shape
    chunks = features.reshape(batch, groups, channels // groups, height, width)
    chunks = chunks / torch.sqrt((chunks * chunks).sum(dim=2, keepdim=True))
    return chunks.reshape(batch, channels, height, width)
