"""Colour maps for depth, uncertainty and error pictures (uint8 RGB, H x W x 3)."""

from __future__ import annotations

import numpy as np
import torch
from matplotlib import colormaps

DEPTH_RANGE = (1.0, 200.0)  # metres; log scale between these, as the reference's summaries
# One colour map per quantity, for every picture of the project (training pictures, eval.py's
# sample pictures, predict.py's previews): depth on a log scale, near = bright; uncertainty,
# bright = uncertain; relative error, bright = wrong.
DEPTH_COLORMAP = "magma_r"
UNCERTAINTY_COLORMAP = "viridis"
ERROR_COLORMAP = "inferno"
COLOUR_BAR_WIDTH = 72  # pixels, the colour bars of pictures drawn without matplotlib


def _as_numpy(x: torch.Tensor | np.ndarray) -> np.ndarray:
    if torch.is_tensor(x):
        x = x.detach().float().cpu().numpy()
    return np.asarray(x, dtype=np.float32).squeeze()


def colorize(values: np.ndarray, cmap: str, invalid: np.ndarray | None = None) -> np.ndarray:
    """Map values in [0, 1] (H, W) to RGB uint8 (H, W, 3); invalid pixels are black."""
    rgb = colormaps[cmap](np.clip(np.nan_to_num(values), 0.0, 1.0))[..., :3]
    if invalid is not None:
        rgb[invalid] = 0.0
    return (rgb * 255 + 0.5).astype(np.uint8)


def colorize_depth(
    depth: torch.Tensor | np.ndarray, depth_range: tuple[float, float] = DEPTH_RANGE, cmap: str = DEPTH_COLORMAP
) -> np.ndarray:
    """Depth (H, W) in metres, log-scaled over ``depth_range``; 0 (invalid) is black. Near = bright."""
    d = _as_numpy(depth)
    lo, hi = depth_range
    scaled = (np.log(np.clip(d, lo, hi)) - np.log(lo)) / (np.log(hi) - np.log(lo))
    return colorize(scaled, cmap, invalid=d <= 0)


def colorize_uncertainty(
    uncertainty: torch.Tensor | np.ndarray, scale: float | None = None, cmap: str = UNCERTAINTY_COLORMAP
) -> np.ndarray:
    """Uncertainty (H, W) scaled by ``scale`` (default its 99th percentile); bright = uncertain."""
    u = _as_numpy(uncertainty)
    finite = u[np.isfinite(u)]
    scale = scale or (float(np.percentile(finite, 99)) if finite.size else 1.0) or 1.0
    return colorize(u / scale, cmap)


def colorize_error(
    estimate: torch.Tensor | np.ndarray,
    gt: torch.Tensor | np.ndarray,
    max_rel_error: float = 0.5,
    cmap: str = ERROR_COLORMAP,
) -> np.ndarray:
    """|est - gt| / gt (H, W) clipped at ``max_rel_error``; invalid gt is black."""
    e, g = _as_numpy(estimate), _as_numpy(gt)
    valid = g > 0
    rel = np.where(valid, np.abs(e - g) / np.where(valid, g, 1.0), 0.0)
    return colorize(rel / max_rel_error, cmap, invalid=~valid)


def to_rgb8(image: torch.Tensor | np.ndarray) -> np.ndarray:
    """(3, H, W) or (H, W, 3) float image nominally in [0, 1] -> uint8 (H, W, 3)."""
    x = _as_numpy(image)
    if x.ndim == 3 and x.shape[0] == 3:
        x = x.transpose(1, 2, 0)
    return (np.clip(x, 0, 1) * 255 + 0.5).astype(np.uint8)


def side_by_side(pictures: list[np.ndarray], gap: int = 2) -> np.ndarray:
    """Concatenate (H, W, 3) uint8 pictures of equal height horizontally with white gaps."""
    height = pictures[0].shape[0]
    spacer = np.full((height, gap, 3), 255, np.uint8)
    parts = []
    for index, p in enumerate(pictures):
        if index:
            parts.append(spacer)
        parts.append(p)
    return np.concatenate(parts, axis=1)


def colour_bar(
    height: int, cmap: str, low: float, high: float, unit: str, log: bool = True, width: int = COLOUR_BAR_WIDTH
) -> np.ndarray:
    """A vertical colour bar (height, width, 3) uint8 for ``cmap`` from ``low`` (bottom) to
    ``high`` (top), labelled with both ends and ``unit``, for pictures drawn without matplotlib."""
    import cv2

    ramp = np.linspace(1.0, 0.0, max(height, 2))[:, None].repeat(max(width // 4, 4), axis=1)
    bar = colorize(ramp, cmap)
    panel = np.full((max(height, 2), width, 3), 255, dtype=np.uint8)
    panel[:, : bar.shape[1]] = bar
    scale = max(0.3, min(0.45, height / 400))
    x = bar.shape[1] + 3
    cv2.putText(panel, f"{high:.3g}", (x, 12), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        panel, f"{low:.3g}", (x, max(height, 2) - 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA
    )
    label = unit + (" (log)" if log else "")
    cv2.putText(panel, label, (x, max(height, 2) // 2), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return panel
