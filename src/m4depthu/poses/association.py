"""Association of camera frames with poses by timestamp (numpy; no ROS import).

Poses are world-from-camera rigid transforms ``T_wc`` (4, 4) as in :mod:`m4depthu.poses.rigid`.
A frame stamped ``t`` gets:

* ``exact``: the pose whose stamp is ``t`` (within :data:`EXACT_TOLERANCE` seconds);
* ``interpolated``: else, between the pose just before ``t`` and the pose just after it, when both
  lie within ``max_delay`` seconds of ``t`` (linear position, slerp rotation along the shortest arc);
* nothing, otherwise: never a pose extrapolated or taken from farther away.

The rule is one function (:func:`_locate`) used by the streaming :class:`PoseBuffer` (the ROS 2
node) and by the batch :func:`associate_poses` (recorded files); they differ only in how they name
a frame after the newest pose: a stream may still receive its pose (``wait``), a file will not
(``outside_span``).

Stamps are float seconds. Convert every stream's stamps the same way (e.g. ``sec + 1e-9 * nanosec``)
so that equal stamps give equal floats.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from m4depthu.errors import UserError
from m4depthu.poses.rigid import ROTATION_TOLERANCE as FILE_ROTATION_TOLERANCE
from m4depthu.poses.rigid import make_pose, matrix_to_quaternion, quaternion_to_matrix

#: Two stamps closer than this (seconds) are the same instant.
EXACT_TOLERANCE: float = 1e-9
#: Tolerance on ``R^T R = I``, ``det R = 1`` and the last row ``0 0 0 1`` of a pose that a program
#: computed (a message's normalised quaternion, an interpolation): far above float64 round-off,
#: far below any real rotation error.
RIGID_TOLERANCE: float = 1e-5
#: A message's quaternion whose norm is farther than this from 1 is refused, not normalised.
QUATERNION_NORM_TOLERANCE: float = 1e-3

#: Seconds: the two poses a frame is interpolated from must both lie this close to its stamp
#: (predict.py's and the ROS node's ``max_pose_delay`` where none is given).
DEFAULT_MAX_POSE_DELAY: float = 0.05
STREAM_STATUSES: tuple[str, ...] = ("exact", "interpolated", "wait", "no_pose")
BATCH_STATUSES: tuple[str, ...] = ("exact", "interpolated", "outside_span", "no_pose_near")

# Codes of _locate.
_EXACT, _INTERPOLATED, _AFTER_SPAN, _BEFORE_SPAN, _GAP = range(5)


class PoseAssociationError(UserError, ValueError):
    """A pose or a pose stream that cannot be associated: NaN/inf, not rigid, a non-unit
    quaternion, stamps that do not increase."""


# --- single poses ----------------------------------------------------------------------------------


def _rigid_deviation(poses: np.ndarray) -> np.ndarray:
    """Largest deviation of poses (..., 4, 4) from a rigid transform (inf where not finite)."""
    rotation = poses[..., :3, :3]
    with np.errstate(invalid="ignore", over="ignore"):
        error = np.abs(np.swapaxes(rotation, -1, -2) @ rotation - np.eye(3)).max(axis=(-2, -1))
        error = np.maximum(error, np.abs(np.linalg.det(rotation) - 1.0))
        error = np.maximum(error, np.abs(poses[..., 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=-1))
    return np.where(np.isfinite(poses).all(axis=(-2, -1)), error, np.inf)


def check_rigid_pose(pose: np.ndarray, source: str, tolerance: float = RIGID_TOLERANCE) -> None:
    """Raise :class:`PoseAssociationError` naming ``source`` unless ``pose`` is a finite (4, 4) rigid
    transform (orthonormal rotation with det 1 and last row 0 0 0 1, within ``tolerance``)."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise PoseAssociationError(f"{source}: expected a 4x4 pose, got shape {pose.shape}")
    if not np.isfinite(pose).all():
        raise PoseAssociationError(f"{source}: pose has NaN/inf entries: {pose.tolist()}")
    deviation = float(_rigid_deviation(pose))
    if deviation > tolerance:
        raise PoseAssociationError(
            f"{source}: pose is not a rigid transform (rotation not orthonormal with det 1, or last row "
            f"not [0 0 0 1]; deviation {deviation:.2e} > {tolerance}): {pose.tolist()}"
        )


def pose_from_position_quaternion(position_xyz, quaternion_xyzw, source: str) -> np.ndarray:
    """World-from-camera (4, 4) from a position (x, y, z) and a quaternion in ROS order (x, y, z, w).

    A quaternion whose norm is within :data:`QUATERNION_NORM_TOLERANCE` of 1 is normalised; any
    other, or a NaN/inf anywhere, raises :class:`PoseAssociationError` naming ``source``.
    """
    position = np.asarray(position_xyz, dtype=np.float64).reshape(-1)
    quaternion = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(-1)
    if position.shape != (3,) or quaternion.shape != (4,):
        raise PoseAssociationError(
            f"{source}: expected a position of 3 and a quaternion of 4 numbers, got {position.size} and "
            f"{quaternion.size}"
        )
    if not (np.isfinite(position).all() and np.isfinite(quaternion).all()):
        raise PoseAssociationError(
            f"{source}: NaN/inf in position {position.tolist()} or quaternion (x, y, z, w) {quaternion.tolist()}"
        )
    norm = float(np.linalg.norm(quaternion))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise PoseAssociationError(
            f"{source}: quaternion (x, y, z, w) = {quaternion.tolist()} is not unit (norm {norm:.6f}, "
            f"tolerance {QUATERNION_NORM_TOLERANCE})"
        )
    quaternion_wxyz = quaternion[[3, 0, 1, 2]] / norm
    return make_pose(quaternion_to_matrix(quaternion_wxyz), position)


def _slerp(q0: np.ndarray, q1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) from q0 (weight 0) to q1 (weight 1) along the shortest arc."""
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)  # q and -q are one rotation: take the nearer one
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    weight = np.asarray(weight, dtype=np.float64)[..., None]
    angle = np.arccos(dot)
    sin = np.sin(angle)
    close = sin < 1e-9  # (nearly) the same rotation: the linear blend is exact to round-off
    safe = np.where(close, 1.0, sin)
    w0 = np.where(close, 1.0 - weight, np.sin((1.0 - weight) * angle) / safe)
    w1 = np.where(close, weight, np.sin(weight * angle) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _interpolate(pose_a: np.ndarray, pose_b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Poses (..., 4, 4) at ``weight`` (0: pose_a, 1: pose_b): linear position, slerp rotation."""
    weight = np.asarray(weight, dtype=np.float64)
    rotation = quaternion_to_matrix(
        _slerp(matrix_to_quaternion(pose_a[..., :3, :3]), matrix_to_quaternion(pose_b[..., :3, :3]), weight)
    )
    position = (1.0 - weight)[..., None] * pose_a[..., :3, 3] + weight[..., None] * pose_b[..., :3, 3]
    return make_pose(rotation, position)


def interpolate_pose(
    stamp_a: float, pose_a: np.ndarray, stamp_b: float, pose_b: np.ndarray, stamp: float
) -> np.ndarray:
    """World-from-camera (4, 4) at ``stamp`` between ``pose_a`` (at ``stamp_a``) and ``pose_b`` (at
    ``stamp_b``), ``stamp_a <= stamp <= stamp_b``: position linear in time, rotation by slerp
    along the shortest arc. ``stamp_a == stamp_b`` returns ``pose_a``."""
    if not stamp_a <= stamp <= stamp_b:
        raise PoseAssociationError(f"interpolate_pose: stamp {stamp!r} is not within [{stamp_a!r}, {stamp_b!r}]")
    pose_a = np.asarray(pose_a, dtype=np.float64)
    pose_b = np.asarray(pose_b, dtype=np.float64)
    span = stamp_b - stamp_a
    weight = 0.0 if span <= 0.0 else (stamp - stamp_a) / span
    return _interpolate(pose_a, pose_b, np.asarray(weight))


# --- the association rule --------------------------------------------------------------------------


def _locate(pose_stamps: np.ndarray, stamps: np.ndarray, max_delay: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where frames ``stamps`` (M,) fall among strictly increasing ``pose_stamps`` (N,).

    Returns ``(code (M,), index (M,), weight (M,))``: ``_EXACT`` (pose ``index``), ``_INTERPOLATED``
    (between poses ``index - 1`` and ``index`` at ``weight``), ``_AFTER_SPAN`` (no pose at or after
    the stamp), ``_BEFORE_SPAN`` (no pose before it) or ``_GAP`` (between two poses, not both
    within ``max_delay``).
    """
    stamps = np.asarray(stamps, dtype=np.float64)
    count = len(pose_stamps)
    code = np.full(stamps.shape, _AFTER_SPAN)
    index = np.zeros(stamps.shape, dtype=np.int64)
    weight = np.zeros(stamps.shape)
    if count == 0:
        return code, index, weight
    # First pose at or after the stamp (up to the tolerance).
    after = np.searchsorted(pose_stamps, stamps - EXACT_TOLERANCE, side="left")
    inside = after < count
    safe_after = np.minimum(after, count - 1)
    exact = inside & (np.abs(pose_stamps[safe_after] - stamps) <= EXACT_TOLERANCE)
    before_span = inside & ~exact & (after == 0)
    between = inside & ~exact & (after > 0)
    t_before = pose_stamps[np.maximum(after - 1, 0)]
    t_after = pose_stamps[safe_after]
    near = between & (stamps - t_before <= max_delay) & (t_after - stamps <= max_delay)
    code[exact] = _EXACT
    code[before_span] = _BEFORE_SPAN
    code[between] = _GAP
    code[near] = _INTERPOLATED
    index[inside] = after[inside]
    with np.errstate(invalid="ignore", divide="ignore"):
        weight[near] = ((stamps - t_before) / (t_after - t_before))[near]
    return code, index, weight


def _check_max_delay(max_delay: float) -> float:
    max_delay = float(max_delay)
    if not (np.isfinite(max_delay) and max_delay >= 0.0):
        raise PoseAssociationError(f"max_pose_delay must be a finite number of seconds >= 0, got {max_delay!r}")
    return max_delay


# --- streaming (the ROS 2 node) --------------------------------------------------------------------


@dataclass(frozen=True)
class PoseLookup:
    """Result of :meth:`PoseBuffer.lookup`.

    Attributes:
        status: ``exact`` | ``interpolated`` (``pose`` is set), ``wait`` (no pose at or after the
            stamp has arrived yet: it may still come) or ``no_pose`` (it will not be associated).
        pose: (4, 4) world-from-camera for ``exact`` / ``interpolated``, else None.
        reason: for ``no_pose`` and ``wait``, a short text naming the nearest poses (for a log line).
    """

    status: str
    pose: np.ndarray | None = None
    reason: str = ""


class PoseBuffer:
    """The recent poses of a stream, for association with frames as they arrive.

    :meth:`lookup` returns ``wait`` while no pose stamped at or after the frame has arrived, since
    that pose (or the pair around the frame) may still come: bounding that wait in time (e.g.
    ``max_delay`` after the frame arrived) is the caller's, who then drops the frame as no pose.
    Once a pose at or after the frame has arrived the answer is final: ``exact``, ``interpolated``
    or ``no_pose``; it is what :func:`associate_poses` gives for the same poses.
    """

    def __init__(self, max_delay: float, capacity: int = 2000) -> None:
        self.max_delay = _check_max_delay(max_delay)
        if int(capacity) < 2:
            raise PoseAssociationError(f"PoseBuffer capacity must be >= 2, got {capacity!r}")
        self.capacity = int(capacity)
        self._stamps: deque[float] = deque(maxlen=self.capacity)
        self._poses: deque[np.ndarray] = deque(maxlen=self.capacity)

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp: float, pose: np.ndarray) -> None:
        """Append a pose (validated: :func:`check_rigid_pose`). A stamp older than the newest (a bag
        restarted) clears the buffer first; the newest's own stamp replaces it. The oldest pose goes
        when ``capacity`` is reached."""
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise PoseAssociationError(f"pose stamp is not finite: {stamp!r}")
        check_rigid_pose(pose, f"pose at stamp {stamp:.9f}")
        pose = np.array(pose, dtype=np.float64)
        if self._stamps:
            newest = self._stamps[-1]
            if stamp < newest - EXACT_TOLERANCE:
                self.clear()
            elif stamp <= newest + EXACT_TOLERANCE:
                self._stamps.pop()
                self._poses.pop()
        self._stamps.append(stamp)
        self._poses.append(pose)

    def lookup(self, stamp: float) -> PoseLookup:
        """The pose at ``stamp``: see the class docstring and the module's rule."""
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise PoseAssociationError(f"frame stamp is not finite: {stamp!r}")
        stamps = np.fromiter(self._stamps, dtype=np.float64, count=len(self._stamps))
        codes, indices, weights = _locate(stamps, np.array([stamp]), self.max_delay)
        code, index, weight = int(codes[0]), int(indices[0]), float(weights[0])
        if code == _EXACT:
            return PoseLookup("exact", self._poses[index].copy())
        if code == _INTERPOLATED:
            return PoseLookup(
                "interpolated", _interpolate(self._poses[index - 1], self._poses[index], np.asarray(weight))
            )
        if code == _AFTER_SPAN:
            newest = f"newest pose {stamp - stamps[-1]:.3f} s earlier" if len(stamps) else "no pose yet"
            return PoseLookup("wait", None, newest)
        if code == _BEFORE_SPAN:
            return PoseLookup("no_pose", None, f"stamp before the oldest pose kept ({stamps[0] - stamp:.3f} s later)")
        return PoseLookup(
            "no_pose",
            None,
            f"poses around the stamp are {stamp - stamps[index - 1]:.3f} s before and {stamps[index] - stamp:.3f} s "
            f"after it (max_pose_delay {self.max_delay} s)",
        )

    def clear(self) -> None:
        """Forget every pose (a new trajectory)."""
        self._stamps.clear()
        self._poses.clear()

    def newest_stamp(self) -> float | None:
        """Stamp of the newest pose, or None when empty."""
        return self._stamps[-1] if self._stamps else None


# --- batch (recorded files) ------------------------------------------------------------------------


def associate_poses(
    frame_stamps: np.ndarray, pose_stamps: np.ndarray, poses: np.ndarray, max_delay: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at the frames' stamps, by the rule of :class:`PoseBuffer` with every pose known.

    Args:
        frame_stamps: (M,) seconds, any order.
        pose_stamps: (N,) seconds, strictly increasing.
        poses: (N, 4, 4) world-from-camera rigid transforms, within the tolerance of pose files
            (:data:`m4depthu.poses.rigid.ROTATION_TOLERANCE`: they hold 6-9 digits).
        max_delay: seconds.

    Returns:
        ``(poses (M, 4, 4), status (M,))``: status ``exact``, ``interpolated``, ``outside_span`` (before
        the first or after the last pose) or ``no_pose_near`` (the poses around it are not both within
        ``max_delay``); the poses are NaN where there is none.

    Raises:
        PoseAssociationError: bad stamps (naming the first bad index) or poses.
    """
    max_delay = _check_max_delay(max_delay)
    frame_stamps = np.asarray(frame_stamps, dtype=np.float64).reshape(-1)
    pose_stamps = np.asarray(pose_stamps, dtype=np.float64).reshape(-1)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (len(pose_stamps), 4, 4):
        raise PoseAssociationError(
            f"expected poses of shape ({len(pose_stamps)}, 4, 4) for {len(pose_stamps)} pose stamps, got {poses.shape}"
        )
    for name, values in (("frame", frame_stamps), ("pose", pose_stamps)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise PoseAssociationError(f"{name} stamp {int(bad[0])} is not finite: {float(values[bad[0]])!r}")
    bad = np.flatnonzero(np.diff(pose_stamps) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise PoseAssociationError(
            f"pose stamps must increase strictly: pose {i} at {float(pose_stamps[i])!r} s follows "
            f"{float(pose_stamps[i - 1])!r} s"
        )
    deviation = _rigid_deviation(poses)
    bad = np.flatnonzero(deviation > FILE_ROTATION_TOLERANCE)
    if bad.size:
        check_rigid_pose(poses[bad[0]], f"pose {int(bad[0])}", FILE_ROTATION_TOLERANCE)

    code, index, weight = _locate(pose_stamps, frame_stamps, max_delay)
    out = np.full((len(frame_stamps), 4, 4), np.nan)
    exact = code == _EXACT
    out[exact] = poses[index[exact]]
    near = code == _INTERPOLATED
    if near.any():
        out[near] = _interpolate(poses[index[near] - 1], poses[index[near]], weight[near])
    status = np.empty(len(frame_stamps), dtype=object)
    status[exact] = "exact"
    status[near] = "interpolated"
    status[(code == _AFTER_SPAN) | (code == _BEFORE_SPAN)] = "outside_span"
    status[code == _GAP] = "no_pose_near"
    return out, status.astype(str)
