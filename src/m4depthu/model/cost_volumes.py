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
from m4depthu.model.fast_paths import FAST_PATHS

#: Use the hand-written backwards of the SNCV and of the PSCV correlation when a gradient is
#: recorded (benchmarks A/B them; bench/studies/fidelity_vs_reference.py switches them off to emulate
#: the reference's float16 products).


def _group_mean_products(a: torch.Tensor, b: torch.Tensor, groups: int) -> torch.Tensor:
    """Mean over each channel group of a*b. a: (B, C, ...), b broadcastable -> (B, groups, ...)."""
    product = a * b
    shape = product.shape
    return product.reshape(shape[0], groups, shape[1] // groups, *shape[2:]).mean(dim=2)


class _GroupCorrelation(torch.autograd.Function):
    """``_group_mean_products(current.unsqueeze(2), sampled, groups)`` with a hand-written
    backward: autograd of the broadcast product and the mean materialises the expanded
    gradient, divides it on a stride-0 view and copies it back (four passes over the (B, C, M,
    H, W) tensor); here each input gradient is one broadcast product (and a sum over M)."""

    @staticmethod
    def forward(ctx, current: torch.Tensor, sampled: torch.Tensor, groups: int) -> torch.Tensor:
        ctx.save_for_backward(current, sampled)
        ctx.groups = groups
        return _group_mean_products(current.unsqueeze(2), sampled, groups)

    @staticmethod
    def backward(ctx, grad_cost: torch.Tensor):
        current, sampled = ctx.saved_tensors
        batch, channels, candidates, height, width = sampled.shape
        groups = ctx.groups
        group_size = channels // groups
        grad = (grad_cost / group_size).unsqueeze(2)  # (B, G, 1, M, H, W)
        grad_current = grad_sampled = None
        if ctx.needs_input_grad[0]:
            products = sampled.reshape(batch, groups, group_size, candidates, height, width) * grad
            grad_current = products.sum(dim=3).reshape(batch, channels, height, width)
        if ctx.needs_input_grad[1]:
            grad_sampled = (grad * current.reshape(batch, groups, group_size, 1, height, width)).reshape(sampled.shape)
        return grad_current, grad_sampled, None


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
    sampled = bilinear_sample(
        previous, rows.reshape(batch, n_candidates * height, width), cols.reshape(batch, n_candidates * height, width)
    )
    sampled = sampled.reshape(batch, channels, n_candidates, height, width)
    if (
        FAST_PATHS.pscv_custom_backward
        and torch.is_grad_enabled()
        and (current.requires_grad or sampled.requires_grad)
        and not torch.jit.is_tracing()
    ):
        cost = _GroupCorrelation.apply(current, sampled, groups)
    else:
        cost = _group_mean_products(current.unsqueeze(2), sampled, groups)  # (B, G, M, H, W)
    return cost.reshape(batch, groups * n_candidates, height, width)


def _sncv_offsets(height: int, width: int, search_range: int):
    """The 25 (of 49) offsets whose products are computed, with their valid windows:
    (index, mirror index, dy, dx, (y0, y1, x0, x1)); the window is empty where the neighbour is
    outside the image everywhere."""
    size = 2 * search_range + 1
    for dy in range(0, search_range + 1):
        for dx in range(-search_range, search_range + 1):
            if dy == 0 and dx < 0:
                continue  # filled with its mirror (-dy, -dx)
            index = (dy + search_range) * size + (dx + search_range)
            mirror = (search_range - dy) * size + (search_range - dx)
            window = (max(0, -dy), min(height, height - dy), max(0, -dx), min(width, width - dx))
            yield index, mirror, dy, dx, window


def _sncv_pre_activation(features: torch.Tensor, groups: int, search_range: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, (2r+1)^2, groups, H, W): group means of f(p) f(p+d), 0 outside."""
    batch, channels, height, width = features.shape
    size = 2 * search_range + 1
    group_size = channels // groups
    # Only the valid window of each offset is multiplied (no (B, 49, C, H, W) stack of shifted
    # copies), then zero-padded back to (H, W). The products are symmetric, f(p) f(p+d) =
    # f(p+d) f(p), so offset -d holds the values of offset d shifted by d: 25 of the 49 products are
    # computed. Pad + stack (rather than writes into a preallocated output) also exports to ONNX
    # as plain Pad/Concat. Same values as the direct formulation up to float rounding of the mean.
    maps: list[torch.Tensor | None] = [None] * (size * size)
    zeros = None
    for index, mirror, dy, dx, (y0, y1, x0, x1) in _sncv_offsets(height, width, search_range):
        if y1 <= y0 or x1 <= x0:
            if zeros is None:
                zeros = features.new_zeros(batch, groups, height, width)
            maps[index] = maps[mirror] = zeros
            continue
        here = features[:, :, y0:y1, x0:x1]
        there = features[:, :, y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        cost = (here * there).reshape(batch, groups, group_size, y1 - y0, x1 - x0).mean(dim=2)
        maps[index] = F.pad(cost, (x0, width - x1, y0, height - y1))
        if dy or dx:
            maps[mirror] = F.pad(cost, (x0 + dx, width - x1 - dx, y0 + dy, height - y1 - dy))
    return torch.stack(maps, dim=1)


class _SNCVFunction(torch.autograd.Function):
    """SNCV with a hand-written backward. Autograd of the windowed formulation materialises a
    zero-filled full-size gradient per slice, pad and mirror (~100 per level); here the gradient
    of each offset is accumulated in place into one (B, C, H, W) buffer. Same values as autograd
    (tests/test_cost_volumes_backward.py)."""

    @staticmethod
    def forward(ctx, features: torch.Tensor, groups: int, search_range: int) -> torch.Tensor:
        pre = _sncv_pre_activation(features, groups, search_range)
        ctx.save_for_backward(features, pre)
        ctx.groups, ctx.search_range = groups, search_range
        return F.leaky_relu(pre, 0.1)

    @staticmethod
    def backward(ctx, grad_output: torch.Tensor):
        features, pre = ctx.saved_tensors
        groups, search_range = ctx.groups, ctx.search_range
        batch, channels, height, width = features.shape
        group_size = channels // groups
        # through the LeakyReLU, and the 1/group_size of the mean
        grad_pre = torch.where(pre > 0, grad_output, grad_output * 0.1) / group_size  # (B, 49, G, H, W)
        # a fresh contiguous buffer: the in-place adds below must not land in a reshape copy
        grad = features.new_zeros(batch, groups, group_size, height, width)
        f = features.reshape(batch, groups, group_size, height, width)
        for index, mirror, dy, dx, (y0, y1, x0, x1) in _sncv_offsets(height, width, search_range):
            if y1 <= y0 or x1 <= x0:
                continue
            # the map of offset d at q and the map of -d at q + d are the same product
            g = grad_pre[:, index, :, y0:y1, x0:x1]
            if dy or dx:
                g = g + grad_pre[:, mirror, :, y0 + dy : y1 + dy, x0 + dx : x1 + dx]
            g = g.unsqueeze(2)
            grad[:, :, :, y0:y1, x0:x1].addcmul_(g, f[:, :, :, y0 + dy : y1 + dy, x0 + dx : x1 + dx])
            grad[:, :, :, y0 + dy : y1 + dy, x0 + dx : x1 + dx].addcmul_(g, f[:, :, :, y0:y1, x0:x1])
        return grad.reshape(batch, channels, height, width), None, None


def spatial_neighbourhood_cost_volume(features: torch.Tensor, groups: int, search_range: int = 3) -> torch.Tensor:
    """SNCV ("autocorrelation").

    Args:
        features: (B, C, H, W) group-normalised current features.

    Returns:
        (B, (2r+1)^2 * groups, H, W); channel ``((dy + r)(2r+1) + (dx + r)) * groups + g`` is the
        mean over group g of ``f(i, j) f(i+dy, j+dx)`` (0 outside the image), then LeakyReLU(0.1).
    """
    if not FAST_PATHS.sncv_shifted_products:
        return stacked_sncv(features, groups, search_range)
    batch, _, height, width = features.shape
    size = 2 * search_range + 1
    if (
        FAST_PATHS.sncv_custom_backward
        and torch.is_grad_enabled()
        and features.requires_grad
        and not torch.jit.is_tracing()
    ):
        cost_volume = _SNCVFunction.apply(features, groups, search_range)
    else:
        cost_volume = F.leaky_relu(_sncv_pre_activation(features, groups, search_range), 0.1)
    return cost_volume.reshape(batch, size * size * groups, height, width)


def stacked_sncv(features: torch.Tensor, groups: int, search_range: int = 3) -> torch.Tensor:
    """The SNCV in its plain formulation: a (B, (2r+1)^2, C, H, W) stack of shifted copies,
    multiplied and group-averaged at once (slower and larger than the shifted-product sums; the
    A/B baseline of docs/performance.md, ``fast_paths(sncv_shifted_products=False)``)."""
    batch, channels, height, width = features.shape
    size = 2 * search_range + 1
    padded = F.pad(features, (search_range,) * 4)
    shifted = torch.stack(
        [padded[:, :, dy : dy + height, dx : dx + width] for dy in range(size) for dx in range(size)], dim=1
    )
    product = (shifted * features.unsqueeze(1)).reshape(batch, size * size, groups, channels // groups, height, width)
    return F.leaky_relu(product.mean(dim=3).reshape(batch, size * size * groups, height, width), 0.1)
