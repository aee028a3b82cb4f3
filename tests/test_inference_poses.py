"""Pose files -> the network's relative motions: conventions, round trips and reprojection."""

import numpy as np
import pytest
import torch

from m4depthu.geometry import reproject
from m4depthu.poses.rigid import (
    PoseFileError,
    integrate_motions,
    invert_pose,
    load_kitti,
    load_matrices,
    load_poses,
    load_tum,
    make_pose,
    matrix_to_quaternion,
    quaternion_to_matrix,
    relative_motion,
    relative_motions,
    save_kitti,
    save_tum,
    to_opencv_camera,
)


def random_poses(count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return make_pose(quaternion_to_matrix(q), rng.normal(scale=3.0, size=(count, 3)))


def test_worked_example_forward_motion_and_yaw():
    # Previous camera at the origin; current camera 1 m forward (z) and turned 90 deg to its right
    # (about +y, which points down): the current optical axis is the previous camera's +x.
    previous = np.eye(4)
    c, s = 0.0, 1.0
    current = make_pose(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), [0.0, 0.0, 1.0])
    q, t = relative_motion(previous, current)
    np.testing.assert_allclose(t, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0], atol=1e-12)
    # A point 5 m in front of the current camera is, in the previous frame, at x = 5 (to the right), z = 1.
    x_prev = quaternion_to_matrix(q) @ np.array([0.0, 0.0, 5.0]) + t
    np.testing.assert_allclose(x_prev, [5.0, 0.0, 1.0], atol=1e-12)


def test_relative_motions_reintegrate_to_the_input_poses():
    poses = random_poses(7)
    motions = relative_motions(poses)
    assert motions.new_traj.tolist() == [True] + [False] * 6
    np.testing.assert_array_equal(motions.rotation[0], [1, 0, 0, 0])
    np.testing.assert_array_equal(motions.translation[0], [0, 0, 0])
    np.testing.assert_allclose(np.linalg.norm(motions.rotation, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(integrate_motions(motions.rotation, motions.translation, poses[0]), poses, atol=1e-10)
    # the motions do not depend on the world frame
    world = random_poses(1, seed=5)[0]
    moved = relative_motions(world @ poses)
    np.testing.assert_allclose(moved.translation, motions.translation, atol=1e-10)
    np.testing.assert_allclose(np.abs(np.sum(moved.rotation * motions.rotation, axis=1)), 1.0, atol=1e-10)


def test_derived_motion_reprojects_a_plane_from_the_previous_frame():
    """The motion from two world-from-camera poses maps previous-frame data onto the current grid."""
    height, width, f = 48, 64, 40.0
    principal = np.array([width / 2, height / 2])
    poses = np.stack(
        [
            make_pose(quaternion_to_matrix(q / np.linalg.norm(q)), p)
            for q, p in (
                (np.array([1.0, 0.02, -0.03, 0.01]), np.array([0.1, -0.05, 0.0])),
                (np.array([1.0, -0.01, 0.05, 0.02]), np.array([0.3, 0.05, 0.6])),
            )
        ]
    )
    normal, offset = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0]), 8.0  # plane n.X = offset (world)

    def plane_points(pose):
        """World points of the plane seen at each pixel centre, and their depths, for camera ``pose``."""
        v, u = np.mgrid[:height, :width] + 0.5
        rays = np.stack([(u - principal[0]) / f, (v - principal[1]) / f, np.ones_like(u)], -1)  # camera, z = 1
        rays_w = rays @ pose[:3, :3].T
        depth = (offset - normal @ pose[:3, 3]) / (rays_w @ normal)
        return pose[:3, 3] + depth[..., None] * rays_w, depth

    def texture(points):  # smooth world-space texture painted on the plane
        return np.sin(0.9 * points[..., 0]) + np.cos(0.7 * points[..., 1])

    points_prev, _ = plane_points(poses[0])
    points_curr, depth_curr = plane_points(poses[1])
    q, t = relative_motion(poses[0], poses[1])
    as_t = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    warped = reproject(
        as_t(texture(points_prev))[None, None],
        as_t(depth_curr)[None, None],
        as_t(q)[None],
        as_t(t)[None],
        as_t([[f, f]]),
        as_t(principal)[None],
    )[0, 0].numpy()
    # compare where the current pixel lands well inside the previous image
    x_prev = (points_curr - poses[0][:3, 3]) @ poses[0][:3, :3]
    u_prev = f * x_prev[..., 0] / x_prev[..., 2] + principal[0]
    v_prev = f * x_prev[..., 1] / x_prev[..., 2] + principal[1]
    inside = (u_prev > 2) & (u_prev < width - 2) & (v_prev > 2) & (v_prev < height - 2)
    assert inside.mean() > 0.5
    error = np.abs(warped - texture(points_curr))[inside]
    assert error.max() < 0.02  # bilinear interpolation of a smooth texture
    # the inverse motion (a convention error) does not reproject
    q_wrong, t_wrong = relative_motion(poses[1], poses[0])
    wrong = reproject(
        as_t(texture(points_prev))[None, None],
        as_t(depth_curr)[None, None],
        as_t(q_wrong)[None],
        as_t(t_wrong)[None],
        as_t([[f, f]]),
        as_t(principal)[None],
    )[0, 0].numpy()
    assert np.abs(wrong - texture(points_curr))[inside].max() > 0.3


def test_tum_uses_xyzw_quaternions_and_round_trips(tmp_path):
    path = tmp_path / "traj.txt"
    h = np.sqrt(0.5)
    path.write_text(f"# timestamp tx ty tz qx qy qz qw\n1.5 1 2 3 0 0 {h} {h}\n\n2.0 0 0 0 0 0 0 1\n")
    stamps, poses = load_tum(path)
    np.testing.assert_array_equal(stamps, [1.5, 2.0])
    np.testing.assert_allclose(poses[0][:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-7)  # +90 deg about z
    np.testing.assert_allclose(poses[0][:3, 3], [1, 2, 3])
    np.testing.assert_allclose(poses[1], np.eye(4))
    many = random_poses(5)
    save_tum(tmp_path / "b.txt", np.arange(5) * 0.1, many)
    stamps, back = load_tum(tmp_path / "b.txt")
    np.testing.assert_allclose(back, many, atol=1e-8)
    np.testing.assert_allclose(stamps, np.arange(5) * 0.1)


def test_kitti_and_matrix_files(tmp_path):
    poses = random_poses(4)
    save_kitti(tmp_path / "00.txt", poses)
    np.testing.assert_allclose(load_kitti(tmp_path / "00.txt"), poses, atol=1e-8)
    (tmp_path / "k.txt").write_text("1 0 0 0.5 0 1 0 -0.2 0 0 1 3.0\n")
    np.testing.assert_allclose(load_kitti(tmp_path / "k.txt")[0][:3, 3], [0.5, -0.2, 3.0])
    np.save(tmp_path / "p.npy", poses)
    np.testing.assert_allclose(load_matrices(tmp_path / "p.npy"), poses)
    np.save(tmp_path / "p34.npy", poses[:, :3])
    np.testing.assert_allclose(load_matrices(tmp_path / "p34.npy"), poses)
    np.savetxt(tmp_path / "p.txt", poses.reshape(4, 16), fmt="%.12f")
    np.testing.assert_allclose(load_matrices(tmp_path / "p.txt"), poses, atol=1e-10)
    np.testing.assert_allclose(load_poses(tmp_path / "00.txt", "kitti"), poses, atol=1e-8)


def test_camera_axis_conventions():
    # OpenGL camera (x right, y up, z backward) at the world origin: a point 5 m in front is at z = -5.
    pose_cv = to_opencv_camera(np.eye(4), "opengl")
    np.testing.assert_allclose(invert_pose(pose_cv) @ [0, 1, -5, 1], [0, -1, 5, 1])
    # NED body frame (x forward, y right, z down): forward -> +z, right -> +x, down -> +y.
    pose_cv = to_opencv_camera(np.eye(4), "ned")
    np.testing.assert_allclose(invert_pose(pose_cv) @ [5, 2, 1, 1], [2, 1, 5, 1])
    with pytest.raises(ValueError, match="unknown camera axis convention 'enu'"):
        to_opencv_camera(np.eye(4), "enu")


def test_quaternion_conversions_are_inverse():
    q = relative_motions(random_poses(6)).rotation
    np.testing.assert_allclose(matrix_to_quaternion(quaternion_to_matrix(q)), q * np.sign(q[:, :1]), atol=1e-12)


def test_pose_file_errors_name_the_file_and_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        load_tum(tmp_path / "missing.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2 3 0 0 0 1\n1 1 2 3 0 0 1\n")
    with pytest.raises(PoseFileError, match=r"bad.txt, line 2: 7 numbers, expected 8"):
        load_tum(bad)
    bad.write_text("0 1 2 3 0 0 0 2\n")
    with pytest.raises(PoseFileError, match="not unit"):
        load_tum(bad)
    bad.write_text("2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(PoseFileError, match="pose 0 is not a rigid transform"):
        load_kitti(bad)
    bad.write_text("1 0 0 zero 0 1 0 0 0 0 1 0\n")
    with pytest.raises(PoseFileError, match="line 1: not numbers"):
        load_kitti(bad)
    with pytest.raises(ValueError, match="unknown pose_format 'colmap'"):
        load_poses(bad, "colmap")


# --- timestamped pose files, the body-to-camera extrinsic, the clock offset (predict.py) ---------


def test_euroc_csv_reads_nanosecond_stamps_exactly_and_its_wxyz_quaternion(tmp_path):
    from m4depthu.poses.files import format_poses, load_euroc

    path = tmp_path / "data.csv"
    # EuRoC's state_groundtruth_estimate0/data.csv: 8 pose columns then velocities and biases (ignored)
    path.write_text(
        "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z "
        "[m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x\n"
        "1403636579763555584,4.688,-1.786,0.783,0.7071067811865476,0,0,0.7071067811865476,0.1\n"
        "1403636579768555520,4.690,-1.786,0.783,1,0,0,0,0.1\n"
    )
    timed = load_euroc(path)
    assert timed.stamps_ns.tolist() == [1403636579763555584, 1403636579768555520]  # no float rounding
    np.testing.assert_allclose(timed.poses[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)  # 90 deg about z
    np.testing.assert_allclose(timed.poses[0, :3, 3], [4.688, -1.786, 0.783])
    again = tmp_path / "again.csv"
    again.write_text(format_poses("euroc", timed.poses, timed.stamps_ns))
    assert load_euroc(again).stamps_ns.tolist() == timed.stamps_ns.tolist()
    np.testing.assert_allclose(load_euroc(again).poses, timed.poses, atol=1e-9)


def test_csv_with_named_columns_and_a_missing_column(tmp_path):
    from m4depthu.poses.files import csv_columns, load_csv

    path = tmp_path / "vio.csv"
    path.write_text("# time_ms, qw, qx, qy, qz, px, py, pz\n1500.5, 1, 0, 0, 0, 1, 2, 3\n1510.5, 1, 0, 0, 0, 1, 2, 4\n")
    columns = csv_columns(
        {"t": "time_ms", "x": "px", "y": "py", "z": "pz", "qx": "qx", "qy": "qy", "qz": "qz", "qw": "qw"}
    )
    timed = load_csv(path, columns, "ms")
    assert timed.stamps_ns.tolist() == [1_500_500_000, 1_510_500_000]
    np.testing.assert_allclose(timed.poses[:, :3, 3], [[1, 2, 3], [1, 2, 4]])
    with pytest.raises(PoseFileError, match=r"no column t: 'timestamp' in its header \['time_ms', 'qw'"):
        load_csv(path, {**columns, "t": "timestamp"}, "s")
    with pytest.raises(PoseFileError, match=r"pose_columns: fields \['qw'\] missing"):
        csv_columns({k: v for k, v in columns.items() if k != "qw"})


def test_camera_from_body_convention_and_time_offset():
    """A camera 0.1 m ahead of the IMU (body x), looking along body x (z_cam = x_body): with the
    body at the world origin, the camera centre is at world (0.1, 0, 0) and its optical axis is world x."""
    from m4depthu.poses.files import TimedPoses, parse_extrinsic, to_camera

    body_from_camera = make_pose(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), [0.1, 0.0, 0.0])  # T_BS
    camera_from_body = invert_pose(body_from_camera)
    timed = TimedPoses(np.eye(4)[None], np.array([1_000_000_000]))
    camera = to_camera(timed, camera_from_body, -250_000_000, "opencv")
    np.testing.assert_allclose(camera.poses[0], body_from_camera, atol=1e-12)  # T_wc = T_wb @ inv(T_cb)
    np.testing.assert_allclose(camera.poses[0] @ [0, 0, 1, 0], [1, 0, 0, 0], atol=1e-12)
    assert camera.stamps_ns.tolist() == [750_000_000]  # t_cam = t_pose + time_offset
    # the 7-number form [tx, ty, tz, qx, qy, qz, qw] is the same transform as the 4x4
    q = matrix_to_quaternion(camera_from_body[:3, :3])  # w x y z
    seven = parse_extrinsic([*camera_from_body[:3, 3], q[1], q[2], q[3], q[0]], "camera_from_body")
    np.testing.assert_allclose(seven, parse_extrinsic(camera_from_body.tolist(), "camera_from_body"), atol=1e-12)
    with pytest.raises(PoseFileError, match="camera_from_body: pose 0 is not a rigid transform"):
        parse_extrinsic(np.diag([2.0, 1.0, 1.0, 1.0]).tolist(), "camera_from_body")
