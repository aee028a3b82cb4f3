"""Stamps and poses of ROS messages as numpy (``geometry_msgs/PoseStamped``, ``nav_msgs/Odometry``).

Both carry world-from-camera of the camera optical frame (x right, y down, z forward, metres), the
pose ``m4depthu.poses.rigid`` and ``Predictor.step`` take.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from m4depthu.poses.association import pose_from_position_quaternion


def stamp_seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/Time`` as float seconds (the one conversion every stream goes through,
    so that equal stamps give equal floats)."""
    return int(stamp.sec) + 1e-9 * int(stamp.nanosec)


def pose_from_message(message: Any, pose_type: str) -> tuple[float, np.ndarray]:
    """``(stamp seconds, world_from_camera (4, 4))`` of a ``PoseStamped`` (``pose_type="pose"``) or an
    ``Odometry`` (``"odom"``, its ``pose.pose``).

    Raises:
        PoseAssociationError: NaN/inf, or a quaternion whose norm is not 1.
    """
    pose = message.pose if pose_type == "pose" else message.pose.pose
    stamp = stamp_seconds(message.header.stamp)
    p, q = pose.position, pose.orientation
    return stamp, pose_from_position_quaternion(
        (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), f"{pose_type} at stamp {stamp:.9f}"
    )
