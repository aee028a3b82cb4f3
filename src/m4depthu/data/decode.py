"""Image and depth decoders (OpenCV) and TF2-compatible resizing.

Resizing conventions (docs/conventions.md): "bilinear" is ``cv2.INTER_LINEAR`` (half-pixel
centres, no antialiasing = torch ``interpolate(bilinear, align_corners=False, antialias=False)``),
"nearest" is ``cv2.INTER_NEAREST_EXACT`` (= torch ``'nearest-exact'``). Both are checked against
torch in ``tests/test_data_decode.py``.

All arrays are numpy, channels-last ``(H, W, C)`` or ``(H, W)``, float32.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np

from m4depthu.errors import UserError

#: Mid-Air: depth (m) = MIDAIR_DISPARITY_NUMERATOR / disparity (docs/data.md).
MIDAIR_DISPARITY_NUMERATOR: float = 512.0

#: Mid-Air zero-disparity rule: depth is capped at this value (metres). A disparity that is zero,
#: negative, NaN or inf (sky, no stereo match) is replaced by ``512 / MIDAIR_MAX_DEPTH`` *before*
#: the division and the resize, so such pixels become "very far" (1000 m) and never inf/NaN.
#: Training clips ground truth at 200 m and evaluation excludes depth >= 80 m, so the exact cap
#: value does not influence the loss or the metrics except at sky borders blended by the resize.
MIDAIR_MAX_DEPTH: float = 1000.0


class DecodeError(UserError, ValueError):
    """A data file exists but cannot be decoded (corrupt, wrong format, wrong size)."""


def _require_file(path: Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data file not found: {path}")
    return path


_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def check_complete(data: bytes, path: Path, size: int | None = None) -> None:
    """Raise ``DecodeError`` if a JPEG or PNG file was cut short.

    OpenCV decodes a truncated JPEG with grey rows and only prints a libjpeg warning; metrics and
    predictions computed from it would silently change. A complete JPEG ends with the end-of-image
    marker (FFD9, trailing zero padding allowed), a complete PNG with its IEND chunk. Other formats
    are left to the decoder. ``size``: the file's size when ``data`` is only its head and tail.
    """
    size = len(data) if size is None else size
    if data.startswith(_JPEG_START):
        if not data.rstrip(b"\x00").endswith(_JPEG_END):
            raise DecodeError(
                f"{path}: truncated or corrupt JPEG (no end-of-image marker; {size} bytes): re-copy or re-encode it"
            )
    elif data.startswith(_PNG_SIGNATURE):
        if not data.endswith(_PNG_END):
            raise DecodeError(
                f"{path}: truncated or corrupt PNG (no IEND chunk at the end; {size} bytes): re-copy or re-encode it"
            )


def check_complete_file(path: Path, tail: int = 4096) -> None:
    """:func:`check_complete` reading only the head and the last ``tail`` bytes of the file
    (a cheap pre-check of a whole image sequence before any output is written)."""
    path = _require_file(path)
    with open(path, "rb") as handle:
        head = handle.read(8)
        size = handle.seek(0, 2)
        handle.seek(max(len(head), size - tail))
        end = handle.read()
    check_complete(head + end, path, size)


#: libjpeg warnings (jerror.h ``JWRN_*``) that mean the decoded pixels are wrong: corrupt
#: entropy-coded data, a file that ends early, a broken progressive sequence. libjpeg reports them
#: as warnings only (OpenCV returns the damaged image and libjpeg prints the text on stderr).
JPEG_CORRUPT_WARNINGS: tuple[str, ...] = (
    "Corrupt JPEG data",
    "Premature end of JPEG file",
    "Inconsistent progression sequence",
)
#: Corrupt-data warnings about metadata only (the pixels are intact).
_JPEG_HARMLESS_WARNINGS: tuple[str, ...] = ("bad ICC marker",)

# One JPEG decode at a time per process holds file descriptor 2 (see _imdecode_capturing_stderr).
_STDERR_LOCK = threading.Lock()


def _new_stderr_lock() -> None:
    global _STDERR_LOCK
    _STDERR_LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):  # a worker forked while another thread decodes must not inherit a held lock
    os.register_at_fork(after_in_child=_new_stderr_lock)


def _imdecode_capturing_stderr(buffer: np.ndarray, flags: int) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` with file descriptor 2 sent to a temporary file; returns what was printed.

    libjpeg prints its warnings with ``fprintf(stderr)`` and OpenCV offers no hook for them, so the
    only way to see them is fd 2. Decodes are serialised by a lock; text another thread writes to
    stderr meanwhile is captured too and printed again afterwards by the caller. Where fd 2 cannot
    be duplicated (no stderr at all), the image is decoded without the check.
    """
    with _STDERR_LOCK:
        try:
            saved = os.dup(2)
        except OSError:
            return cv2.imdecode(buffer, flags), ""
        try:
            capture = _capture_fd()
            try:
                try:
                    sys.stderr.flush()  # Python's own buffered text goes out before the switch
                except (AttributeError, OSError, ValueError):
                    pass
                os.dup2(capture, 2)
                try:
                    image = cv2.imdecode(buffer, flags)
                finally:
                    os.dup2(saved, 2)
                size = os.lseek(capture, 0, os.SEEK_END)
                printed = os.pread(capture, size, 0).decode("utf-8", errors="replace") if size else ""
            finally:
                os.close(capture)
        finally:
            os.close(saved)
    return image, printed


def _capture_fd() -> int:
    """A new anonymous file (in memory where the system has ``memfd_create``)."""
    if hasattr(os, "memfd_create"):
        try:
            return os.memfd_create("m4depthu-jpeg-warnings", getattr(os, "MFD_CLOEXEC", 0))
        except OSError:
            pass
    handle = tempfile.TemporaryFile()
    fd = os.dup(handle.fileno())
    handle.close()
    return fd


def _decode_jpeg_strict(buffer: np.ndarray, flags: int, path: Path) -> np.ndarray | None:
    """``cv2.imdecode`` of a JPEG that raises ``DecodeError`` on libjpeg's corrupt-data warnings."""
    image, printed = _imdecode_capturing_stderr(buffer, flags)
    corrupt = [
        line.strip()
        for line in printed.splitlines()
        if line.strip().startswith(JPEG_CORRUPT_WARNINGS) and not any(h in line for h in _JPEG_HARMLESS_WARNINGS)
    ]
    others = "".join(line + "\n" for line in printed.splitlines() if line.strip() and line.strip() not in corrupt)
    if others:  # anything else (another thread's output, a harmless warning) is printed as it would have been
        try:
            os.write(2, others.encode("utf-8", errors="replace"))
        except OSError:
            pass
    if corrupt:
        raise DecodeError(
            f"{path}: corrupt JPEG data (libjpeg: {corrupt[0]!r}; OpenCV would decode it with wrong pixels): "
            "re-copy or re-encode it"
        )
    return image


def decode_image_file(path: Path, flags: int) -> np.ndarray:
    """``cv2.imread(path, flags)`` that refuses missing, truncated, corrupt and undecodable files.

    A JPEG whose data libjpeg reports as corrupt (:data:`JPEG_CORRUPT_WARNINGS`) is refused,
    although OpenCV alone would decode it with wrong pixels and a warning on stderr.

    Raises:
        FileNotFoundError: missing file.  DecodeError: truncated, corrupt or not an image.
    """
    path = _require_file(path)
    data = path.read_bytes()
    check_complete(data, path)
    buffer = np.frombuffer(data, dtype=np.uint8)
    if data.startswith(_JPEG_START):
        image = _decode_jpeg_strict(buffer, flags, path)
    else:
        image = cv2.imdecode(buffer, flags)
    if image is None or image.size == 0:
        raise DecodeError(f"cannot decode image {path} (corrupt or not an image)")
    return image


def check_same_size(image: np.ndarray, image_path: Path, depth: np.ndarray, depth_path: Path) -> None:
    """Raise ``DecodeError`` unless an image and its depth map have the same height and width
    (resizing both to the network size would silently stretch one against the other)."""
    if image.shape[:2] != depth.shape[:2]:
        raise DecodeError(
            f"{image_path} is {image.shape[1]}x{image.shape[0]} (WxH) but its depth map {depth_path} is "
            f"{depth.shape[1]}x{depth.shape[0]}: an image and its depth map must have the same size"
        )


def read_color(path: Path) -> np.ndarray:
    """Read a colour image (JPEG/PNG) as RGB float32 in [0, 1], shape (H, W, 3).

    Raises:
        FileNotFoundError: missing file.  DecodeError: unreadable/corrupt file.
    """
    image = decode_image_file(path, cv2.IMREAD_COLOR)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def read_uint16_png(path: Path) -> np.ndarray:
    """Read a single-channel 16-bit PNG as uint16, shape (H, W).

    Raises:
        FileNotFoundError: missing file.  DecodeError: corrupt file or not 16-bit single-channel.
    """
    image = decode_image_file(path, cv2.IMREAD_UNCHANGED)
    if image.dtype != np.uint16 or image.ndim != 2:
        raise DecodeError(
            f"{path}: expected a single-channel 16-bit PNG, got dtype {image.dtype} and shape {image.shape}"
        )
    return image


def read_depth_map(path: Path, depth_scale: float, invalid_value: int | None = None) -> np.ndarray:
    """A recording's depth map in metres (H, W) float32, 0 where there is no measurement.

    ``.png``: single-channel 16-bit, divided by ``depth_scale`` (``invalid_value``: a raw value
    that also means no measurement, e.g. 7-Scenes' 65535); ``.npy``: (H, W) metres, where
    non-finite and negative values become 0.

    Raises:
        FileNotFoundError: missing file. DecodeError: another type or shape (naming the file).
    """
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"data file not found: {path}")
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise DecodeError(f"cannot read depth map {path}: {error}") from error
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise DecodeError(f"{path}: expected a (H, W) float array of metres, got {depth.dtype} {depth.shape}")
        depth = depth.astype(np.float32)
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return depth
    if path.suffix.lower() != ".png":
        decode_image_file(path, -1)  # a missing or corrupt file says so first
        raise DecodeError(f"{path}: a depth map must be a 16-bit PNG or a .npy array of metres")
    raw = read_uint16_png(path)
    depth = raw.astype(np.float32) / np.float32(depth_scale)
    if invalid_value is not None:
        depth[raw == invalid_value] = 0.0
    return depth


def _resize(array: np.ndarray, size: tuple[int, int], interpolation: int) -> np.ndarray:
    height, width = size
    array = np.ascontiguousarray(array, dtype=np.float32)
    if array.shape[:2] == (height, width):
        return array.copy()
    out = cv2.resize(array, (width, height), interpolation=interpolation)
    return out.reshape((height, width) + array.shape[2:])


def resize_bilinear(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """TF2 bilinear resize (half-pixel centres, no antialias) to ``size = (H, W)``; float32."""
    return _resize(array, size, cv2.INTER_LINEAR)


def resize_nearest(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """TF2 nearest resize (output pixel j takes input floor((j + 0.5)·in/out)) to ``(H, W)``."""
    return _resize(array, size, cv2.INTER_NEAREST_EXACT)


def midair_disparity_to_depth(bits: np.ndarray) -> np.ndarray:
    """Mid-Air disparity PNG content (uint16 holding float16 bits) → depth in metres (float32).

    The 16 bits are bit-cast to IEEE float16 (not converted numerically). Invalid disparities
    (``<= 0``, NaN, inf) follow the :data:`MIDAIR_MAX_DEPTH` rule: depth = 1000 m, finite.
    """
    disparity = np.ascontiguousarray(bits, dtype=np.uint16).view(np.float16).astype(np.float32)
    min_disparity = np.float32(MIDAIR_DISPARITY_NUMERATOR / MIDAIR_MAX_DEPTH)
    disparity = np.where(np.isfinite(disparity) & (disparity > min_disparity), disparity, min_disparity)
    return (np.float32(MIDAIR_DISPARITY_NUMERATOR) / disparity).astype(np.float32)


def read_midair_depth(path: Path) -> np.ndarray:
    """Mid-Air stereo-disparity PNG → depth (H, W) float32 metres at native resolution."""
    return midair_disparity_to_depth(read_uint16_png(path))


def read_kitti_depth(path: Path) -> np.ndarray:
    """KITTI annotated depth PNG (uint16 / 256) → depth (H, W) float32 metres, 0 = no measurement."""
    return read_uint16_png(path).astype(np.float32) / 256.0


def read_tartanair_depth(path: Path, native_size: tuple[int, int] = (480, 640)) -> np.ndarray:
    """TartanAir ``.npy`` depth → (H, W) float32 metres.

    As the reference: the raw file is read as float32 and only the last ``H·W`` values are kept
    (this skips the .npy header without parsing it). Non-finite values become 0 (invalid).

    Raises:
        FileNotFoundError: missing file.  DecodeError: file smaller than H·W float32 values.
    """
    path = _require_file(path)
    height, width = native_size
    count = height * width
    raw = path.read_bytes()
    if len(raw) < 4 * count:
        raise DecodeError(
            f"TartanAir depth {path}: {len(raw)} bytes, expected at least {4 * count} ({height}×{width} float32 values)"
        )
    depth = np.frombuffer(raw[len(raw) - 4 * count :], dtype="<f4").reshape(height, width).astype(np.float32)
    return np.where(np.isfinite(depth), depth, np.float32(0.0)).astype(np.float32)


def garg_crop_mask(height: int, width: int) -> np.ndarray:
    """Garg/Eigen evaluation crop for KITTI as a (H, W) float32 0/1 mask.

    Rows [int(0.40810811·H), int(0.99189189·H)), columns [int(0.03594771·W), int(0.96405229·W));
    at 256×768: rows [104, 253), columns [27, 740).
    """
    mask = np.zeros((height, width), dtype=np.float32)
    top, bottom = int(0.40810811 * height), int(0.99189189 * height)
    left, right = int(0.03594771 * width), int(0.96405229 * width)
    mask[top:bottom, left:right] = 1.0
    return mask
