"""Keyframes by camera baseline (predict.py min_baseline=) and by stride (frame_stride=)."""

import numpy as np

from m4depthu.poses.keyframes import select_keyframes


def test_keyframes_by_baseline_on_a_known_trajectory():
    # along x: 0.3 m steps, a hover (frames 4-6), then 0.6 m steps; a frame without pose (NaN) at 8
    x = [0.0, 0.3, 0.6, 0.9, 1.2, 1.2, 1.2, 1.8, np.nan, 2.4, 3.0, 3.6]
    centres = np.stack([x, np.zeros(12), np.zeros(12)], axis=1)
    has_pose = np.isfinite(centres[:, 0])
    # 0 kept; 1 (0.3 from 0) no; 2 (0.6) yes; 3 (0.3 from 2) no; 4 (0.6) yes; 5, 6 hover; 7 (0.6) yes; 8 no pose;
    # 9 (0.6) yes; 10, 11 likewise
    np.testing.assert_array_equal(np.flatnonzero(select_keyframes(centres, has_pose, 0.5)), [0, 2, 4, 7, 9, 10, 11])
    # 1.0 m: 0 -> 4 (1.2) -> 9 (1.2) -> 11 (1.2); the distance is from the last kept frame, not the previous one
    np.testing.assert_array_equal(np.flatnonzero(select_keyframes(centres, has_pose, 1.0)), [0, 4, 9, 11])
    # 0: every frame with a pose
    np.testing.assert_array_equal(select_keyframes(centres, has_pose, 0.0), has_pose)
    # a diagonal step counts by its length: 0.3 in x and 0.4 in y = 0.5 m
    diagonal = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0], [0.3, 0.4, 0.49]])
    np.testing.assert_array_equal(select_keyframes(diagonal, np.ones(3, bool), 0.5), [True, True, False])


def test_keyframes_by_stride_count_frames_with_a_pose():
    has_pose = np.array([False, True, True, False, True, True, True, True])
    centres = np.zeros((8, 3))
    # frames with a pose: 1, 2, 4, 5, 6, 7 -> every 2nd of them: 1, 4, 6; min_baseline is ignored
    np.testing.assert_array_equal(np.flatnonzero(select_keyframes(centres, has_pose, 100.0, frame_stride=2)), [1, 4, 6])
    np.testing.assert_array_equal(
        np.flatnonzero(select_keyframes(centres, has_pose, frame_stride=1)), [1, 2, 4, 5, 6, 7]
    )
