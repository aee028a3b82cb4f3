"""Synthetic Mid-Air: on-disk layout, hdf5 structure, disparity encoding, completed-marker logic."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from m4depthu.data.synthetic import (
    CLIMATES,
    MARKER_NAME,
    SKY_DEPTH_M,
    decode_disparity,
    encode_disparity,
    generate_synthetic_midair,
    render,
    trajectory_scene,
)
from m4depthu.data.synthetic import generate as gen_module

RES = 64
DURATION = 2.0
N_GT = 200
TINY = dict(resolution=RES, trajectories_per_climate=2, duration_s=DURATION, workers=1)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return generate_synthetic_midair(tmp_path_factory.mktemp("synmidair"), seed=3, **TINY)


@pytest.mark.slow
def test_layout_and_hdf5_match_the_split_generator_rule(dataset: Path) -> None:
    expected = {"sunny": ("Kite_training", [0, 1]), "fall": ("PLE_training", [4000, 4001])}
    split_of = set()
    for climate, (set_name, numbers) in expected.items():
        base = dataset / set_name / climate
        folders = sorted(p.name for p in (base / "color_left").iterdir())
        assert folders == [f"trajectory_{n:04d}" for n in numbers]
        assert sorted(p.name for p in (base / "stereo_disparity").iterdir()) == folders
        with h5py.File(base / "sensor_records.hdf5", "r") as f:
            assert sorted(f.keys()) == folders
            for name in folders:
                att = f[name]["groundtruth"]["attitude"][()]
                pos = f[name]["groundtruth"]["position"][()]
                assert att.shape == (N_GT, 4) and pos.shape == (N_GT, 3)
                np.testing.assert_allclose(np.linalg.norm(att, axis=1), 1.0, atol=1e-9)
                # speed: several m/s, smooth (100 Hz samples)
                speed = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1) * 100.0
                assert 2.0 < speed.mean() < 12.0
                rows = (N_GT - 16) // 16
                assert rows == 11
                for k in range(rows):  # every image the split generator refers to exists
                    frame = f"{4 * k + 4:06d}"
                    img = cv2.imread(str(base / "color_left" / name / f"{frame}.JPEG"), cv2.IMREAD_COLOR)
                    png = cv2.imread(str(base / "stereo_disparity" / name / f"{frame}.PNG"), cv2.IMREAD_UNCHANGED)
                    assert img.shape == (RES, RES, 3) and img.dtype == np.uint8
                    assert png.shape == (RES, RES) and png.dtype == np.uint16
                assert (base / "color_left" / name / "000000.JPEG").exists()
                split_of.add(int(name[-4:]) % 3 == 0)
    assert split_of == {True, False}  # the n % 3 rule yields both test and train trajectories


def test_disparity_png_is_float16_bitcast_of_512_over_depth(dataset: Path) -> None:
    climate = CLIMATES["fall"]
    scene, flight = trajectory_scene(3, climate, 4001, N_GT)
    frame = 8
    _, depth = render(scene, flight.position[4 * frame], flight.attitude[4 * frame], RES)
    path = dataset / "PLE_training" / "fall" / "stereo_disparity" / "trajectory_4001" / f"{frame:06d}.PNG"
    png = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    disp = png.view(np.float16)
    np.testing.assert_array_equal(disp, (512.0 / depth.astype(np.float64)).astype(np.float16))
    decoded = 512.0 / disp.astype(np.float32)
    np.testing.assert_allclose(decoded, depth, rtol=1e-3)
    np.testing.assert_allclose(decode_disparity(png), depth, rtol=1e-3)
    assert np.isfinite(decoded).all() and (disp > 0).all()
    # A numeric (not bit-cast) uint16 reading would be meaningless: e.g. 512/15000 m.
    assert not np.allclose(512.0 / png.astype(np.float32), depth, rtol=0.5)


def test_sky_is_far_finite_never_zero_disparity() -> None:
    depth = np.array([[SKY_DEPTH_M, 0.0, 3.0]], dtype=np.float32)
    disp = encode_disparity(depth).view(np.float16)
    assert np.isfinite(disp).all() and (disp > 0).all()
    assert abs(float(disp[0, 0]) - 0.512) < 1e-3
    np.testing.assert_allclose(decode_disparity(encode_disparity(depth))[0, 2], 3.0, rtol=1e-3)


def test_every_frame_has_sky_or_finite_depth_and_no_crash(dataset: Path) -> None:
    folder = dataset / "Kite_training" / "sunny" / "stereo_disparity" / "trajectory_0001"
    depths = np.stack([decode_disparity(cv2.imread(str(p), cv2.IMREAD_UNCHANGED)) for p in sorted(folder.iterdir())])
    assert np.isfinite(depths).all()
    assert depths.min() > 0.5  # the camera never touches anything
    assert (depths < 200).mean() > 0.3  # mostly scene, not only sky
    assert np.isclose(depths, SKY_DEPTH_M, rtol=1e-3).mean() > 0.01  # some sky


def test_marker_skip_interrupt_and_parameter_change(tmp_path: Path, monkeypatch) -> None:
    small = dict(resolution=32, trajectories_per_climate=1, duration_s=0.5, climates=("sunny",), workers=1)
    root = generate_synthetic_midair(tmp_path, seed=1, **small)
    marker = root / MARKER_NAME
    assert json.loads(marker.read_text())["resolution"] == 32
    img = root / "Kite_training" / "sunny" / "color_left" / "trajectory_0000" / "000004.JPEG"
    mtime = img.stat().st_mtime_ns

    # Same parameters: nothing is redone.
    def boom(*a, **k):
        raise AssertionError("should not render")

    monkeypatch.setattr(gen_module, "render", boom)
    generate_synthetic_midair(tmp_path, seed=1, **small)
    assert img.stat().st_mtime_ns == mtime

    # Interrupted regeneration (different seed): marker gone, rendering dies midway.
    calls = {"n": 0}

    def dies_after_two(*a, **k):
        calls["n"] += 1
        if calls["n"] > 2:
            raise KeyboardInterrupt
        return render(*a, **k)

    monkeypatch.setattr(gen_module, "render", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        generate_synthetic_midair(tmp_path, seed=2, **small)
    assert not marker.exists()
    assert not (root / "Kite_training" / "sunny" / "sensor_records.hdf5").exists()
    assert not list(root.rglob("*.tmp*"))

    # The next call (even with the original parameters) regenerates everything.
    monkeypatch.setattr(gen_module, "render", render)
    generate_synthetic_midair(tmp_path, seed=1, **small)
    assert marker.exists() and (root / "Kite_training" / "sunny" / "sensor_records.hdf5").exists()
    # N_gt = 50 -> camera frames 0..11, written every 4th; the 2 split rows use 4 and 8.
    assert sorted(p.name for p in img.parent.iterdir()) == ["000000.JPEG", "000004.JPEG", "000008.JPEG"]

    # Changing a parameter regenerates at the new size.
    generate_synthetic_midair(tmp_path, seed=1, **{**small, "resolution": 48})
    assert cv2.imread(str(img)).shape == (48, 48, 3)


def test_refuses_to_overwrite_foreign_midair_folder(tmp_path: Path) -> None:
    (tmp_path / "Kite_training" / "sunny").mkdir(parents=True)
    with pytest.raises(FileExistsError):
        generate_synthetic_midair(
            tmp_path, resolution=32, trajectories_per_climate=1, duration_s=0.5, climates=("sunny",), workers=1
        )


def test_generator_workers_do_not_import_lightning() -> None:
    """Each spawned render worker imports m4depthu.data.synthetic; with m4depthu.data importing its
    data module eagerly, every worker paid ~7 s of Lightning import before its first frame."""
    import subprocess
    import sys

    code = (
        "import sys, m4depthu.data.synthetic.generate; "
        "print(sorted(m for m in ('lightning', 'pandas', 'm4depthu.data.datamodule') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    from m4depthu.data import M4DepthDataModule, SplitError  # the package's names still resolve, lazily
    from m4depthu.data.datamodule import M4DepthDataModule as direct

    assert M4DepthDataModule is direct and issubclass(SplitError, Exception)
