"""Which frame the network estimates next: poses by stamp, newest complete frame first, never a queue.

Pure Python (no rclpy); the node calls it under one lock. A frame (image + intrinsics) is
*complete* once :class:`~m4depthu.poses.association.PoseBuffer` gives its pose (exact or
interpolated). Until then it waits, at most ``max_wait`` seconds after it arrived (a pose stamped
after it may still come). Only the newest complete frame waits for the network: an older one is
dropped when a newer one completes, and so is any frame still waiting that is older than it (it
could only be estimated after a newer one, i.e. out of order). A frame stamped earlier than the
newest frame seen so far means the stream restarted (a bag played again): every frame held is
dropped, and unless the pose stream has restarted too (a pose stamped earlier than the newest
pose came since, which cleared the buffer), the poses held are the old run's and are forgotten:
a frame of the new run is never associated with a pose of the old one.

Each call returns :class:`Outcome` records (dropped or skipped frames) for the caller to count.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from m4depthu.poses.association import EXACT_TOLERANCE, PoseBuffer


@dataclass(eq=False)  # frames compare by identity
class Frame:
    """An image ready for ``Predictor.step`` but for its pose.

    Attributes:
        stamp: seconds (``pose_messages.stamp_seconds`` of the header).
        header: the image's ``std_msgs/Header``, copied onto the outputs.
        image: (H, W, 3) RGB.
        intrinsics: (fx, fy, cx, cy) of this image.
        received: when it arrived (``time.monotonic()`` seconds).
        pose: world-from-camera (4, 4) once associated.
    """

    stamp: float
    header: Any
    image: np.ndarray
    intrinsics: np.ndarray
    received: float
    pose: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Outcome:
    """A frame leaving the scheduler without being estimated: ``kind`` ``"dropped"`` (a newer frame
    went first: the real-time policy) or ``"skipped"`` (``cause`` ``no_pose`` or ``bad_pose``)."""

    kind: str
    frame: Frame
    cause: str
    reason: str


class FrameScheduler:
    """Frames waiting for poses and the newest complete frame (see the module docstring).

    Args:
        poses: the pose buffer (its ``max_delay`` is the pose window).
        max_wait: seconds a frame waits for a later pose after it arrived.
        max_waiting: frames waiting at most (the oldest is dropped beyond).
    """

    def __init__(self, poses: PoseBuffer, max_wait: float, max_waiting: int = 64) -> None:
        self.poses = poses
        self.max_wait = float(max_wait)
        self.max_waiting = int(max_waiting)
        self._waiting: list[Frame] = []
        self._ready: Frame | None = None
        self._newest_stamp: float | None = None
        self._rejected_pose_stamps: deque[float] = deque(maxlen=64)
        self._poses_restarted = False  # a pose stamped earlier than the newest came since the last frame restart
        self.restarts = 0

    @property
    def held(self) -> int:
        """Frames waiting for a pose or for the network."""
        return len(self._waiting) + (self._ready is not None)

    def add_frame(self, frame: Frame) -> list[Outcome]:
        """A new frame: associated now, or waiting for its pose."""
        outcomes: list[Outcome] = []
        if self._newest_stamp is not None and frame.stamp < self._newest_stamp:
            outcomes += [
                Outcome("dropped", f, "restart", "the stream restarted (a frame stamped earlier arrived)")
                for f in self._waiting + ([self._ready] if self._ready is not None else [])
            ]
            self._waiting, self._ready = [], None
            if not self._poses_restarted:
                self.poses.clear()  # the old run's poses: none may be associated with the new run's frames
            self._poses_restarted = False
            self._rejected_pose_stamps.clear()
            self.restarts += 1
        self._newest_stamp = frame.stamp
        lookup = self.poses.lookup(frame.stamp)
        if lookup.pose is not None:
            frame.pose = lookup.pose
            outcomes += self._make_ready(frame)
        elif lookup.status == "wait":
            self._waiting.append(frame)
            if len(self._waiting) > self.max_waiting:
                outcomes.append(
                    Outcome("dropped", self._waiting.pop(0), "overflow", "too many frames waiting for poses")
                )
        else:
            outcomes.append(self._no_pose(frame, lookup.reason))
        return outcomes

    def add_pose(self, stamp: float, pose: np.ndarray) -> list[Outcome]:
        """A new pose (``PoseBuffer.add`` validates it: PoseAssociationError); resolves waiting frames."""
        newest = self.poses.newest_stamp()
        if newest is not None and stamp < newest - EXACT_TOLERANCE:
            self._poses_restarted = True  # the buffer now holds the new run's poses only
        self.poses.add(stamp, pose)
        outcomes: list[Outcome] = []
        for frame in sorted(self._waiting, key=lambda f: f.stamp):
            if frame not in self._waiting:
                continue  # dropped by a newer frame completing just now
            lookup = self.poses.lookup(frame.stamp)
            if lookup.status == "wait":
                continue
            self._waiting.remove(frame)
            if lookup.pose is not None:
                frame.pose = lookup.pose
                outcomes += self._make_ready(frame)
            else:
                outcomes.append(self._no_pose(frame, lookup.reason))
        return outcomes

    def reject_pose(self, stamp: float | None) -> None:
        """A pose message was refused (NaN, non-unit quaternion): frames near its stamp that get no
        pose are counted as ``bad_pose``, not ``no_pose``."""
        if stamp is not None and np.isfinite(stamp):
            self._rejected_pose_stamps.append(float(stamp))

    def expire(self, now: float) -> list[Outcome]:
        """Frames that waited ``max_wait`` for a pose are skipped."""
        late = [f for f in self._waiting if now - f.received >= self.max_wait]
        self._waiting = [f for f in self._waiting if f not in late]
        return [self._no_pose(f, f"no pose at or after its stamp arrived within {self.max_wait} s") for f in late]

    def next_deadline(self) -> float | None:
        """When the first waiting frame expires (monotonic seconds), None if none waits."""
        return min((f.received + self.max_wait for f in self._waiting), default=None)

    def take(self) -> Frame | None:
        """The newest complete frame (removed), or None."""
        frame, self._ready = self._ready, None
        return frame

    def _make_ready(self, frame: Frame) -> list[Outcome]:
        outcomes = [
            Outcome("dropped", f, "superseded", "a newer frame was complete")
            for f in self._waiting
            if f.stamp < frame.stamp
        ]
        self._waiting = [f for f in self._waiting if f.stamp >= frame.stamp]
        if self._ready is not None and self._ready.stamp > frame.stamp:
            return outcomes + [Outcome("dropped", frame, "superseded", "a newer frame was complete")]
        if self._ready is not None:
            outcomes.append(Outcome("dropped", self._ready, "superseded", "a newer frame was complete"))
        self._ready = frame
        return outcomes

    def _no_pose(self, frame: Frame, reason: str) -> Outcome:
        bad = any(abs(s - frame.stamp) <= self.poses.max_delay for s in self._rejected_pose_stamps)
        return Outcome(
            "skipped",
            frame,
            "bad_pose" if bad else "no_pose",
            ("a pose near its stamp was refused; " if bad else "") + reason,
        )
