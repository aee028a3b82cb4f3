"""model.init_weights: a run starts from a checkpoint's network weights, or is refused naming what differs."""

from __future__ import annotations

import pytest
import torch

from m4depthu.model.checkpoint import CheckpointError, save_network
from m4depthu.model.initial_weights import load_initial_weights
from m4depthu.model.network import M4DepthU
from tests.helpers import tiny_net


def test_the_weights_are_copied_into_a_fresh_network(tmp_path):
    source = tiny_net(seed=1)
    save_network(source, tmp_path / "a.ckpt")
    target = tiny_net(seed=2)
    assert any(not torch.equal(target.state_dict()[k], v) for k, v in source.state_dict().items())
    load_initial_weights(target, tmp_path / "a.ckpt")
    for name, value in source.state_dict().items():
        assert torch.equal(target.state_dict()[name], value), name


def test_training_only_keys_may_differ(tmp_path):
    save_network(tiny_net(seed=1), tmp_path / "a.ckpt")
    target = M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16), zero_init_heads=True)
    load_initial_weights(target, tmp_path / "a.ckpt")


@pytest.mark.parametrize(
    ("network", "message"),
    [
        (
            lambda: tiny_net(mode="probabilistic"),
            r"uncertainty_mode 'relative' \(this run: 'probabilistic'\).*loss=urho",
        ),
        (lambda: tiny_net(levels=3), r"levels 4 \(this run: 3\)"),
        (
            lambda: M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16), use_dinl=False),
            r"use_dinl True \(this run: False\)",
        ),
    ],
)
def test_another_network_is_refused_naming_what_differs(tmp_path, network, message):
    save_network(tiny_net(), tmp_path / "a.ckpt")
    with pytest.raises(CheckpointError, match=message) as caught:
        load_initial_weights(network(), tmp_path / "a.ckpt")
    assert "model.init_weights=" in str(caught.value)


def test_a_missing_or_foreign_file_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="model.init_weights=.*not found"):
        load_initial_weights(tiny_net(), tmp_path / "none.ckpt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.ckpt")
    with pytest.raises(CheckpointError, match="not an m4depthu checkpoint"):
        load_initial_weights(tiny_net(), tmp_path / "other.ckpt")
