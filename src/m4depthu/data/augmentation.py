"""Training augmentation (docs/data.md, augmentation): one random draw per window, applied to all frames.

Geometric augmentations change image, depth, motion and camera consistently, so that warping
frame t-1 into frame t with the ground-truth depth still works (tested in
tests/test_data_augmentation.py):

* vertical flip:   rows reversed;    q → (w, −x, y, −z); t → (tx, −ty, tz); cy → H − cy
* horizontal flip: columns reversed; q → (w, x, −y, −z); t → (−tx, ty, tz); cx → W − cx
* transpose (square images only): q → (w, −y, −x, −z); t → (ty, tx, tz); (fx, fy) and (cx, cy)
  are swapped (a no-op for Mid-Air where fx = fy and cx = cy, i.e. identical to the reference).

Colour (TF semantics, no clipping except the HSV saturation): brightness + U(−0.2, 0.2);
contrast (x − mean)·f + mean with f ~ U(0.75, 1.25) and the mean per image and channel;
saturation × U(0.75, 1.25) on HSV S clipped to [0, 1]; hue + U(−0.4, 0.4) of the circle; then
with p = 0.5 inversion x → 1 − x. Factors are shared by the frames of a window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from m4depthu.data.base import AugmentationFlags


@dataclass(frozen=True)
class AugmentationDraw:
    """One random draw (for one window)."""

    vertical_flip: bool = False
    horizontal_flip: bool = False
    transpose: bool = False
    color: bool = False
    brightness: float = 0.0
    contrast: float = 1.0
    saturation: float = 1.0
    hue: float = 0.0
    invert: bool = False


def draw_augmentation(
    flags: AugmentationFlags,
    rng: np.random.Generator,
    *,
    square: bool,
    contrast_range: tuple[float, float] = (0.75, 1.25),
    saturation_range: tuple[float, float] = (0.75, 1.25),
    max_hue: float = 0.4,
    max_brightness: float = 0.2,
) -> AugmentationDraw:
    """Draw the augmentation of one window from ``rng`` (always consumes the same number of draws)."""
    u = rng.random(9)
    return AugmentationDraw(
        vertical_flip=flags.vertical_flip and bool(u[0] < 0.5),
        horizontal_flip=flags.horizontal_flip and bool(u[1] < 0.5),
        transpose=flags.transpose and square and bool(u[2] < 0.5),
        color=flags.color,
        brightness=float(-max_brightness + 2 * max_brightness * u[3]),
        contrast=float(contrast_range[0] + (contrast_range[1] - contrast_range[0]) * u[4]),
        saturation=float(saturation_range[0] + (saturation_range[1] - saturation_range[0]) * u[5]),
        hue=float(-max_hue + 2 * max_hue * u[6]),
        invert=flags.color and flags.color_inversion and bool(u[7] < 0.5),
    )


def vertical_flip(sample: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Flip rows. ``sample``: image (T,3,H,W), depth (T,1,H,W), rotation (T,4), translation (T,3),
    focal (2,), principal (2,) in pixels."""
    out = dict(sample)
    height = sample["image"].shape[-2]
    out["image"] = sample["image"].flip(-2)
    out["depth"] = sample["depth"].flip(-2)
    out["rotation"] = sample["rotation"] * sample["rotation"].new_tensor([1.0, -1.0, 1.0, -1.0])
    out["translation"] = sample["translation"] * sample["translation"].new_tensor([1.0, -1.0, 1.0])
    out["principal"] = torch.stack([sample["principal"][0], height - sample["principal"][1]])
    return out


def horizontal_flip(sample: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Flip columns (see :func:`vertical_flip` for the keys)."""
    out = dict(sample)
    width = sample["image"].shape[-1]
    out["image"] = sample["image"].flip(-1)
    out["depth"] = sample["depth"].flip(-1)
    out["rotation"] = sample["rotation"] * sample["rotation"].new_tensor([1.0, 1.0, -1.0, -1.0])
    out["translation"] = sample["translation"] * sample["translation"].new_tensor([-1.0, 1.0, 1.0])
    out["principal"] = torch.stack([width - sample["principal"][0], sample["principal"][1]])
    return out


def transpose(sample: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Swap rows and columns (square images only; see :func:`vertical_flip` for the keys)."""
    height, width = sample["image"].shape[-2:]
    if height != width:
        raise ValueError(f"transpose augmentation needs square images, got {height}×{width}")
    out = dict(sample)
    out["image"] = sample["image"].transpose(-1, -2)
    out["depth"] = sample["depth"].transpose(-1, -2)
    w, x, y, z = sample["rotation"].unbind(-1)
    out["rotation"] = torch.stack([w, -y, -x, -z], dim=-1)
    tx, ty, tz = sample["translation"].unbind(-1)
    out["translation"] = torch.stack([ty, tx, tz], dim=-1)
    out["focal"] = sample["focal"].flip(0)
    out["principal"] = sample["principal"].flip(0)
    return out


def _to_numpy(x: torch.Tensor | np.ndarray) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def _like(result: np.ndarray, reference: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    return torch.from_numpy(np.ascontiguousarray(result)) if isinstance(reference, torch.Tensor) else result


def _rgb_to_hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, g, b = rgb[..., 0, :, :], rgb[..., 1, :, :], rgb[..., 2, :, :]
    value = np.maximum(np.maximum(r, g), b)
    chroma = value - np.minimum(np.minimum(r, g), b)
    with np.errstate(divide="ignore", invalid="ignore"):
        saturation = np.where(value > 0, chroma / np.where(value > 0, value, 1), 0)
        safe = np.where(chroma > 0, chroma, 1)
        hue = np.where(value == r, (g - b) / safe, np.where(value == g, 2 + (b - r) / safe, 4 + (r - g) / safe))
    hue = np.where(chroma > 0, hue / 6, 0)
    return np.mod(hue, 1).astype(rgb.dtype), saturation.astype(rgb.dtype), value


def _hsv_to_rgb(hue: np.ndarray, saturation: np.ndarray, value: np.ndarray) -> np.ndarray:
    h6 = np.mod(hue, 1) * 6
    chroma = value * saturation
    channels = []
    for offset in (5.0, 3.0, 1.0):  # r, g, b via k = (n + 6h) mod 6
        k = np.mod(offset + h6, 6)
        channels.append(value - chroma * np.clip(np.minimum(k, 4 - k), 0, 1))
    return np.stack(channels, axis=-3).astype(value.dtype)


def rgb_to_hsv(rgb: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """(…, 3, H, W) RGB → HSV with hue in [0, 1) (TF formulas; valid for any float input)."""
    return _like(np.stack(_rgb_to_hsv(_to_numpy(rgb)), axis=-3), rgb)


def hsv_to_rgb(hsv: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """(…, 3, H, W) HSV (hue in [0, 1)) → RGB."""
    x = _to_numpy(hsv)
    return _like(_hsv_to_rgb(x[..., 0, :, :], x[..., 1, :, :], x[..., 2, :, :]), hsv)


def color_jitter(image: torch.Tensor, draw: AugmentationDraw) -> torch.Tensor:
    """Apply brightness, contrast, saturation, hue and inversion of ``draw`` to (T, 3, H, W).

    Computed with numpy (single-threaded: cheap in DataLoader workers and in the main process).
    """
    x = _to_numpy(image).astype(np.float32) + np.float32(draw.brightness)
    mean = x.mean(axis=(-2, -1), keepdims=True)
    x = (x - mean) * np.float32(draw.contrast) + mean
    hue, saturation, value = _rgb_to_hsv(x)
    saturation = np.clip(saturation * np.float32(draw.saturation), 0, 1)
    hue = np.mod(hue + np.float32(draw.hue), 1)
    x = _hsv_to_rgb(hue, saturation, value)
    if draw.invert:
        x = 1 - x
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def apply_augmentation(sample: dict[str, torch.Tensor], draw: AugmentationDraw) -> dict[str, torch.Tensor]:
    """Apply a draw to a window sample (order: vertical flip, horizontal flip, transpose, colour)."""
    if draw.vertical_flip:
        sample = vertical_flip(sample)
    if draw.horizontal_flip:
        sample = horizontal_flip(sample)
    if draw.transpose:
        sample = transpose(sample)
    if draw.color:
        sample = dict(sample)
        sample["image"] = color_jitter(sample["image"], draw)
    for key in ("image", "depth"):
        sample[key] = sample[key].contiguous()
    return sample
