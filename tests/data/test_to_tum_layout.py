"""python -m m4depthu.data.to_tum_layout: a recording predict.py reads becomes a data=tum_rgbd recording."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from m4depthu.data import to_tum_layout
from m4depthu.data.tum_recording import associate_recording
from m4depthu.poses.rigid import make_pose, save_tum
from tests.data.recordings import SAMPLE

SIZE = (24, 32)


def _inputs(tmp_path, frames=6, depth_kind="npy"):
    images, depths = tmp_path / "images", tmp_path / "depths"
    images.mkdir()
    depths.mkdir()
    rng = np.random.default_rng(0)
    for i in range(frames):
        cv2.imwrite(str(images / f"{10 + i * 0.1:.1f}.png"), rng.integers(0, 255, (*SIZE, 3), dtype=np.uint8))
        depth = np.full(SIZE, 1.5 + i * 0.1)
        depth[0, 0] = 0.0  # a hole
        if depth_kind == "npy":
            np.save(depths / f"d{i:03d}.npy", depth)
        else:
            cv2.imwrite(str(depths / f"d{i:03d}.png"), np.round(depth * 1000).astype(np.uint16))
    poses = np.stack([make_pose(np.eye(3), [0.05 * i, 0, 0]) for i in range(frames)])
    return images, depths, poses


def _convert(tmp_path, *extra):
    return to_tum_layout.main(
        ["--intrinsics", "30", "30", "16", "12", "--out", str(tmp_path / "out"), *map(str, extra)]
    )


def test_images_depth_and_matrices_become_a_recording_that_reads_back(tmp_path):
    images, depths, poses = _inputs(tmp_path)
    np.savetxt(tmp_path / "poses.txt", poses.reshape(len(poses), 16))
    assert (
        _convert(
            tmp_path,
            "--images",
            images,
            "--depth",
            depths,
            "--poses",
            tmp_path / "poses.txt",
            "--pose-format",
            "matrices",
            "--image-stamps",
            "order",
            "--fps",
            10,
        )
        == 0
    )
    recording = associate_recording(tmp_path / "out")
    assert len(recording) == 6
    np.testing.assert_allclose(recording.poses[:, 0, 3], 0.05 * np.arange(6), atol=1e-9)
    depth = cv2.imread(str(tmp_path / "out" / recording.depth[3]), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth[0, 0] == 0 and depth[5, 5] == round(1.8 * 5000)
    assert "intrinsics: [30, 30, 16, 12]" in (tmp_path / "out" / "recording.yaml").read_text()


def test_a_timed_pose_file_is_associated_by_the_image_names(tmp_path):
    images, depths, poses = _inputs(tmp_path, depth_kind="png")
    stamps = 10 + np.arange(-2, 12) * 0.05  # poses every 50 ms around the images' 100 ms
    trajectory = np.stack([make_pose(np.eye(3), [t, 0, 0]) for t in stamps])
    save_tum(tmp_path / "traj.txt", stamps, trajectory)
    assert (
        _convert(
            tmp_path,
            "--images",
            images,
            "--depth",
            depths,
            "--depth-scale",
            1000,
            "--poses",
            tmp_path / "traj.txt",
            "--pose-format",
            "tum",
        )
        == 0
    )
    recording = associate_recording(tmp_path / "out")
    np.testing.assert_allclose(recording.poses[:, 0, 3], 10 + np.arange(6) * 0.1, atol=1e-6)


def test_the_real_sample_round_trips(tmp_path):
    rgb = tmp_path / "rgb"
    depth = tmp_path / "depth"
    rgb.mkdir()
    depth.mkdir()
    recording = associate_recording(SAMPLE)
    for r, d in zip(recording.rgb, recording.depth):
        (rgb / r.split("/")[-1]).write_bytes((SAMPLE / r).read_bytes())
        (depth / f"{r.split('/')[-1]}").write_bytes((SAMPLE / d).read_bytes())  # named as its image
    assert (
        _convert(
            tmp_path, "--images", rgb, "--depth", depth, "--poses", SAMPLE / "groundtruth.txt", "--pose-format", "tum"
        )
        == 0
    )
    again = associate_recording(tmp_path / "out", max_difference=0.0)
    assert len(again) == len(recording)
    np.testing.assert_allclose(again.poses, recording.poses, atol=1e-6)


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("fewer_depths", "holds 6 images but --depth .* holds 5"),
        ("out_inside", "lies inside the input"),
        ("eight_bit", "d002.png: expected a single-channel 16-bit PNG"),
        ("too_deep", "does not fit a 16-bit PNG"),
        ("pose_count", "holds 4 poses for 6 images"),
        ("not_rigid", "not a rigid transform.*--orthonormalize"),
    ],
)
def test_what_cannot_be_mapped_is_refused_naming_the_file(tmp_path, capsys, setup, message):
    images, depths, poses = _inputs(tmp_path, depth_kind="png")
    out = tmp_path / "out"
    if setup == "fewer_depths":
        sorted(depths.iterdir())[-1].unlink()
    if setup == "out_inside":
        out = images / "converted"
    if setup == "eight_bit":
        cv2.imwrite(str(depths / "d002.png"), np.zeros(SIZE, dtype=np.uint8))
    if setup == "pose_count":
        poses = poses[:4]
    if setup == "not_rigid":
        poses[2, 0, 0] = 1.05
    scale = 1e5 if setup == "too_deep" else 5000
    np.savetxt(tmp_path / "poses.txt", poses.reshape(len(poses), 16))
    status = to_tum_layout.main(
        [
            "--images",
            str(images),
            "--depth",
            str(depths),
            "--depth-scale",
            "1000",
            "--out-depth-scale",
            str(scale),
            "--poses",
            str(tmp_path / "poses.txt"),
            "--pose-format",
            "matrices",
            "--image-stamps",
            "order",
            "--intrinsics",
            "30",
            "30",
            "16",
            "12",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert __import__("re").search(message, err), err
    assert not out.exists() and not any(p.name.startswith(".") for p in tmp_path.iterdir())
    assert sorted(p.name for p in images.iterdir()) == [f"{10 + i * 0.1:.1f}.png" for i in range(6)]
