"""Mid-Air split generator (docs/data.md): sensor_records.hdf5 → split CSVs.

Usage::

    python -m m4depthu.data.midair_splits --root /path/to/midair --out data/midair            # train/test
    python -m m4depthu.data.midair_splits --root /path/to/midair --out data/midair-eval --eval  # robustness

Training splits (from ``Kite_training`` and ``PLE_training``): per climate, the trajectories are
enumerated in sorted ``color_left/`` order; enumeration index ``i % 3 == 0`` goes to
``<out>/test_data/<set>/<climate>/traj_%04d.csv``, the others to ``train_data``.
Robustness sets (``--eval``, from ``Kite_test`` and ``PLE_test``): all trajectories of a climate go
to ``<out>/midair-<climate>/traj_%04d.csv``.

Rows: ``FRAME_SKIP = 4`` camera frames (25 Hz) per row, ground truth at 100 Hz (camera frame n ↔
sample 4n). Row k holds image frame 4k+4 and the motion between gt samples 16k and 16k+16::

    rot_body   = conj(q_a) ⊗ q_b                  (body → world attitudes, NED)
    trans_body = rotate(conj(q_a), p_b − p_a)
    camera     = body permuted: q (w,x,y,z) → (w,y,z,x), t (x,y,z) → (y,z,x)

with ``floor((N_gt − 16) / 16)`` rows. Columns ``id camera_l disp qw qx qy qz tx ty tz``, 6 decimals,
paths relative to the Mid-Air root.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import torch

from m4depthu.geometry.rotation import quaternion_conjugate, quaternion_multiply, quaternion_rotate

FRAME_SKIP: int = 4
GT_PER_FRAME: int = 4  # 100 Hz ground truth / 25 Hz camera
GT_STEP: int = FRAME_SKIP * GT_PER_FRAME  # 16 ground-truth samples per row
TRAINING_SETS: tuple[str, ...] = ("Kite_training", "PLE_training")
TEST_SETS: tuple[str, ...] = ("Kite_test", "PLE_test")
COLUMNS: tuple[str, ...] = ("id", "camera_l", "disp", "qw", "qx", "qy", "qz", "tx", "ty", "tz")


def camera_motion(attitude: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row camera motion from ground truth at 100 Hz.

    Args:
        attitude: (N, 4) quaternions (w, x, y, z), body → world (NED).
        position: (N, 3) body positions in the world frame, metres.

    Returns:
        rotation (K, 4) (w, x, y, z) and translation (K, 3) metres in camera axes (x right,
        y down, z forward), K = floor((N − 16) / 16); row k = motion from sample 16k to 16k+16.
    """
    attitude = np.asarray(attitude, dtype=np.float64)
    position = np.asarray(position, dtype=np.float64)
    count = max((len(attitude) - GT_STEP) // GT_STEP, 0)
    a = np.arange(count) * GT_STEP
    q_a = torch.from_numpy(attitude[a])
    q_b = torch.from_numpy(attitude[a + GT_STEP])
    dp = torch.from_numpy(position[a + GT_STEP] - position[a])
    conj_a = quaternion_conjugate(q_a)
    rot_body = quaternion_multiply(conj_a, q_b).numpy()
    trans_body = quaternion_rotate(conj_a, dp).numpy()
    rotation = rot_body[:, [0, 2, 3, 1]]
    translation = trans_body[:, [1, 2, 0]]
    return rotation.reshape(count, 4), translation.reshape(count, 3)


def trajectory_table(root: Path, set_name: str, climate: str, trajectory: str, records: h5py.File) -> pd.DataFrame:
    """Split CSV table of one trajectory (paths relative to ``root``)."""
    hdf5_path = root / set_name / climate / "sensor_records.hdf5"
    try:
        attitude = np.asarray(records[trajectory]["groundtruth"]["attitude"])
        position = np.asarray(records[trajectory]["groundtruth"]["position"])
    except KeyError as exc:
        raise KeyError(f"{hdf5_path}: missing '{trajectory}/groundtruth/attitude' or '/position' ({exc})") from exc
    if attitude.ndim != 2 or attitude.shape[1] != 4 or position.shape != (len(attitude), 3):
        raise ValueError(
            f"{hdf5_path}:{trajectory}: expected attitude (N, 4) and position (N, 3), got "
            f"{attitude.shape} and {position.shape}"
        )
    rotation, translation = camera_motion(attitude, position)
    frames = [f"{FRAME_SKIP * (k + 1):06d}" for k in range(len(rotation))]
    prefix = f"{set_name}/{climate}"
    table = pd.DataFrame(
        {
            "id": np.arange(len(rotation)),
            "camera_l": [f"{prefix}/color_left/{trajectory}/{f}.JPEG" for f in frames],
            "disp": [f"{prefix}/stereo_disparity/{trajectory}/{f}.PNG" for f in frames],
        }
    )
    for i, column in enumerate(("qw", "qx", "qy", "qz")):
        table[column] = rotation[:, i]
    for i, column in enumerate(("tx", "ty", "tz")):
        table[column] = translation[:, i]
    return table


def _climates(root: Path, set_name: str) -> list[str]:
    folder = root / set_name
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if (p / "color_left").is_dir())


def _write(table: pd.DataFrame, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(path, sep="\t", index=False, float_format="%.6f")


def _climate_tables(root: Path, set_name: str, climate: str) -> list[pd.DataFrame]:
    base = root / set_name / climate
    hdf5_path = base / "sensor_records.hdf5"
    if not hdf5_path.is_file():
        raise FileNotFoundError(
            f"Mid-Air sensor records not found: {hdf5_path} (download them with the images from "
            f"https://midair.ulg.ac.be)"
        )
    trajectories = sorted(p.name for p in (base / "color_left").iterdir() if p.is_dir())
    with h5py.File(hdf5_path, "r") as records:
        return [trajectory_table(root, set_name, climate, t, records) for t in trajectories]


def generate_training_splits(root: str | Path, out: str | Path, sets: Sequence[str] = TRAINING_SETS) -> list[Path]:
    """Write ``<out>/{train_data,test_data}/<set>/<climate>/traj_%04d.csv``; returns the files written.

    Raises:
        FileNotFoundError: no ``<set>/<climate>/color_left`` under ``root`` or a missing hdf5 file.
    """
    root, out = Path(root), Path(out)
    written: list[Path] = []
    for set_name in sets:
        for climate in _climates(root, set_name):
            for index, table in enumerate(_climate_tables(root, set_name, climate)):
                split = "test_data" if index % 3 == 0 else "train_data"
                path = out / split / set_name / climate / f"traj_{index:04d}.csv"
                _write(table, path)
                written.append(path)
    if not written:
        raise FileNotFoundError(
            f"no Mid-Air trajectory found under {root} (expected {list(sets)}/<climate>/color_left/trajectory_NNNN "
            f"and sensor_records.hdf5; download from https://midair.ulg.ac.be)"
        )
    return written


def generate_robustness_splits(root: str | Path, out: str | Path, sets: Sequence[str] = TEST_SETS) -> list[Path]:
    """Write ``<out>/midair-<climate>/traj_%04d.csv`` from Kite_test / PLE_test; returns the files."""
    root, out = Path(root), Path(out)
    written: list[Path] = []
    for set_name in sets:
        for climate in _climates(root, set_name):
            for index, table in enumerate(_climate_tables(root, set_name, climate)):
                path = out / f"midair-{climate}" / f"traj_{index:04d}.csv"
                _write(table, path)
                written.append(path)
    if not written:
        raise FileNotFoundError(
            f"no Mid-Air test trajectory found under {root} (expected {list(sets)}/<climate>/color_left and "
            f"sensor_records.hdf5: download the Mid-Air benchmark test data from https://midair.ulg.ac.be)"
        )
    return written


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(description="Generate Mid-Air split CSVs from sensor_records.hdf5")
    parser.add_argument("--root", required=True, type=Path, help="Mid-Air root (holding Kite_training/ ...)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument(
        "--eval", action="store_true", help="robustness sets midair-<climate> from Kite_test/PLE_test instead"
    )
    args = parser.parse_args(argv)
    files = (generate_robustness_splits if args.eval else generate_training_splits)(args.root, args.out)
    print(f"wrote {len(files)} split CSV files under {args.out}")


if __name__ == "__main__":
    main()
