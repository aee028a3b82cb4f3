"""model.net.zero_init_heads: every seed's untrained decoder outputs the same parallax; the heads still learn."""

from __future__ import annotations

import torch

from m4depthu.model import M4DepthU
from tests.test_straight_through_log_clip import _sequence

CHANNELS = (8, 8, 8, 16)


def _net(seed: int, zero_init_heads: bool) -> M4DepthU:
    torch.manual_seed(seed)
    return M4DepthU(levels=4, encoder_channels=CHANNELS, zero_init_heads=zero_init_heads)


def _last_frame(net: M4DepthU) -> list[dict[str, torch.Tensor]]:
    return net(**_sequence())[-1]  # the last frame's levels, finest first


def test_the_untrained_parallax_is_one_level3_pixel_at_every_level_for_every_seed():
    for seed in (0, 81686):
        levels = _last_frame(_net(seed, zero_init_heads=True))
        for number, level in enumerate(levels, start=1):
            scale = 2.0 ** (number - 3)  # DecoderLevel.log_scale: raw 0 -> a parallax of 1/scale level-l pixels
            assert torch.allclose(level["para"], torch.full_like(level["para"], 1.0 / scale))
            assert torch.allclose(level["uncertainty_para"], torch.full_like(level["para"], 1.0 / scale))
            assert torch.equal(level["other"], torch.zeros_like(level["other"]))


def test_off_is_the_reference_initialisation():
    reference, zeroed = _net(3, zero_init_heads=False), _net(3, zero_init_heads=True)
    last = reference.levels[0].refiner.parallax_head[-1]
    assert last.weight.abs().sum() > 0  # He-normal
    seed_dependent = [_last_frame(_net(seed, zero_init_heads=False))[0]["para"] for seed in (0, 81686)]
    assert not torch.allclose(*seed_dependent)
    # Only the heads' last convs differ: the rest draws the same random numbers in the same order.
    for (name, a), (_, b) in zip(reference.state_dict().items(), zeroed.state_dict().items()):
        is_last = any(
            f"{head}.{len(getattr(reference.levels[0].refiner, head)) - 1}." in name
            for head in ("parallax_head", "uncertainty_head")
        )
        if is_last:
            assert torch.count_nonzero(b) == 0, name
        else:
            assert torch.equal(a, b), name


def test_the_zeroed_heads_get_gradients():
    net = _net(0, zero_init_heads=True).train()
    depth = _last_frame(net)[0]["depth"]
    depth.log().mean().backward()
    head = net.levels[0].refiner.parallax_head[-1]
    assert head.weight.grad.abs().sum() > 0
    assert head.bias.grad[0] != 0


def test_the_default_run_starts_from_zeroed_heads_and_the_paper_and_cpu_presets_from_the_reference():
    from tests.helpers import compose_config

    def zeroed(overrides: list[str]) -> bool:
        return compose_config("train", overrides).model.net.zero_init_heads

    assert zeroed([]) is True  # schedule/synthetic.yaml
    assert zeroed(["model.net.zero_init_heads=false"]) is False  # the command line wins
    for reference in (["data=midair"], ["experiment=paper_midair_urho"], ["experiment=cpu_urho"], ["data=kitti"]):
        assert zeroed(reference) is False, reference


def test_the_config_key_reaches_the_network(tmp_path):
    from m4depthu.training.run import build_module
    from tests.helpers import compose_train

    for value in (True, False):
        module = build_module(compose_train(tmp_path, f"model.net.zero_init_heads={str(value).lower()}"))
        assert module.net.config.zero_init_heads is value
        last = module.net.levels[0].refiner.uncertainty_head[-1]
        assert bool(torch.count_nonzero(last.weight) == 0) is value
