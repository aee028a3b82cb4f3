"""Which frame the ROS 2 node estimates next (m4depthu.ros.frame_scheduler; plain Python) and its
warning throttle."""

import numpy as np

from m4depthu.poses.association import PoseBuffer
from m4depthu.poses.rigid import make_pose
from m4depthu.ros.frame_scheduler import Frame, FrameScheduler
from m4depthu.ros.throttle import Throttle


def pose(z: float) -> np.ndarray:
    return make_pose(np.eye(3), [0.0, 0.0, z])


def frame(stamp: float, received: float = 0.0) -> Frame:
    return Frame(stamp, None, np.zeros((2, 2, 3), np.uint8), np.array([1.0, 1.0, 1.0, 1.0]), received)


def scheduler() -> FrameScheduler:
    return FrameScheduler(PoseBuffer(0.05), max_wait=0.05)


def kinds(outcomes):
    return [(o.kind, o.frame.stamp, o.cause) for o in outcomes]


def test_only_the_newest_complete_frame_waits_for_the_network():
    s = scheduler()
    for t in (1.0, 1.1, 1.2):
        s.add_pose(t, pose(t))
    assert s.add_frame(frame(1.0)) == []
    assert kinds(s.add_frame(frame(1.1))) == [("dropped", 1.0, "superseded")]
    assert kinds(s.add_frame(frame(1.2))) == [("dropped", 1.1, "superseded")]
    taken = s.take()
    assert taken.stamp == 1.2 and np.array_equal(taken.pose, pose(1.2))
    assert s.take() is None and s.held == 0


def test_a_frame_waits_for_the_pose_after_it_then_is_interpolated():
    s = scheduler()
    s.add_pose(0.98, pose(0.0))
    f = frame(1.0)
    assert s.add_frame(f) == [] and s.take() is None and s.held == 1
    assert s.next_deadline() == 0.05
    assert s.add_pose(1.03, pose(5.0)) == []
    taken = s.take()
    assert taken is f
    np.testing.assert_allclose(taken.pose[:3, 3], [0, 0, 2.0], atol=1e-9)  # 0.02 of 0.05 s: 40 % of the way


def test_no_pose_in_time_is_skipped_and_a_refused_pose_is_named():
    s = scheduler()
    s.add_pose(0.9, pose(0.0))
    s.add_frame(frame(1.0, received=10.0))
    assert s.expire(10.04) == []
    assert kinds(s.expire(10.05)) == [("skipped", 1.0, "no_pose")]
    s.reject_pose(1.1)  # a NaN pose at the next frame's stamp
    s.add_frame(frame(1.1, received=11.0))
    assert kinds(s.expire(12.0)) == [("skipped", 1.1, "bad_pose")]
    assert kinds(s.add_frame(frame(1.5))) == []  # waits (no pose at or after 1.5 yet)
    assert kinds(s.add_pose(1.6, pose(1.0))) == [("skipped", 1.5, "no_pose")]  # 0.6 s gap: final


def test_one_pose_completing_two_waiting_frames_keeps_the_newer():
    s = scheduler()
    s.add_pose(1.0, pose(0.0))
    s.add_frame(frame(1.01))
    s.add_frame(frame(1.02))  # both wait for a pose after them
    assert kinds(s.add_pose(1.03, pose(1.0))) == [("dropped", 1.01, "superseded")]
    assert s.take().stamp == 1.02 and s.held == 0


def test_a_restart_drops_held_frames_and_never_uses_the_old_runs_poses():
    s = scheduler()
    for t in (10.0, 10.1, 10.2):
        s.add_pose(t, pose(t))
    s.add_frame(frame(10.2))
    s.add_frame(frame(10.25, received=0.0))  # waiting
    outcomes = s.add_frame(frame(10.1))  # the images restart first: the poses held are the old run's
    assert sorted(kinds(outcomes)) == [("dropped", 10.2, "restart"), ("dropped", 10.25, "restart")]
    assert s.restarts == 1 and len(s.poses) == 0 and s.take() is None
    s.add_pose(10.1, pose(7.0))
    assert np.array_equal(s.take().pose, pose(7.0))
    # The poses restart first (a pose stamped earlier cleared the buffer): the new run's are kept.
    s.add_pose(10.2, pose(8.0))
    s.add_frame(frame(10.2))
    s.take()
    s.add_pose(9.0, pose(1.0))
    s.add_frame(frame(9.0))
    assert s.restarts == 2 and np.array_equal(s.take().pose, pose(1.0))


def test_throttle_once_per_cause_per_period():
    now = [0.0]
    throttle = Throttle(10.0, clock=lambda: now[0])
    assert throttle.ready("no_pose") and throttle.ready("bad_image")
    now[0] = 9.9
    assert not throttle.ready("no_pose")
    now[0] = 10.0
    assert throttle.ready("no_pose") and not throttle.ready("no_pose")
