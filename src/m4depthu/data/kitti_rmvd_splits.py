"""Robust MVD KITTI key-frame sequences (paper Table II): KITTI raw → one split CSV per key frame.

Usage::

    python -m m4depthu.data.kitti_rmvd_splits --root /path/to/kitti-raw --out data/kitti-raw-rmvd/context3_stride2

The 93 key frames are those of the Robust MVD benchmark (shipped list
``kitti-raw-rmvd/rmvd_kitti_keyframes.tsv``: 4 drives, which are KITTI odometry sequences 00, 04,
05 and 07). For each key frame ``k`` the CSV holds the causal sequence ``k − N·s, …, k − s, k``
(``N = context_frames``, ``s = context_stride``): only frames *before* the key frame in its drive,
never after it. Rows: ``id`` 0..N (``id 0`` starts the sequence: identity motion, memory reset),
the left colour camera ``image_02`` image, ``depth`` = the key frame's annotated depth on every row
(as the kitti-raw CSVs: only the last row's ground truth is scored), the motion from the previous
row, normalised intrinsics ``fx fy cx cy`` (``P_rect_02`` divided by the image size ``S_rect_02``)
and ``width height`` (the native size), ``frame`` (the frame number) and ``sample_name`` (the
benchmark's name of the key frame). File: ``<out>/<drive>/key_<frame:010d>.csv``.

Motion (docs/data.md convention, ``X_prev = R·X_curr + t``, camera axes x right, y down,
z forward): from the drive's OXTS packets (``oxts/data/<frame>.txt``: latitude, longitude,
altitude, roll, pitch, yaw) with the KITTI devkit's conventions: IMU position by a Mercator
projection whose scale is ``cos(latitude of frame 0)`` (Earth radius 6378137 m), attitude
``Rz(yaw)·Ry(pitch)·Rx(roll)``; then the rectified ``image_02`` camera from
``calib_imu_to_velo.txt``, ``calib_velo_to_cam.txt`` and ``calib_cam_to_cam.txt`` (``R_rect_00``,
``P_rect_02``): ``T_cam2_imu = T2·R_rect_00·T_cam0_velo·T_velo_imu`` with ``T2`` the translation
``P_rect_02[:, :3]⁻¹·P_rect_02[:, 3]``.

Two KITTI root layouts are accepted: this project's (``<date>/<drive>/…`` and
``<train|val>/<drive>/proj_depth/…``, docs/data.md) and the benchmark's (``raw_data/<date>/…`` and
``depth_completion_prediction/<train|val>/…``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from m4depthu.data.base import DatasetRootError
from m4depthu.data.csv_split import SHIPPED_SPLITS_DIR, SplitError
from m4depthu.geometry.rotation import rotation_matrix_to_quaternion

#: The benchmark's key-frame list (sample name, key image, gt depth; robustmvd layout).
KEYFRAMES_TSV: Path = SHIPPED_SPLITS_DIR / "kitti-raw-rmvd" / "rmvd_kitti_keyframes.tsv"
#: Number of key frames of the benchmark on KITTI.
NUM_KEYFRAMES: int = 93
#: Defaults: the 4-frame sequences at stride 2 of the reference's KITTI CSVs (docs/data.md).
DEFAULT_CONTEXT_FRAMES: int = 3
DEFAULT_CONTEXT_STRIDE: int = 2
#: Earth radius of the KITTI devkit's Mercator projection [m].
EARTH_RADIUS: float = 6378137.0
COLUMNS: tuple[str, ...] = (
    "id",
    "camera_l",
    "depth",
    "qw",
    "qx",
    "qy",
    "qz",
    "tx",
    "ty",
    "tz",
    "fx",
    "fy",
    "cx",
    "cy",
    "width",
    "height",
    "frame",
    "sample_name",
)
DOWNLOAD_HINT = (
    "download the KITTI raw drive (synced+rectified, with its oxts/ and the date's calibration files) from "
    "https://www.cvlibs.net/datasets/kitti/raw_data.php and the annotated depth maps (data_depth_annotated.zip) "
    "from https://www.cvlibs.net/datasets/kitti/eval_depth.php?benchmark=depth_prediction into the KITTI root"
)

_IMAGE = re.compile(r"^raw_data/(\d{4}_\d{2}_\d{2})/(\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)/image_02/data/(\d{10})\.png$")
_DEPTH = re.compile(
    r"^depth_completion_prediction/(train|val)/(\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)/proj_depth/groundtruth/image_02/(\d{10})\.png$"
)


@dataclass(frozen=True)
class KeyFrame:
    """One benchmark key frame: its name, drive and frame number, and where its gt depth lies."""

    sample_name: str
    date: str
    drive: str
    frame: int
    gt_split: str  # "train" or "val" part of the annotated depth maps

    def image(self, frame: int | None = None) -> str:
        """Colour image of ``frame`` (default: the key frame) in this project's layout."""
        return f"{self.date}/{self.drive}/image_02/data/{self.frame if frame is None else frame:010d}.png"

    def depth(self) -> str:
        """Annotated depth map of the key frame in this project's layout."""
        return f"{self.gt_split}/{self.drive}/proj_depth/groundtruth/image_02/{self.frame:010d}.png"


def read_keyframes(path: str | Path = KEYFRAMES_TSV) -> list[KeyFrame]:
    """The key frames of the benchmark list, in file order (drive after drive, frame order)."""
    table = pd.read_csv(path, sep="\t", dtype=str)
    keys = []
    for row, (name, image, depth) in enumerate(table[["sample_name", "key_image", "gt_depth"]].itertuples(index=False)):
        m_image, m_depth = _IMAGE.match(image), _DEPTH.match(depth)
        if m_image is None or m_depth is None or m_image.group(2, 3) != m_depth.group(2, 3):
            raise SplitError(
                f"{path}: data row {row}: key image {image!r} and gt depth {depth!r} do not name one "
                f"image_02 frame of one drive"
            )
        keys.append(KeyFrame(name, m_image.group(1), m_image.group(2), int(m_image.group(3)), m_depth.group(1)))
    return keys


def root_prefixes(root: Path) -> tuple[str, str]:
    """(raw prefix, depth prefix) of the paths under ``root``: ``("", "")`` for this project's
    layout, ``("raw_data/", "depth_completion_prediction/")`` for the benchmark's."""
    if (root / "raw_data").is_dir():
        return "raw_data/", "depth_completion_prediction/"
    return "", ""


def _read_calib(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise DatasetRootError(f"KITTI calibration file not found: {path} ({DOWNLOAD_HINT})")
    values = {}
    for line in path.read_text().splitlines():
        key, sep, rest = line.partition(":")
        if not sep:
            continue
        try:
            values[key.strip()] = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:  # calib_time and other text entries
            continue
    return values


def _rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    out[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return out


def _calib_entry(calib: dict[str, np.ndarray], key: str, size: int, path: Path) -> np.ndarray:
    value = calib.get(key)
    if value is None or value.size != size:
        raise DatasetRootError(f"{path}: entry {key!r} with {size} numbers expected")
    return value


def camera2_from_imu(date_dir: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """``T_cam2_imu`` (4×4, rectified ``image_02`` camera ← IMU), ``P_rect_02`` (3×4) and the
    rectified size (W, H) of a KITTI date folder's calibration."""
    imu_path, velo_path, cam_path = (date_dir / f"calib_{n}.txt" for n in ("imu_to_velo", "velo_to_cam", "cam_to_cam"))
    imu, velo, cam = _read_calib(imu_path), _read_calib(velo_path), _read_calib(cam_path)
    t_velo_imu = _rigid(_calib_entry(imu, "R", 9, imu_path), _calib_entry(imu, "T", 3, imu_path))
    t_cam0_velo = _rigid(_calib_entry(velo, "R", 9, velo_path), _calib_entry(velo, "T", 3, velo_path))
    r_rect = _rigid(_calib_entry(cam, "R_rect_00", 9, cam_path), np.zeros(3))
    projection = _calib_entry(cam, "P_rect_02", 12, cam_path).reshape(3, 4)
    t2 = _rigid(np.eye(3), np.linalg.solve(projection[:, :3], projection[:, 3]))
    width, height = (int(round(v)) for v in _calib_entry(cam, "S_rect_02", 2, cam_path))
    return t2 @ r_rect @ t_cam0_velo @ t_velo_imu, projection, (width, height)


def read_oxts(path: Path) -> np.ndarray:
    """The first 6 values of an OXTS packet: latitude, longitude [deg], altitude [m], roll, pitch, yaw [rad]."""
    if not path.is_file():
        raise DatasetRootError(f"KITTI OXTS packet not found: {path} ({DOWNLOAD_HINT})")
    values = path.read_text().split()
    if len(values) < 6:
        raise DatasetRootError(f"{path}: an OXTS packet has 30 numbers, found {len(values)}")
    return np.array([float(v) for v in values[:6]], dtype=np.float64)


def imu_pose(packet: np.ndarray, scale: float) -> np.ndarray:
    """World ← IMU (4×4) of an OXTS packet (devkit convention: Mercator x east, y north, z up)."""
    lat, lon, alt, roll, pitch, yaw = packet
    x = scale * np.radians(lon) * EARTH_RADIUS
    y = scale * EARTH_RADIUS * np.log(np.tan(np.radians(90.0 + lat) / 2.0))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return _rigid(rz @ ry @ rx, [x, y, alt])


def relative_motion(world_from_prev: np.ndarray, world_from_curr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(quaternion (w, x, y, z), translation) with ``X_prev = R·X_curr + t`` between two camera poses."""
    prev_from_curr = np.linalg.solve(world_from_prev, world_from_curr)
    quat = rotation_matrix_to_quaternion(torch.from_numpy(prev_from_curr[:3, :3].copy())).numpy()
    return quat, prev_from_curr[:3, 3].copy()


def context_frames_of(key: KeyFrame, context_frames: int, context_stride: int) -> list[int]:
    """Frame numbers of a key frame's sequence: ``k − N·s, …, k − s, k`` (never after ``k``).

    Raises:
        SplitError: the sequence would start before the drive's first frame 0.
    """
    frames = [key.frame - (context_frames - j) * context_stride for j in range(context_frames + 1)]
    if frames[0] < 0:
        raise SplitError(
            f"key frame {key.sample_name} is frame {key.frame} of {key.drive}: {context_frames} context frames at "
            f"stride {context_stride} would start at frame {frames[0]}, before the drive's first frame 0 "
            f"(lower data.context_frames or data.context_stride)"
        )
    return frames


def _drive_frames(image_dir: Path) -> list[int]:
    return sorted(int(p.stem) for p in image_dir.glob("*.png") if p.stem.isdigit())


def sequence_table(root: Path, key: KeyFrame, context_frames: int, context_stride: int) -> pd.DataFrame:
    """The split CSV table of one key frame (paths relative to ``root``).

    Raises:
        DatasetRootError: the drive, an image, an OXTS packet, a calibration file or the gt depth is missing
            (the message names the drive and the file).
        SplitError: the key frame is not a frame of its drive, or its context starts before the drive.
    """
    raw, gt = root_prefixes(root)
    drive_dir = root / raw / key.date / key.drive
    image_dir = drive_dir / "image_02" / "data"
    if not image_dir.is_dir():
        raise DatasetRootError(f"KITTI drive {key.drive} not found: {image_dir} is missing ({DOWNLOAD_HINT})")
    frames = context_frames_of(key, context_frames, context_stride)
    if not (root / raw / key.image()).is_file():
        present = _drive_frames(image_dir)
        span = f"frames {present[0]}..{present[-1]}" if present else "no image"
        raise SplitError(
            f"key frame {key.sample_name} (frame {key.frame}) is outside drive {key.drive}: "
            f"{root / raw / key.image()} is missing ({image_dir} holds {span})"
        )
    for frame in frames:
        if not (root / raw / key.image(frame)).is_file():
            raise DatasetRootError(
                f"KITTI drive {key.drive}: context frame {frame} of key frame {key.sample_name} "
                f"is missing: {root / raw / key.image(frame)} ({DOWNLOAD_HINT})"
            )
    depth_rel = gt + key.depth()
    if not (root / depth_rel).is_file():
        raise DatasetRootError(
            f"annotated depth of key frame {key.sample_name} ({key.drive}) not found: "
            f"{root / depth_rel} ({DOWNLOAD_HINT})"
        )
    cam2_from_imu, projection, (width, height) = camera2_from_imu(root / raw / key.date)
    imu_from_cam2 = np.linalg.inv(cam2_from_imu)
    oxts_dir = drive_dir / "oxts" / "data"
    scale = float(np.cos(np.radians(read_oxts(oxts_dir / f"{0:010d}.txt")[0])))
    poses = [imu_pose(read_oxts(oxts_dir / f"{f:010d}.txt"), scale) @ imu_from_cam2 for f in frames]
    rows = []
    for j, frame in enumerate(frames):
        if j == 0:
            quat, trans = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
        else:
            quat, trans = relative_motion(poses[j - 1], poses[j])
        rows.append(
            {
                "id": j,
                "camera_l": raw + key.image(frame),
                "depth": depth_rel,
                "qw": quat[0],
                "qx": quat[1],
                "qy": quat[2],
                "qz": quat[3],
                "tx": trans[0],
                "ty": trans[1],
                "tz": trans[2],
                "fx": projection[0, 0] / width,
                "fy": projection[1, 1] / height,
                "cx": projection[0, 2] / width,
                "cy": projection[1, 2] / height,
                "width": width,
                "height": height,
                "frame": frame,
                "sample_name": key.sample_name,
            }
        )
    return pd.DataFrame(rows, columns=list(COLUMNS))


def csv_name(key: KeyFrame) -> str:
    """``<drive>/key_<frame:010d>.csv``: sorted paths follow the benchmark's order."""
    return f"{key.drive}/key_{key.frame:010d}.csv"


def generate_rmvd_splits(
    root: str | Path,
    out: str | Path,
    context_frames: int = DEFAULT_CONTEXT_FRAMES,
    context_stride: int = DEFAULT_CONTEXT_STRIDE,
    keyframes: Sequence[KeyFrame] | None = None,
) -> list[Path]:
    """Write one CSV per key frame under ``out`` (see the module docstring); returns the files.

    Every key frame is checked before anything is written, so a missing drive leaves no partial split.

    Raises:
        DatasetRootError: the KITTI root, a drive or a file of it is missing.
        SplitError: a key frame outside its drive, or a context that starts before the drive.
        ValueError: ``context_frames < 1`` or ``context_stride < 1``.
    """
    if int(context_frames) < 1:
        raise ValueError(
            f"context_frames must be >= 1 (a sequence's first frame has no estimate), got {context_frames}"
        )
    if int(context_stride) < 1:
        raise ValueError(f"context_stride must be >= 1, got {context_stride}")
    root, out = Path(root).expanduser(), Path(out)
    if not root.is_dir():
        raise DatasetRootError(f"KITTI root not found: {root} ({DOWNLOAD_HINT})")
    keys = list(read_keyframes() if keyframes is None else keyframes)
    tables = [(key, sequence_table(root, key, int(context_frames), int(context_stride))) for key in keys]
    written = []
    for key, table in tables:
        path = out / csv_name(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(path, sep="\t", index=False, float_format="%.9f")
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(
        description="Write the Robust MVD KITTI key-frame sequence CSVs from a KITTI raw root"
    )
    parser.add_argument("--root", required=True, type=Path, help="KITTI root (holding <date>/ and train/, val/)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument(
        "--context-frames",
        type=int,
        default=DEFAULT_CONTEXT_FRAMES,
        help=f"frames streamed before each key frame (default {DEFAULT_CONTEXT_FRAMES})",
    )
    parser.add_argument(
        "--context-stride",
        type=int,
        default=DEFAULT_CONTEXT_STRIDE,
        help=f"frame step between them (default {DEFAULT_CONTEXT_STRIDE})",
    )
    args = parser.parse_args(argv)
    try:
        files = generate_rmvd_splits(args.root, args.out, args.context_frames, args.context_stride)
    except (DatasetRootError, SplitError, ValueError) as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    print(f"wrote {len(files)} key-frame sequence CSV files under {args.out}")


if __name__ == "__main__":
    main()
