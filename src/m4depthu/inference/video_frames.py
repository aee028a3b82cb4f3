"""predict.py's frames: a folder of images or a video file, and the frames' timestamps.

A video is read twice with OpenCV's ``VideoCapture``: a first pass decodes every frame (a file
OpenCV cannot read, a frame size that changes, container stamps that do not increase are refused
before any output is written) and records the container stamps (``CAP_PROP_POS_MSEC``); a second
pass decodes the frames again for the network. Memory stays one frame whatever the video's length.

Frame stamps (integer nanoseconds, as :mod:`m4depthu.poses.files`) come from
(``image_timestamps``): ``container`` (a video's own stamps, from 0 at its first frame), ``names``
(a folder whose file names are numbers: EuRoC's ``1403636579763555584.png``, TUM RGB-D's
``1305031102.175304.png``; :func:`names_look_like_stamps`), a text file with one stamp per frame
(first number of each line, ``#`` comments skipped), or ``none``; ``auto`` is ``container`` for a
video and ``names`` for a folder whose names look like stamps (not frame counters such as
``000123``), else ``none``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path

import cv2
import numpy as np

from m4depthu.errors import UserError
from m4depthu.poses.files import TIME_UNITS

#: ``image_timestamps_unit=auto``: integer stamps of at least this are nanoseconds (1e15 ns is
#: 11.6 days after the epoch; 1e15 s is no date), others are seconds.
AUTO_NS_THRESHOLD: int = 10**15
TIMESTAMP_SOURCES: tuple[str, ...] = ("auto", "none", "names", "container")


class FrameInputError(UserError, ValueError):
    """A video or a timestamp source that cannot be used (one line naming the key at fault)."""


def is_video_input(path: str | Path) -> bool:
    """True when ``input`` names a file (a video), False for a folder (images)."""
    return Path(path).is_file()


def frame_names(count: int) -> list[str]:
    """Output stems of a video's frames: ``000000``, ``000001``, ... (zero-padded, 6 digits at least)."""
    width = max(6, len(str(max(count - 1, 0))))
    return [f"{i:0{width}d}" for i in range(count)]


class VideoFrames:
    """A video file's frames (RGB uint8) and container stamps, decoded by OpenCV."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.count = 0
        self.size: tuple[int, int] | None = None
        self.container_stamps_ns: np.ndarray | None = None

    def _open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            capture.release()
            raise FrameInputError(
                f"input={self.path}: OpenCV cannot open it as a video (not a folder of images either); "
                "give a folder of images or a video file OpenCV reads (mp4, avi, mkv, ...)"
            )
        return capture

    def scan(self) -> None:
        """First pass: decode every frame, check one size, record the container stamps."""
        capture = self._open()
        stamps: list[int] = []
        try:
            while True:
                ok, frame = capture.read()
                if not ok:
                    break
                size = frame.shape[:2]
                if self.size is None:
                    self.size = size
                elif size != self.size:
                    raise FrameInputError(
                        f"input={self.path}: frame {len(stamps)} is {size[1]}x{size[0]} (WxH) but the "
                        f"first is {self.size[1]}x{self.size[0]}: a video must keep one frame size"
                    )
                stamps.append(int(round(capture.get(cv2.CAP_PROP_POS_MSEC) * 1e6)))
        finally:
            capture.release()
        if not stamps:
            raise FrameInputError(f"input={self.path}: OpenCV decodes no frame of this video")
        self.count = len(stamps)
        self.container_stamps_ns = np.asarray(stamps, dtype=np.int64)

    def frames(self) -> Iterator[np.ndarray]:
        """Second pass: the frames as RGB; a video that now decodes to another count or size is refused."""
        capture = self._open()
        index = 0
        try:
            while True:
                ok, frame = capture.read()
                if not ok:
                    break
                if index >= self.count or frame.shape[:2] != self.size:
                    break
                index += 1
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        finally:
            capture.release()
        if index != self.count:
            raise FrameInputError(
                f"input={self.path}: the second decoding pass gave another frame count or size "
                f"({index} frames of {self.count} read): is the file being written to?"
            )


def _parse_stamps(tokens: list[str], unit: str, what: Callable[[int], str]) -> np.ndarray:
    """Decimal tokens -> int64 ns (``unit`` ``auto``: ns if all are integers >= AUTO_NS_THRESHOLD, else s)."""
    values = []
    for i, token in enumerate(tokens):
        try:
            value = Decimal(token)
        except InvalidOperation as error:
            raise FrameInputError(f"{what(i)}: {token!r} is not a number") from error
        if not value.is_finite():
            raise FrameInputError(f"{what(i)}: {token!r} is not finite")
        values.append(value)
    if unit == "auto":
        integers = all(v == v.to_integral_value() for v in values)
        unit = "ns" if integers and values and min(values) >= AUTO_NS_THRESHOLD else "s"
    return np.asarray([int((v * TIME_UNITS[unit]).to_integral_value()) for v in values], dtype=np.int64)


def stamps_from_names(stems: list[str], unit: str) -> np.ndarray | None:
    """Stamps (ns) of files named by their stamp, or None when some name is not a number."""
    try:
        for stem in stems:
            if not Decimal(stem).is_finite():
                return None
    except InvalidOperation:
        return None
    return _parse_stamps(stems, unit, lambda i: f"image name {stems[i]!r}")


def names_look_like_stamps(stems: list[str]) -> bool:
    """``image_timestamps=auto``: names are stamps when every one is an integer >= AUTO_NS_THRESHOLD
    (nanoseconds, EuRoC) or every one has a decimal point (seconds, TUM RGB-D); a frame counter
    (``000123``) is not a stamp."""
    if all("." in s for s in stems):
        return True
    return all(s.isdigit() and int(s) >= AUTO_NS_THRESHOLD for s in stems)


def read_timestamps_file(path: str | Path, unit: str) -> np.ndarray:
    """One stamp per frame: the first number of each non-empty line (``#`` comments and a
    non-numeric first line, a header, are skipped; commas separate like spaces)."""
    path = Path(path)
    if not path.is_file():
        raise FrameInputError(f"image_timestamps={path}: file not found")
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise FrameInputError(f"image_timestamps={path}: cannot read it: {error}") from error
    tokens, numbers = [], []
    for number, line in enumerate(lines, start=1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        if not tokens and not numbers:
            try:
                Decimal(fields[0])
            except InvalidOperation:
                numbers.append(-1)  # a header line
                continue
        tokens.append(fields[0])
        numbers.append(number)
    if not tokens:
        raise FrameInputError(f"image_timestamps={path}: no stamp found")
    line_of = [n for n in numbers if n >= 0]
    return _parse_stamps(tokens, unit, lambda i: f"image_timestamps={path}, line {line_of[i]}")


def check_increasing(stamps_ns: np.ndarray, source: str, names: list[str]) -> None:
    """Refuse frame stamps that do not increase strictly, naming the first frame at fault."""
    bad = np.flatnonzero(np.diff(stamps_ns) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FrameInputError(
            f"{source}: frame stamps must increase strictly, but frame {i} ({names[i]}) at {stamps_ns[i] * 1e-9:.9f} s "
            f"follows frame {i - 1} ({names[i - 1]}) at {stamps_ns[i - 1] * 1e-9:.9f} s"
        )


def check_container_stamps(video: VideoFrames, names: list[str]) -> None:
    """Refuse a video whose container stamps do not increase strictly (some streams carry none)."""
    check_increasing(
        video.container_stamps_ns, f"input={video.path} (container stamps; give image_timestamps=<file> instead)", names
    )


def frame_stamps(source: str, unit: str, names: list[str], video: VideoFrames | None) -> tuple[np.ndarray | None, str]:
    """The frames' stamps (ns) for ``image_timestamps=source`` and a description of where they came from.

    Returns ``(stamps or None, source)`` with ``source`` one of ``none``, ``names``, ``container`` or
    the file's path.
    """
    source = str(source)
    if unit not in ("auto", *TIME_UNITS):
        raise FrameInputError(f"image_timestamps_unit={unit!r}: expected one of {['auto', *TIME_UNITS]}")
    if source == "none":
        return None, "none"
    if source == "container" or (source == "auto" and video is not None):
        if video is None:
            raise FrameInputError("image_timestamps=container: only a video input has container stamps")
        stamps = video.container_stamps_ns
        if source == "container":  # auto: checked where they are used (not with one pose per frame)
            check_container_stamps(video, names)
        return stamps, "container"
    if source in ("names", "auto"):
        stamps = stamps_from_names(names, unit)
        if source == "auto" and stamps is not None and not names_look_like_stamps(names):
            stamps = None  # frame counters (000000.png): the frames are in order, not stamped
        if stamps is None:
            if source == "names":
                bad = next(n for n in names if stamps_from_names([n], "s") is None)
                raise FrameInputError(f"image_timestamps=names: image name {bad!r} is not a number (a stamp)")
            return None, "none"
        check_increasing(stamps, "image_timestamps=names (stamps from the image names, in name order)", names)
        return stamps, "names"
    stamps = read_timestamps_file(source, unit)
    if len(stamps) != len(names):
        raise FrameInputError(
            f"image_timestamps={source} holds {len(stamps)} stamps but the input has {len(names)} "
            "frames; one stamp per frame is needed, in frame order"
        )
    check_increasing(stamps, f"image_timestamps={source}", names)
    return stamps, source
