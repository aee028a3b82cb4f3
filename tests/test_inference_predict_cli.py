"""predict.py end to end on tiny images, its error messages, and the output writers."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from m4depthu import result_files
from m4depthu.inference import writers
from m4depthu.inference.precision import onednn_has_bf16_convolution
from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import save_network
from m4depthu.poses.rigid import make_pose, quaternion_to_matrix, save_kitti, save_tum
from tests.helpers import REPO as ROOT
from tests.helpers import compose_config


def load_predict_module():
    import m4depthu.inference.run as predict

    return predict


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """4 images 48x80 (PNG), TUM + KITTI pose files and a tiny checkpoint."""
    root = tmp_path_factory.mktemp("scene")
    (root / "images").mkdir()
    y, x = np.mgrid[:48, :80]
    for t in range(4):
        bgr = np.stack([127 + 100 * np.sin(0.2 * (x + 2 * t) + 0.5 * c) * np.cos(0.13 * y) for c in range(3)], -1)
        cv2.imwrite(
            str(root / "images" / f"frame_{3 - t:02d}.png"), np.round(bgr).astype(np.uint8)
        )  # name order != write order
    q = [np.array([1.0, 0.0, 0.02 * t, 0.0]) for t in range(4)]
    poses = make_pose(
        quaternion_to_matrix(np.stack([v / np.linalg.norm(v) for v in q])), [[0.0, 0.0, 0.5 * t] for t in range(4)]
    )
    save_tum(root / "traj.txt", np.arange(4) * 0.1, poses)
    save_kitti(root / "kitti.txt", poses)
    torch.manual_seed(0)
    save_network(M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16)), root / "net.ckpt")
    return root


def config(scene, out, **overrides):
    values = {
        "input": str(scene / "images"),
        "poses": str(scene / "traj.txt"),
        "pose_format": "tum",
        "intrinsics": "[60,60,40,24]",
        "ckpt_path": str(scene / "net.ckpt"),
        "input_size": "[32,64]",
        "output_dir": str(out),
        **overrides,
    }
    return compose_config("predict", [f"{k}={v}" for k, v in values.items()])


@pytest.mark.slow
def test_predict_script_end_to_end(scene, tmp_path):
    out = tmp_path / "out"
    command = [
        sys.executable,
        str(ROOT / "predict.py"),
        f"input={scene / 'images'}",
        f"poses={scene / 'traj.txt'}",
        "pose_format=tum",
        "intrinsics=[60,60,40,24]",
        f"ckpt_path={scene / 'net.ckpt'}",
        "input_size=[32,64]",
        f"output_dir={out}",
        "video=true",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "out"
    ]  # no outputs/predict/<date>/<time>/ in the current folder
    assert (out / ".hydra").is_dir() and (out / "predict.log").exists()  # Hydra's bookkeeping is in output_dir
    stems = [f"frame_{i:02d}" for i in range(4)]
    for folder in ("depth", "uncertainty", "rel_uncertainty", "depth_lower", "depth_upper"):
        assert sorted(p.name for p in (out / folder).iterdir()) == sorted(
            [f"{s}.npy" for s in stems] + [f"{s}.png" for s in stems]
        )
    assert sorted(p.name for p in (out / "preview").iterdir()) == [f"{s}.png" for s in stems]
    video = cv2.VideoCapture(str(out / "preview.mp4"))
    assert video.isOpened() and video.get(cv2.CAP_PROP_FRAME_COUNT) == 4
    video.release()
    assert (out / "predict_info.json").exists()
    assert not list(out.rglob(".*tmp*"))  # no temporary file left behind
    lines = (out / "frames.csv").read_text().splitlines()
    assert lines[0] == "index,image,valid,status,depth_median_m"
    assert [line.split(",")[1:4] for line in lines[1:]] == [
        [f"{s}.png", str(int(i > 0)), "ok" if i else "first_frame"] for i, s in enumerate(stems)
    ]
    # first frame: no estimate, written as 0 = invalid; later frames: float32 maps at image size, PNG = round(256 d)
    np.testing.assert_array_equal(np.load(out / "depth" / "frame_00.npy"), 0.0)
    depth = np.load(out / "depth" / "frame_02.npy")
    assert depth.shape == (48, 80) and depth.dtype == np.float32 and np.all(depth > 0)
    png = cv2.imread(str(out / "depth" / "frame_02.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    np.testing.assert_array_equal(png, np.clip(np.round(depth.astype(np.float64) * 256), 1, 65535).astype(np.uint16))
    rel = np.load(out / "rel_uncertainty" / "frame_02.npy")
    rel_png = cv2.imread(str(out / "rel_uncertainty" / "frame_02.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(rel_png, np.clip(np.round(rel.astype(np.float64) * 1000), 1, 65535).astype(np.uint16))
    assert cv2.imread(str(out / "preview" / "frame_02.png")).shape[0] == 384  # preview_height
    # the 90 % depth interval; an uncalibrated checkpoint is said to be one
    lower, upper = (np.load(out / name / "frame_02.npy") for name in ("depth_lower", "depth_upper"))
    assert np.all(lower <= depth) and np.all(upper >= depth)
    upper_png = cv2.imread(str(out / "depth_upper" / "frame_02.png"), cv2.IMREAD_UNCHANGED)
    assert np.all(upper_png[np.isinf(upper)] == 65535) and np.all(upper_png > 0)
    info = __import__("json").loads((out / "predict_info.json").read_text())
    assert info["interval_coverage"] == 0.9 and info["uncertainty_calibration"] is None
    assert "carries no uncertainty calibration" in done.stderr + done.stdout


def test_same_maps_as_the_predictor_and_kitti_poses(scene, tmp_path):
    """predict.py with KITTI poses gives the Predictor's maps for the images in name order."""
    from m4depthu.inference import Predictor
    from m4depthu.poses.rigid import load_kitti

    predict = load_predict_module()
    out = predict.run(
        config(
            scene,
            tmp_path / "k",
            pose_format="kitti",
            poses=str(scene / "kitti.txt"),
            save_png="false",
            save_preview="false",
        )
    )
    predictor = Predictor.from_checkpoint(scene / "net.ckpt", input_size=(32, 64))
    for i, pose in enumerate(load_kitti(scene / "kitti.txt")):
        rgb = cv2.cvtColor(cv2.imread(str(scene / "images" / f"frame_{i:02d}.png")), cv2.COLOR_BGR2RGB)
        result = predictor.step(rgb, (60, 60, 40, 24), pose=pose)
        if i:
            np.testing.assert_allclose(np.load(out / "depth" / f"frame_{i:02d}.npy"), result.depth, rtol=1e-5)
            np.testing.assert_allclose(
                np.load(out / "uncertainty" / f"frame_{i:02d}.npy"), result.uncertainty, rtol=1e-5
            )
    assert not (out / "depth" / "frame_00.png").exists()


def test_predict_errors_name_what_is_wrong(scene, tmp_path):
    predict = load_predict_module()
    short = tmp_path / "short.txt"
    short.write_text("\n".join((scene / "traj.txt").read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(predict.PredictError, match=r"holds 3 poses but input=.* holds 4 images"):
        predict.run(config(scene, tmp_path / "o", poses=str(short)))
    with pytest.raises(predict.PredictError, match="pose_format='colmap' is unknown"):
        predict.run(config(scene, tmp_path / "o", pose_format="colmap"))
    with pytest.raises(predict.PredictError, match="checkpoint not found"):
        predict.run(config(scene, tmp_path / "o", ckpt_path=str(tmp_path / "none.ckpt")))
    with pytest.raises(predict.PredictError, match="intrinsics"):
        predict.run(config(scene, tmp_path / "o", intrinsics="[60,60,40]"))
    with pytest.raises(predict.PredictError, match=r"^precision='fp8'; expected one of"):
        predict.run(config(scene, tmp_path / "o", precision="fp8"))
    with pytest.raises(predict.PredictError, match="not a folder"):
        predict.run(config(scene, tmp_path / "o", input=str(tmp_path / "nothing")))
    broken = tmp_path / "broken"
    broken.mkdir()
    for p in sorted((scene / "images").iterdir()):
        (broken / p.name).write_bytes(p.read_bytes())
    (broken / "frame_02.png").write_bytes(b"not a png")
    with pytest.raises(predict.PredictError, match=r"cannot decode image .*frame_02\.png"):
        predict.run(config(scene, tmp_path / "b", input=str(broken)))
    assert not (tmp_path / "b").exists()  # every frame is decoded before the first output: nothing written


@pytest.mark.slow
def test_script_exit_code_and_message(scene, tmp_path):
    command = [
        sys.executable,
        str(ROOT / "predict.py"),
        f"input={scene / 'images'}",
        f"poses={scene / 'traj.txt'}",
        "pose_format=kitti",
        "intrinsics=[60,60,40,24]",
        f"ckpt_path={scene / 'net.ckpt'}",
        f"hydra.run.dir={tmp_path}",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    assert "8 numbers, expected 12" in done.stderr and "Traceback" not in done.stderr


def test_atomic_writes_keep_the_old_file_on_interrupt(tmp_path):
    path = tmp_path / "depth" / "a.npy"
    writers.write_npy(path, np.ones((2, 3)))

    def interrupted(tmp):
        tmp.write_bytes(b"half a file")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        result_files.atomic_write(path, interrupted)
    np.testing.assert_array_equal(np.load(path), np.ones((2, 3)))
    assert [p.name for p in path.parent.iterdir()] == ["a.npy"]
    with pytest.raises(RuntimeError):
        with writers.PreviewVideo(tmp_path / "v.mp4", 5) as video:
            video.write(np.zeros((32, 48, 3), np.uint8))
            raise RuntimeError("stop")
    assert not any(p.suffix == ".mp4" for p in tmp_path.iterdir())


def test_png16_encoding_and_previews():
    depth = np.array([[0.0, -1.0, np.nan, 1e-4], [1.0, 12.3456, 255.99, 1e6]], np.float32)
    png = writers.encode_png16(depth, writers.DEPTH_PNG_SCALE)
    assert png.dtype == np.uint16
    assert png.tolist() == [[0, 0, 0, 1], [256, 3160, 65533, 65535]]
    back = writers.decode_png16(png, writers.DEPTH_PNG_SCALE)
    assert abs(back[1, 1] - 12.3456) <= 0.5 / 256
    assert not writers.encode_png16(depth, 256.0, valid=False).any()
    rgb = writers.colorize(np.array([[1.0, 10.0, 100.0, 0.0]]), (1.0, 100.0), writers.DEPTH_COLORMAP)
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8 and rgb[0, 3].tolist() == [0, 0, 0]
    assert rgb[0, 0].tolist() != rgb[0, 2].tolist()
    panel = writers.preview_panel(
        np.zeros((20, 30, 3), np.uint8), np.ones((20, 30)), np.ones((20, 30)), True, height=40
    )
    assert panel.shape == (40, 2 * (3 * 30 + 2 * 72), 3)  # image | depth | its colour bar | uncertainty | its bar


def test_previews_use_the_projects_colour_maps_with_colour_bars():
    from m4depthu import visualization

    depth = np.tile(np.geomspace(2.0, 50.0, 30), (20, 1))
    unc = np.full((20, 30), 0.5)
    panel = writers.preview_panel(
        np.zeros((20, 30, 3), np.uint8), depth, unc, True, depth_range=(2.0, 50.0), uncertainty_range=(0.1, 1.0)
    )
    near = visualization.colorize(np.array([[0.0]]), visualization.DEPTH_COLORMAP)[0, 0]
    far = visualization.colorize(np.array([[1.0]]), visualization.DEPTH_COLORMAP)[0, 0]
    np.testing.assert_array_equal(panel[10, 30], near)  # nearest column of the depth map
    np.testing.assert_array_equal(panel[10, 59], far)
    bar = panel[:, 60:132]
    np.testing.assert_array_equal(bar[0, 0], far)  # the bar's top is the far end (high value)
    np.testing.assert_array_equal(bar[-1, 0], near)
    assert (bar[:, -30:] < 128).any()  # labelled (dark text on white)
    # the same colour maps in the training pictures' helpers
    import inspect

    assert inspect.signature(visualization.colorize_depth).parameters["cmap"].default == visualization.DEPTH_COLORMAP
    assert (
        inspect.signature(visualization.colorize_uncertainty).parameters["cmap"].default
        == visualization.UNCERTAINTY_COLORMAP
    )


@pytest.mark.skipif(not onednn_has_bf16_convolution(), reason="this CPU has no bfloat16 convolution (AVX2 only)")
def test_bf16_deploy_path_is_recorded_and_close(scene, tmp_path):
    import json
    import warnings

    predict = load_predict_module()
    exact = predict.run(config(scene, tmp_path / "f", save_png="false", save_preview="false"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # CPU without bf16 units
        reduced = predict.run(config(scene, tmp_path / "b", precision="bf16", save_png="false", save_preview="false"))
    assert json.loads((reduced / "predict_info.json").read_text())["precision"] == "bf16"
    assert json.loads((exact / "predict_info.json").read_text())["precision"] == "float32"
    a, b = np.load(exact / "depth" / "frame_03.npy"), np.load(reduced / "depth" / "frame_03.npy")
    assert not np.array_equal(a, b)
    # random weights, whose gain-20 heads amplify rounding; trained weights: bench_deploy_bf16.py
    assert np.median(np.abs(b - a) / np.maximum(a, 0.1)) < 0.15


def test_bad_input_is_refused_before_anything_is_written(scene, tmp_path):
    predict = load_predict_module()
    out = tmp_path / "never"
    with pytest.raises(predict.PredictError, match=r"intrinsics=.*4 finite numbers"):
        predict.run(config(scene, out, intrinsics="[nan,60,40,24]"))
    with pytest.raises(predict.PredictError, match=r"^input_size=\[30, 64\] must be \(H, W\), both multiples"):
        predict.run(config(scene, out, input_size="[30,64]"))
    # A JPEG cut short: OpenCV would decode it with grey rows and a mere warning.
    cut = tmp_path / "cut"
    cut.mkdir()
    for p in sorted((scene / "images").iterdir()):
        ok, jpeg = cv2.imencode(".jpg", cv2.imread(str(p)))
        (cut / f"{p.stem}.jpg").write_bytes(jpeg.tobytes())
    whole = (cut / "frame_03.jpg").read_bytes()
    (cut / "frame_03.jpg").write_bytes(whole[: len(whole) * 2 // 3])
    assert cv2.imread(str(cut / "frame_03.jpg")) is not None  # what the decoder alone lets through
    with pytest.raises(predict.PredictError, match=r"frame_03\.jpg: truncated or corrupt JPEG"):
        predict.run(config(scene, out, input=str(cut)))
    assert not out.exists()


def test_checkpoints_that_do_not_rebuild_give_one_clear_error(scene, tmp_path):
    predict = load_predict_module()
    saved = torch.load(scene / "net.ckpt", weights_only=True)
    unknown = dict(
        saved, m4depthu=dict(saved["m4depthu"], network_config=dict(saved["m4depthu"]["network_config"], wings=2))
    )
    torch.save(unknown, tmp_path / "unknown.ckpt")
    with pytest.raises(
        predict.PredictError,
        match=r"ckpt_path=.*unknown\.ckpt: .*keys this version of m4depthu does not know: \['wings'\]",
    ):
        predict.run(config(scene, tmp_path / "o", ckpt_path=str(tmp_path / "unknown.ckpt")))
    state = dict(saved["state_dict"])
    name = next(k for k, v in state.items() if v.ndim == 4)
    state[name] = torch.zeros(3, 3, 3, 3)
    torch.save(dict(saved, state_dict=state), tmp_path / "shape.ckpt")
    with pytest.raises(predict.PredictError, match=r"weights have the wrong shape .*\(3, 3, 3, 3\)"):
        predict.run(config(scene, tmp_path / "o", ckpt_path=str(tmp_path / "shape.ckpt")))


def test_an_output_folder_holding_a_run_is_refused_unless_overwrite(scene, tmp_path):
    predict = load_predict_module()
    out = tmp_path / "out"
    predict.run(config(scene, out, save_preview="false"))
    (out / "depth" / "frame_99.npy").write_bytes(b"stale")  # a frame of an older, longer run: in its manifest
    manifest = json.loads((out / "predict_manifest.json").read_text())
    (out / "predict_manifest.json").write_text(
        json.dumps(dict(manifest, files=manifest["files"] + ["depth/frame_99.npy"]))
    )
    (out / "depth" / "mine.txt").write_text("mine")  # a user's file in predict.py's folder: in no manifest
    (out / "notes.txt").write_text("mine")
    with pytest.raises(predict.PredictError, match=r"output_dir=.* is not empty .*overwrite=true"):
        predict.run(config(scene, out, save_preview="false"))
    predict.run(config(scene, out, save_preview="false", overwrite="true"))
    assert sorted(p.name for p in (out / "depth").glob("*.npy")) == [f"frame_{i:02d}.npy" for i in range(4)]
    assert (out / "notes.txt").read_text() == "mine"  # not one of predict.py's outputs: kept
    assert (out / "depth" / "mine.txt").read_text() == "mine"


def test_frames_without_translation_are_marked_in_frames_csv(scene, tmp_path):
    predict = load_predict_module()
    poses = np.stack([np.eye(4)] * 4)
    save_tum(tmp_path / "still.txt", np.arange(4) * 0.1, poses)
    out = predict.run(config(scene, tmp_path / "s", poses=str(tmp_path / "still.txt"), save_preview="false"))
    rows = [line.split(",") for line in (out / "frames.csv").read_text().splitlines()[1:]]
    assert [(r[2], r[3]) for r in rows] == [("0", "first_frame")] + [("0", "no_translation")] * 3
    assert not np.load(out / "depth" / "frame_02.npy").any()  # 0 = invalid


def test_device_defaults_to_auto_and_bad_devices_are_named(scene, tmp_path):
    import json

    predict = load_predict_module()
    out = predict.run(config(scene, tmp_path / "auto", save_png="false", save_preview="false"))
    info = json.loads((out / "predict_info.json").read_text())
    assert info["config"]["device"] == "auto" and info["device"] == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(predict.PredictError, match=r"device='gpu0' is not a device"):
        predict.run(config(scene, tmp_path / "bad", device="gpu0"))
    if not torch.cuda.is_available():
        with pytest.raises(predict.PredictError, match="CUDA is not available"):
            predict.run(config(scene, tmp_path / "cuda", device="cuda"))


FAST = {"save_png": "false", "save_preview": "false"}


def copy_images(scene, folder, suffix=".png"):
    """The scene's images in ``folder`` (re-encoded as JPEG for ``suffix=".jpg"``)."""
    folder.mkdir(parents=True)
    for path in sorted((scene / "images").iterdir()):
        ok, data = cv2.imencode(suffix, cv2.imread(str(path)))
        (folder / f"{path.stem}{suffix}").write_bytes(data.tobytes())
    return folder


def test_a_corrupt_jpeg_in_the_middle_is_refused_before_anything_is_written(scene, tmp_path):
    from tests.test_data_decode import corrupt_jpeg_scan

    predict = load_predict_module()
    jpegs = copy_images(scene, tmp_path / "jpegs", ".jpg")
    bad = jpegs / "frame_02.jpg"
    bad.write_bytes(corrupt_jpeg_scan(bad.read_bytes()))
    assert cv2.imread(str(bad)) is not None  # OpenCV alone decodes it (libjpeg's warning on stderr only)
    out = tmp_path / "out"
    with pytest.raises(predict.PredictError, match=r"frame_02\.jpg: corrupt JPEG data"):
        predict.run(config(scene, out, input=str(jpegs), **FAST))
    assert not out.exists()


@pytest.mark.slow
def test_frames_of_another_size_are_refused_unless_they_share_a_camera(scene, tmp_path):
    from m4depthu.inference import Predictor
    from m4depthu.poses.rigid import load_tum

    predict = load_predict_module()
    mixed = copy_images(scene, tmp_path / "mixed")
    small = mixed / "frame_02.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(small)), (40, 24), interpolation=cv2.INTER_AREA))
    out = tmp_path / "out"
    with pytest.raises(
        predict.PredictError,
        match=r"frame_02\.png is 40x24 \(WxH\) but frame_00\.png is 80x48: .*"
        r"intrinsics_scale_with_size=true",
    ):
        predict.run(config(scene, out, input=str(mixed), **FAST))
    assert not out.exists()
    out = predict.run(config(scene, out, input=str(mixed), intrinsics_scale_with_size="true", **FAST))
    predictor = Predictor.from_checkpoint(scene / "net.ckpt", input_size=(32, 64))
    for i, pose in enumerate(load_tum(scene / "traj.txt")[1]):
        rgb = cv2.cvtColor(cv2.imread(str(mixed / f"frame_{i:02d}.png")), cv2.COLOR_BGR2RGB)
        result = predictor.step(
            rgb, (30, 30, 20, 12) if i == 2 else (60, 60, 40, 24), pose=pose
        )  # the camera at half size
        if i >= 2:
            depth = np.load(out / "depth" / f"frame_{i:02d}.npy")
            assert depth.shape == rgb.shape[:2]
            np.testing.assert_allclose(depth, result.depth, rtol=1e-5)
    assert json.loads((out / "predict_info.json").read_text())["intrinsics_scaled_with_size"] is True


def test_a_principal_point_outside_the_image_is_refused(scene, tmp_path):
    predict = load_predict_module()
    out = tmp_path / "out"
    with pytest.raises(
        predict.PredictError,
        match=r"intrinsics: cx=1e\+09 is outside the image \(frame_00\.png is 80x48: "
        r"cx must be in \[0, 80\]",
    ):
        predict.run(config(scene, out, intrinsics="[60,60,1e9,24]"))
    with pytest.raises(predict.PredictError, match=r"intrinsics: cy=-1 is outside the image .*cy must be in \[0, 48\]"):
        predict.run(config(scene, out, intrinsics="[60,60,40,-1]"))
    assert not out.exists()


@pytest.mark.slow
def test_overwrite_replaces_only_the_files_predict_wrote(scene, tmp_path):
    """output_dir=seq beside seq/rgb: a TUM-like sequence whose seq/depth/ is the sensor's."""
    predict = load_predict_module()
    seq = tmp_path / "seq"
    rgb = copy_images(scene, seq / "rgb")
    (seq / "depth").mkdir()
    (seq / "depth" / "0001.png").write_bytes(b"sensor")
    with pytest.raises(
        predict.PredictError,
        match=r"output_dir=.*seq: depth/ was not written by predict\.py \(there is "
        r"no predict_manifest\.json\).*move it away or choose another output_dir",
    ):
        predict.run(config(scene, seq, input=str(rgb), overwrite="true", **FAST))
    assert sorted(p.relative_to(seq).as_posix() for p in seq.rglob("*")) == [
        "depth",
        "depth/0001.png",
        "rgb",
        *[f"rgb/frame_{i:02d}.png" for i in range(4)],
    ]
    (seq / "depth").rename(seq / "sensor_depth")
    predict.run(config(scene, seq, input=str(rgb), overwrite="true", **FAST))
    listed = json.loads((seq / "predict_manifest.json").read_text())["files"]
    ours = {p.relative_to(seq).as_posix() for p in seq.rglob("*") if p.is_file()} - {"predict_manifest.json"}
    assert set(listed) == {f for f in ours if not f.startswith(("rgb/", "sensor_depth/"))}
    assert "depth_lower/frame_01.npy" in listed and "frames.csv" in listed
    predict.run(config(scene, seq, input=str(rgb), overwrite="true", save_interval="false", **FAST))
    assert not (seq / "depth_lower").exists() and not (seq / "depth_upper").exists()  # the previous run's, replaced
    assert (seq / "sensor_depth" / "0001.png").read_bytes() == b"sensor" and len(list(rgb.iterdir())) == 4
    assert not any("depth_lower" in f for f in json.loads((seq / "predict_manifest.json").read_text())["files"])


@pytest.mark.slow
def test_an_interrupted_run_leaves_the_output_folder_as_it_was(scene, tmp_path, monkeypatch):
    predict = load_predict_module()
    out = tmp_path / "out"
    killed = out / ".predict-partial-999999999-dead" / "depth"  # a staging folder left by kill -9 (no such process)
    killed.mkdir(parents=True)
    (killed / "frame_00.npy").write_bytes(b"half")
    predict.run(config(scene, out, **FAST))
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert "frames.csv" in before and not any(".predict-partial" in name for name in before)
    written = []

    def interrupted(path, array):
        written.append(path)
        if len(written) == 12:  # frame_02's third map
            raise KeyboardInterrupt
        return real(path, array)

    real = writers.write_npy
    monkeypatch.setattr(writers, "write_npy", interrupted)
    with pytest.raises(KeyboardInterrupt):
        predict.run(config(scene, out, overwrite="true", **FAST))
    assert {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
