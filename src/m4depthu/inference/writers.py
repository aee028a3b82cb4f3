"""Output files of predict.py: float32 .npy, 16-bit PNG, colour previews and a preview video.

Every file is written to a temporary name in its folder and renamed into place, so an interrupted
run (Ctrl-C, crash) never leaves a truncated file under a final name, and an existing output is
either kept or replaced whole.

16-bit PNG scales (``value = png / scale``; png 0 = invalid / no estimate):

* depth and uncertainty (metres): ``round(x · 256)`` (as KITTI), clipped to [1, 65535], i.e. up
  to 255.99 m with a 3.9 mm step;
* relative uncertainty (unitless): ``round(x · 1000)`` clipped to [1, 65535] (up to 65.5).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from m4depthu import result_files
from m4depthu.visualization import COLOUR_BAR_WIDTH, DEPTH_COLORMAP, UNCERTAINTY_COLORMAP, colour_bar
from m4depthu.visualization import colorize as colorize_unit_range

DEPTH_PNG_SCALE: float = 256.0
UNCERTAINTY_PNG_SCALE: float = 256.0
REL_UNCERTAINTY_PNG_SCALE: float = 1000.0


def write_npy(path: str | Path, array: np.ndarray) -> Path:
    """Save ``array`` as float32 .npy (atomically)."""
    data = np.ascontiguousarray(array, dtype=np.float32)

    def save(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, data)

    return result_files.atomic_write(path, save)


def write_image(path: str | Path, image: np.ndarray) -> Path:
    """Save an image with OpenCV (uint8 RGB (H, W, 3) is converted to BGR; uint16 (H, W) as is)."""
    data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image

    def save(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), data):
            raise OSError(f"OpenCV could not write {path}")

    return result_files.atomic_write(path, save)


def encode_png16(values: np.ndarray, scale: float, valid: bool = True) -> np.ndarray:
    """Float map (H, W) -> uint16 ``round(values · scale)`` clipped to [1, 65535]; 0 where the value
    is not finite or <= 0, and everywhere when ``valid`` is False."""
    values = np.asarray(values, dtype=np.float64)
    good = np.isfinite(values) & (values > 0) & valid
    scaled = np.clip(np.round(np.where(good, values, 0.0) * scale), 1, 65535)
    return np.where(good, scaled, 0).astype(np.uint16)


def decode_png16(png: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of ``encode_png16``: uint16 -> float32 values (0 = invalid)."""
    return (np.asarray(png, dtype=np.float32) / np.float32(scale)).astype(np.float32)


def colorize(values: np.ndarray, value_range: tuple[float, float], colormap: str) -> np.ndarray:
    """Log-scaled colour map of positive values (H, W) -> uint8 RGB (H, W, 3); values outside
    ``value_range`` saturate, non-positive/non-finite ones are black."""
    low, high = np.log(value_range[0]), np.log(value_range[1])
    values = np.asarray(values, dtype=np.float64)
    good = np.isfinite(values) & (values > 0)
    scaled = (np.log(np.where(good, values, 1.0)) - low) / max(high - low, 1e-12)
    return colorize_unit_range(scaled, colormap, invalid=~good)


def auto_range(values: np.ndarray, percentiles: tuple[float, float] = (2.0, 98.0)) -> tuple[float, float]:
    """Colour range from percentiles of the positive finite values (a sane fallback if none)."""
    good = values[np.isfinite(values) & (values > 0)]
    if good.size == 0:
        return 1.0, 100.0
    low, high = np.percentile(good, percentiles)
    return float(low), float(max(high, low * 1.01))


def preview_panel(
    image: np.ndarray,
    depth: np.ndarray,
    rel_uncertainty: np.ndarray,
    valid: bool,
    depth_range: tuple[float, float] | None = None,
    uncertainty_range: tuple[float, float] | None = None,
    height: int | None = None,
) -> np.ndarray:
    """Side-by-side uint8 RGB preview: image | log depth + colour bar [m] | log relative
    uncertainty + colour bar (the project's colour maps, m4depthu.visualization).

    Args:
        image: (H0, W0, 3) RGB uint8 or float in [0, 1].
        depth: (H0, W0) metres; rel_uncertainty: (H0, W0) unitless.
        valid: False = first frame of a trajectory: the two maps are drawn grey with a note.
        depth_range, uncertainty_range: colour ranges (None = 2nd-98th percentile of the frame).
        height: panel height in pixels (None = H0), width scaled to keep the aspect ratio.
    """
    if image.dtype != np.uint8:
        image = np.round(np.clip(image, 0.0, 1.0) * 255).astype(np.uint8)
    rows = image.shape[0]
    if valid:
        d_range = depth_range or auto_range(depth)
        u_range = uncertainty_range or auto_range(rel_uncertainty)
        depth_rgb = colorize(depth, d_range, DEPTH_COLORMAP)
        unc_rgb = colorize(rel_uncertainty, u_range, UNCERTAINTY_COLORMAP)
        depth_bar = colour_bar(rows, DEPTH_COLORMAP, *d_range, "depth m")
        unc_bar = colour_bar(rows, UNCERTAINTY_COLORMAP, *u_range, "rel. unc.")
    else:
        depth_rgb = np.full_like(image, 64)
        cv2.putText(depth_rgb, "first frame: no estimate", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
        unc_rgb = np.full_like(image, 64)
        depth_bar = unc_bar = np.full((rows, COLOUR_BAR_WIDTH, 3), 255, dtype=np.uint8)
    panel = np.concatenate([image, depth_rgb, depth_bar, unc_rgb, unc_bar], axis=1)
    if height is not None and height != panel.shape[0]:
        width = max(2, int(round(panel.shape[1] * height / panel.shape[0])))
        panel = cv2.resize(panel, (width, int(height)), interpolation=cv2.INTER_AREA)
    return panel


class PreviewVideo:
    """mp4 (OpenCV ``mp4v``) of preview panels, written to a temporary file and renamed on ``close``.

    Use as a context manager; on an exception the temporary file is deleted.
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = result_files.temporary_path(self.path)
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None

    def write(self, panel: np.ndarray) -> None:
        """Append an RGB uint8 frame (all frames are resized to the first one's size)."""
        if self._writer is None:
            self._size = (panel.shape[1] // 2 * 2, panel.shape[0] // 2 * 2)  # even sizes for codecs
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self._size)
            if not self._writer.isOpened():
                raise OSError(
                    f"OpenCV cannot write an mp4v video to {self.path} (no video encoder in this OpenCV build?)"
                )
        if (panel.shape[1], panel.shape[0]) != self._size:
            panel = cv2.resize(panel, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))

    def close(self, keep: bool = True) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if keep and self._tmp.exists() and self._size is not None:
            result_files.commit(self._tmp, self.path)
        else:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> PreviewVideo:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)
