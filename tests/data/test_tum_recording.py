"""m4depthu.data.tum_recording: frame lists, the one-to-one association by stamp, poses at the colour
stamps, and recordings that cannot be read (each refused naming its file)."""

from __future__ import annotations

import numpy as np
import pytest

from m4depthu.data.csv_split import SplitError
from m4depthu.data.tum_recording import (
    RecordingError,
    associate_recording,
    nearest_one_to_one,
    read_frame_list,
    recording_folders,
)
from m4depthu.poses.files import load_tum_timed
from tests.data.recordings import SAMPLE, copy_sample, write_recording


def test_the_real_sample_associates_every_frame_with_its_depth_and_an_interpolated_pose():
    recording = associate_recording(SAMPLE)
    assert len(recording) == 48 and sum(recording.left_out.values()) == 0
    rgb, depth = read_frame_list(SAMPLE / "rgb.txt"), read_frame_list(SAMPLE / "depth.txt")
    # each colour image took the depth map nearest in time, within 20 ms
    for i, name in enumerate(recording.depth):
        j = depth.files.index(name)
        gaps = np.abs(depth.stamps_ns - rgb.stamps_ns[i])
        assert j == int(np.argmin(gaps)) and gaps[j] <= 20_000_000
    # the pose of frame 5, by hand: linear between the two mocap poses around its stamp
    truth = load_tum_timed(SAMPLE / "groundtruth.txt")
    stamp = recording.stamps_ns[5]
    after = int(np.searchsorted(truth.stamps_ns, stamp))
    w = (stamp - truth.stamps_ns[after - 1]) / (truth.stamps_ns[after] - truth.stamps_ns[after - 1])
    expected = (1 - w) * truth.poses[after - 1, :3, 3] + w * truth.poses[after, :3, 3]
    np.testing.assert_allclose(recording.poses[5, :3, 3], expected, atol=1e-9)


def test_the_association_is_one_to_one_from_the_closest_pair():
    ms = 1_000_000
    first = np.array([0, 10, 20, 30]) * ms
    second = np.array([9.5, 11, 50]) * ms
    # closest first: 10 <-> 9.5 (0.5 ms); 11 is then 9 ms from 20; 0 finds 9.5 taken; 30 <-> 50 (20 ms)
    assert nearest_one_to_one(first, second.astype(np.int64), 20 * ms).tolist() == [-1, 0, 1, 2]
    assert nearest_one_to_one(first, second.astype(np.int64), 5 * ms).tolist() == [-1, 0, -1, -1]
    assert nearest_one_to_one(first, np.array([], dtype=np.int64), 5 * ms).tolist() == [-1] * 4


def test_frames_without_depth_or_pose_are_left_out_and_counted(tmp_path):
    folder = write_recording(tmp_path / "rec", frames=10)
    lines = (folder / "groundtruth.txt").read_text().splitlines()
    (folder / "groundtruth.txt").write_text("\n".join(lines[:15]) + "\n")  # poses end after ~4 frames
    recording = associate_recording(folder)
    assert 0 < len(recording) < 10
    assert recording.left_out[next(k for k in recording.left_out if "pose" in k)] == 10 - len(recording)
    assert "left out" in recording.summary()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda f: (f / "rgb.txt").unlink(), "rgb.txt not found"),
        (lambda f: (f / "groundtruth.txt").unlink(), "groundtruth.txt not found"),
        (lambda f: _swap_lines(f / "rgb.txt", 2, 3), "rgb.txt, line 4: .* earlier than line 3"),
        (lambda f: _duplicate_line(f / "depth.txt", 2), "depth.txt, line 4: .* the same stamp as line 3"),
        (lambda f: _append(f / "rgb.txt", "1.0 a.png extra"), "3 fields"),
        (lambda f: _append(f / "rgb.txt", "abc rgb/x.png"), "rgb.txt"),
        (lambda f: _swap_lines(f / "groundtruth.txt", 3, 4), "does not come after"),
        (lambda f: _shift_poses(f, 1000.0), "no frame of"),
        (lambda f: _append(f / "groundtruth.txt", "200 0 0 0 0 0 0"), "groundtruth.txt"),
    ],
    ids=[
        "no-rgb-list",
        "no-trajectory",
        "unsorted",
        "duplicate",
        "three-fields",
        "bad-stamp",
        "unsorted-poses",
        "poses-elsewhere",
        "short-pose-line",
    ],
)
def test_a_bad_recording_is_refused_naming_its_file(tmp_path, edit, message):
    folder = write_recording(tmp_path / "rec")
    edit(folder)
    with pytest.raises(RecordingError, match=message) as caught:
        associate_recording(folder)
    assert str(folder) in str(caught.value)


def test_recording_folders_finds_one_recording_or_its_subfolders(tmp_path):
    one = write_recording(tmp_path / "a" / "rec1")
    write_recording(tmp_path / "a" / "rec2")
    (tmp_path / "a" / "notes").mkdir()
    assert recording_folders(one) == [one]
    assert [p.name for p in recording_folders(tmp_path / "a")] == ["rec1", "rec2"]
    with pytest.raises(SplitError, match="not a TUM RGB-D recording"):
        recording_folders(tmp_path / "a" / "notes")
    with pytest.raises(SplitError, match="not found"):
        recording_folders(tmp_path / "missing")


def test_a_copy_of_the_sample_reads_like_the_sample(tmp_path):
    copy = associate_recording(copy_sample(tmp_path))
    assert copy.rgb == associate_recording(SAMPLE).rgb


def _swap_lines(path, a, b):
    lines = path.read_text().splitlines()
    lines[a], lines[b] = lines[b], lines[a]
    path.write_text("\n".join(lines) + "\n")


def _duplicate_line(path, index):
    lines = path.read_text().splitlines()
    stamp = lines[index].split()[0]
    lines.insert(index + 1, f"{stamp} other.png")
    path.write_text("\n".join(lines) + "\n")


def _append(path, line):
    path.write_text(path.read_text() + line + "\n")


def _shift_poses(folder, seconds):
    rows = []
    for line in (folder / "groundtruth.txt").read_text().splitlines():
        if line.startswith("#"):
            rows.append(line)
            continue
        stamp, *rest = line.split()
        rows.append(" ".join([f"{float(stamp) + seconds:.4f}", *rest]))
    (folder / "groundtruth.txt").write_text("\n".join(rows) + "\n")
