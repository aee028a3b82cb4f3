"""Domain-invariant normalisation layer (DINL) of the encoder's first level."""

from __future__ import annotations

import torch
from torch import nn


def domain_invariant_normalize(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Per-sample channel standardisation by the *variance*, then per-pixel L2 normalisation.

    Args:
        x: (B, C, H, W).

    Returns:
        (B, C, H, W): ``y = (x - mean) / (var + eps)`` per sample and channel over pixels (divided
        by the variance, not the standard deviation, as the reference does), then
        ``y / sqrt(max(sum_c y^2, eps))`` at every pixel.
    """
    mean = x.mean(dim=(2, 3), keepdim=True)
    variance = ((x - mean) ** 2).mean(dim=(2, 3), keepdim=True)
    y = (x - mean) / (variance + eps)
    return y / torch.sqrt(torch.clamp((y * y).sum(dim=1, keepdim=True), min=eps))


class DomainInvariantNorm(nn.Module):
    """DINL with a learnt per-channel scale (init 1) and bias (init 0)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W)."""
        return domain_invariant_normalize(x) * self.scale.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)
