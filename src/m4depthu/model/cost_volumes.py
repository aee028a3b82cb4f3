"""The two cost volumes of a decoder level.

* Parallax-sweeping cost volume (PSCV): correlation of the current features with the previous
  frame's features sampled along the epipolar direction at 2r+1 parallax candidates around the
  prior. Channel order group-major, candidate-minor; no activation.
* Spatial-neighbourhood cost volume (SNCV): correlation of the current features with themselves
  over a (2r+1)^2 neighbourhood. Channel order offset-major, group-minor; LeakyReLU(0.1).

Both are computed in float32 (the reference used float16; the difference is ~2e-4 on unit-norm
features, see docs/fidelity.md).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from m4depthu.geometry.parallax import VirtualCamera
from m4depthu.geometry.warp import bilinear_sample


def _group_mean_products(a: torch.Tensor, b: torch.Tensor, groups: int) -> torch.Tensor:
    """Mean over each channel group of a*b. a: (B, C, ...), b broadcastable -> (B, groups, ...)."""
    product = a * b
    shape = product.shape
    return product.reshape(shape[0], groups, shape[1] // groups, *shape[2:]).mean(dim=2)


def parallax_sweeping_cost_volume(
    current: torch.Tensor,
    previous: torch.Tensor,
    parallax_prior: torch.Tensor,
    camera: VirtualCamera,
    principal: torch.Tensor,
    groups: int,
    search_range: int = 4,
) -> torch.Tensor:
    """PSCV.

    Args:
        current, previous: (B, C, H, W) group-normalised features of frames t and t-1.
        parallax_prior: (B, 1, H, W) prior parallax in pixels of this map.
        camera: virtual-camera quantities of this map (``virtual_camera``).
        principal: (B, 2) principal point of this map, pixels.
        groups: number of channel groups.

    Returns:
        (B, groups * (2r+1), H, W); channel ``g * (2r+1) + (m + r)`` is the mean over group g's
        channels of ``current * previous`` sampled at candidate parallax ``clip(prior + m, 1e-6, 1e6)``.
    """
    batch, channels, height, width = current.shape
    n_candidates = 2 * search_range + 1
    offsets = torch.arange(-search_range, search_range + 1, device=current.device, dtype=current.dtype)
    candidates = torch.clamp(parallax_prior + offsets.view(1, -1, 1, 1), 1e-6, 1e6)  # (B, M, H, W)
    # Position of each candidate in the previous image, as pixel indices (offset + c - 0.5).
    cx = principal[:, 0].view(-1, 1, 1, 1)
    cy = principal[:, 1].view(-1, 1, 1, 1)
    cols = camera.i_v + candidates * (camera.delta_x / camera.s) + cx - 0.5
    rows = camera.j_v + candidates * (camera.delta_y / camera.s) + cy - 0.5
    # One sampling call for all candidates: stack them along the output height.
    sampled = bilinear_sample(previous, rows.reshape(batch, n_candidates * height, width), cols.reshape(batch, n_candidates * height, width))
    sampled = sampled.reshape(batch, channels, n_candidates, height, width)
    cost = _group_mean_products(current.unsqueeze(2), sampled, groups)  # (B, G, M, H, W)
    return cost.reshape(batch, groups * n_candidates, height, width)


def spatial_neighbourhood_cost_volume(features: torch.Tensor, groups: int, search_range: int = 3) -> torch.Tensor:
    """SNCV ("autocorrelation").

    Args:
        features: (B, C, H, W) group-normalised current features.

    Returns:
        (B, (2r+1)^2 * groups, H, W); channel ``((dy + r)(2r+1) + (dx + r)) * groups + g`` is the
        mean over group g of ``f(i, j) f(i+dy, j+dx)`` (0 outside the image), then LeakyReLU(0.1).
    """
    batch, channels, height, width = features.shape
    size = 2 * search_range + 1
    padded = F.pad(features, (search_range,) * 4)
    shifted = torch.stack(
        [padded[:, :, dy : dy + height, dx : dx + width] for dy in range(size) for dx in range(size)],
        dim=1,
    )  # (B, size*size, C, H, W)
    product = (shifted * features.unsqueeze(1)).reshape(batch, size * size, groups, channels // groups, height, width)
    cost = product.mean(dim=3).reshape(batch, size * size * groups, height, width)
    return F.leaky_relu(cost, 0.1)
