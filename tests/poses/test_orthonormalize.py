"""orthonormalize_poses: poses a little off a rotation (few digits, a tracker's round-off) are repaired
to the nearest rotation; poses far from one are refused."""

from __future__ import annotations

import numpy as np
import pytest

from m4depthu.poses.rigid import PoseFileError, check_poses, load_matrices, make_pose, orthonormalize_poses


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_a_slightly_off_rotation_becomes_the_nearest_rotation(tmp_path):
    exact = make_pose(_rotation_z(0.3), [1.0, 2.0, 3.0])
    noisy = exact.copy()
    noisy[:3, :3] += 3e-4 * np.array([[1, -1, 0], [0.5, 1, -1], [0, 1, 0.5]])
    np.savetxt(tmp_path / "poses.txt", noisy.reshape(1, 16))
    with pytest.raises(PoseFileError, match="not a rigid transform"):
        load_matrices(tmp_path / "poses.txt")
    repaired = orthonormalize_poses(load_matrices(tmp_path / "poses.txt", checked=False))
    check_poses(repaired)
    np.testing.assert_allclose(repaired[0], exact, atol=5e-4)
    np.testing.assert_array_equal(repaired[0, :3, 3], [1.0, 2.0, 3.0])


def test_a_matrix_far_from_a_rotation_is_refused():
    bad = np.tile(np.eye(4), (3, 1, 1))
    bad[2, 0, 0] = 1.5
    with pytest.raises(PoseFileError, match="pose 2 is too far from a rigid transform"):
        orthonormalize_poses(bad, "poses.txt")
    mirror = np.eye(4)
    mirror[0, 0] = -1.0  # orthonormal, but a reflection: no rotation is near it
    with pytest.raises(PoseFileError, match="pose 0 is too far"):
        orthonormalize_poses(mirror[None], "m")
