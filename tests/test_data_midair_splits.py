"""Mid-Air split generator (m4depthu.data.midair_splits) on hand-made sensor records."""

from __future__ import annotations

import h5py
import numpy as np
import pandas as pd
import pytest

from m4depthu.data.csv_split import read_split
from m4depthu.data.midair_splits import COLUMNS, camera_motion, generate_robustness_splits, main


def _circle_flight(n_gt: int, speed: float, yaw_rate: float):
    """Constant forward speed (body x) and yaw rate (about NED down), level flight, at 100 Hz."""
    time = np.arange(n_gt) / 100.0
    yaw = yaw_rate * time
    attitude = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    radius = speed / yaw_rate
    position = np.stack([radius * np.sin(yaw), radius * (1 - np.cos(yaw)), -5.0 + 0 * yaw], axis=1)
    return attitude, position


def test_known_motion_in_camera_axes():
    speed, yaw_rate = 3.0, 0.4
    attitude, position = _circle_flight(16 * 5 + 16 + 7, speed, yaw_rate)
    rotation, translation = camera_motion(attitude, position)
    assert rotation.shape == (5, 4) and translation.shape == (5, 3)  # floor((N - 16) / 16) = floor(87 / 16)
    angle = yaw_rate * 0.16  # 16 samples at 100 Hz
    # yaw to the right = rotation about the camera y axis (down)
    np.testing.assert_allclose(rotation, np.tile([np.cos(angle / 2), 0, np.sin(angle / 2), 0], (5, 1)), atol=1e-12)
    radius = speed / yaw_rate
    expected_t = [radius * (1 - np.cos(angle)), 0.0, radius * np.sin(angle)]  # right, down, forward
    np.testing.assert_allclose(translation, np.tile(expected_t, (5, 1)), atol=1e-12)


def test_general_motion_satisfies_convention():
    """X_prev = R(q) X_curr + t: a world point seen by both cameras maps correctly."""
    rng = np.random.default_rng(0)
    n = 33
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = rng.normal(size=(n, 3)) * 5
    rotation, translation = camera_motion(q, p)

    def mat(qq):
        w, x, y, z = qq
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    body_to_cam = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=float)  # (x,y,z)_body -> (y,z,x)
    world_point = rng.normal(size=3) * 10
    a, b = 0, 16
    x_prev = body_to_cam @ mat(q[a]).T @ (world_point - p[a])
    x_curr = body_to_cam @ mat(q[b]).T @ (world_point - p[b])
    np.testing.assert_allclose(mat(rotation[0]) @ x_curr + translation[0], x_prev, atol=1e-10)


def _make_root(tmp_path, sets):
    """sets: {(set_name, climate): [(trajectory number, n_gt), ...]}"""
    for (set_name, climate), trajectories in sets.items():
        base = tmp_path / set_name / climate
        with h5py.File(base.mkdir(parents=True) or base / "sensor_records.hdf5", "w") as f:
            for number, n_gt in trajectories:
                name = f"trajectory_{number:04d}"
                (base / "color_left" / name).mkdir(parents=True)
                attitude, position = _circle_flight(n_gt, 2.0, 0.1)
                f[f"{name}/groundtruth/attitude"] = attitude
                f[f"{name}/groundtruth/position"] = position
    return tmp_path


def test_cli_writes_train_test_split_like_the_shipped_one(tmp_path, capsys):
    root = _make_root(
        tmp_path / "midair",
        {
            ("Kite_training", "sunset"): [(1000 + i, 16 * (i + 2) + 3) for i in range(7)],
            ("PLE_training", "fall"): [(4000, 100)],
        },
    )
    out = tmp_path / "out"
    main(["--root", str(root), "--out", str(out)])
    assert "wrote 8" in capsys.readouterr().out
    test_files = sorted(p.relative_to(out).as_posix() for p in (out / "test_data").rglob("*.csv"))
    assert test_files == [f"test_data/Kite_training/sunset/traj_{i:04d}.csv" for i in (0, 3, 6)] + [
        "test_data/PLE_training/fall/traj_0000.csv"
    ]
    train = sorted(p.name for p in (out / "train_data" / "Kite_training" / "sunset").glob("*.csv"))
    assert train == ["traj_0001.csv", "traj_0002.csv", "traj_0004.csv", "traj_0005.csv"]

    table = pd.read_csv(out / "test_data/Kite_training/sunset/traj_0003.csv", sep="\t")
    shipped = pd.read_csv("src/m4depthu/data/splits/midair/test_data/Kite_training/sunset/traj_0003.csv.xz", sep="\t")
    assert list(table.columns) == list(COLUMNS) == list(shipped.columns)
    assert len(table) == (16 * 5 + 3 - 16) // 16  # floor((N_gt - 16) / 16)
    # same relative path scheme as the shipped CSV of the same trajectory
    assert table["camera_l"].tolist() == shipped["camera_l"].tolist()[: len(table)]
    assert table["disp"].tolist() == shipped["disp"].tolist()[: len(table)]
    assert table["id"].tolist() == list(range(len(table)))
    # 6 decimals, like the shipped files
    line = (out / "test_data/Kite_training/sunset/traj_0003.csv").read_text().splitlines()[1]
    assert all(len(v.split(".")[1]) == 6 for v in line.split("\t")[3:])
    # readable by the loader, forward motion is +z like in the shipped Mid-Air CSVs
    trajectories = read_split(out / "train_data", COLUMNS)
    assert all((t.table["tz"] > 0).all() for t in trajectories)
    assert shipped["tz"].median() > 0


def test_robustness_sets(tmp_path):
    root = _make_root(
        tmp_path / "midair",
        {
            ("Kite_test", "cloudy"): [(3000, 50), (3001, 70)],
            ("PLE_test", "winter"): [(6000, 40)],
        },
    )
    files = generate_robustness_splits(root, tmp_path / "eval")
    assert sorted(p.relative_to(tmp_path / "eval").as_posix() for p in files) == [
        "midair-cloudy/traj_0000.csv",
        "midair-cloudy/traj_0001.csv",
        "midair-winter/traj_0000.csv",
    ]
    table = pd.read_csv(files[0], sep="\t")
    assert table["camera_l"].iloc[0] == "Kite_test/cloudy/color_left/trajectory_3000/000004.JPEG"


def test_missing_root_and_records(tmp_path):
    with pytest.raises(FileNotFoundError, match="midair.ulg.ac.be"):
        main(["--root", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    (tmp_path / "m" / "Kite_training" / "sunny" / "color_left" / "trajectory_0000").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="sensor_records.hdf5"):
        main(["--root", str(tmp_path / "m"), "--out", str(tmp_path / "o")])
