"""model.net.straight_through_log_clip: the same outputs, and a gradient for a head pushed past its clamp."""

from __future__ import annotations

import torch

from m4depthu.model.level import LOG_CLIP, clamp_log_output
from tests.helpers import tiny_net


def test_the_value_is_the_clamp_and_the_gradient_the_identity():
    raw = torch.tensor([-150000.0, -7.5, -3.25, 0.1, 7.0, 12.0], dtype=torch.float32, requires_grad=True)
    plain = clamp_log_output(raw)
    through = clamp_log_output(raw, straight_through=True)
    assert torch.equal(through, plain)
    assert torch.equal(plain, torch.tensor([-LOG_CLIP, -LOG_CLIP, -3.25, 0.1, LOG_CLIP, LOG_CLIP]))
    (grad_plain,) = torch.autograd.grad(plain.sum(), raw)
    (grad_through,) = torch.autograd.grad(through.sum(), raw)
    assert grad_plain.tolist() == [0.0, 0.0, 1.0, 1.0, 1.0, 0.0]  # torch.clamp passes the bounds themselves
    assert grad_through.tolist() == [1.0] * 6


def _sequence(seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    b, t, size = 1, 3, 64
    translation = torch.zeros(b, t, 3)
    translation[..., 2] = 1.5
    return {
        "image": torch.rand(b, t, 3, size, size, generator=generator),
        "rotation": torch.tensor([1.0, 0.0, 0.0, 0.0]).repeat(b, t, 1),
        "translation": translation,
        "focal": torch.full((b, 2), 32.0),
        "principal": torch.full((b, 2), 32.0),
    }


def _dead_finest_level(net) -> None:
    """Push the finest level's log-parallax far below the clamp, as a diverged seed's were."""
    with torch.no_grad():
        net.levels[0].refiner.parallax_head[-1].bias[0] = -1000.0  # channel 0: the raw log-parallax


def test_a_level_pushed_past_the_clamp_gets_a_gradient_only_with_the_switch():
    grads, depths = {}, {}
    for switch in (False, True):
        net = tiny_net(levels=4)
        net.train()
        _dead_finest_level(net)
        for level in net.levels:
            level.straight_through_log_clip = switch
        outputs = net(**_sequence())
        depth = outputs[-1][0]["depth"]  # last frame, finest level
        depths[switch] = depth.detach()
        depth.log().mean().backward()
        grads[switch] = net.levels[0].refiner.parallax_head[-1].bias.grad[0].item()
    assert torch.equal(depths[False], depths[True])  # the same outputs
    assert grads[False] == 0.0  # the plain clamp: the dead level never comes back
    assert grads[True] != 0.0
