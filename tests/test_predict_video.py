"""predict.py on a recorded flight: a video, poses at another rate, clock and frame (body/IMU),
keyframes; and its refusals (one line, nothing written)."""

import csv
import json
import logging

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from m4depthu.data.synthetic.climate import CLIMATES
from m4depthu.data.synthetic.generate import trajectory_scene
from m4depthu.data.synthetic.render import render
from m4depthu.inference.predictor import Predictor
from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import save_network
from m4depthu.poses import files as pose_files
from m4depthu.poses.keyframes import select_keyframes
from m4depthu.poses.rigid import CAMERA_AXES, invert_pose, make_pose, quaternion_to_matrix, save_kitti, save_tum
from tests.helpers import compose_config

FRAMES = 6
EPOCH_NS = 1403636579000000000  # a EuRoC-like clock
FAST = {"save_png": "false", "save_preview": "false", "save_interval": "false"}


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """6 frames 32x32 of a synthetic flight at 25 Hz as an MJPG video, its 100 Hz poses (NED body,
    camera looking along body x) as TUM and EuRoC files, and a tiny checkpoint."""
    root = tmp_path_factory.mktemp("flight")
    scene, track = trajectory_scene(0, CLIMATES["sunny"], 1, 4 * FRAMES + 8)
    writer = cv2.VideoWriter(str(root / "flight.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25, (32, 32))
    assert writer.isOpened()
    for n in range(FRAMES):
        rgb, _ = render(scene, track.position[4 * n], track.attitude[4 * n], 32)
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    body = make_pose(quaternion_to_matrix(track.attitude), track.position)  # world-from-body, 100 Hz
    # poses in another clock: TUM at 100 s + k/100 (camera clock = pose clock - 99.997 s)
    save_tum(root / "body.tum", 100.0 + 0.01 * np.arange(len(body)), body)
    # EuRoC: ns since EPOCH, frames stamped 3 ms after a pose (image_timestamps file)
    stamps = [EPOCH_NS + 10_000_000 * k for k in range(len(body))]
    (root / "body.csv").write_text(pose_files.format_poses("euroc", body, np.asarray(stamps)))
    (root / "frames_ns.txt").write_text("".join(f"{EPOCH_NS + 40_000_000 * n + 3_000_000}\n" for n in range(FRAMES)))
    torch.manual_seed(0)
    save_network(M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16)), root / "net.ckpt")
    return {"root": root, "body": body, "pose_stamps_s": 0.01 * np.arange(len(body))}


def config(flight, out, **overrides):
    root = flight["root"]
    values = {
        "input": str(root / "flight.avi"),
        "poses": str(root / "body.csv"),
        "pose_format": "euroc",
        "camera_axes": "ned",
        "intrinsics": "[16,16,16,16]",
        "ckpt_path": str(root / "net.ckpt"),
        "input_size": "[32,32]",
        "output_dir": str(out),
        "min_baseline": 0,
        **FAST,
        **overrides,
    }
    return compose_config("predict", [f"{k}={v}" for k, v in values.items()])


def record_steps(monkeypatch):
    """The motions predict.py feeds the network, frame by frame."""
    calls = []
    real = Predictor.step

    def step(self, image, intrinsics, **kwargs):
        calls.append(kwargs)
        return real(self, image, intrinsics, **kwargs)

    monkeypatch.setattr(Predictor, "step", step)
    return calls


def hand_poses(flight, frame_stamps_s):
    """World-from-camera (OpenCV axes) at the frame stamps: scipy's slerp and a linear position."""
    body, stamps = flight["body"], flight["pose_stamps_s"]
    rotation = Slerp(stamps, Rotation.from_matrix(body[:, :3, :3]))(frame_stamps_s).as_matrix()
    position = np.stack([np.interp(frame_stamps_s, stamps, body[:, i, 3]) for i in range(3)], axis=1)
    change = np.eye(4)
    change[:3, :3] = CAMERA_AXES["ned"]
    return make_pose(rotation, position) @ change


def save_tum_exact(path, stamps_s, poses):
    """TUM with 17 significant digits (save_tum's 9 decimals would differ between two frames' files)."""
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    path.write_text(
        "".join(" ".join(f"{v:.17g}" for v in (t, *p[:3, 3], *v)) + "\n" for t, p, v in zip(stamps_s, poses, q))
    )


def read_rows(path):
    return list(csv.DictReader(path.open()))


def test_video_and_euroc_poses_by_time_give_the_hand_computed_motions(flight, tmp_path, monkeypatch):
    calls = record_steps(monkeypatch)
    frames_ns = flight["root"] / "frames_ns.txt"
    out = _run(config(flight, tmp_path / "o", image_timestamps=str(frames_ns)))
    frame_s = 0.04 * np.arange(FRAMES) + 0.003
    expected = hand_poses(flight, frame_s)
    assert len(calls) == FRAMES and calls[0]["new_trajectory"] and not any(c["new_trajectory"] for c in calls[1:])
    for n in range(1, FRAMES):
        relative = invert_pose(expected[n - 1]) @ expected[n]
        q = Rotation.from_matrix(relative[:3, :3]).as_quat()  # x y z w
        q = np.r_[q[3], q[:3]] * np.sign(q[3])
        np.testing.assert_allclose(calls[n]["rotation"], q, atol=1e-8)
        np.testing.assert_allclose(calls[n]["translation"], relative[:3, 3], atol=1e-8)
    # the estimated frames' poses, EuRoC like the input, stamps exactly the frames' nanoseconds
    rows = (out / "poses_estimated.csv").read_text().splitlines()
    assert rows[0].startswith("#timestamp [ns]") and len(rows) == FRAMES + 1
    stamps = [int(r.split(",")[0]) for r in rows[1:]]
    assert stamps == [int(v) for v in frames_ns.read_text().split()]
    written = pose_files.load_euroc(out / "poses_estimated.csv").poses
    np.testing.assert_allclose(written, expected, atol=1e-8)
    table = read_rows(out / "frames.csv")
    assert [r["pose"] for r in table] == ["interpolated"] * FRAMES
    assert table[1]["stamp_s"] == "1403636579.043000000" and table[1]["image"] == "000001"
    info = json.loads((out / "predict_info.json").read_text())
    assert info["association"]["mode"] == "time" and info["association"]["interpolated"] == FRAMES
    assert info["input"]["kind"] == "video" and info["frames"]["estimated"] == FRAMES
    assert sorted(p.name for p in (out / "depth").iterdir()) == [f"{n:06d}.npy" for n in range(FRAMES)]


def test_container_stamps_tum_time_offset_and_a_frame_before_the_poses(flight, tmp_path, caplog):
    out = _run(
        config(flight, tmp_path / "o", poses=str(flight["root"] / "body.tum"), pose_format="tum", time_offset=-99.997),
        caplog,
    )
    table = read_rows(out / "frames.csv")
    # container stamps 0, 40 ms, ...; poses from 3 ms on: frame 0 is before them
    assert [r["stamp_s"] for r in table[:2]] == ["0.000000000", "0.040000000"]
    assert table[0]["status"] == "outside_span" and table[0]["valid"] == "0" and table[1]["status"] == "first_frame"
    assert not (out / "depth" / "000000.npy").exists() and (out / "depth" / "000001.npy").exists()
    written = pose_files.load_tum_timed(out / "poses_estimated.txt")
    np.testing.assert_array_equal(written.stamps_ns, 40_000_000 * np.arange(1, FRAMES))
    np.testing.assert_allclose(written.poses, hand_poses(flight, 0.04 * np.arange(1, FRAMES) - 0.003), atol=1e-8)
    info = json.loads((out / "predict_info.json").read_text())
    assert info["frames"]["skipped"] == {"outside_span": 1, "no_pose_near": 0, "not_keyframe": 0}
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and "no pose" in r.getMessage()]
    assert len(warnings) == 1 and "1 of 6 frames" in warnings[0] and "000000" in warnings[0]


def test_poses_covering_half_the_video_skip_and_count_the_rest(flight, tmp_path, caplog):
    half = flight["root"] / "half.tum"
    lines = (flight["root"] / "body.tum").read_text().splitlines()
    half.write_text("\n".join(lines[: 1 + 4 * 3 + 1]) + "\n")  # poses up to frame 3's stamp
    out = _run(config(flight, tmp_path / "o", poses=str(half), pose_format="tum", time_offset=-100), caplog)
    table = read_rows(out / "frames.csv")
    assert [r["status"] for r in table] == ["first_frame", "ok", "ok", "ok", "outside_span", "outside_span"]
    assert [r["pose"] for r in table] == ["exact"] * 4 + ["outside_span"] * 2
    info = json.loads((out / "predict_info.json").read_text())
    assert info["frames"]["skipped"]["outside_span"] == 2 and info["frames"]["estimated"] == 4
    warning = next(r.getMessage() for r in caplog.records if "no pose" in r.getMessage())
    assert "2 of 6 frames" in warning and "000004-000005" in warning


@pytest.fixture(scope="module")
def camera_run(flight, tmp_path_factory):
    """The video with OpenCV camera poses (TUM): the reference of the body-frame runs."""
    folder = tmp_path_factory.mktemp("camera_run")
    change = np.eye(4)
    change[:3, :3] = CAMERA_AXES["ned"]
    camera = flight["body"] @ change
    save_tum_exact(folder / "camera.tum", flight["pose_stamps_s"], camera)
    out = _run(
        config(flight, folder / "out", poses=str(folder / "camera.tum"), pose_format="tum", camera_axes="opencv")
    )
    return camera, out


@pytest.mark.parametrize("key", ["camera_from_body", "body_from_camera"])
def test_body_poses_with_the_extrinsic_give_the_camera_runs_outputs(flight, camera_run, tmp_path, key):
    """A pose file of the IMU plus T_cam_imu gives the maps of the same run with camera poses."""
    camera, reference = camera_run
    angle = np.deg2rad(20.0)
    camera_from_imu = make_pose(Rotation.from_euler("xyz", [angle, -angle, 0.5]).as_matrix(), [0.1, -0.05, 0.2])
    imu = camera @ camera_from_imu  # T_w_imu = T_w_cam @ T_cam_imu
    save_tum_exact(tmp_path / "imu.tum", flight["pose_stamps_s"], imu)
    if key == "camera_from_body":
        q = Rotation.from_matrix(camera_from_imu[:3, :3]).as_quat()
        value = "[" + ",".join(f"{v:.17g}" for v in (*camera_from_imu[:3, 3], *q)) + "]"
    else:
        value = (
            "[" + ",".join("[" + ",".join(f"{v:.17g}" for v in row) + "]" for row in invert_pose(camera_from_imu)) + "]"
        )
    out = _run(
        config(
            flight,
            tmp_path / "imu",
            poses=str(tmp_path / "imu.tum"),
            pose_format="tum",
            camera_axes="opencv",
            **{key: value},
        )
    )
    for n in range(1, FRAMES):
        np.testing.assert_allclose(
            np.load(out / "depth" / f"{n:06d}.npy"), np.load(reference / "depth" / f"{n:06d}.npy"), rtol=1e-5
        )
    np.testing.assert_allclose(
        pose_files.load_tum_timed(out / "poses_estimated.txt").poses,
        pose_files.load_tum_timed(reference / "poses_estimated.txt").poses,
        atol=1e-7,
    )


def test_keyframes_by_baseline_and_stride_are_listed_as_skipped(flight, tmp_path):
    frames_ns = flight["root"] / "frames_ns.txt"
    centres = hand_poses(flight, 0.04 * np.arange(FRAMES) + 0.003)[:, :3, 3]
    step = np.linalg.norm(np.diff(centres, axis=0), axis=1).mean()
    baseline = 1.5 * step  # every other frame, give or take the speed's changes
    expected, last = [0], 0
    for n in range(1, FRAMES):
        if np.linalg.norm(centres[n] - centres[last]) >= baseline:
            expected.append(n)
            last = n
    assert 1 < len(expected) < FRAMES
    out = _run(config(flight, tmp_path / "b", image_timestamps=str(frames_ns), min_baseline=baseline))
    table = read_rows(out / "frames.csv")
    assert [int(r["index"]) for r in table if r["status"] != "not_keyframe"] == expected
    assert sorted(p.stem for p in (out / "depth").iterdir()) == [f"{n:06d}" for n in expected]
    assert len((out / "poses_estimated.csv").read_text().splitlines()) == 1 + len(expected)
    out = _run(config(flight, tmp_path / "s", image_timestamps=str(frames_ns), frame_stride=4))
    assert [r["status"] for r in read_rows(out / "frames.csv")] == [
        "first_frame",
        *["not_keyframe"] * 3,
        "ok",
        "not_keyframe",
    ]
    assert json.loads((out / "predict_info.json").read_text())["frames"]["skipped"]["not_keyframe"] == 4
    # min_baseline=auto (the default) with frames associated by time: the measured default
    from m4depthu.inference.run import DEFAULT_MIN_BASELINE

    out = _run(
        config(flight, tmp_path / "auto", image_timestamps=str(frames_ns), min_baseline="auto", save_npy="false")
    )
    info = json.loads((out / "predict_info.json").read_text())
    assert info["keyframes"]["min_baseline_m"] == DEFAULT_MIN_BASELINE > 0
    expected = np.flatnonzero(select_keyframes(centres, np.ones(FRAMES, bool), DEFAULT_MIN_BASELINE)).tolist()
    assert [int(r["index"]) for r in read_rows(out / "frames.csv") if r["status"] != "not_keyframe"] == expected


def test_a_folder_named_by_nanosecond_stamps_is_associated_by_its_names(flight, tmp_path):
    folder = tmp_path / "cam0"
    folder.mkdir()
    video = cv2.VideoCapture(str(flight["root"] / "flight.avi"))
    stamps = [int(v) for v in (flight["root"] / "frames_ns.txt").read_text().split()]
    for stamp in stamps:
        ok, frame = video.read()
        assert ok
        cv2.imwrite(str(folder / f"{stamp}.png"), frame)
    video.release()
    out = _run(config(flight, tmp_path / "o", input=str(folder)))
    table = read_rows(out / "frames.csv")
    assert table[0]["image"] == f"{stamps[0]}.png" and [r["pose"] for r in table] == ["interpolated"] * FRAMES
    assert [int(r.split(",")[0]) for r in (out / "poses_estimated.csv").read_text().splitlines()[1:]] == stamps


def test_bad_recorded_inputs_are_one_line_and_write_nothing(flight, tmp_path):
    from m4depthu.inference.run import PredictError

    root = flight["root"]
    bad_video = tmp_path / "flight.mp4"
    bad_video.write_bytes(b"not a video" * 50)
    backwards = tmp_path / "backwards.txt"
    stamps = [int(v) for v in (root / "frames_ns.txt").read_text().split()]
    stamps[3], stamps[4] = stamps[4], stamps[3]
    backwards.write_text("\n".join(map(str, stamps)) + "\n")
    columns = tmp_path / "columns.csv"
    columns.write_text("time,px,py,pz,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n")
    kitti = tmp_path / "kitti.txt"
    save_kitti(kitti, flight["body"][:FRAMES])
    cases = [
        ({"input": str(bad_video)}, r"^input=.*flight\.mp4: OpenCV cannot open it as a video"),
        (
            {"image_timestamps": str(backwards)},
            r"^image_timestamps=.*: frame stamps must increase strictly, but frame 4 \(000004\)",
        ),
        (
            {"poses": str(columns), "pose_format": "csv"},
            r"^poses=.*columns\.csv: csv pose file .*: no column t: 'timestamp', x: 'x'",
        ),
        (
            {"image_timestamps": str(root / "frames_ns.txt"), "time_offset": 3600},
            r"^poses=.*: no frame of input=.* has a pose within max_pose_delay=0.05 s",
        ),
        ({"camera_from_body": "[1,2,3]"}, r"^camera_from_body: 3 numbers; expected a 4x4 matrix"),
        ({"min_baseline": -1}, r"^min_baseline=-1: expected a finite number >= 0"),
        (
            {"pose_format": "kitti", "poses": str(kitti), "image_timestamps": str(root / "frames_ns.txt")},
            r"^image_timestamps=.*pose_format=kitti has no stamps",
        ),
    ]
    for overrides, message in cases:
        out = tmp_path / "never"
        with pytest.raises(PredictError, match=message) as caught:
            _run(config(flight, out, **overrides))
        assert "\n" not in str(caught.value)
        assert not out.exists(), overrides
    # a csv with its columns named gives the EuRoC run's poses
    named = tmp_path / "named.csv"
    body, stamps_s = flight["body"], flight["pose_stamps_s"]
    q = Rotation.from_matrix(body[:, :3, :3]).as_quat()
    named.write_text(
        "time,px,py,pz,qx,qy,qz,qw\n"
        + "".join(
            f"{int(EPOCH_NS + round(t * 1e9))},{p[0]:.12f},{p[1]:.12f},{p[2]:.12f},"
            f"{v[0]:.12f},{v[1]:.12f},{v[2]:.12f},{v[3]:.12f}\n"
            for t, p, v in zip(stamps_s, body[:, :3, 3], q)
        )
    )
    out = _run(
        config(
            flight,
            tmp_path / "named",
            poses=str(named),
            pose_format="csv",
            pose_time_unit="ns",
            image_timestamps=str(root / "frames_ns.txt"),
            pose_columns="{t:time,x:px,y:py,z:pz,qx:qx,qy:qy,qz:qz,qw:qw}",
        )
    )
    rows = (out / "poses_estimated.csv").read_text().splitlines()
    assert rows[0] == "time,px,py,pz,qx,qy,qz,qw" and rows[1].split(",")[0] == str(EPOCH_NS + 3_000_000)
    np.testing.assert_allclose(
        pose_files.load_csv(
            out / "poses_estimated.csv",
            {"t": "time", "x": "px", "y": "py", "z": "pz", "qx": "qx", "qy": "qy", "qz": "qz", "qw": "qw"},
            "ns",
        ).poses,
        hand_poses(flight, 0.04 * np.arange(FRAMES) + 0.003),
        atol=1e-8,
    )


def _run(cfg, caplog=None):
    from m4depthu.inference.run import run

    if caplog is not None:
        caplog.set_level(logging.WARNING, logger="predict")
    return run(cfg)


def test_frame_stamps_from_names_and_files(tmp_path):
    from m4depthu.inference.video_frames import FrameInputError, frame_stamps

    # frame counters are not stamps (one pose per frame in order, as before); EuRoC ns and TUM s names are
    assert frame_stamps("auto", "auto", ["000000", "000001"], None) == (None, "none")
    stamps, source = frame_stamps("auto", "auto", ["1403636579763555584", "1403636579813555456"], None)
    assert source == "names" and stamps.tolist() == [1403636579763555584, 1403636579813555456]
    stamps, _ = frame_stamps("auto", "auto", ["1305031102.175304", "1305031102.211214"], None)
    assert stamps.tolist() == [1305031102175304000, 1305031102211214000]
    assert frame_stamps("names", "ms", ["000000", "000040"], None)[0].tolist() == [0, 40_000_000]
    file = tmp_path / "stamps.csv"
    file.write_text("# frame stamps\ntimestamp,filename\n1500,a.png\n1540,b.png\n")
    assert frame_stamps(str(file), "ms", ["a", "b"], None)[0].tolist() == [1_500_000_000, 1_540_000_000]
    with pytest.raises(FrameInputError, match=r"holds 2 stamps but the input has 3 frames"):
        frame_stamps(str(file), "ms", ["a", "b", "c"], None)
    with pytest.raises(FrameInputError, match=r"^image_timestamps=names: image name 'left_0' is not a number"):
        frame_stamps("names", "auto", ["left_0"], None)
    with pytest.raises(
        FrameInputError, match=r"frame 1 \(b\) at 1\.000000000 s follows frame 0 \(a\) at 1\.000000000 s"
    ):
        frame_stamps(str(_write(tmp_path, "1\n1\n")), "s", ["a", "b"], None)
    with pytest.raises(FrameInputError, match=r"image_timestamps_unit='min'"):
        frame_stamps("auto", "min", ["a"], None)


def _write(tmp_path, text):
    path = tmp_path / "written.txt"
    path.write_text(text)
    return path
