"""The real recording the tests carry (tests/data/tum_fr1_rpy_sample, TUM RGB-D, CC BY 4.0) and
hand-made recordings in the TUM RGB-D layout, good and bad."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from m4depthu.poses.rigid import matrix_to_quaternion

SAMPLE = Path(__file__).resolve().parent / "tum_fr1_rpy_sample"
#: TUM freiburg1 intrinsics / 4 (the sample is 160x120).
SAMPLE_INTRINSICS = [129.325, 129.125, 79.65, 63.825]
SAMPLE_OPTIONS = [f"data.root={SAMPLE}", f"data.intrinsics=[{','.join(map(str, SAMPLE_INTRINSICS))}]"]


def copy_sample(tmp_path: Path, name: str = "rec") -> Path:
    """A writable copy of the real sample."""
    target = tmp_path / name
    shutil.copytree(SAMPLE, target)
    return target


def write_recording(
    folder: Path,
    frames: int = 12,
    size: tuple[int, int] = (48, 64),
    step: float = 0.1,
    depth_m: float = 2.0,
    hole: bool = True,
) -> Path:
    """A synthetic recording: the camera moves ``step`` m along x per frame (30 Hz), a fronto-parallel
    wall at ``depth_m``, depth PNGs at 5000/m (the left quarter 0 when ``hole``), poses at 100 Hz."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rng = np.random.default_rng(0)
    rgb_lines, depth_lines, pose_lines = ["# rgb"], ["# depth"], ["# timestamp tx ty tz qx qy qz qw"]
    for i in range(frames):
        stamp = 100.0 + i / 30
        image = rng.integers(0, 255, (*size, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"rgb/{stamp:.6f}.png"), image)
        depth = np.full(size, int(depth_m * 5000), dtype=np.uint16)
        if hole:
            depth[:, : size[1] // 4] = 0
        cv2.imwrite(str(folder / f"depth/{stamp + 0.004:.6f}.png"), depth)
        rgb_lines.append(f"{stamp:.6f} rgb/{stamp:.6f}.png")
        depth_lines.append(f"{stamp + 0.004:.6f} depth/{stamp + 0.004:.6f}.png")
    q = matrix_to_quaternion(np.eye(3))
    for k in range(int((frames + 2) / 30 * 100) + 2):
        t = 100.0 - 0.02 + k / 100
        x = (t - 100.0) * 30 * step
        pose_lines.append(f"{t:.4f} {x:.6f} 0 0 {q[1]} {q[2]} {q[3]} {q[0]}")
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(pose_lines) + "\n")
    return folder
