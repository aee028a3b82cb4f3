"""Augmentation (m4depthu.data.augmentation): geometric consistency and colour semantics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from m4depthu.data.augmentation import (
    AugmentationDraw,
    apply_augmentation,
    color_jitter,
    draw_augmentation,
    hsv_to_rgb,
    rgb_to_hsv,
)
from m4depthu.data.base import AugmentationFlags
from m4depthu.geometry.rotation import quaternion_to_rotation_matrix
from m4depthu.geometry.warp import reproject, reprojection_flow

SIZE = 64


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _render(rotation_wc: np.ndarray, centre: np.ndarray, focal, principal):
    """Image (3, H, W) and depth (1, H, W) of a textured tilted plane seen by a camera with
    X_world = R_wc X_cam + centre (world = previous camera frame)."""
    normal = np.array([0.15, -0.25, 1.0])
    normal /= np.linalg.norm(normal)
    offset = 12.0
    v, u = np.mgrid[0:SIZE, 0:SIZE].astype(float)
    ray = np.stack([(u + 0.5 - principal[0]) / focal[0], (v + 0.5 - principal[1]) / focal[1], np.ones_like(u)])
    ray_world = np.einsum("ij,jhw->ihw", rotation_wc, ray)
    s = (offset - normal @ centre) / np.einsum("i,ihw->hw", normal, ray_world)
    point = centre[:, None, None] + s * ray_world
    a, b = point[0], point[1]
    image = np.stack(
        [
            0.5 + 0.4 * np.sin(1.3 * a + 0.4 * b),
            0.5 + 0.4 * np.sin(0.9 * b - 0.7 * a + 1.0),
            0.5 + 0.3 * np.cos(0.6 * a + 1.1 * b),
        ]
    )
    return torch.tensor(image, dtype=torch.float32), torch.tensor(s[None], dtype=torch.float32)


def _scene_sample(focal=(40.0, 40.0), principal=(32.0, 32.0)):
    q = _axis_angle([0.3, -0.5, 0.8], 0.06)
    t = np.array([0.5, -0.35, 0.9])
    rot = quaternion_to_rotation_matrix(torch.tensor(q))[None].numpy()[0]
    prev_image, prev_depth = _render(np.eye(3), np.zeros(3), focal, principal)
    curr_image, curr_depth = _render(rot, t, focal, principal)
    return {
        "image": torch.stack([prev_image, curr_image]),
        "depth": torch.stack([prev_depth, curr_depth]),
        "rotation": torch.tensor(np.stack([[1.0, 0, 0, 0], q]), dtype=torch.float32),
        "translation": torch.tensor(np.stack([np.zeros(3), t]), dtype=torch.float32),
        "focal": torch.tensor(focal, dtype=torch.float32),
        "principal": torch.tensor(principal, dtype=torch.float32),
    }


def _warp_error(sample, rotation=None, translation=None) -> float:
    """Mean |warp(frame 0 → 1) − frame 1| over pixels that land inside frame 0."""
    rotation = sample["rotation"][1:] if rotation is None else rotation
    translation = sample["translation"][1:] if translation is None else translation
    args = (sample["depth"][1:], rotation, translation, sample["focal"][None], sample["principal"][None])
    warped = reproject(sample["image"][:1], *args)
    flow = reprojection_flow(*args)
    rows = torch.arange(SIZE).view(-1, 1) + flow[0, 0]
    cols = torch.arange(SIZE).view(1, -1) + flow[0, 1]
    inside = (rows > 1) & (rows < SIZE - 2) & (cols > 1) & (cols < SIZE - 2)
    assert inside.float().mean() > 0.5
    return float((warped[0] - sample["image"][1]).abs().mean(0)[inside].mean())


GEOMETRIC = {
    "vertical_flip": AugmentationDraw(vertical_flip=True),
    "horizontal_flip": AugmentationDraw(horizontal_flip=True),
    "transpose": AugmentationDraw(transpose=True),
    "all_three": AugmentationDraw(vertical_flip=True, horizontal_flip=True, transpose=True),
}


@pytest.mark.parametrize("name", list(GEOMETRIC))
def test_geometric_augmentation_keeps_warp_consistent(name):
    sample = _scene_sample(principal=(30.0, 35.0) if name != "transpose" else (32.0, 32.0))
    reference = _warp_error(sample)
    assert reference < 0.01  # the scene and the warp agree
    augmented = apply_augmentation(sample, GEOMETRIC[name])
    assert not torch.equal(augmented["image"], sample["image"])
    assert _warp_error(augmented) < 1.5 * reference + 1e-3
    # sensitivity: with the motion left unchanged the warp is clearly worse
    stale = _warp_error(augmented, sample["rotation"][1:], sample["translation"][1:])
    assert stale > 5 * reference + 0.01


def test_flip_updates_principal_point():
    sample = _scene_sample(principal=(30.0, 35.0))
    out = apply_augmentation(sample, AugmentationDraw(vertical_flip=True, horizontal_flip=True))
    np.testing.assert_allclose(out["principal"].numpy(), [SIZE - 30.0, SIZE - 35.0])
    np.testing.assert_allclose(out["rotation"][1].numpy(), sample["rotation"][1].numpy() * [1, -1, -1, 1], atol=1e-7)
    np.testing.assert_allclose(out["translation"][1].numpy(), sample["translation"][1].numpy() * [-1, -1, 1])


def test_transpose_refuses_non_square():
    sample = _scene_sample()
    sample["image"] = sample["image"][..., :40]
    sample["depth"] = sample["depth"][..., :40]
    with pytest.raises(ValueError, match="square"):
        apply_augmentation(sample, AugmentationDraw(transpose=True))


def test_hsv_round_trip_and_hue_rotation():
    rgb = torch.rand(2, 3, 5, 7)
    torch.testing.assert_close(hsv_to_rgb(rgb_to_hsv(rgb)), rgb, atol=1e-5, rtol=0)
    red = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    green = color_jitter(red, AugmentationDraw(color=True, hue=1 / 3))
    torch.testing.assert_close(green, torch.tensor([0.0, 1.0, 0.0]).view(1, 3, 1, 1), atol=1e-5, rtol=0)
    wrapped = color_jitter(red, AugmentationDraw(color=True, hue=-1 / 3))  # negative shift wraps to blue
    torch.testing.assert_close(wrapped, torch.tensor([0.0, 0.0, 1.0]).view(1, 3, 1, 1), atol=1e-5, rtol=0)


def test_brightness_contrast_saturation_inversion_semantics():
    image = torch.rand(3, 3, 8, 8) * 0.5 + 0.25
    identity = AugmentationDraw(color=True)
    torch.testing.assert_close(color_jitter(image, identity), image, atol=1e-5, rtol=0)
    bright = color_jitter(torch.full((1, 3, 2, 2), 0.95), AugmentationDraw(color=True, brightness=0.2))
    torch.testing.assert_close(bright, torch.full((1, 3, 2, 2), 1.15), atol=1e-5, rtol=0)  # no clipping
    contrast = color_jitter(image, AugmentationDraw(color=True, contrast=1.2))
    torch.testing.assert_close(contrast.mean((-2, -1)), image.mean((-2, -1)), atol=1e-5, rtol=0)  # per image & channel
    torch.testing.assert_close(
        contrast - contrast.mean((-2, -1), keepdim=True),
        1.2 * (image - image.mean((-2, -1), keepdim=True)),
        atol=1e-5,
        rtol=0,
    )
    grey = color_jitter(image, AugmentationDraw(color=True, saturation=0.0))
    torch.testing.assert_close(grey, image.max(1, keepdim=True).values.expand_as(image), atol=1e-5, rtol=0)
    inverted = color_jitter(image, AugmentationDraw(color=True, invert=True))
    torch.testing.assert_close(inverted, 1 - image, atol=1e-5, rtol=0)


def test_draws_follow_flags_and_ranges():
    rng = np.random.default_rng(0)
    kitti = AugmentationFlags(color=True)
    draws = [draw_augmentation(kitti, rng, square=False) for _ in range(200)]
    assert not any(d.vertical_flip or d.horizontal_flip or d.transpose or d.invert for d in draws)
    midair = AugmentationFlags(True, True, True, True, True)
    draws = [draw_augmentation(midair, rng, square=True) for _ in range(400)]
    for field in ("vertical_flip", "horizontal_flip", "transpose", "invert"):
        rate = np.mean([getattr(d, field) for d in draws])
        assert 0.4 < rate < 0.6, field
    assert all(
        -0.2 <= d.brightness <= 0.2
        and 0.75 <= d.contrast <= 1.25
        and 0.75 <= d.saturation <= 1.25
        and -0.4 <= d.hue <= 0.4
        for d in draws
    )
    assert not any(draw_augmentation(midair, rng, square=False).transpose for _ in range(50))
    a = draw_augmentation(midair, np.random.default_rng([3, 4]), square=True)
    b = draw_augmentation(midair, np.random.default_rng([3, 4]), square=True)
    assert dataclasses.asdict(a) == dataclasses.asdict(b)


def test_same_colour_draw_for_all_frames():
    frame = torch.rand(1, 3, 6, 6)
    window = frame.expand(4, 3, 6, 6).clone()
    draw = AugmentationDraw(color=True, brightness=0.1, contrast=0.8, saturation=1.2, hue=0.2, invert=True)
    out = color_jitter(window, draw)
    for t in range(1, 4):
        torch.testing.assert_close(out[t], out[0])
