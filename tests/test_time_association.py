"""Frames associated with poses by stamp (m4depthu.poses.association): interpolation
against hand computations, the max_delay rule, the streaming buffer against the batch function."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m4depthu.poses.association import (
    PoseAssociationError,
    PoseBuffer,
    associate_poses,
    check_rigid_pose,
    interpolate_pose,
    pose_from_position_quaternion,
)


def rotation_z(degrees: float, position=(0.0, 0.0, 0.0)) -> np.ndarray:
    """World-from-camera pose rotated about z by ``degrees``, at ``position`` (hand-written)."""
    a = math.radians(degrees)
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    pose[:3, 3] = position
    return pose


def test_halfway_between_0_and_90_degrees_is_45_and_the_position_midpoint():
    a, b = rotation_z(0.0, (0.0, 0.0, 0.0)), rotation_z(90.0, (2.0, -4.0, 6.0))
    np.testing.assert_allclose(interpolate_pose(1.0, a, 3.0, b, 2.0), rotation_z(45.0, (1.0, -2.0, 3.0)), atol=1e-12)
    # A quarter of the way: 22.5 degrees (slerp is uniform in angle), a quarter of the translation.
    np.testing.assert_allclose(interpolate_pose(1.0, a, 3.0, b, 1.5), rotation_z(22.5, (0.5, -1.0, 1.5)), atol=1e-12)
    np.testing.assert_array_equal(interpolate_pose(1.0, a, 3.0, b, 1.0), a)
    np.testing.assert_allclose(interpolate_pose(1.0, a, 3.0, b, 3.0), b, atol=1e-12)


def test_slerp_takes_the_shortest_arc():
    # 170 and -170 degrees are 20 degrees apart through 180, not 340 through 0.
    halfway = interpolate_pose(0.0, rotation_z(170.0), 1.0, rotation_z(-170.0), 0.5)
    np.testing.assert_allclose(halfway, rotation_z(180.0), atol=1e-12)
    # q and -q are one rotation: a pose given with -q interpolates as with q.
    s = math.sin(math.radians(45.0))
    plus = pose_from_position_quaternion((0, 0, 0), (0.0, 0.0, s, s), "q")  # 90 degrees about z (x y z w)
    minus = pose_from_position_quaternion((0, 0, 0), (0.0, 0.0, -s, -s), "-q")
    np.testing.assert_allclose(minus, plus, atol=1e-15)
    np.testing.assert_allclose(interpolate_pose(0.0, rotation_z(0.0), 1.0, minus, 0.5), rotation_z(45.0), atol=1e-12)


def test_interpolate_pose_refuses_a_stamp_outside_its_poses():
    with pytest.raises(PoseAssociationError, match="not within"):
        interpolate_pose(0.0, np.eye(4), 1.0, np.eye(4), 1.5)


def test_pose_from_ros_quaternion_order_and_its_refusals():
    s = math.sin(math.radians(45.0))
    pose = pose_from_position_quaternion([1.0, 2.0, 3.0], [0.0, 0.0, s, s], "pose")
    np.testing.assert_allclose(pose, rotation_z(90.0, (1.0, 2.0, 3.0)), atol=1e-15)
    # A norm within 1e-3 of 1 (a message's float32 round-off, say) is normalised to a rigid pose.
    slightly = pose_from_position_quaternion([0, 0, 0], [0.0, 0.0, 1.0005 * s, 1.0005 * s], "pose")
    check_rigid_pose(slightly, "normalised")
    np.testing.assert_allclose(slightly, rotation_z(90.0), atol=1e-12)
    with pytest.raises(PoseAssociationError, match=r"odom msg: quaternion .* not unit \(norm 1\.0100"):
        pose_from_position_quaternion([0, 0, 0], [0.0, 0.0, 0.0, 1.01], "odom msg")
    with pytest.raises(PoseAssociationError, match="not unit"):
        pose_from_position_quaternion([0, 0, 0], [0.0, 0.0, 0.0, 0.0], "pose")
    with pytest.raises(PoseAssociationError, match="pose msg: NaN/inf"):
        pose_from_position_quaternion([0, math.nan, 0], [0.0, 0.0, 0.0, 1.0], "pose msg")
    with pytest.raises(PoseAssociationError, match="NaN/inf"):
        pose_from_position_quaternion([0, 0, 0], [0.0, 0.0, math.inf, 1.0], "pose msg")


@pytest.mark.parametrize(
    "name, change",
    [
        ("scaled", lambda p: p @ np.diag([1.001, 1.0, 1.0, 1.0])),
        ("mirrored", lambda p: p @ np.diag([-1.0, 1.0, 1.0, 1.0])),
        ("last row", lambda p: p + np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0.5, 0, 0]])),
    ],
)
def test_check_rigid_pose_refuses_what_is_not_rigid(name, change):
    pose = rotation_z(30.0, (1.0, 2.0, 3.0))
    check_rigid_pose(pose, name)
    with pytest.raises(PoseAssociationError, match=f"{name}: pose is not a rigid transform"):
        check_rigid_pose(change(pose), name)


def test_check_rigid_pose_refuses_nan_and_a_bad_shape():
    pose = np.eye(4)
    pose[0, 3] = math.nan
    with pytest.raises(PoseAssociationError, match="NaN/inf"):
        check_rigid_pose(pose, "p")
    with pytest.raises(PoseAssociationError, match="4x4"):
        check_rigid_pose(np.eye(3), "p")
    with pytest.raises(PoseAssociationError, match="NaN/inf"):
        PoseBuffer(0.05).add(0.0, pose)


def test_an_exact_stamp_gives_that_pose():
    buffer = PoseBuffer(max_delay=0.05)
    poses = [rotation_z(10.0 * i, (i, 0.0, 0.0)) for i in range(3)]
    for i, pose in enumerate(poses):
        buffer.add(100.0 + 0.01 * i, pose)
    for i, pose in enumerate(poses):
        found = buffer.lookup(100.0 + 0.01 * i)
        assert found.status == "exact"
        np.testing.assert_array_equal(found.pose, pose)


def test_max_delay_boundary_wait_and_no_pose():
    # Binary-exact stamps: poses at 0 and 0.125, a frame at 0.0625 is max_delay = 0.0625 from both.
    a, b = rotation_z(0.0), rotation_z(90.0, (1.0, 0.0, 0.0))
    inclusive = PoseBuffer(max_delay=0.0625)
    inclusive.add(0.0, a)
    assert inclusive.lookup(0.0625).status == "wait"  # its later pose has not arrived
    assert inclusive.lookup(5.0).status == "wait"  # still may come (the caller bounds the wait in time)
    assert inclusive.lookup(-0.001).status == "no_pose"  # before every pose: none will come
    inclusive.add(0.125, b)
    found = inclusive.lookup(0.0625)
    assert found.status == "interpolated"
    np.testing.assert_allclose(found.pose, rotation_z(45.0, (0.5, 0.0, 0.0)), atol=1e-12)

    strict = PoseBuffer(max_delay=0.0625 - 1e-6)
    strict.add(0.0, a)
    strict.add(0.125, b)
    missed = strict.lookup(0.0625)
    assert missed.status == "no_pose" and missed.pose is None
    assert "0.062 s before and 0.062 s after" in missed.reason
    # One side near is not enough: both poses around the frame must lie within max_delay.
    assert strict.lookup(0.01).status == "no_pose"
    assert strict.lookup(0.125 + 1e-3).status == "wait"


def test_an_older_pose_stamp_restarts_the_buffer_and_capacity_drops_the_oldest():
    buffer = PoseBuffer(max_delay=0.05, capacity=3)
    for i in range(5):
        buffer.add(10.0 + 0.01 * i, rotation_z(i))
    assert len(buffer) == 3 and buffer.lookup(10.0).status == "no_pose"  # dropped by capacity
    assert buffer.lookup(10.02).status == "exact"
    buffer.add(1.0, rotation_z(5.0))  # the bag restarted
    assert buffer.newest_stamp() == 1.0 and len(buffer) == 1
    assert buffer.lookup(10.035).status == "wait"  # the old poses are gone: no interpolation with them
    np.testing.assert_array_equal(buffer.lookup(1.0).pose, rotation_z(5.0))
    buffer.add(1.0, rotation_z(6.0))  # the same stamp again replaces the pose
    assert len(buffer) == 1
    np.testing.assert_array_equal(buffer.lookup(1.0).pose, rotation_z(6.0))
    buffer.clear()
    assert buffer.newest_stamp() is None and buffer.lookup(1.0).status == "wait"


def smooth_trajectory(stamps: np.ndarray) -> np.ndarray:
    """A flight: position and yaw/pitch smooth functions of time."""
    poses = np.empty((len(stamps), 4, 4))
    for k, t in enumerate(stamps):
        yaw, pitch = 0.8 * math.sin(0.7 * t), 0.2 * math.cos(1.3 * t)
        rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
        poses[k] = np.eye(4)
        poses[k, :3, :3] = rz @ ry
        poses[k, :3, 3] = [2.0 * t, math.sin(t), 0.1 * t * t]
    return poses


def test_streaming_and_batch_agree_on_a_200hz_trajectory_with_30hz_frames():
    rng = np.random.default_rng(0)
    pose_stamps = 1000.0 + np.arange(0.0, 3.0, 1 / 200) + rng.uniform(-5e-4, 5e-4, 600)
    keep = (pose_stamps < 1001.0) | (pose_stamps > 1001.2)  # a 0.2 s gap: frames there have no pose near
    pose_stamps = pose_stamps[keep]
    poses = smooth_trajectory(pose_stamps - 1000.0)
    frame_stamps = 1000.0 - 0.05 + 0.003 + np.arange(0, 3.2, 1 / 30)  # offset, and beyond both ends
    frame_stamps[10] = pose_stamps[40]  # one frame shares a pose's stamp
    max_delay = 0.02

    batch_poses, batch_status = associate_poses(frame_stamps, pose_stamps, poses, max_delay)
    assert {"exact", "interpolated", "outside_span", "no_pose_near"} == set(batch_status)
    assert batch_status[10] == "exact"
    in_gap = (frame_stamps > 1001.0 + max_delay) & (frame_stamps < 1001.2 - max_delay)
    assert in_gap.sum() >= 4 and (batch_status[in_gap] == "no_pose_near").all()
    assert (batch_status[(frame_stamps < pose_stamps[0]) | (frame_stamps > pose_stamps[-1])] == "outside_span").all()
    assert np.isnan(batch_poses[batch_status != "exact"][batch_status[batch_status != "exact"] != "interpolated"]).all()

    # Interpolation between 200 Hz poses is close to the trajectory itself.
    found = np.isin(batch_status, ["exact", "interpolated"])
    truth = smooth_trajectory(frame_stamps[found] - 1000.0)
    assert np.abs(batch_poses[found] - truth).max() < 1e-4

    # The stream: poses and frames arrive in stamp order; a frame is looked up when it arrives and
    # again after each pose while it waits.
    buffer = PoseBuffer(max_delay)
    stream_status, stream_poses = [], []
    next_pose = 0
    for stamp in frame_stamps:
        while next_pose < len(pose_stamps) and pose_stamps[next_pose] < stamp - 0.01:
            buffer.add(pose_stamps[next_pose], poses[next_pose])
            next_pose += 1
        result = buffer.lookup(stamp)
        while result.status == "wait" and next_pose < len(pose_stamps):
            buffer.add(pose_stamps[next_pose], poses[next_pose])
            next_pose += 1
            result = buffer.lookup(stamp)
        stream_status.append(result.status)
        stream_poses.append(np.full((4, 4), np.nan) if result.pose is None else result.pose)
    stream_status = np.array(stream_status)
    after_last = frame_stamps > pose_stamps[-1]
    assert (stream_status[after_last] == "wait").all() and after_last.any()
    expected = np.where(np.isin(batch_status, ["outside_span", "no_pose_near"]), "no_pose", batch_status)
    np.testing.assert_array_equal(stream_status[~after_last], expected[~after_last])
    np.testing.assert_allclose(np.array(stream_poses)[found], batch_poses[found], atol=1e-12)


def test_batch_refuses_pose_stamps_that_do_not_increase():
    poses = np.stack([np.eye(4)] * 4)
    with pytest.raises(PoseAssociationError, match=r"increase strictly: pose 2 at 0\.1 s follows 0\.2 s"):
        associate_poses(np.array([0.0]), np.array([0.0, 0.2, 0.1, 0.3]), poses, 0.05)
    with pytest.raises(PoseAssociationError, match="pose 1 at 0.0 s follows 0.0 s"):
        associate_poses(np.array([0.0]), np.array([0.0, 0.0, 0.1, 0.3]), poses, 0.05)
    with pytest.raises(PoseAssociationError, match="frame stamp 1 is not finite"):
        associate_poses(np.array([0.0, math.nan]), np.arange(4.0), poses, 0.05)
    bad = poses.copy()
    bad[3, 0, 0] = 2.0
    with pytest.raises(PoseAssociationError, match="pose 3: pose is not a rigid transform"):
        associate_poses(np.array([0.0]), np.arange(4.0), bad, 0.05)
    # A pose file's 5 decimals (pose 2 deviates 1.0e-5 from rigid: poses.load_poses accepts it) pass.
    rounded = np.round(np.stack([rotation_z(10.0 * i + 3.3) for i in range(4)]), 5)
    assert (associate_poses(np.array([1.0]), np.arange(4.0), rounded, 0.05)[1] == "exact").all()
    with pytest.raises(PoseAssociationError, match="max_pose_delay"):
        associate_poses(np.array([0.0]), np.arange(4.0), poses, -1.0)
