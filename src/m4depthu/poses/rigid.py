"""Camera pose files and their conversion to the network's relative motions (numpy).

A *pose* here is a world-from-camera rigid transform ``T_wc`` (4, 4): ``X_world = T_wc @ X_cam``
(homogeneous), camera axes x right, y down, z forward (OpenCV). The choice of world frame does
not matter (only relative motions reach the network); the camera axes do: convert other camera
conventions with :func:`to_opencv_camera`.

The network wants, for frame t, the motion from the current camera to the previous one:

    T_prev_curr = inv(T_wc[t-1]) @ T_wc[t]      X_prev = R @ X_curr + t

``rotation`` = R as a unit quaternion (w, x, y, z) and ``translation`` = t (the current camera
centre in the previous camera frame, metres). Frame 0 of a trajectory has no previous frame: its
motion is the identity and it is flagged ``new_traj``.

Supported files (:func:`load_poses`):

* ``matrices``: ``.npy`` array (N, 4, 4) or (N, 3, 4), or a text file with 16 (4x4) or 12 (3x4)
  row-major numbers per line;
* ``tum``: TUM RGB-D trajectory, lines ``timestamp tx ty tz qx qy qz qw`` (quaternion **x y z w**
  order, camera-to-world), ``#`` comments allowed;
* ``kitti``: KITTI odometry ground truth, 12 numbers per line = 3x4 row-major world-from-camera of
  the left camera (the world is the first camera).

Timestamped files for predict.py's association by time (TUM, EuRoC/ASL, CSV with named columns),
body-frame poses and clock offsets: :mod:`m4depthu.poses.files`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from m4depthu.errors import UserError
from m4depthu.geometry.rotation import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion

POSE_FORMATS: tuple[str, ...] = ("matrices", "tum", "kitti")

#: Tolerance on ``R^T R = I`` and ``det R = 1`` for poses read from files (they are often
#: written with 6-9 significant digits).
ROTATION_TOLERANCE: float = 1e-4
QUATERNION_NORM_TOLERANCE: float = 1e-3

#: ``A`` such that ``X_other = A @ X_opencv`` for a camera frame convention (rotation matrices).
#: OpenGL / Blender / ARKit cameras: x right, y up, z backward. NED body frame with the camera
#: looking along the body x axis (Mid-Air, many drones): x forward, y right, z down.
CAMERA_AXES: dict[str, np.ndarray] = {
    "opencv": np.eye(3),
    "opengl": np.diag([1.0, -1.0, -1.0]),
    "ned": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}


class PoseFileError(UserError, ValueError):
    """A pose file cannot be read or holds something that is not a rigid transform."""


@dataclass(frozen=True)
class RelativeMotions:
    """Network motions of a trajectory of N frames.

    Attributes:
        rotation: (N, 4) float64 unit quaternions (w, x, y, z), current -> previous camera.
        translation: (N, 3) float64 metres, current camera centre in the previous camera frame.
        new_traj: (N,) bool, True on frame 0 (whose motion is the identity and is ignored).
    """

    rotation: np.ndarray
    translation: np.ndarray
    new_traj: np.ndarray

    def __len__(self) -> int:
        return len(self.rotation)


# --- small conversions -------------------------------------------------------------------------


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) (w, x, y, z) with w >= 0."""
    return rotation_matrix_to_quaternion(torch.from_numpy(np.asarray(rotation, dtype=np.float64))).numpy()


def quaternion_to_matrix(quaternion: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(quaternion, dtype=np.float64)
    return quaternion_to_rotation_matrix(torch.from_numpy(q)).numpy()


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) and translation (..., 3) -> rigid transforms (..., 4, 4)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    pose = np.zeros(rotation.shape[:-2] + (4, 4))
    pose[..., :3, :3] = rotation
    pose[..., :3, 3] = translation
    pose[..., 3, 3] = 1.0
    return pose


def invert_pose(pose: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) (uses R^T, exact for rotations)."""
    rotation = np.swapaxes(pose[..., :3, :3], -1, -2)
    return make_pose(rotation, -(rotation @ pose[..., :3, 3:4])[..., 0])


def to_opencv_camera(poses: np.ndarray, convention: str) -> np.ndarray:
    """Re-express world-from-camera poses (..., 4, 4) of another camera axis convention with
    OpenCV camera axes (x right, y down, z forward). The world frame is unchanged.

    With ``X_other = A @ X_opencv`` (:data:`CAMERA_AXES`): ``T_w_opencv = T_w_other @ [[A, 0], [0, 1]]``.
    """
    if convention not in CAMERA_AXES:
        raise ValueError(f"unknown camera axis convention {convention!r}; expected one of {sorted(CAMERA_AXES)}")
    change = np.eye(4)
    change[:3, :3] = CAMERA_AXES[convention]
    return np.asarray(poses, dtype=np.float64) @ change


def check_poses(poses: np.ndarray, source: str = "poses") -> np.ndarray:
    """Validate (N, 4, 4) rigid transforms (finite, orthonormal R with det 1, last row 0 0 0 1).

    Raises:
        PoseFileError: naming ``source`` and the first bad pose index.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise PoseFileError(f"{source}: expected poses of shape (N, 4, 4), got {poses.shape}")
    if len(poses) == 0:
        raise PoseFileError(f"{source}: no pose found")
    bad_finite = np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2)))
    if bad_finite.size:
        raise PoseFileError(f"{source}: pose {int(bad_finite[0])} has NaN/inf entries")
    rotation = poses[:, :3, :3]
    error = np.abs(np.swapaxes(rotation, 1, 2) @ rotation - np.eye(3)).max(axis=(1, 2))
    error = np.maximum(error, np.abs(np.linalg.det(rotation) - 1.0))
    error = np.maximum(error, np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1))
    bad = np.flatnonzero(error > ROTATION_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise PoseFileError(
            f"{source}: pose {i} is not a rigid transform (rotation not orthonormal with det 1, or last "
            f"row not [0 0 0 1]; deviation {error[i]:.2e} > {ROTATION_TOLERANCE}): {poses[i].tolist()}"
        )
    return poses


#: Largest deviation from a rotation that :func:`orthonormalize_poses` repairs (poses written with few
#: digits or by a tracker that accumulates round-off: 7-Scenes' KinectFusion poses deviate ~4e-4).
ORTHONORMALIZE_TOLERANCE: float = 1e-2


def orthonormalize_poses(poses: np.ndarray, source: str = "poses") -> np.ndarray:
    """Rigid transforms (N, 4, 4) whose rotation is the nearest rotation matrix (SVD) of each given
    one, for poses that deviate from a rotation by at most :data:`ORTHONORMALIZE_TOLERANCE`.

    Raises:
        PoseFileError: a pose farther from a rigid transform (naming ``source`` and the index).
    """
    poses = np.array(poses, dtype=np.float64)
    rotation = poses[:, :3, :3]
    error = np.abs(np.swapaxes(rotation, 1, 2) @ rotation - np.eye(3)).max(axis=(1, 2))
    error = np.maximum(error, np.abs(np.linalg.det(rotation) - 1.0))  # a reflection is no rotation
    error = np.maximum(error, np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1))
    bad = np.flatnonzero(~np.isfinite(error) | (error > ORTHONORMALIZE_TOLERANCE))
    if bad.size:
        raise PoseFileError(
            f"{source}: pose {int(bad[0])} is too far from a rigid transform to repair "
            f"(deviation {error[bad[0]]:.2e} > {ORTHONORMALIZE_TOLERANCE})"
        )
    u, _, vt = np.linalg.svd(rotation)
    poses[:, :3, :3] = u @ vt
    poses[:, 3] = [0.0, 0.0, 0.0, 1.0]
    return poses


# --- relative motions ----------------------------------------------------------------------------


def relative_motion(pose_previous: np.ndarray, pose_current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Network motion between two world-from-camera poses (4, 4).

    Returns:
        ``(rotation (4,), translation (3,))``: quaternion (w, x, y, z) of R and t (metres) with
        ``inv(T_wc_prev) @ T_wc_curr = [[R, t], [0, 1]]``.
    """
    relative = invert_pose(np.asarray(pose_previous, dtype=np.float64)) @ np.asarray(pose_current, dtype=np.float64)
    return matrix_to_quaternion(relative[:3, :3]), relative[:3, 3].copy()


def relative_motions(poses: np.ndarray) -> RelativeMotions:
    """World-from-camera poses (N, 4, 4) of one trajectory -> per-frame network motions.

    Frame 0 gets the identity motion and ``new_traj = True``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    relative = invert_pose(poses[:-1]) @ poses[1:]
    rotation = np.concatenate([[[1.0, 0.0, 0.0, 0.0]], matrix_to_quaternion(relative[:, :3, :3])]).reshape(-1, 4)
    translation = np.concatenate([np.zeros((1, 3)), relative[:, :3, 3]]).reshape(-1, 3)
    new_traj = np.zeros(len(poses), dtype=bool)
    new_traj[0] = True
    return RelativeMotions(rotation, translation, new_traj)


def integrate_motions(
    rotation: np.ndarray, translation: np.ndarray, first_pose: np.ndarray | None = None
) -> np.ndarray:
    """Inverse of :func:`relative_motions`: chain motions (N, 4) / (N, 3) into poses (N, 4, 4).

    ``T_wc[0] = first_pose`` (identity by default; the motion of frame 0 is ignored) and
    ``T_wc[t] = T_wc[t-1] @ [[R(q_t), t_t], [0, 1]]``.
    """
    steps = make_pose(quaternion_to_matrix(rotation), translation)
    poses = np.empty_like(steps)
    poses[0] = np.eye(4) if first_pose is None else np.asarray(first_pose, dtype=np.float64)
    for i in range(1, len(steps)):
        poses[i] = poses[i - 1] @ steps[i]
    return poses


# --- files ----------------------------------------------------------------------------------------


def _read_rows(path: Path, widths: tuple[int, ...], kind: str) -> np.ndarray:
    """Numeric rows of a text file (blank lines and ``#`` comments skipped); every row must have
    one of ``widths`` numbers (the same for the whole file)."""
    if not path.is_file():
        raise FileNotFoundError(f"{kind} pose file not found: {path}")
    rows: list[list[float]] = []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise PoseFileError(f"cannot read {kind} pose file {path}: {error}") from error
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError as error:
            raise PoseFileError(f"{kind} pose file {path}, line {number}: not numbers: {line!r}") from error
        if len(values) not in widths or (rows and len(values) != len(rows[0])):
            expected = " or ".join(map(str, widths)) if not rows else str(len(rows[0]))
            raise PoseFileError(f"{kind} pose file {path}, line {number}: {len(values)} numbers, expected {expected}")
        rows.append(values)
    if not rows:
        raise PoseFileError(f"{kind} pose file {path} holds no pose")
    return np.asarray(rows, dtype=np.float64)


def load_matrices(path: str | Path, checked: bool = True) -> np.ndarray:
    """World-from-camera matrices: ``.npy`` (N, 4, 4) / (N, 3, 4), or text with 16 or 12 numbers per
    line (row-major). Returns (N, 4, 4) float64, checked to be rigid unless ``checked=False``
    (:func:`orthonormalize_poses` then repairs or refuses them)."""
    path = Path(path)
    if path.suffix == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"matrices pose file not found: {path}")
        try:
            array = np.load(path, allow_pickle=False)
        except Exception as error:  # noqa: BLE001 - numpy raises several types for bad files
            raise PoseFileError(f"cannot read matrices pose file {path}: {error}") from error
        if array.ndim != 3 or array.shape[1:] not in ((4, 4), (3, 4)):
            raise PoseFileError(
                f"matrices pose file {path}: expected an array (N, 4, 4) or (N, 3, 4), got {array.shape}"
            )
    else:
        rows = _read_rows(path, (16, 12), "matrices")
        array = rows.reshape(len(rows), -1, 4)
    array = np.asarray(array, dtype=np.float64)
    if array.shape[1] == 3:
        array = np.concatenate([array, np.tile([[[0.0, 0.0, 0.0, 1.0]]], (len(array), 1, 1))], axis=1)
    return check_poses(array, str(path)) if checked else array


def load_kitti(path: str | Path, checked: bool = True) -> np.ndarray:
    """KITTI odometry poses (12 numbers per line, 3x4 row-major) -> (N, 4, 4) world-from-camera
    (checked to be rigid unless ``checked=False``)."""
    path = Path(path)
    rows = _read_rows(path, (12,), "kitti")
    poses = np.concatenate([rows.reshape(-1, 3, 4), np.tile([[[0.0, 0.0, 0.0, 1.0]]], (len(rows), 1, 1))], axis=1)
    return check_poses(poses, str(path)) if checked else poses


def tum_to_poses(rows: np.ndarray, source: str = "TUM rows") -> tuple[np.ndarray, np.ndarray]:
    """TUM rows (N, 8) ``timestamp tx ty tz qx qy qz qw`` -> (timestamps (N,), poses (N, 4, 4))."""
    rows = np.asarray(rows, dtype=np.float64)
    quaternion_xyzw = rows[:, 4:8]
    norm = np.linalg.norm(quaternion_xyzw, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise PoseFileError(
            f"{source}: pose {i}: quaternion (qx, qy, qz, qw) = {quaternion_xyzw[i].tolist()} is not unit "
            f"(norm {norm[i]:.6f}); is the file in TUM order 'timestamp tx ty tz qx qy qz qw'?"
        )
    quaternion_wxyz = quaternion_xyzw[:, [3, 0, 1, 2]] / norm[:, None]
    poses = make_pose(quaternion_to_matrix(quaternion_wxyz), rows[:, 1:4])
    return rows[:, 0].copy(), check_poses(poses, source)


def poses_to_tum(timestamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(timestamps (N,), poses (N, 4, 4)) -> TUM rows (N, 8) ``timestamp tx ty tz qx qy qz qw``."""
    poses = np.asarray(poses, dtype=np.float64)
    quaternion_wxyz = matrix_to_quaternion(poses[:, :3, :3])
    return np.column_stack(
        [np.asarray(timestamps, dtype=np.float64), poses[:, :3, 3], quaternion_wxyz[:, [1, 2, 3, 0]]]
    )


def load_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """TUM trajectory file -> (timestamps (N,), poses (N, 4, 4) world-from-camera)."""
    path = Path(path)
    return tum_to_poses(_read_rows(path, (8,), "tum"), str(path))


def save_tum(path: str | Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """Write a TUM trajectory file (``timestamp tx ty tz qx qy qz qw``, 9 decimals)."""
    np.savetxt(path, poses_to_tum(timestamps, poses), fmt="%.9f", header="timestamp tx ty tz qx qy qz qw")


def save_kitti(path: str | Path, poses: np.ndarray) -> None:
    """Write a KITTI odometry pose file (12 numbers per line)."""
    np.savetxt(path, np.asarray(poses, dtype=np.float64)[:, :3, :].reshape(-1, 12), fmt="%.9e")


def load_poses(path: str | Path, pose_format: str, camera_axes: str = "opencv") -> np.ndarray:
    """Read a pose file of ``pose_format`` (:data:`POSE_FORMATS`) -> (N, 4, 4) world-from-camera with
    OpenCV camera axes (``camera_axes`` names the file's camera convention, see :data:`CAMERA_AXES`)."""
    if pose_format == "matrices":
        poses = load_matrices(path)
    elif pose_format == "tum":
        poses = load_tum(path)[1]
    elif pose_format == "kitti":
        poses = load_kitti(path)
    else:
        raise ValueError(f"unknown pose_format {pose_format!r}; expected one of {list(POSE_FORMATS)}")
    return to_opencv_camera(poses, camera_axes)
