"""Pinhole camera helpers: pixel-centre grids and per-level intrinsics.

Intrinsics are in pixels of the map they describe; pixel (row v, column u) has its centre at
(u + 0.5, v + 0.5).
"""

from __future__ import annotations

import torch


def pixel_offsets(
    height: int, width: int, principal: torch.Tensor, dtype: torch.dtype | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Offsets of every pixel centre from the principal point.

    Args:
        height, width: map size in pixels.
        principal: (B, 2) principal point (cx, cy) in pixels.

    Returns:
        ``(U, V)``, each (B, 1, H, W): ``U = u + 0.5 - cx``, ``V = v + 0.5 - cy`` in pixels.
    """
    dtype = dtype or principal.dtype
    cols = torch.arange(width, device=principal.device, dtype=dtype) + 0.5
    rows = torch.arange(height, device=principal.device, dtype=dtype) + 0.5
    u = cols.view(1, 1, 1, width) - principal[:, 0].view(-1, 1, 1, 1)
    v = rows.view(1, 1, height, 1) - principal[:, 1].view(-1, 1, 1, 1)
    return u.expand(-1, 1, height, width), v.expand(-1, 1, height, width)


def scale_intrinsics(focal: torch.Tensor, principal: torch.Tensor, factor: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Intrinsics of the same camera on a map resized by ``factor`` (e.g. 1/2**l for level l).

    Args:
        focal: (B, 2) (fx, fy) in pixels; principal: (B, 2) (cx, cy) in pixels.
    """
    return focal * factor, principal * factor


def level_intrinsics(focal: torch.Tensor, principal: torch.Tensor, level: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Intrinsics at decoder level ``level`` (1 = finest, half the input resolution): f/2^l, c/2^l."""
    return scale_intrinsics(focal, principal, 1.0 / 2**level)
