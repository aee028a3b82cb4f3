"""Decoders and TF2-compatible resizing (m4depthu.data.decode)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from m4depthu.data.decode import (
    MIDAIR_MAX_DEPTH,
    DecodeError,
    garg_crop_mask,
    midair_disparity_to_depth,
    read_color,
    read_kitti_depth,
    read_midair_depth,
    read_tartanair_depth,
    read_uint16_png,
    resize_bilinear,
    resize_nearest,
)


def _torch_resize(array: np.ndarray, size: tuple[int, int], mode: str) -> np.ndarray:
    x = torch.from_numpy(array).permute(2, 0, 1)[None] if array.ndim == 3 else torch.from_numpy(array)[None, None]
    kwargs = {"align_corners": False, "antialias": False} if mode == "bilinear" else {}
    y = F.interpolate(x, size=size, mode=mode, **kwargs)[0]
    return (y.permute(1, 2, 0) if array.ndim == 3 else y[0]).numpy()


@pytest.mark.parametrize("size", [(7, 5), (16, 24), (40, 33), (12, 12)])
def test_bilinear_matches_torch_half_pixel_no_antialias(size):
    rng = np.random.default_rng(0)
    image = rng.random((12, 18, 3)).astype(np.float32)
    ours = resize_bilinear(image, size)
    assert ours.shape == size + (3,)
    np.testing.assert_allclose(ours, _torch_resize(image, size, "bilinear"), atol=2e-5)
    depth = rng.random((12, 18)).astype(np.float32) * 100
    np.testing.assert_allclose(
        resize_bilinear(depth, size), _torch_resize(depth, size, "bilinear"), rtol=1e-5, atol=1e-4
    )


def test_bilinear_is_not_antialiased_nor_align_corners():
    # /4 downscale averages only the central 2x2 of each 4x4 block (TF2 / torch antialias=False)
    image = np.arange(64, dtype=np.float32).reshape(8, 8)
    out = resize_bilinear(image, (2, 2))
    np.testing.assert_allclose(out[0, 0], image[1:3, 1:3].mean())


@pytest.mark.parametrize("size", [(5, 7), (24, 30), (10, 40)])
def test_nearest_matches_torch_nearest_exact(size):
    rng = np.random.default_rng(1)
    depth = rng.random((13, 21)).astype(np.float32)
    ours = resize_nearest(depth, size)
    np.testing.assert_array_equal(ours, _torch_resize(depth, size, "nearest-exact"))
    # output pixel j takes input pixel floor((j + 0.5) * in / out)
    rows = np.floor((np.arange(size[0]) + 0.5) * 13 / size[0]).astype(int)
    cols = np.floor((np.arange(size[1]) + 0.5) * 21 / size[1]).astype(int)
    np.testing.assert_array_equal(ours, depth[rows][:, cols])


def test_midair_disparity_is_bitcast_float16(tmp_path):
    disparity = np.array([[1.0, 2.5], [64.0, 512.0]], dtype=np.float16)
    path = tmp_path / "d.PNG"
    cv2.imwrite(str(path), disparity.view(np.uint16))
    depth = read_midair_depth(path)
    np.testing.assert_allclose(depth, 512.0 / disparity.astype(np.float32))


def test_zero_and_invalid_disparity_give_finite_capped_depth():
    bits = np.array([0.0, -3.0, np.inf, np.nan, 0.1, 8.0], dtype=np.float16).view(np.uint16)
    depth = midair_disparity_to_depth(bits)
    assert np.isfinite(depth).all()
    np.testing.assert_allclose(depth[:5], MIDAIR_MAX_DEPTH)  # 0.1 px would be 5120 m > cap
    np.testing.assert_allclose(depth[5], 64.0)
    # the resize of a sky border never produces NaN/inf
    disp = np.full((8, 8), 16.0, dtype=np.float16)
    disp[:3] = 0
    resized = resize_bilinear(midair_disparity_to_depth(disp.view(np.uint16)), (5, 5))
    assert np.isfinite(resized).all() and resized.max() <= MIDAIR_MAX_DEPTH


def test_read_color_is_rgb_in_unit_range(tmp_path):
    bgr = np.zeros((4, 6, 3), dtype=np.uint8)
    bgr[..., 2] = 255  # red in OpenCV's BGR order
    path = tmp_path / "x.png"
    cv2.imwrite(str(path), bgr)
    rgb = read_color(path)
    assert rgb.dtype == np.float32 and rgb.shape == (4, 6, 3)
    np.testing.assert_allclose(rgb[..., 0], 1.0)
    np.testing.assert_allclose(rgb[..., 1:], 0.0)


def test_missing_and_corrupt_files_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.JPEG"):
        read_color(tmp_path / "nothere.JPEG")
    bad = tmp_path / "broken.JPEG"
    bad.write_bytes(b"\xff\xd8 this is not a jpeg")
    with pytest.raises(DecodeError, match="broken.JPEG"):
        read_color(bad)
    bad_png = tmp_path / "broken.PNG"
    bad_png.write_bytes(b"garbage")
    with pytest.raises(DecodeError, match="broken.PNG"):
        read_midair_depth(bad_png)
    rgb_png = tmp_path / "rgb.PNG"
    cv2.imwrite(str(rgb_png), np.zeros((3, 3, 3), dtype=np.uint8))
    with pytest.raises(DecodeError, match="16-bit"):
        read_midair_depth(rgb_png)
    short = tmp_path / "short.npy"
    np.save(short, np.zeros((4, 4), dtype=np.float32))
    with pytest.raises(DecodeError, match="short.npy"):
        read_tartanair_depth(short)


def test_kitti_depth_divides_by_256_and_keeps_zero_invalid(tmp_path):
    raw = np.array([[0, 256], [512 + 128, 65535]], dtype=np.uint16)
    path = tmp_path / "k.png"
    cv2.imwrite(str(path), raw)
    np.testing.assert_allclose(read_kitti_depth(path), raw.astype(np.float32) / 256)


def test_tartanair_depth_takes_last_values_of_raw_file(tmp_path):
    depth = np.random.default_rng(0).random((6, 8)).astype(np.float32)
    path = tmp_path / "d.npy"
    np.save(path, depth)
    np.testing.assert_array_equal(read_tartanair_depth(path, (6, 8)), depth)


def test_garg_crop_at_kitti_resolution():
    mask = garg_crop_mask(256, 768)
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (104, 253, 27, 740)
    assert mask[104:253, 27:740].all()


def test_truncated_jpeg_and_png_files_are_refused(tmp_path):
    from m4depthu.data.decode import check_complete_file

    y, x = np.mgrid[:64, :96]
    image = np.stack([(x * 2) % 256, (y * 3) % 256, (x + y) % 256], -1).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "whole.jpg"), image)
    cv2.imwrite(str(tmp_path / "depth.png"), (y * 1000 + x).astype(np.uint16))
    data = (tmp_path / "whole.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    (tmp_path / "padded.jpg").write_bytes(data + b"\x00" * 16)  # zero padding after EOI is fine
    png = (tmp_path / "depth.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(png[:-20])
    assert cv2.imread(str(tmp_path / "cut.jpg")) is not None  # OpenCV alone decodes it (grey rows)
    assert read_color(tmp_path / "padded.jpg").shape == (64, 96, 3)
    with pytest.raises(DecodeError, match=r"cut\.jpg: truncated or corrupt JPEG"):
        read_color(tmp_path / "cut.jpg")
    with pytest.raises(DecodeError, match=r"cut\.png: truncated or corrupt PNG"):
        read_uint16_png(tmp_path / "cut.png")
    big = np.random.default_rng(0).integers(0, 256, (256, 256, 3), dtype=np.uint8)  # > 4 KB: head + tail only
    cv2.imwrite(str(tmp_path / "big.jpg"), big)
    data = (tmp_path / "big.jpg").read_bytes()
    assert len(data) > 8192
    check_complete_file(tmp_path / "big.jpg")
    (tmp_path / "big_cut.jpg").write_bytes(data[:-100])
    with pytest.raises(DecodeError, match=rf"big_cut\.jpg: truncated or corrupt JPEG .*{len(data) - 100} bytes"):
        check_complete_file(tmp_path / "big_cut.jpg")


def corrupt_jpeg_scan(jpeg: bytes) -> bytes:
    """``jpeg`` with 64 bytes in the middle of its scan data replaced by stuffed 0xFF bytes (a run of
    one-bits, which no Huffman code is): SOI, headers and EOI intact, so only the decoder sees it."""
    data = bytearray(jpeg)
    sos = data.find(b"\xff\xda")
    start, end = sos + 2 + int.from_bytes(data[sos + 2 : sos + 4], "big"), len(data) - 2
    middle = (start + end) // 2
    while data[middle - 1] == 0xFF:  # not inside a stuffed pair or a marker
        middle += 1
    assert end - middle > 64, "scan data too short to corrupt in the middle"
    data[middle : middle + 64] = b"\xff\x00" * 32
    return bytes(data)


def test_jpeg_with_corrupt_scan_data_is_refused(tmp_path, capfd):
    y, x = np.mgrid[:64, :96]
    image = np.stack([(x * 2) % 256, (y * 3) % 256, (x + y) % 256], -1).astype(np.uint8)
    ok, jpeg = cv2.imencode(".jpg", image)
    (tmp_path / "good.jpg").write_bytes(jpeg.tobytes())
    (tmp_path / "bad.jpg").write_bytes(corrupt_jpeg_scan(jpeg.tobytes()))
    assert cv2.imread(str(tmp_path / "bad.jpg")) is not None  # what OpenCV alone lets through (a warning on stderr)
    assert read_color(tmp_path / "good.jpg").shape == (64, 96, 3)
    with pytest.raises(DecodeError, match=r"bad\.jpg: corrupt JPEG data \(libjpeg: 'Corrupt JPEG data"):
        read_color(tmp_path / "bad.jpg")
    capfd.readouterr()
    print("before", file=__import__("sys").stderr)  # stderr still works after the capture
    assert read_color(tmp_path / "good.jpg").shape == (64, 96, 3)
    assert capfd.readouterr().err == "before\n"


def test_training_frames_refuse_corrupt_jpegs_and_images_whose_depth_map_has_another_size(tmp_path):
    from m4depthu.data.midair import MidAirSource
    from m4depthu.data.midair_splits import generate_training_splits
    from tests.fake_datasets import write_fake_midair

    root = write_fake_midair(tmp_path / "m", size=16, trajectories=2, rows=9)
    generate_training_splits(root, root / "splits")
    source = MidAirSource(root, root / "splits/test_data", size=(16, 16))
    table = source.trajectories[0].table
    jpeg, disparity = source.path(table["camera_l"].iloc[2]), source.path(table["disp"].iloc[3])
    source.load_frame(0, 2), source.load_frame(0, 3)
    ok, encoded = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8))
    jpeg.write_bytes(corrupt_jpeg_scan(encoded.tobytes()))
    with pytest.raises(DecodeError, match=rf"{jpeg.name}: corrupt JPEG data"):
        source.load_frame(0, 2)
    cv2.imwrite(str(disparity), np.full((8, 12), 16.0, np.float16).view(np.uint16))  # 12x8 beside a 16x16 image
    with pytest.raises(
        DecodeError,
        match=rf"{source.path(table['camera_l'].iloc[3]).name} is 16x16 .* its depth map "
        rf".*{disparity.name} is 12x8",
    ):
        source.load_frame(0, 3)
