"""Resizing with the exact semantics the reference used.

* ``resize_bilinear``: TF2 bilinear (half-pixel centres, no antialias), used on images and dense
  ground truth.
* ``resize_nearest``: TF2 nearest = torch ``'nearest-exact'`` (half-pixel), never ``'nearest'``.
* ``upsample_legacy_bilinear``: TF1 legacy bilinear (no half-pixel offset, ``align_corners=False``),
  used between decoder levels.
* ``downscale_sparse``: block mean of the valid (> 0) entries, for sparse LiDAR ground truth.
* ``downscale_valid_bilinear``: TF2 bilinear of the valid entries only (normalised), for dense
  ground truth with holes (an RGB-D camera's 0 = no measurement).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def resize_bilinear(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """TF2 bilinear resize of (B, C, H, W) to ``size = (h, w)``."""
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=False)


def resize_nearest(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """TF2 nearest resize of (B, C, H, W): output j takes input floor((j + 0.5) * in / out)."""
    return F.interpolate(x, size=size, mode="nearest-exact")


def _legacy_axis(in_size: int, out_size: int, device: torch.device, dtype: torch.dtype):
    position = torch.arange(out_size, device=device, dtype=torch.float64) * (in_size / out_size)
    lower = torch.floor(position)
    weight = (position - lower).to(dtype)
    lower = lower.long()
    upper = torch.clamp(lower + 1, max=in_size - 1)
    return lower, upper, weight


def _upsample_legacy_x2(x: torch.Tensor, dim: int) -> torch.Tensor:
    """The legacy bilinear x2 along ``dim`` without index tensors (the decoder's case, ~3x fewer
    operators): even outputs are the inputs, odd ones ``a_i + (a_{i+1} - a_i) * 0.5`` with the
    last input repeated, the values of the general path (whose even weight is exactly 0)."""
    n = x.shape[dim]
    following = torch.cat([x.narrow(dim, 1, n - 1), x.narrow(dim, n - 1, 1)], dim) if n > 1 else x
    odd = x + (following - x) * 0.5
    dim = dim % x.dim()
    return torch.stack([x, odd], dim + 1).flatten(dim, dim + 1)


def upsample_legacy_bilinear(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """TF1 legacy bilinear resize of (B, C, H, W) to ``size`` (``half_pixel_centers=False``).

    Output index j samples the input at ``j * in / out``; the upper neighbour is clamped to the
    last row/column. For x2 along one axis: ``[a0, (a0+a1)/2, a1, ..., a_{n-1}, a_{n-1}]``.
    """
    if tuple(size) == (2 * x.shape[-2], 2 * x.shape[-1]):
        return _upsample_legacy_x2(_upsample_legacy_x2(x, -2), -1)
    return _upsample_legacy_indexed(x, size)


def _upsample_legacy_indexed(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``upsample_legacy_bilinear`` for any size, with gathered neighbours and weights."""
    out_h, out_w = size
    r0, r1, wr = _legacy_axis(x.shape[-2], out_h, x.device, x.dtype)
    c0, c1, wc = _legacy_axis(x.shape[-1], out_w, x.device, x.dtype)
    top, bottom = x.index_select(-2, r0), x.index_select(-2, r1)
    rows = top + (bottom - top) * wr.view(-1, 1)
    left, right = rows.index_select(-1, c0), rows.index_select(-1, c1)
    return left + (right - left) * wc


def downscale_sparse(
    x: torch.Tensor, size: tuple[int, int], valid: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Downscale sparse ground truth (B, C, H, W) by non-overlapping block means of its valid entries.

    Args:
        valid: (B, C, H, W) validity (1 = a measurement); None = the strictly positive entries of
            ``x`` (the reference's rule, which also drops a valid log-depth <= 0, i.e. a depth <= 1 m).

    Returns:
        ``(values, mask)``, each (B, C, h, w): mean of the valid entries of each block (0 where
        none) and 1 where the block has at least one valid entry.
    """
    batch, channels, height, width = x.shape
    h, w = size
    if height % h or width % w:
        raise ValueError(f"sparse downscale needs integer factors, got {(height, width)} -> {size}")
    blocks = x.reshape(batch, channels, h, height // h, w, width // w)
    if valid is None:
        valid = (blocks > 0).to(x.dtype)
    else:
        valid = valid.to(x.dtype).reshape(blocks.shape)
        blocks = blocks * valid
    total = (blocks * valid).sum(dim=(3, 5))
    count = valid.sum(dim=(3, 5))
    return total / (count + 1e-12), (count > 0).to(x.dtype)


def downscale_valid_bilinear(
    x: torch.Tensor, valid: torch.Tensor, size: tuple[int, int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """TF2 bilinear resize of ``x`` (B, C, H, W) in which invalid entries take no part.

    Each output is the bilinear weighting of its valid taps only, renormalised to their weight
    (``bilinear(x · valid) / bilinear(valid)``), so an invalid value never blends into a valid one.

    Args:
        valid: (B, C, H, W) validity (1 = a measurement, 0 = none).

    Returns:
        ``(values, mask)`` (B, C, h, w): the renormalised values (0 where no tap is valid) and 1
        where at least one tap is valid.
    """
    valid = valid.to(x.dtype)
    weight = resize_bilinear(valid, size)
    total = resize_bilinear(x * valid, size)
    mask = (weight > 0).to(x.dtype)
    return torch.where(weight > 0, total / weight.clamp(min=1e-12), torch.zeros_like(total)), mask
