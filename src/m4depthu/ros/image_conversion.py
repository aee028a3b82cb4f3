"""``sensor_msgs/msg/Image`` <-> numpy without cv_bridge.

Incoming images become the RGB arrays ``Predictor.step`` takes: 8-bit encodings (``rgb8``, ``bgr8``,
``rgba8``, ``bgra8``, ``mono8``) -> (H, W, 3) uint8, 16-bit ones (``rgb16``, ``bgr16``, ``mono16``)
-> uint16, ``32FC3`` (RGB in [0, 1]) -> float32; alpha is dropped and a mono image is repeated on
the three channels (the network was trained on colour). Outgoing maps are ``32FC1``.
"""

from __future__ import annotations

import array
import sys
from typing import Any

import numpy as np

#: encoding -> (channels, dtype, channel order taking the message's channels to R, G, B)
ENCODINGS: dict[str, tuple[int, np.dtype, tuple[int, int, int]]] = {
    "rgb8": (3, np.dtype(np.uint8), (0, 1, 2)),
    "bgr8": (3, np.dtype(np.uint8), (2, 1, 0)),
    "rgba8": (4, np.dtype(np.uint8), (0, 1, 2)),
    "bgra8": (4, np.dtype(np.uint8), (2, 1, 0)),
    "mono8": (1, np.dtype(np.uint8), (0, 0, 0)),
    "rgb16": (3, np.dtype(np.uint16), (0, 1, 2)),
    "bgr16": (3, np.dtype(np.uint16), (2, 1, 0)),
    "mono16": (1, np.dtype(np.uint16), (0, 0, 0)),
    "32FC3": (3, np.dtype(np.float32), (0, 1, 2)),
}


class ImageConversionError(ValueError):
    """An image message the node cannot use; ``cause`` is its diagnostics key."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


def image_to_rgb(message: Any) -> np.ndarray:
    """An ``Image`` message -> a new (H, W, 3) RGB array (uint8, uint16 or float32, see module doc).

    Raises:
        ImageConversionError: ``unsupported_encoding``, or ``bad_image`` (empty, data shorter than
            ``step * height``, ``step`` shorter than a row, NaN/inf in a float image).
    """
    encoding = message.encoding
    if encoding not in ENCODINGS:
        raise ImageConversionError(
            "unsupported_encoding", f"encoding {encoding!r} is not supported (use one of {', '.join(ENCODINGS)})"
        )
    channels, dtype, order = ENCODINGS[encoding]
    height, width, step = int(message.height), int(message.width), int(message.step)
    row_bytes = width * channels * dtype.itemsize
    if height <= 0 or width <= 0:
        raise ImageConversionError("bad_image", f"empty image ({width}x{height})")
    if step < row_bytes:
        raise ImageConversionError(
            "bad_image", f"step {step} is shorter than a row of {width} {encoding} pixels ({row_bytes} bytes)"
        )
    data = np.frombuffer(message.data, dtype=np.uint8)
    if data.size < step * height:
        raise ImageConversionError("bad_image", f"{data.size} data bytes for {height} rows of step {step}")
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    big_endian = bool(message.is_bigendian)
    pixel_dtype = dtype.newbyteorder(">" if big_endian else "<") if dtype.itemsize > 1 else dtype
    pixels = np.ascontiguousarray(rows).view(pixel_dtype).reshape(height, width, channels)
    rgb = np.ascontiguousarray(pixels[:, :, list(order)], dtype=dtype)  # native byte order, own copy
    if dtype.kind == "f" and not np.isfinite(rgb).all():
        raise ImageConversionError("bad_image", "the image holds NaN or inf values")
    return rgb


def fill_float_image(message: Any, values: np.ndarray, header: Any) -> Any:
    """Fill an ``Image`` message (given, e.g. ``sensor_msgs.msg.Image()``) with a (H, W) float32 map
    as ``32FC1`` under ``header``; returns the message."""
    values = np.ascontiguousarray(values, dtype=np.float32)
    message.header = header
    message.height, message.width = int(values.shape[0]), int(values.shape[1])
    message.encoding = "32FC1"
    message.is_bigendian = int(sys.byteorder == "big")
    message.step = int(values.shape[1]) * 4
    message.data = array.array("B", values.tobytes())  # an array.array skips the per-byte field check
    return message


def float_image_to_array(message: Any) -> np.ndarray:
    """A ``32FC1`` ``Image`` message -> (H, W) float32 (the inverse of :func:`fill_float_image`)."""
    if message.encoding != "32FC1":
        raise ImageConversionError("unsupported_encoding", f"expected a 32FC1 image, got {message.encoding!r}")
    dtype = np.dtype(np.float32).newbyteorder(">" if message.is_bigendian else "<")
    rows = np.frombuffer(message.data, dtype=np.uint8).reshape(message.height, message.step)[:, : message.width * 4]
    return np.ascontiguousarray(rows).view(dtype).reshape(message.height, message.width).astype(np.float32)
