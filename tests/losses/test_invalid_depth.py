"""Ground truth 0 (no measurement) never reaches a loss term, for dense and sparse ground truth and
both uncertainty modes; where every pixel is valid, the loss is the reference's."""

from __future__ import annotations

import pytest
import torch

from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss

H, W, T, LEVELS = 32, 64, 3, 4


def _outputs(generator: torch.Generator, width: int = W) -> list[list[dict]]:
    """Hand-made multi-level predictions (frames x levels, finest first at H/2 x W/2)."""
    frames = []
    for _ in range(T):
        levels = []
        for level in range(LEVELS):
            size = (H // 2 ** (level + 1), width // 2 ** (level + 1))
            levels.append(
                {
                    "depth": (torch.rand(1, 1, *size, generator=generator) * 4 + 0.5).requires_grad_(),
                    "para": torch.rand(1, 1, *size, generator=generator) * 2,
                    "uncertainty_para": torch.rand(1, 1, *size, generator=generator) + 0.1,
                    "uncertainty_depth": torch.rand(1, 1, *size, generator=generator) + 0.1,
                }
            )
        frames.append(levels)
    return frames


def _batch(generator: torch.Generator) -> dict:
    depth = torch.rand(1, T, 1, H, W, generator=generator) * 3 + 0.3  # 0.3..3.3 m: many below 1 m
    return {
        "depth": depth,
        "rotation": torch.tensor([[1.0, 0.0, 0.0, 0.0]]).repeat(1, T, 1),
        "translation": torch.tensor([[0.05, 0.01, 0.02]]).repeat(1, T, 1),
        "focal": torch.tensor([[40.0, 40.0]]),
        "principal": torch.tensor([[32.0, 16.0]]),
    }


def _right_half(outputs, batch):
    """The same predictions and ground truth restricted to the right half of every map."""
    cropped = [[{k: v[..., v.shape[-1] // 2 :] for k, v in level.items()} for level in frame] for frame in outputs]
    half = dict(batch, depth=batch["depth"][..., W // 2 :], principal=batch["principal"] - torch.tensor([[W / 2, 0.0]]))
    return cropped, half


@pytest.mark.parametrize("loss_class", [RelativeParallaxLoss, ProbabilisticDepthLoss])
@pytest.mark.parametrize("sparse", [False, True])
def test_a_hole_counts_as_if_the_frame_had_no_such_pixels(loss_class, sparse):
    """Left half without ground truth: the loss equals that of the right half alone (every level's
    pixels lie wholly in one half, so a masked mean over the valid half is the right half's mean)."""
    generator = torch.Generator().manual_seed(0)
    outputs, batch = _outputs(generator), _batch(generator)
    holed = dict(batch, depth=batch["depth"].clone())
    holed["depth"][..., : W // 2] = 0.0
    loss = loss_class(sparse_depth=sparse)
    with_holes = loss(outputs, holed)
    alone = loss(*_right_half(outputs, batch))
    for key in ("loss", "depth_loss", "uncertainty_loss"):
        torch.testing.assert_close(with_holes[key], alone[key], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("loss_class", [RelativeParallaxLoss, ProbabilisticDepthLoss])
def test_no_gradient_reaches_a_prediction_whose_ground_truth_is_a_hole(loss_class):
    generator = torch.Generator().manual_seed(1)
    outputs, batch = _outputs(generator), _batch(generator)
    batch["depth"][..., :8, :16] = 0.0  # a 8x16 hole: level 0 (H/2) pixels [:4, :8] see only it
    loss_class()(outputs, batch)["loss"].backward()
    for frame in outputs[1:]:
        grad = frame[0]["depth"].grad
        assert grad[..., :4, :8].abs().max() == 0 and grad[..., 8:, 16:].abs().max() > 0


def test_without_holes_the_dense_loss_is_unchanged_and_sparse_keeps_depths_below_a_metre():
    generator = torch.Generator().manual_seed(2)
    outputs, batch = _outputs(generator), _batch(generator)
    dense = RelativeParallaxLoss()(outputs, batch)
    # the reference's dense path by hand: plain bilinear of the whole frame, mask all ones
    from m4depthu.geometry.resize import resize_bilinear
    from m4depthu.losses.multilevel import level_weight

    expected = torch.zeros(())
    for t in range(1, T):
        gt_log = torch.log(torch.clamp(batch["depth"][:, t], 0.01, 200.0))
        for i, pred in enumerate(outputs[t]):
            target = resize_bilinear(gt_log, tuple(pred["depth"].shape[-2:]))
            error = torch.abs(target - torch.log(torch.clamp(pred["depth"], 0.01, 200.0))).mean()
            expected = expected + level_weight(i) / (T - 1) * error
    torch.testing.assert_close(dense["depth_loss"], expected.detach())
    # sparse blocks average every valid depth, also those below 1 m (a log depth <= 0)
    shallow = dict(batch, depth=torch.full_like(batch["depth"], 0.5))
    sparse = RelativeParallaxLoss(sparse_depth=True)(outputs, shallow)["depth_loss"]
    dense_shallow = RelativeParallaxLoss()(outputs, shallow)["depth_loss"]
    torch.testing.assert_close(sparse, dense_shallow)  # a constant map: block mean == bilinear
