"""A recording in the TUM RGB-D layout, read and associated: frames with a colour image, a depth map
and a camera pose.

The layout (TUM RGB-D, ETH3D SLAM, Bonn RGB-D and many recording tools)::

    <recording>/rgb.txt           lines "timestamp path" (seconds; '#' comments), path relative to <recording>
    <recording>/depth.txt         the same for the depth maps
    <recording>/groundtruth.txt   TUM trajectory "timestamp tx ty tz qx qy qz qw" (world-from-camera)
    <recording>/rgb/, depth/      the files

Association (:func:`associate_recording`): each colour image takes the depth map nearest in time, one
to one, when it lies within ``max_difference`` seconds (TUM's ``associate.py`` rule, 0.02 s by
default); its pose is the trajectory's at the colour stamp, exact or interpolated between two poses
both within ``max_pose_delay`` seconds (:func:`m4depthu.poses.association.associate_poses`, the
rule predict.py and the ROS node use). Frames without a depth map or a pose are left out and
counted (:attr:`Recording.left_out`), never silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from m4depthu.data.csv_split import SplitError
from m4depthu.errors import UserError
from m4depthu.poses.association import PoseAssociationError, associate_poses
from m4depthu.poses.files import PoseFileError, load_tum_timed, parse_stamp_ns, seconds_since, to_camera

#: The files of a recording.
RGB_LIST, DEPTH_LIST, TRAJECTORY = "rgb.txt", "depth.txt", "groundtruth.txt"
#: TUM RGB-D's depth PNG units per metre (the layout's default ``data.depth_scale``).
TUM_DEPTH_SCALE: float = 5000.0
#: Seconds: a colour image and a depth map further apart than this are not one frame (TUM's associate.py).
DEFAULT_MAX_DIFFERENCE: float = 0.02


class RecordingError(UserError, ValueError):
    """A recording that cannot be read: a missing or malformed list or trajectory, unsorted or
    duplicate stamps, no frame left after the association (the message names the file)."""


@dataclass(frozen=True)
class FrameList:
    """One of ``rgb.txt`` / ``depth.txt``: stamps (ns, strictly increasing) and relative paths."""

    path: Path
    stamps_ns: np.ndarray
    files: list[str]


@dataclass(frozen=True)
class Recording:
    """The associated frames of one recording, in time order.

    Attributes:
        name: the recording's folder name.
        folder: the recording's folder.
        stamps_ns: (N,) int64 colour stamps.
        rgb, depth: (N,) paths relative to ``folder``.
        poses: (N, 4, 4) world-from-camera (OpenCV camera axes).
        left_out: why frames of ``rgb.txt`` were left out: ``{"no depth within max_difference": n, ...}``.
    """

    name: str
    folder: Path
    stamps_ns: np.ndarray
    rgb: list[str]
    depth: list[str]
    poses: np.ndarray
    left_out: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def summary(self) -> str:
        """One line: frames kept, and those left out with the reason."""
        dropped = ", ".join(f"{n} {why}" for why, n in self.left_out.items() if n)
        return f"recording {self.folder}: {len(self)} frames" + (f" ({dropped}: left out)" if dropped else "")


def read_frame_list(path: Path) -> FrameList:
    """Read ``rgb.txt`` / ``depth.txt``: ``timestamp path`` per line, ``#`` comments.

    Raises:
        RecordingError: missing file, a line without two fields, a stamp that is not a number,
            stamps not strictly increasing (naming the file and line).
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path} not found: a TUM RGB-D recording lists its frames in {RGB_LIST} and {DEPTH_LIST}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RecordingError(f"cannot read {path}: {error}") from error
    stamps: list[int] = []
    files: list[str] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].split()
        if not content:
            continue
        where = f"{path}, line {number}"
        if len(content) != 2:
            raise RecordingError(f"{where}: {len(content)} fields, expected 2 (timestamp path): {line.strip()!r}")
        try:
            stamp = parse_stamp_ns(content[0], "s", where)
        except PoseFileError as error:
            raise RecordingError(str(error)) from None
        if stamps and stamp <= stamps[-1]:
            what = "the same stamp as" if stamp == stamps[-1] else "a stamp earlier than"
            raise RecordingError(
                f"{where}: {content[0]} has {what} line {lines[-1]}: the stamps of a frame list must increase strictly"
            )
        stamps.append(stamp)
        files.append(content[1])
        lines.append(number)
    if not stamps:
        raise RecordingError(f"{path} lists no frame")
    return FrameList(path, np.asarray(stamps, dtype=np.int64), files)


def nearest_one_to_one(first_ns: np.ndarray, second_ns: np.ndarray, max_difference_ns: int) -> np.ndarray:
    """For each stamp of ``first_ns`` (N,), the index into ``second_ns`` of its partner, or -1.

    Pairs are made greedily from the closest (TUM's associate.py): each stamp of either list is used
    at most once, and a pair is never further apart than ``max_difference_ns``. Both lists must be
    sorted.
    """
    partner = np.full(len(first_ns), -1, dtype=np.int64)
    if len(second_ns) == 0:
        return partner
    candidates: list[tuple[int, int, int]] = []
    for i, stamp in enumerate(first_ns):
        j = int(np.searchsorted(second_ns, stamp))
        for k in (j - 1, j):
            if 0 <= k < len(second_ns):
                gap = abs(int(second_ns[k]) - int(stamp))
                if gap <= max_difference_ns:
                    candidates.append((gap, i, k))
    used = set()
    for _, i, k in sorted(candidates):
        if partner[i] < 0 and k not in used:
            partner[i] = k
            used.add(k)
    return partner


def associate_recording(
    folder: str | Path,
    *,
    max_difference: float = DEFAULT_MAX_DIFFERENCE,
    max_pose_delay: float = 0.05,
    camera_axes: str = "opencv",
) -> Recording:
    """Read a TUM-layout recording and associate its colour images, depth maps and poses.

    Args:
        folder: the recording (holding rgb.txt, depth.txt, groundtruth.txt).
        max_difference: seconds between a colour image and its depth map, at most.
        max_pose_delay: seconds: the two poses a frame is interpolated between must both be this close.
        camera_axes: the trajectory's camera axis convention (:data:`m4depthu.poses.rigid.CAMERA_AXES`).

    Raises:
        RecordingError: naming the file at fault; also when no frame has both a depth map and a pose.
    """
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise RecordingError(f"recording folder not found: {folder}")
    for value, key in ((max_difference, "data.max_difference"), (max_pose_delay, "data.max_pose_delay")):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
            raise RecordingError(f"{key}={value!r}: expected a number of seconds >= 0")
    rgb = read_frame_list(folder / RGB_LIST)
    depth = read_frame_list(folder / DEPTH_LIST)
    trajectory_path = folder / TRAJECTORY
    if not trajectory_path.is_file():
        raise RecordingError(
            f"{trajectory_path} not found: the camera poses of a TUM RGB-D recording "
            "(timestamp tx ty tz qx qy qz qw per line; docs/data.md, 'Your own recording')"
        )
    try:
        timed = to_camera(load_tum_timed(trajectory_path), None, 0, camera_axes)
    except (PoseFileError, ValueError) as error:
        raise RecordingError(f"{trajectory_path}: {error}") from None
    pose_stamps = timed.stamps_ns
    assert pose_stamps is not None
    unsorted = np.flatnonzero(np.diff(pose_stamps) <= 0)
    if unsorted.size:
        bad = int(unsorted[0]) + 1
        raise RecordingError(
            f"{trajectory_path}: pose {bad} (stamp {pose_stamps[bad] * 1e-9:.6f} s) does not come after the one "
            "before it: the stamps of a trajectory must increase strictly"
        )
    partner = nearest_one_to_one(rgb.stamps_ns, depth.stamps_ns, int(round(max_difference * 1e9)))
    has_depth = partner >= 0
    origin = int(rgb.stamps_ns[0])
    try:
        poses, status = associate_poses(
            seconds_since(rgb.stamps_ns, origin), seconds_since(pose_stamps, origin), timed.poses, max_pose_delay
        )
    except PoseAssociationError as error:
        raise RecordingError(f"{trajectory_path}: {error}") from None
    has_pose = np.isin(status, ("exact", "interpolated"))
    keep = has_depth & has_pose
    left_out = {
        f"without a depth map within max_difference={max_difference} s": int((~has_depth).sum()),
        f"without a pose within max_pose_delay={max_pose_delay} s": int((has_depth & ~has_pose).sum()),
    }
    if not keep.any():
        raise RecordingError(
            f"recording {folder}: no frame of {rgb.path} has both a depth map in {depth.path} within "
            f"{max_difference} s and a pose in {trajectory_path} within {max_pose_delay} s "
            f"(colour stamps {rgb.stamps_ns[0] * 1e-9:.3f}..{rgb.stamps_ns[-1] * 1e-9:.3f} s, poses "
            f"{pose_stamps[0] * 1e-9:.3f}..{pose_stamps[-1] * 1e-9:.3f} s); check the files belong together"
        )
    index = np.flatnonzero(keep)
    return Recording(
        name=folder.name,
        folder=folder,
        stamps_ns=rgb.stamps_ns[index],
        rgb=[rgb.files[i] for i in index],
        depth=[depth.files[int(partner[i])] for i in index],
        poses=poses[index],
        left_out=left_out,
    )


def recording_folders(root: str | Path) -> list[Path]:
    """The recordings under ``root``: ``root`` itself when it holds ``rgb.txt``, else its sub-folders
    that do (sorted by name).

    Raises:
        SplitError: ``root`` is missing or holds no recording.
    """
    root = Path(root).expanduser()
    if not root.is_dir():
        raise SplitError(f"recording root not found: {root} (data.root: one recording, or a folder of recordings)")
    if (root / RGB_LIST).is_file():
        return [root]
    found = sorted(p for p in root.iterdir() if p.is_dir() and (p / RGB_LIST).is_file())
    if not found:
        raise SplitError(
            f"{root} is not a TUM RGB-D recording (no {RGB_LIST}) and none of its sub-folders is one "
            "(docs/data.md, 'Your own recording')"
        )
    return found
