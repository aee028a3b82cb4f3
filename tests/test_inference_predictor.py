"""Predictor: same maps as the evaluation path, resizing/intrinsics scaling, trajectory state."""

import functools

import cv2
import numpy as np
import pytest
import torch

from m4depthu.geometry import resize_bilinear, resize_nearest, rotation_matrix_to_quaternion
from m4depthu.inference import Predictor
from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import CheckpointError, save_network
from m4depthu.poses.rigid import make_pose, quaternion_to_matrix
from tests import helpers

SIZE = (64, 64)


@functools.lru_cache(maxsize=None)
def tiny_net(mode: str = "relative") -> M4DepthU:
    """A small random network (built once: initialisation takes ~1 s; Predictor does not modify it)."""
    return helpers.tiny_net(4, mode)


def frames(count: int, height: int, width: int) -> list[np.ndarray]:
    """Smooth moving uint8 RGB frames (H, W, 3)."""
    y, x = np.mgrid[:height, :width].astype(np.float64)
    out = []
    for t in range(count):
        channels = [
            127 + 110 * np.sin(0.15 * (x + 2 * t) * (1 + 0.2 * c) + 0.09 * y) * np.cos(0.07 * y - 0.5 * c)
            for c in range(3)
        ]
        out.append(np.round(np.stack(channels, -1)).astype(np.uint8))
    return out


def trajectory(count: int) -> np.ndarray:
    """World-from-camera poses: forward motion with a slow turn."""
    poses = []
    for t in range(count):
        q = np.array([1.0, 0.01 * t, 0.03 * t, -0.005 * t])
        poses.append(make_pose(quaternion_to_matrix(q / np.linalg.norm(q)), [0.05 * t, -0.02 * t, 0.4 * t]))
    return np.stack(poses)


def evaluation_path(net, images, poses, intrinsics, size):
    """What evaluation does: resize with the TF2 bilinear, scale intrinsics, motions in float64."""
    fx, fy, cx, cy = intrinsics
    state, results = None, []
    for t, image in enumerate(images):
        h0, w0 = image.shape[:2]
        x = torch.from_numpy(image.astype(np.float32)).permute(2, 0, 1)[None] / 255.0
        x = resize_bilinear(x, size)
        sx, sy = size[1] / w0, size[0] / h0
        focal = torch.tensor([[fx * sx, fy * sy]], dtype=torch.float32)
        principal = torch.tensor([[cx * sx, cy * sy]], dtype=torch.float32)
        if t == 0:
            q, tr = torch.tensor([[1.0, 0, 0, 0]]), torch.zeros(1, 3)
        else:
            rel = torch.from_numpy(np.linalg.inv(poses[t - 1]) @ poses[t])
            q = rotation_matrix_to_quaternion(rel[:3, :3]).float()[None]
            tr = rel[:3, 3].float()[None]
        with torch.no_grad():
            out, state = net.step(x, q, tr, focal, principal, t == 0, state)
        results.append(out)
    return results


def test_predictor_equals_the_evaluation_path():
    net = tiny_net()
    images, poses = frames(4, 96, 128), trajectory(4)
    intrinsics = (90.0, 88.0, 63.0, 49.0)
    expected = evaluation_path(net, images, poses, intrinsics, SIZE)
    predictor = Predictor(net, input_size=SIZE)
    for t, (image, pose) in enumerate(zip(images, poses)):
        result = predictor.step(image, intrinsics, pose=pose)
        assert result.valid == (t > 0) and result.frame_index == t
        for key, value in expected[t].items():
            torch.testing.assert_close(result.outputs[key], value, rtol=1e-6, atol=1e-7, msg=f"frame {t} {key}")
        assert result.depth.shape == (96, 128) and result.depth.dtype == np.float32
        back = resize_nearest(expected[t]["depth"], (96, 128))[0, 0].numpy()
        np.testing.assert_array_equal(result.depth, back)
        np.testing.assert_array_equal(
            result.rel_uncertainty, resize_nearest(expected[t]["rel_uncertainty_depth"], (96, 128))[0, 0].numpy()
        )
        np.testing.assert_array_equal(
            result.uncertainty, resize_nearest(expected[t]["uncertainty_depth"], (96, 128))[0, 0].numpy()
        )


def test_relative_motion_input_equals_pose_input():
    net = tiny_net("probabilistic")
    images, poses = frames(3, 64, 64), trajectory(3)
    a, b = Predictor(net, input_size=SIZE), Predictor(net, input_size=SIZE)
    for t, (image, pose) in enumerate(zip(images, poses)):
        from_pose = a.step(image, (50, 50, 32, 32), pose=pose)
        rel = np.linalg.inv(poses[t - 1]) @ pose if t else np.eye(4)
        q = rotation_matrix_to_quaternion(torch.from_numpy(rel[:3, :3])).numpy()
        from_motion = b.step(image, np.array([[50, 0, 32], [0, 50, 32], [0, 0, 1]]), rotation=q, translation=rel[:3, 3])
        np.testing.assert_allclose(from_pose.depth, from_motion.depth, rtol=1e-6)
        np.testing.assert_allclose(from_pose.uncertainty, from_motion.uncertainty, rtol=1e-6)


def test_image_resize_matches_opencv_and_intrinsics_scale():
    predictor = Predictor(tiny_net(), input_size=SIZE)
    image = frames(1, 96, 128)[0]
    tensor, focal, principal = predictor.prepare(image, (100.0, 90.0, 64.0, 48.0))
    reference = cv2.resize(image.astype(np.float32) / 255.0, (64, 64), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(tensor[0].permute(1, 2, 0).numpy(), reference, atol=2e-6)
    torch.testing.assert_close(focal, torch.tensor([[50.0, 60.0]]))
    torch.testing.assert_close(principal, torch.tensor([[32.0, 32.0]]))


def test_full_size_image_equals_pre_resized_image():
    """A 128x128 image with f = 128 gives the maps of its exact 2x2-average 64x64 with f = 64."""
    net = tiny_net()
    big = [f.astype(np.float32) / 255.0 for f in frames(3, 128, 128)]
    small = [f.reshape(64, 2, 64, 2, 3).mean(axis=(1, 3)) for f in big]  # = TF2 bilinear for x1/2
    poses = trajectory(3)
    p_big, p_small = Predictor(net, input_size=SIZE), Predictor(net, input_size=SIZE)
    for t in range(3):
        r_big = p_big.step(big[t], (128.0, 128.0, 64.0, 64.0), pose=poses[t])
        r_small = p_small.step(small[t], (64.0, 64.0, 32.0, 32.0), pose=poses[t])
        torch.testing.assert_close(r_big.outputs["depth"], r_small.outputs["depth"], rtol=1e-4, atol=1e-6)
        assert r_big.depth.shape == (128, 128) and r_small.depth.shape == (64, 64)
        np.testing.assert_array_equal(r_big.depth[::2, ::2], r_big.depth[1::2, 1::2])  # nearest x2 blocks
        np.testing.assert_allclose(r_big.depth[::2, ::2], r_small.depth, rtol=1e-4, atol=1e-6)
    # the intrinsics matter: unscaled focal lengths give other maps
    wrong = Predictor(net, input_size=SIZE)
    for t in range(3):
        r_wrong = wrong.step(small[t], (128.0, 128.0, 32.0, 32.0), pose=poses[t])
    assert not np.allclose(r_wrong.depth, r_small.depth, rtol=1e-2)


def test_first_frame_is_flagged_and_reset_starts_a_new_trajectory():
    predictor = Predictor(tiny_net(), input_size=SIZE)
    images, poses = frames(3, 64, 64), trajectory(3)
    first = predictor.step(images[0], (50, 50, 32, 32), pose=poses[0])
    assert not first.valid
    np.testing.assert_array_equal(first.depth, 1000.0)
    np.testing.assert_array_equal(first.rel_uncertainty, 1.0)
    second = predictor.step(images[1], (50, 50, 32, 32), pose=poses[1])
    assert second.valid and second.frame_index == 1 and np.all(second.depth < 1000.0)
    predictor.reset()
    again = predictor.step(images[2], (50, 50, 32, 32), pose=poses[2])
    assert not again.valid and again.frame_index == 0
    assert predictor.step(images[0], (50, 50, 32, 32), pose=poses[0], new_trajectory=True).valid is False


def test_output_interpolation_and_odd_sizes():
    net = tiny_net()
    images = frames(2, 50, 70)
    for mode in ("nearest", "bilinear"):
        predictor = Predictor(net, input_size=SIZE, output_interpolation=mode)
        predictor.step(images[0], (40, 40, 35, 25))
        result = predictor.step(images[1], (40, 40, 35, 25), rotation=[1, 0, 0, 0], translation=[0, 0, 0.3])
        network = result.outputs["depth"][0, 0].numpy()
        assert result.depth.shape == (50, 70)
        if mode == "nearest":
            assert np.isin(result.depth, network).all()
        else:
            # Bilinear blends stay within the network's range (up to float32 rounding of the weights).
            slack = 1e-6 * float(np.abs(network).max())
            assert network.min() - slack <= result.depth.min() and result.depth.max() <= network.max() + slack
            assert not np.isin(result.depth, network).all()


def test_tensor_images_and_checkpoint_input_size(tmp_path):
    net = tiny_net()
    path = tmp_path / "net.ckpt"
    save_network(net, path, extra={"input_size": [64, 64]})
    predictor = Predictor.from_checkpoint(path)
    assert predictor.input_size == (64, 64)
    assert Predictor(predictor.net, input_size=(32, 48)).input_size == (32, 48)
    image = frames(1, 64, 64)[0]
    a = predictor.step(image, (50, 50, 32, 32))
    b = predictor.step(torch.from_numpy(image).permute(2, 0, 1), (50, 50, 32, 32), new_trajectory=True)
    np.testing.assert_array_equal(a.outputs["para"].numpy(), b.outputs["para"].numpy())
    save_network(net, tmp_path / "plain.ckpt")
    assert Predictor.from_checkpoint(tmp_path / "plain.ckpt").input_size == (384, 384)
    assert Predictor.from_checkpoint(path, device="auto").device.type in ("cpu", "cuda")  # "auto" as everywhere else
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        Predictor.from_checkpoint(tmp_path / "missing.ckpt")


def test_predictor_errors():
    net = tiny_net()
    with pytest.raises(ValueError, match="multiples of 2\\^levels = 16"):
        Predictor(net, input_size=(60, 64))
    with pytest.raises(ValueError, match="output_interpolation"):
        Predictor(net, input_size=SIZE, output_interpolation="cubic")
    predictor = Predictor(net, input_size=SIZE)
    image = frames(1, 64, 64)[0]
    with pytest.raises(ValueError, match="intrinsics must be"):
        predictor.step(image, (50, 50, 32))
    with pytest.raises(ValueError, match=r"must be \(H, W, 3\) RGB"):
        predictor.step(image[..., 0], (50, 50, 32, 32))
    predictor.step(image, (50, 50, 32, 32), pose=np.eye(4))
    with pytest.raises(ValueError, match="need the motion"):
        predictor.step(image, (50, 50, 32, 32))
    with pytest.raises(ValueError, match="not both"):
        predictor.step(image, (50, 50, 32, 32), pose=np.eye(4), rotation=[1, 0, 0, 0], translation=[0, 0, 1])
    with pytest.raises(ValueError, match="unit quaternion"):
        predictor.step(image, (50, 50, 32, 32), rotation=[2, 0, 0, 0], translation=[0, 0, 1])
    predictor.step(image, (50, 50, 32, 32), rotation=[1, 0, 0, 0], translation=[0, 0, 1])
    with pytest.raises(ValueError, match="relative motions so far"):
        predictor.step(image, (50, 50, 32, 32), pose=np.eye(4))


# --- unobservable and non-finite frames --------------------------------------------------------

K64 = (40.0, 40.0, 32.0, 32.0)


def _maps(result):
    return result.depth, result.uncertainty, result.rel_uncertainty


def test_a_camera_that_does_not_translate_gets_no_estimate_and_the_motion_is_carried_over():
    images, poses = frames(5, *SIZE), trajectory(5)
    hover = Predictor(tiny_net(), input_size=SIZE)
    first = hover.step(images[0], K64, pose=poses[0])
    assert first.status == "first_frame" and not first.valid
    for image in images[1:4]:  # the same pose, again and again: no parallax at all
        still = hover.step(image, K64, pose=poses[0])
        assert (still.status, still.valid, still.outputs) == ("no_translation", False, {})
        assert not still.depth.any() and still.depth.shape == SIZE
    moved = hover.step(images[4], K64, pose=poses[4])
    direct = Predictor(tiny_net(), input_size=SIZE)
    direct.step(images[0], K64, pose=poses[0])
    expected = direct.step(images[4], K64, pose=poses[4])
    assert moved.status == "ok" and moved.valid and moved.frame_index == 4
    for a, b in zip(_maps(moved), _maps(expected)):
        np.testing.assert_array_equal(a, b)  # as if the hovering frames had never been seen


def test_relative_motions_of_skipped_frames_are_composed():
    images, poses = frames(3, *SIZE), trajectory(3)
    q = lambda pose: rotation_matrix_to_quaternion(torch.from_numpy(pose[:3, :3])).numpy()  # noqa: E731
    creep = np.linalg.inv(poses[0]) @ poses[0] @ make_pose(quaternion_to_matrix(q(poses[1])), [2e-4, 0.0, 3e-4])
    rest = np.linalg.inv(creep) @ poses[2]  # from the creeping frame to frame 2
    skipping = Predictor(tiny_net(), input_size=SIZE)
    skipping.step(images[0], K64)
    assert skipping.step(images[1], K64, rotation=q(creep), translation=creep[:3, 3]).status == "no_translation"
    got = skipping.step(images[2], K64, rotation=q(rest), translation=rest[:3, 3])
    total = creep @ rest
    direct = Predictor(tiny_net(), input_size=SIZE)
    direct.step(images[0], K64)
    expected = direct.step(images[2], K64, rotation=q(total), translation=total[:3, 3])
    assert got.status == "ok"
    for a, b in zip(_maps(got), _maps(expected)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="min_translation"):
        Predictor(tiny_net(), input_size=SIZE, min_translation=float("nan"))


@pytest.mark.parametrize(
    "motion, message",
    [
        ({"rotation": [float("nan"), 0, 0, 0], "translation": [0, 0, 1]}, "finite unit quaternion"),
        ({"rotation": [1, 0, 0, 0], "translation": [0, float("inf"), 1]}, "3 finite numbers"),
        ({"pose": np.diag([2.0, 2.0, 2.0, 1.0])}, "not a rigid transform"),
        ({"pose": np.full((4, 4), np.nan)}, "NaN"),
    ],
)
def test_non_finite_or_non_rigid_motion_is_rejected(motion, message):
    predictor = Predictor(tiny_net(), input_size=SIZE)
    predictor.step(frames(1, *SIZE)[0], K64, pose=np.eye(4) if "pose" in motion else None)
    with pytest.raises(ValueError, match=message):
        predictor.step(frames(1, *SIZE)[0], K64, **motion)


def test_non_finite_images_are_rejected():
    predictor = Predictor(tiny_net(), input_size=SIZE)
    image = frames(1, *SIZE)[0].astype(np.float32) / 255.0
    image[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        predictor.step(image, K64)
    with pytest.raises(ValueError, match="NaN or inf"):
        predictor.step(torch.from_numpy(image).permute(2, 0, 1), K64)


def test_a_frame_with_non_finite_outputs_does_not_enter_the_state(monkeypatch):
    images, poses = frames(3, *SIZE), trajectory(3)
    net = tiny_net()
    predictor = Predictor(net, input_size=SIZE)
    predictor.step(images[0], K64, pose=poses[0])
    real_step = net.step

    def poisoned(*args, **kwargs):
        outputs, state = real_step(*args, **kwargs)
        outputs = dict(outputs, depth=outputs["depth"].clone().fill_(float("nan")))
        return outputs, state

    monkeypatch.setattr(net, "step", poisoned)
    bad = predictor.step(images[1], K64, pose=poses[1])
    assert (bad.status, bad.valid) == ("non_finite_output", False)
    monkeypatch.setattr(net, "step", real_step)
    after = predictor.step(images[2], K64, pose=poses[2])
    direct = Predictor(net, input_size=SIZE)
    direct.step(images[0], K64, pose=poses[0])
    expected = direct.step(images[2], K64, pose=poses[2])
    assert after.status == "ok"
    for a, b in zip(_maps(after), _maps(expected)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mode", ["relative", "probabilistic"])
def test_predictions_carry_the_error_models_interval_and_apply_a_stored_calibration(mode, tmp_path):
    from m4depthu.calibration import DepthErrorModel, UncertaintyCalibration
    from m4depthu.model.checkpoint import write_calibrated_checkpoint

    net = tiny_net(mode)
    images, poses = frames(3, 96, 128), trajectory(3)
    intrinsics = (90.0, 88.0, 63.0, 49.0)
    expected = evaluation_path(net, images, poses, intrinsics, SIZE)
    predictor = Predictor(net, input_size=SIZE, interval_coverage=0.68)
    results = [predictor.step(image, intrinsics, pose=pose) for image, pose in zip(images, poses)]
    result = results[2]
    assert result.interval_coverage == 0.68
    maps = {k: resize_nearest(v.double(), (96, 128)) for k, v in expected[2].items()}
    lower, upper = DepthErrorModel.from_outputs(maps, mode).interval(0.68)
    np.testing.assert_allclose(result.depth_lower, lower[0, 0].numpy(), rtol=1e-6)
    np.testing.assert_allclose(result.depth_upper, upper[0, 0].numpy(), rtol=1e-6)
    finite = np.isfinite(result.depth_upper)
    assert np.all(result.depth_lower <= result.depth + 1e-4) and np.all(
        result.depth_upper[finite] >= result.depth[finite] - 1e-4
    )
    # a checkpoint copy with a calibration: same depth, intervals scaled by the stored factor
    source = tmp_path / "net.ckpt"
    save_network(net, source)
    calibrated = write_calibrated_checkpoint(
        source, tmp_path / "net.calibrated.ckpt", UncertaintyCalibration.single_scale(mode, 0.1)
    )
    narrow = Predictor.from_checkpoint(calibrated, input_size=SIZE, interval_coverage=0.68)
    assert narrow.calibrated and not predictor.calibrated
    again = [narrow.step(image, intrinsics, pose=pose) for image, pose in zip(images, poses)][2]
    np.testing.assert_array_equal(again.depth, result.depth)
    np.testing.assert_allclose(again.uncertainty, result.uncertainty * 0.1, rtol=1e-5)
    assert np.all(again.depth_upper - again.depth_lower <= result.depth_upper - result.depth_lower + 1e-4)
    with pytest.raises(ValueError, match="interval_coverage"):
        Predictor(net, input_size=SIZE, interval_coverage=1.0)
