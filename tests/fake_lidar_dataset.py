"""A dataset added the way docs/data.md "Adding a dataset" says, outside the package: a frame source
with sparse (LiDAR-like) ground truth, registered as kind ``fake_lidar``, and a writer of a tiny
copy on disk. tests/test_adding_a_dataset.py uses it through a data config whose
``source_module: tests.fake_lidar_dataset`` imports this module.

On-disk format (what ``write_fake_lidar`` writes under ``root``):

* ``drive_<k>/image/<n>.png``: 8-bit colour, 32×48;
* ``drive_<k>/depth/<n>.npy``: float32 metres (H, W), 0 where no LiDAR point fell (about 90 % of
  the pixels), 2-70 m but for a few points at 95 m, beyond the 80 m cap;
* ``splits/test/drive_<k>.csv``: the common columns ``id camera_l depth qw qx qy qz tx ty tz``,
  sequences of ``SEQUENCE_LENGTH`` rows (``id`` 0, 1, ...): as in KITTI, only a sequence's last
  row has ground truth of its own, which the source declares with ``scored_frame_stride``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from m4depthu.data.base import AugmentationFlags, FrameSource
from m4depthu.data.decode import read_color, resize_bilinear, resize_nearest
from m4depthu.data.registry import register_source

#: Rows of one sequence; the last one alone is scored.
SEQUENCE_LENGTH = 3
#: Native size (H, W) of the fake frames.
NATIVE_SIZE = (32, 48)


@register_source("fake_lidar")
class FakeLidarSource(FrameSource):
    """Tiny sparse-depth dataset: colour PNG, depth ``.npy`` (0 = no point), fixed intrinsics.

    Evaluation rules (class attributes, read by ``EvaluationProtocol.for_source``): sparse depth,
    one scored frame per ``SEQUENCE_LENGTH`` rows, the 80 m cap of FrameSource.
    """

    depth_is_sparse = True
    scored_frame_stride = SEQUENCE_LENGTH
    augmentations = AugmentationFlags(color=True)
    download_hint = "write it with tests.fake_lidar_dataset.write_fake_lidar"
    default_size = NATIVE_SIZE

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image = resize_bilinear(read_color(self.path(table["camera_l"].iloc[row])), self.size)
        depth = resize_nearest(np.load(self.path(table["depth"].iloc[row])).astype(np.float32), self.size)
        return image, (self.evaluation_depth(depth) if evaluation else depth)

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        height, width = self.size
        return (
            np.array([0.5 * width, 0.5 * width], dtype=np.float32),
            np.array([0.5 * width, 0.5 * height], dtype=np.float32),
        )


def write_fake_lidar(root: str | Path, *, drives: int = 2, sequences: int = 3, seed: int = 0) -> tuple[Path, Path]:
    """Write ``drives`` drives of ``sequences`` sequences each under ``root``; returns (root, test split folder)."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    split = root / "splits" / "test"
    split.mkdir(parents=True, exist_ok=True)
    height, width = NATIVE_SIZE
    for drive in range(drives):
        (root / f"drive_{drive}" / "image").mkdir(parents=True, exist_ok=True)
        (root / f"drive_{drive}" / "depth").mkdir(parents=True, exist_ok=True)
        records = []
        for n in range(sequences * SEQUENCE_LENGTH):
            image_rel, depth_rel = f"drive_{drive}/image/{n:04d}.png", f"drive_{drive}/depth/{n:04d}.npy"
            cv2.imwrite(str(root / image_rel), rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8))
            depth = rng.uniform(2.0, 70.0, size=(height, width)).astype(np.float32)
            draw = rng.random((height, width))
            depth[draw < 0.01] = 95.0  # beyond the 80 m cap: never scored
            depth[draw > 0.1] = 0.0  # ~10 % of the pixels hold a point
            np.save(root / depth_rel, depth)
            records.append(
                {
                    "id": n % SEQUENCE_LENGTH,
                    "camera_l": image_rel,
                    "depth": depth_rel,
                    "qw": 1.0,
                    "qx": 0.0,
                    "qy": 0.0,
                    "qz": 0.0,
                    "tx": 0.0,
                    "ty": 0.0,
                    "tz": 0.5,
                }
            )
        pd.DataFrame(records).to_csv(split / f"drive_{drive}.csv", sep="\t", index=False, float_format="%.6f")
    return root, split
