"""Domain-invariant normalisation layer (DINL) of the encoder's first level."""

from __future__ import annotations

import torch
from torch import nn

from m4depthu.model.fast_paths import FAST_PATHS

#: Use the hand-written backward when a gradient is recorded (benchmarks A/B it).


def domain_invariant_normalize(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Per-sample channel standardisation by the *variance*, then per-pixel L2 normalisation.

    Args:
        x: (B, C, H, W).

    Returns:
        (B, C, H, W): ``y = (x - mean) / (var + eps)`` per sample and channel over pixels (divided
        by the variance, not the standard deviation, as the reference does), then
        ``y / sqrt(max(sum_c y^2, eps))`` at every pixel.
    """
    if FAST_PATHS.dinl_custom_backward and torch.is_grad_enabled() and x.requires_grad and not torch.jit.is_tracing():
        return _DomainInvariantNormalize.apply(x, eps)
    mean = x.mean(dim=(2, 3), keepdim=True)
    variance = ((x - mean) ** 2).mean(dim=(2, 3), keepdim=True)
    y = (x - mean) / (variance + eps)
    return y / torch.sqrt(torch.clamp((y * y).sum(dim=1, keepdim=True), min=eps))


class _DomainInvariantNormalize(torch.autograd.Function):
    """``domain_invariant_normalize`` with a hand-written backward. At level 1 it runs on
    full-resolution maps, where autograd's chain of a dozen elementwise gradients were a large
    share of the encoder's training time (docs/performance.md, "Fast paths in the code").
    With y = (x - mean) * inv,
    inv = 1 / (var + eps), r = 1 / sqrt(max(sum_c y^2, eps)) and z = y r:
    g_y = r g_z - y r^3 sum_c(g_z y)  (second term only where sum_c y^2 > eps),
    g_d = inv g_y - (2 / N) y sum_pixels(g_y y),  g_x = g_d - mean_pixels(g_d)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, eps: float) -> torch.Tensor:
        mean = x.mean(dim=(2, 3), keepdim=True)
        centred = x - mean
        inv = 1.0 / ((centred * centred).mean(dim=(2, 3), keepdim=True) + eps)
        y = centred * inv
        squares = (y * y).sum(dim=1, keepdim=True)
        r = 1.0 / torch.sqrt(torch.clamp(squares, min=eps))
        ctx.save_for_backward(y, inv, r, squares > eps)
        return y * r

    @staticmethod
    def backward(ctx, grad_z: torch.Tensor):
        y, inv, r, unclamped = ctx.saved_tensors
        pixels = y.shape[2] * y.shape[3]
        # elementwise ops on mixed layouts (channels-last y, NCHW gradient) take a slow strided path
        layout = (
            torch.channels_last
            if y.is_contiguous(memory_format=torch.channels_last) and not y.is_contiguous()
            else torch.contiguous_format
        )
        grad_z = grad_z.contiguous(memory_format=layout)
        along_y = (grad_z * y).sum(dim=1, keepdim=True)
        grad_y = grad_z * r - y * (r * r * r * along_y * unclamped)
        grad_d = grad_y * inv - y * ((2.0 / pixels) * (grad_y * y).sum(dim=(2, 3), keepdim=True))
        return grad_d - grad_d.mean(dim=(2, 3), keepdim=True), None


class DomainInvariantNorm(nn.Module):
    """DINL with a learnt per-channel scale (init 1) and bias (init 0)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W)."""
        return domain_invariant_normalize(x) * self.scale.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)
