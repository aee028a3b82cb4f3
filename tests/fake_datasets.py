"""Tiny fake datasets in the exact on-disk formats (for tests and the loading benchmark).

Random-texture images, not a scene: use :mod:`m4depthu.data.synthetic` for geometrically
consistent data. Each writer returns the dataset root and writes the split CSVs next to it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np
import pandas as pd

from m4depthu.data.midair_splits import GT_STEP


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    small = rng.integers(0, 256, size=(max(height // 8, 2), max(width // 8, 2), 3)).astype(np.uint8)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)


def write_fake_midair(
    root: str | Path,
    *,
    size: int = 64,
    trajectories: int = 3,
    rows: int = 10,
    set_name: str = "Kite_training",
    climate: str = "sunny",
    first_number: int = 0,
    seed: int = 0,
    zero_disparity_rows: int = 4,
) -> Path:
    """Write a Mid-Air-format folder: JPEG colour, float16-bit disparity PNG, sensor_records.hdf5.

    Each trajectory has ``rows`` usable rows (N_gt = 16·rows + 16 ground-truth samples, frames
    4, 8, …, 4·rows written); the top ``zero_disparity_rows`` image rows have disparity 0 (sky).
    Ground truth: constant forward speed 2 m/s and yaw rate 0.1 rad/s. Returns ``root``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    base = root / set_name / climate
    n_gt = GT_STEP * rows + GT_STEP
    time = np.arange(n_gt) / 100.0
    yaw = 0.1 * time
    attitude = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    position = np.stack([20.0 * np.sin(yaw), 20.0 * (1 - np.cos(yaw)), -10.0 + 0 * yaw], axis=1)
    base.mkdir(parents=True, exist_ok=True)
    with h5py.File(base / "sensor_records.hdf5", "w") as records:
        for t in range(trajectories):
            name = f"trajectory_{first_number + t:04d}"
            group = records.create_group(f"{name}/groundtruth")
            group.create_dataset("attitude", data=attitude)
            group.create_dataset("position", data=position)
            color_dir = base / "color_left" / name
            disp_dir = base / "stereo_disparity" / name
            color_dir.mkdir(parents=True, exist_ok=True)
            disp_dir.mkdir(parents=True, exist_ok=True)
            for k in range(rows + 1):
                frame = f"{4 * k:06d}"
                cv2.imwrite(str(color_dir / f"{frame}.JPEG"), _texture(rng, size, size))
                disparity = rng.uniform(1.0, 50.0, size=(size, size)).astype(np.float16)
                disparity[:zero_disparity_rows] = 0.0
                cv2.imwrite(str(disp_dir / f"{frame}.PNG"), disparity.view(np.uint16))
    return root


def write_fake_kitti(
    root: str | Path, *, size: tuple[int, int] = (30, 90), sequences: int = 2, seed: int = 0
) -> tuple[Path, Path]:
    """Write a KITTI-format folder (raw colour + annotated depth) and one split CSV.

    Returns (root, split folder). Depth: uint16 = metres·256, ~30 % of the pixels valid.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    height, width = size
    drive = "2011_09_26_drive_0001_sync"
    raw_dir = root / "2011_09_26" / drive / "image_02" / "data"
    depth_dir = root / "train" / drive / "proj_depth" / "groundtruth" / "image_02"
    raw_dir.mkdir(parents=True, exist_ok=True)
    depth_dir.mkdir(parents=True, exist_ok=True)
    records = []
    for s in range(sequences):
        last = 6 + 10 * s
        depth = (rng.uniform(1, 80, size=size) * 256).astype(np.uint16)
        depth[rng.random(size) > 0.3] = 0
        depth_rel = f"train/{drive}/proj_depth/groundtruth/image_02/{last:010d}.png"
        cv2.imwrite(str(root / depth_rel), depth)
        for i, frame in enumerate(range(last - 6, last + 1, 2)):
            image_rel = f"2011_09_26/{drive}/image_02/data/{frame:010d}.png"
            cv2.imwrite(str(root / image_rel), _texture(rng, height, width))
            records.append(
                dict(
                    id=i,
                    camera_l=image_rel,
                    depth=depth_rel,
                    qw=1.0,
                    qx=0.0,
                    qy=0.0,
                    qz=0.0,
                    tx=0.0,
                    ty=0.0,
                    tz=1.0 * (i > 0),
                    fx=0.58,
                    fy=1.92,
                    cx=0.49,
                    cy=0.46,
                )
            )
    split = root / "splits" / "test_data"
    split.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(records).to_csv(split / f"{drive}.csv", sep="\t", index=False, float_format="%.6f")
    return root, split


def write_fake_tartanair(root: str | Path, *, frames: int = 3, seed: int = 0) -> tuple[Path, Path]:
    """Write a TartanAir-format trajectory (480×640 PNG + .npy depth) and its split CSV.

    The left 40 columns of every image are pure black (masked). Returns (root, split folder).
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    rel = "gascola/gascola/Easy/P001"
    (root / rel / "image_left").mkdir(parents=True, exist_ok=True)
    (root / rel / "depth_left").mkdir(parents=True, exist_ok=True)
    records = []
    for i in range(frames):
        number = 2 * i + 1
        image = np.clip(_texture(rng, 480, 640).astype(np.int32), 1, 255).astype(np.uint8)
        image[:, :40] = 0
        image_rel = f"{rel}/image_left/{number:06d}_left.png"
        depth_rel = f"{rel}/depth_left/{number:06d}_left_depth.npy"
        cv2.imwrite(str(root / image_rel), image)
        np.save(root / depth_rel, rng.uniform(1, 50, size=(480, 640)).astype(np.float32))
        records.append(
            dict(id=2 * i, camera_l=image_rel, depth=depth_rel, qw=1.0, qx=0.0, qy=0.0, qz=0.0, tx=0.0, ty=0.0, tz=0.5)
        )
    split = root / "splits" / "gascola"
    split.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(records).to_csv(split / "traj_0000.csv", sep="\t", index=False, float_format="%.6f")
    return root, split


def write_fake_kitti_rmvd(
    root: str | Path,
    *,
    size: tuple[int, int] = (20, 60),
    before: int = 6,
    after: int = 2,
    speed: float = 1.0,
    skip_drives: tuple[str, ...] = (),
    seed: int = 0,
) -> Path:
    """Write a KITTI raw root in the real layout for the 93 Robust MVD key frames (tiny images).

    Per key frame ``k``: ``image_02`` PNGs and OXTS packets of frames ``k − before … k + after``, the
    annotated depth of ``k`` (uint16 = metres·256, ~30 % valid; value of pixel (0, 0) = 1 + k/100 m);
    per date the three calibration files (velodyne = IMU, camera 0 looking along the IMU's x axis,
    no rectification rotation, ``P_rect_02`` with the focal 50 and principal point at the centre).
    OXTS: heading east at ``speed`` metres per frame, level; frame 0's packet is always written (the
    Mercator scale). Drives listed in ``skip_drives`` are left out. Returns ``root``.
    """
    from m4depthu.data.kitti_rmvd_splits import EARTH_RADIUS, read_keyframes

    root = Path(root)
    rng = np.random.default_rng(seed)
    height, width = size
    lat0, lon0 = 49.0, 8.4
    metres_per_degree = np.cos(np.radians(lat0)) * np.pi * EARTH_RADIUS / 180.0
    for date in ("2011_09_30", "2011_10_03"):
        (root / date).mkdir(parents=True, exist_ok=True)
        (root / date / "calib_imu_to_velo.txt").write_text("calib_time: fake\nR: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
        (root / date / "calib_velo_to_cam.txt").write_text(
            "calib_time: fake\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\ndelta_f: 0 0\ndelta_c: 0 0\n"
        )
        (root / date / "calib_cam_to_cam.txt").write_text(
            "calib_time: fake\ncorner_dist: 9.95\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
            f"S_rect_02: {width:.6e} {height:.6e}\n"
            f"P_rect_02: 50 0 {width / 2} 0 0 50 {height / 2} 0 0 0 1 0\n"
        )
    for key in read_keyframes():
        if key.drive in skip_drives:
            continue
        drive_dir = root / key.date / key.drive
        (drive_dir / "image_02" / "data").mkdir(parents=True, exist_ok=True)
        (drive_dir / "oxts" / "data").mkdir(parents=True, exist_ok=True)
        for frame in sorted({0, *range(max(key.frame - before, 0), key.frame + after + 1)}):
            packet = [lat0, lon0 + speed * frame / metres_per_degree, 100.0, 0.0, 0.0, 0.0] + [0.0] * 24
            (drive_dir / "oxts" / "data" / f"{frame:010d}.txt").write_text(" ".join(f"{v:.12f}" for v in packet) + "\n")
            if frame >= key.frame - before:
                cv2.imwrite(str(root / key.image(frame)), _texture(rng, height, width))
        depth = (rng.uniform(1, 80, size=size) * 256).astype(np.uint16)
        depth[rng.random(size) > 0.3] = 0
        depth[0, 0] = int(round((1 + key.frame / 100) * 256))
        (root / key.depth()).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / key.depth()), depth)
    return root
