"""Mid-Air file formats: colour JPEG, float16-bit-cast disparity PNG, sensor_records.hdf5.

All writes are atomic (``m4depthu.result_files``: temporary file in the same folder, then a rename), so an interrupted
generation never leaves a truncated file under a final name.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np

from m4depthu import result_files

DISPARITY_SCALE = 512.0  # Mid-Air: depth [m] = 512 / disparity, whatever the image resolution
_MIN_DEPTH_M = DISPARITY_SCALE / 65504.0  # largest finite float16 disparity


def encode_disparity(depth: np.ndarray) -> np.ndarray:
    """Depth (H, W) metres -> (H, W) uint16 whose bits are the float16 disparity ``512 / depth``."""
    disp = (DISPARITY_SCALE / np.maximum(depth.astype(np.float64), _MIN_DEPTH_M)).astype(np.float16)
    return disp.view(np.uint16)


def decode_disparity(png: np.ndarray) -> np.ndarray:
    """(H, W) uint16 PNG content -> (H, W) float32 depth in metres (Mid-Air decoding)."""
    return (DISPARITY_SCALE / png.view(np.float16).astype(np.float32)).astype(np.float32)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (creating parent folders; the data set is re-creatable,
    so no fsync per file)."""
    result_files.write_bytes(path, data, durable=False)


def write_jpeg(path: Path, rgb: np.ndarray, quality: int = 95) -> None:
    """(H, W, 3) uint8 RGB -> JPEG file."""
    # 4:4:4 chroma: no colour subsampling, so photometric errors stay small on fine texture.
    flags = [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), flags)
    assert ok
    atomic_write_bytes(path, buf.tobytes())


def write_disparity_png(path: Path, depth: np.ndarray) -> None:
    """(H, W) float depth in metres -> 16-bit PNG of the float16 disparity bits."""
    ok, buf = cv2.imencode(".png", encode_disparity(depth))
    assert ok
    atomic_write_bytes(path, buf.tobytes())


def write_sensor_records(path: Path, trajectories: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """Write ``sensor_records.hdf5``: one group per trajectory (``trajectory_NNNN``).

    Args:
        trajectories: name -> (attitude (N, 4) quaternion w,x,y,z body->world NED,
            position (N, 3) metres NED), both sampled at 100 Hz.
    """
    with result_files.atomic_output(path, durable=False) as tmp, h5py.File(tmp, "w") as f:
        for name in sorted(trajectories):
            att, pos = trajectories[name]
            g = f.create_group(f"{name}/groundtruth")
            g.create_dataset("attitude", data=np.asarray(att, dtype=np.float64))
            g.create_dataset("position", data=np.asarray(pos, dtype=np.float64))
