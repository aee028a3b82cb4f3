"""Timestamped pose files (TUM, EuRoC/ASL, CSV with named columns), the body-to-camera extrinsic
and the clock offset, for predict.py's association of frames with poses by time.

Stamps are kept as integer **nanoseconds** (``np.int64``) from the file's text to the output
files, so that a stamp written by a sensor (e.g. EuRoC's ``1403636579763555584``) comes back
unchanged; they become float seconds only for the association
(:mod:`m4depthu.poses.association`), relative to one origin shared by frames and poses.

The one place where a pose of the body (IMU, flight controller) becomes a pose of the camera, and
a pose stamp becomes a camera-clock stamp, is :func:`to_camera`:

    T_world_camera = T_world_body @ inv(camera_from_body)      t_camera = t_pose + time_offset

``camera_from_body`` is ``T_cb``: ``X_camera = T_cb @ X_body`` (homogeneous). EuRoC's
``cam0/sensor.yaml`` gives ``T_BS``, the camera (sensor S) in the body (IMU, B) frame,
``X_body = T_BS @ X_camera``: that is ``body_from_camera`` (the inverse of ``camera_from_body``).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from m4depthu.poses.rigid import (
    PoseFileError,
    check_poses,
    invert_pose,
    load_kitti,
    load_matrices,
    make_pose,
    matrix_to_quaternion,
    quaternion_to_matrix,
    to_opencv_camera,
    tum_to_poses,
)

#: Pose file formats predict.py reads; the first three carry a stamp per pose.
TIMED_POSE_FORMATS: tuple[str, ...] = ("tum", "euroc", "csv")
ALL_POSE_FORMATS: tuple[str, ...] = ("tum", "euroc", "csv", "kitti", "matrices")
#: Nanoseconds per unit of a stamp.
TIME_UNITS: dict[str, int] = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}
#: The columns a ``csv`` pose file must name (``pose_columns`` maps each to the file's header).
CSV_FIELDS: tuple[str, ...] = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
#: EuRoC/ASL column order: ``#timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z``.
EUROC_HEADER: str = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"


@dataclass(frozen=True)
class TimedPoses:
    """Poses read from a file, with their stamps when the format has them.

    Attributes:
        poses: (N, 4, 4) world-from-frame rigid transforms (the file's frame: camera or body).
        stamps_ns: (N,) int64 nanoseconds, or None (kitti, matrices: one pose per frame, in order).
    """

    poses: np.ndarray
    stamps_ns: np.ndarray | None


# --- stamps ----------------------------------------------------------------------------------------


def parse_stamp_ns(token: str, unit: str, source: str) -> int:
    """``token`` (a decimal number in ``unit``) -> integer nanoseconds, exactly (no float rounding)."""
    try:
        value = Decimal(token.strip())
    except InvalidOperation as error:
        raise PoseFileError(f"{source}: {token!r} is not a number") from error
    if not value.is_finite():
        raise PoseFileError(f"{source}: stamp {token!r} is not finite")
    return int((value * TIME_UNITS[unit]).to_integral_value())


def check_unit(unit: str, key: str) -> str:
    """``unit`` if it is one of :data:`TIME_UNITS`, else a :class:`PoseFileError` naming ``key``."""
    if unit not in TIME_UNITS:
        raise PoseFileError(f"{key}={unit!r}: expected one of {list(TIME_UNITS)}")
    return unit


def format_seconds(stamp_ns: int) -> str:
    """Integer nanoseconds -> seconds with 9 decimals, exactly (e.g. ``1403636579.763555584``)."""
    sign = "-" if stamp_ns < 0 else ""
    whole, fraction = divmod(abs(int(stamp_ns)), 10**9)
    return f"{sign}{whole}.{fraction:09d}"


def format_stamp(stamp_ns: int, unit: str) -> str:
    """Integer nanoseconds -> text in ``unit`` (exact: ``ns`` as an integer, others as decimals)."""
    if unit == "ns":
        return str(int(stamp_ns))
    if unit == "s":
        return format_seconds(stamp_ns)
    return format(Decimal(int(stamp_ns)) / Decimal(TIME_UNITS[unit]), "f")


def seconds_since(stamps_ns: np.ndarray, origin_ns: int) -> np.ndarray:
    """float64 seconds of ``stamps_ns`` after ``origin_ns`` (equal stamps give equal floats)."""
    return (np.asarray(stamps_ns, dtype=np.int64) - np.int64(origin_ns)).astype(np.float64) * 1e-9


# --- readers ---------------------------------------------------------------------------------------


def _text_lines(path: Path, kind: str) -> list[tuple[int, str]]:
    if not path.is_file():
        raise PoseFileError(f"{kind} pose file not found: {path}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise PoseFileError(f"cannot read {kind} pose file {path}: {error}") from error
    return [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]


def _rows_to_poses(
    stamps: list[int], position: list[list[float]], quaternion_xyzw: list[list[float]], source: str
) -> TimedPoses:
    if not stamps:
        raise PoseFileError(f"{source} holds no pose")
    rows = np.column_stack(
        [np.zeros(len(stamps)), np.asarray(position, dtype=np.float64), np.asarray(quaternion_xyzw, dtype=np.float64)]
    )
    _, poses = tum_to_poses(rows, source)
    return TimedPoses(poses, np.asarray(stamps, dtype=np.int64))


def _numbers(tokens: list[str], source: str) -> list[float]:
    try:
        return [float(v) for v in tokens]
    except ValueError as error:
        raise PoseFileError(f"{source}: not numbers: {' '.join(tokens)!r}") from error


def load_tum_timed(path: str | Path) -> TimedPoses:
    """TUM ``timestamp tx ty tz qx qy qz qw`` (seconds; ``#`` comments) -> stamps (ns) and poses."""
    path = Path(path)
    stamps, position, quaternion = [], [], []
    for number, line in _text_lines(path, "tum"):
        tokens = line.split("#", 1)[0].replace(",", " ").split()
        if not tokens:
            continue
        where = f"tum pose file {path}, line {number}"
        if len(tokens) != 8:
            raise PoseFileError(f"{where}: {len(tokens)} numbers, expected 8 (timestamp tx ty tz qx qy qz qw)")
        stamps.append(parse_stamp_ns(tokens[0], "s", where))
        values = _numbers(tokens[1:], where)
        position.append(values[:3])
        quaternion.append(values[3:])
    return _rows_to_poses(stamps, position, quaternion, str(path))


def load_euroc(path: str | Path) -> TimedPoses:
    """EuRoC/ASL CSV (``#timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y,
    q_RS_z[, more columns]``; quaternion **w x y z**, the pose of the sensor S in the world R)."""
    path = Path(path)
    stamps, position, quaternion = [], [], []
    for number, line in _text_lines(path, "euroc"):
        if line.lstrip().startswith("#"):
            continue
        tokens = [t.strip() for t in line.split(",")]
        where = f"euroc pose file {path}, line {number}"
        if len(tokens) < 8:
            raise PoseFileError(
                f"{where}: {len(tokens)} comma-separated values, expected at least 8 "
                "(timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z)"
            )
        stamps.append(parse_stamp_ns(tokens[0], "ns", where))
        values = _numbers(tokens[1:8], where)
        position.append(values[:3])
        quaternion.append([values[4], values[5], values[6], values[3]])
    return _rows_to_poses(stamps, position, quaternion, str(path))


def csv_columns(value) -> dict[str, str]:
    """``pose_columns`` -> {field: header name} for every field of :data:`CSV_FIELDS`."""
    try:
        mapping = {str(k): str(v) for k, v in dict(value).items()}
    except (TypeError, ValueError) as error:
        raise PoseFileError(f"pose_columns={value}: expected a mapping {{t: <name>, x: <name>, ...}}") from error
    unknown = sorted(set(mapping) - set(CSV_FIELDS))
    missing = [f for f in CSV_FIELDS if f not in mapping]
    if unknown or missing:
        raise PoseFileError(
            f"pose_columns: fields {unknown or missing} {'unknown' if unknown else 'missing'}; "
            f"expected exactly {list(CSV_FIELDS)}"
        )
    return mapping


def load_csv(path: str | Path, columns: dict[str, str], time_unit: str) -> TimedPoses:
    """CSV whose first line names the columns (a leading ``#`` is ignored, names are stripped);
    ``columns`` maps ``t x y z qx qy qz qw`` to those names; stamps in ``time_unit``; other
    columns are ignored. Comma-separated, or whitespace-separated if the header has no comma."""
    path = Path(path)
    lines = _text_lines(path, "csv")
    if not lines:
        raise PoseFileError(f"csv pose file {path} is empty (expected a header naming the columns)")
    header_line = lines[0][1].lstrip().lstrip("#")
    comma = "," in header_line

    def split(line: str) -> list[str]:
        return [t.strip() for t in (next(csv.reader(io.StringIO(line))) if comma else line.split())]

    header = split(header_line)
    missing = [f"{field}: {name!r}" for field, name in columns.items() if name not in header]
    if missing:
        raise PoseFileError(
            f"csv pose file {path}: no column {', '.join(missing)} in its header {header}; name the columns "
            "with pose_columns={t: <time>, x: ..., y: ..., z: ..., qx: ..., qy: ..., qz: ..., qw: ...}"
        )
    where_of = {field: header.index(name) for field, name in columns.items()}
    stamps, position, quaternion = [], [], []
    for number, line in lines[1:]:
        if line.lstrip().startswith("#"):
            continue
        tokens = split(line)
        where = f"csv pose file {path}, line {number}"
        if len(tokens) != len(header):
            raise PoseFileError(f"{where}: {len(tokens)} values, the header names {len(header)}")
        stamps.append(parse_stamp_ns(tokens[where_of["t"]], time_unit, where))
        values = _numbers([tokens[where_of[f]] for f in CSV_FIELDS[1:]], where)
        position.append(values[:3])
        quaternion.append(values[3:])
    return _rows_to_poses(stamps, position, quaternion, str(path))


def read_pose_file(
    path: str | Path,
    pose_format: str,
    columns: dict[str, str] | None = None,
    time_unit: str = "s",
    checked: bool = True,
) -> TimedPoses:
    """Any of :data:`ALL_POSE_FORMATS` -> :class:`TimedPoses` (stamps None for kitti, matrices).

    ``checked=False``: kitti and matrices rotations are not checked to be orthonormal (the caller
    repairs them with :func:`~m4depthu.poses.rigid.orthonormalize_poses`); quaternion formats are
    always rigid once normalised."""
    if pose_format == "tum":
        return load_tum_timed(path)
    if pose_format == "euroc":
        return load_euroc(path)
    if pose_format == "csv":
        return load_csv(path, columns or {f: f if f != "t" else "timestamp" for f in CSV_FIELDS}, time_unit)
    if pose_format == "kitti":
        return TimedPoses(load_kitti(path, checked), None)
    if pose_format == "matrices":
        return TimedPoses(load_matrices(path, checked), None)
    raise PoseFileError(f"pose_format={pose_format!r} is unknown; expected one of {list(ALL_POSE_FORMATS)}")


# --- the extrinsic and the clock -------------------------------------------------------------------


def parse_extrinsic(value, key: str) -> np.ndarray | None:
    """A 4x4 (nested list, or 16 numbers row-major) or ``[tx, ty, tz, qx, qy, qz, qw]`` -> (4, 4)
    rigid transform; None stays None."""
    if value is None:
        return None
    try:
        numbers = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as error:
        raise PoseFileError(f"{key}={value}: expected a 4x4 matrix or [tx, ty, tz, qx, qy, qz, qw]") from error
    if numbers.size == 16:
        matrix = numbers.reshape(4, 4)
    elif numbers.size == 7:
        quaternion = numbers[3:]
        norm = float(np.linalg.norm(quaternion))
        if not np.isfinite(numbers).all() or abs(norm - 1.0) > 1e-3:
            raise PoseFileError(
                f"{key}={list(numbers)}: [tx, ty, tz, qx, qy, qz, qw] needs a finite unit quaternion (norm {norm:.6f})"
            )
        matrix = make_pose(quaternion_to_matrix(quaternion[[3, 0, 1, 2]] / norm), numbers[:3])
    else:
        raise PoseFileError(
            f"{key}: {numbers.size} numbers; expected a 4x4 matrix (16) or [tx, ty, tz, qx, qy, qz, qw] (7)"
        )
    try:
        return check_poses(matrix[None], key)[0]
    except ValueError as error:
        raise PoseFileError(str(error)) from error


def to_camera(
    timed: TimedPoses, camera_from_body: np.ndarray | None, time_offset_ns: int, camera_axes: str
) -> TimedPoses:
    """The file's poses and stamps -> world-from-camera poses (OpenCV axes) at camera-clock stamps.

    ``T_wc = T_wb @ inv(camera_from_body)`` (identity when None: the file holds camera poses), then
    ``camera_axes`` (the camera frame's axis convention, :data:`m4depthu.poses.rigid.CAMERA_AXES`);
    ``t_camera = t_pose + time_offset``.
    """
    poses = timed.poses
    if camera_from_body is not None:
        poses = poses @ invert_pose(camera_from_body)
    poses = to_opencv_camera(poses, camera_axes)
    stamps = None if timed.stamps_ns is None else timed.stamps_ns + np.int64(time_offset_ns)
    return TimedPoses(poses, stamps)


# --- writers ---------------------------------------------------------------------------------------


def estimated_poses_name(pose_format: str, poses_path: str | Path) -> str:
    """File name of the estimated frames' poses, in the input's format."""
    if pose_format == "matrices" and Path(poses_path).suffix == ".npy":
        return "poses_estimated.npy"
    return "poses_estimated.csv" if pose_format in ("euroc", "csv") else "poses_estimated.txt"


def format_poses(
    pose_format: str,
    poses: np.ndarray,
    stamps_ns: np.ndarray | None,
    columns: dict[str, str] | None = None,
    time_unit: str = "s",
) -> str:
    """Text of a pose file of ``pose_format`` (not ``.npy`` matrices) holding ``poses`` (N, 4, 4)."""
    poses = np.asarray(poses, dtype=np.float64)
    quaternion_wxyz = matrix_to_quaternion(poses[:, :3, :3]) if len(poses) else np.zeros((0, 4))
    lines: list[str] = []
    if pose_format == "tum":
        lines.append("# timestamp tx ty tz qx qy qz qw")
        for stamp, pose, q in zip(stamps_ns, poses, quaternion_wxyz):
            lines.append(
                " ".join([format_seconds(stamp), *(f"{v:.9f}" for v in (*pose[:3, 3], q[1], q[2], q[3], q[0]))])
            )
    elif pose_format == "euroc":
        lines.append(EUROC_HEADER)
        for stamp, pose, q in zip(stamps_ns, poses, quaternion_wxyz):
            lines.append(",".join([str(int(stamp)), *(f"{v:.9f}" for v in (*pose[:3, 3], *q))]))
    elif pose_format == "csv":
        columns = columns or {f: f for f in CSV_FIELDS}
        lines.append(",".join(columns[f] for f in CSV_FIELDS))
        for stamp, pose, q in zip(stamps_ns, poses, quaternion_wxyz):
            lines.append(
                ",".join(
                    [format_stamp(stamp, time_unit), *(f"{v:.9f}" for v in (*pose[:3, 3], q[1], q[2], q[3], q[0]))]
                )
            )
    elif pose_format in ("kitti", "matrices"):
        width = 12 if pose_format == "kitti" else 16
        for pose in poses:
            lines.append(" ".join(f"{v:.9e}" for v in pose.reshape(-1)[:width]))
    else:
        raise PoseFileError(f"pose_format={pose_format!r} is unknown; expected one of {list(ALL_POSE_FORMATS)}")
    return "\n".join(lines) + "\n"
