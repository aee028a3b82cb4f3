"""Image / camera_info / pose messages <-> numpy for the ROS 2 node (duck-typed messages: no ROS needed)."""

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from m4depthu.poses.association import PoseAssociationError
from m4depthu.ros.camera_info import CameraInfoError, intrinsics_for_image
from m4depthu.ros.image_conversion import ImageConversionError, fill_float_image, float_image_to_array, image_to_rgb
from m4depthu.ros.pose_messages import pose_from_message, stamp_seconds

RGB = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3) * 7


def message(pixels: np.ndarray, encoding: str, padding: int = 0, big_endian: bool = False):
    rows = np.ascontiguousarray(pixels).reshape(pixels.shape[0], -1)
    raw = rows.view(np.uint8) if not big_endian else rows.astype(rows.dtype.newbyteorder(">")).view(np.uint8)
    raw = np.concatenate([raw, np.full((raw.shape[0], padding), 255, np.uint8)], 1)
    return SimpleNamespace(
        encoding=encoding,
        height=pixels.shape[0],
        width=pixels.shape[1],
        step=raw.shape[1],
        is_bigendian=int(big_endian),
        data=raw.tobytes(),
    )


@pytest.mark.parametrize(
    "encoding, pixels",
    [
        ("rgb8", RGB),
        ("bgr8", RGB[:, :, ::-1]),
        ("rgba8", np.concatenate([RGB, np.full((2, 3, 1), 9, np.uint8)], 2)),
        ("bgra8", np.concatenate([RGB[:, :, ::-1], np.full((2, 3, 1), 9, np.uint8)], 2)),
    ],
)
def test_colour_encodings_give_rgb(encoding, pixels):
    for padding in (0, 5):  # rows padded beyond width * channels (step)
        out = image_to_rgb(message(pixels, encoding, padding))
        np.testing.assert_array_equal(out, RGB)
        assert out.dtype == np.uint8 and out.flags.c_contiguous


def test_mono_16_bit_and_float_encodings():
    np.testing.assert_array_equal(image_to_rgb(message(RGB[:, :, :1], "mono8")), np.repeat(RGB[:, :, :1], 3, 2))
    deep = RGB.astype(np.uint16) * 257 + 1
    for big_endian in (False, True):
        out = image_to_rgb(message(deep[:, :, ::-1], "bgr16", big_endian=big_endian))
        np.testing.assert_array_equal(out, deep)
        assert out.dtype == np.uint16 and out.dtype.isnative
    floats = RGB.astype(np.float32) / 255
    np.testing.assert_array_equal(image_to_rgb(message(floats, "32FC3")), floats)


@pytest.mark.parametrize(
    "change, cause",
    [
        (dict(encoding="yuv422"), "unsupported_encoding"),
        (dict(encoding="16UC1"), "unsupported_encoding"),
        (dict(step=8), "bad_image"),  # shorter than a row of 3 rgb8 pixels
        (dict(data=b"\x00" * 10), "bad_image"),
        (dict(height=0), "bad_image"),
    ],
)
def test_unusable_images_name_their_cause(change, cause):
    bad = message(RGB, "rgb8")
    for key, value in change.items():
        setattr(bad, key, value)
    with pytest.raises(ImageConversionError) as error:
        image_to_rgb(bad)
    assert error.value.cause == cause


def test_nan_in_a_float_image_is_bad():
    floats = RGB.astype(np.float32) / 255
    floats[1, 2, 0] = np.nan
    with pytest.raises(ImageConversionError, match="NaN") as error:
        image_to_rgb(message(floats, "32FC3"))
    assert error.value.cause == "bad_image"


def test_float_maps_round_trip_with_inf():
    values = np.array([[0.0, 1.5, np.inf], [2.0, 3.25, 1e-3]], dtype=np.float32)
    header = SimpleNamespace(frame_id="cam")
    out = fill_float_image(SimpleNamespace(), values, header)
    assert (out.encoding, out.height, out.width, out.step, out.header) == ("32FC1", 2, 3, 12, header)
    assert out.is_bigendian == int(sys.byteorder == "big")
    np.testing.assert_array_equal(float_image_to_array(out), values)


def test_camera_info_intrinsics_and_mismatches():
    info = SimpleNamespace(width=3, height=2, k=[50.0, 0, 1.5, 0, 51.0, 1.0, 0, 0, 1])
    np.testing.assert_array_equal(intrinsics_for_image(info, 3, 2), [50.0, 51.0, 1.5, 1.0])
    with pytest.raises(CameraInfoError) as error:
        intrinsics_for_image(info, 4, 2)
    assert error.value.cause == "camera_info_size"
    for k in ([0.0] * 9, [float("nan")] + [1.0] * 8):
        with pytest.raises(CameraInfoError) as error:
            intrinsics_for_image(SimpleNamespace(width=3, height=2, k=k), 3, 2)
        assert error.value.cause == "bad_camera_info"


def pose_message(position, quaternion, sec=5, nanosec=250_000_000):
    p = SimpleNamespace(x=position[0], y=position[1], z=position[2])
    q = SimpleNamespace(x=quaternion[0], y=quaternion[1], z=quaternion[2], w=quaternion[3])
    return SimpleNamespace(
        x=None,
        header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec)),
        pose=SimpleNamespace(position=p, orientation=q),
    )


def test_pose_and_odometry_messages_give_world_from_camera():
    s = np.sqrt(0.5)
    stamped = pose_message((1.0, 2.0, 3.0), (0.0, 0.0, s, s))  # 90 degrees about z
    stamp, pose = pose_from_message(stamped, "pose")
    assert stamp == 5.25 == stamp_seconds(stamped.header.stamp)
    np.testing.assert_allclose(pose, [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], atol=1e-12)
    odometry = SimpleNamespace(header=stamped.header, pose=SimpleNamespace(pose=stamped.pose))  # pose.pose
    np.testing.assert_array_equal(pose_from_message(odometry, "odom")[1], pose)
    for position, quaternion in [
        ((np.nan, 0, 0), (0, 0, 0, 1)),
        ((0, 0, 0), (0, 0, 0.3, 1.0)),
        ((0, 0, 0), (0, 0, 0, np.inf)),
    ]:
        with pytest.raises(PoseAssociationError):
            pose_from_message(pose_message(position, quaternion), "pose")
