"""The depth term's clip: the reference's hard clip gives a prediction outside [min, max] no
gradient; the opt-in straight-through clip keeps the value and passes the gradient."""

import pytest
import torch

from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss
from tests.helpers import compose_config


def _depth_gradient(loss_class, straight_through: bool, predicted: float) -> tuple[float, float]:
    loss = loss_class(straight_through_clip=straight_through)
    depth = torch.full((1, 1, 4, 4), predicted, requires_grad=True)
    gt = torch.full((1, 1, 4, 4), 20.0)
    value = torch.abs(loss.log_depth(gt) - loss.predicted_log_depth(depth)).mean()
    value.backward()
    return float(value), float(depth.grad.abs().sum())


@pytest.mark.parametrize("loss_class", [RelativeParallaxLoss, ProbabilisticDepthLoss])
def test_hard_clip_kills_the_gradient_beyond_max_depth_and_straight_through_keeps_it(loss_class):
    for predicted in (500.0, 0.001):  # beyond max_depth (200 m) and below min_depth (0.01 m)
        hard_value, hard_grad = _depth_gradient(loss_class, False, predicted)
        st_value, st_grad = _depth_gradient(loss_class, True, predicted)
        assert hard_grad == 0.0
        assert st_value == pytest.approx(hard_value)  # same loss value: the clip still applies
        assert st_grad > 0
    # inside the range both are the plain log-depth L1
    _, hard_grad = _depth_gradient(loss_class, False, 50.0)
    _, st_grad = _depth_gradient(loss_class, True, 50.0)
    assert st_grad == pytest.approx(hard_grad) and hard_grad > 0


def test_straight_through_gradient_points_back_into_the_range():
    loss = RelativeParallaxLoss(straight_through_clip=True)
    depth = torch.tensor([500.0], requires_grad=True)
    torch.abs(loss.log_depth(torch.tensor([20.0])) - loss.predicted_log_depth(depth)).sum().backward()
    assert depth.grad.item() > 0  # gradient descent lowers the far prediction


def test_only_the_synthetic_recipes_use_it():
    """The default run and the CPU presets (its recipe, longer) use it; the paper's recipe does not."""
    for overrides in ([], ["experiment=cpu_urho"], ["experiment=cpu_uz"]):
        cfg = compose_config("train", overrides)
        assert cfg.loss.straight_through_clip is True, overrides
        assert cfg.data.image_size == [64, 64], overrides
    default = compose_config("train")
    assert default.trainer.max_steps == 800 and default.trainer.val_check_interval == 400
    assert default.model.optimizer.lr == 2e-3 and default.model.scheduler.total_steps == 800
    assert compose_config("train", ["experiment=cpu_uz"]).model.optimizer.lr == 1e-3  # the presets' measured lr
    assert compose_config("train", ["experiment=cpu_uz"]).trainer.max_steps == 3000
    assert compose_config("train", ["experiment=cpu_uz"]).model.scheduler.total_steps == 3000  # the decay spans the run
    assert compose_config("train", ["experiment=paper_midair_urho"]).loss.straight_through_clip is False
    assert compose_config("train", ["data=midair"]).loss.straight_through_clip is False
