"""Each uncertainty mode's behaviour (m4depthu.uncertainty_representation) against hand-computed
values, and the training configuration taking the mode from the loss alone."""

from __future__ import annotations

import math

import pytest
import torch
from hydra.errors import ConfigCompositionException, InstantiationException

from m4depthu.calibration import DepthErrorModel
from m4depthu.geometry.parallax import (
    PreviousParallax,
    VirtualCamera,
    parallax_to_depth,
    previous_depth_to_parallax,
)
from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss
from m4depthu.model.network import M4DepthU
from m4depthu.training.module import M4DepthULitModule
from m4depthu.training.run import build_module
from m4depthu.uncertainty_mode import UncertaintyMode
from m4depthu.uncertainty_representation import (
    REPRESENTATIONS,
    ProbabilisticUncertainty,
    RelativeUncertainty,
)
from tests.helpers import compose_train

RELATIVE, PROBABILISTIC = UncertaintyMode.RELATIVE.representation, UncertaintyMode.PROBABILISTIC.representation
# A 2-level network of 8 channels, so that building the module stays fast.
SMALL_NET = ("model.net.levels=2", "+model.net.encoder_channels=[8,8]")


def t(*values: float) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64).view(1, 1, 1, -1)


def close(actual: torch.Tensor, *expected: float) -> None:
    torch.testing.assert_close(actual, t(*expected), rtol=1e-12, atol=1e-12)


# One pixel of a virtual camera: s = |delta| = 2 px m, z_V = 1, tz = 0.5 m, so a parallax of 0.5 px
# is at z = (s / rho - tz) / z_V = 3.5 m, with a = s / z_V = 2 and c = -tz / z_V = -0.5.
CAMERA = VirtualCamera(
    i_v=t(0.0),
    j_v=t(0.0),
    z_v=t(1.0),
    delta_x=t(2.0),
    delta_y=t(0.0),
    s=t(2.0),
    tz=torch.full((1, 1, 1, 1), 0.5, dtype=torch.float64),
)


def test_every_mode_has_its_representation_with_its_names():
    assert set(REPRESENTATIONS) == set(UncertaintyMode)
    assert isinstance(RELATIVE, RelativeUncertainty) and isinstance(PROBABILISTIC, ProbabilisticUncertainty)
    assert RELATIVE.mode is UncertaintyMode.RELATIVE and PROBABILISTIC.mode is UncertaintyMode.PROBABILISTIC
    assert (RELATIVE.evaluated_key, RELATIVE.method_label) == ("rel_uncertainty_depth", "M4Depth+U_rho")
    assert (PROBABILISTIC.evaluated_key, PROBABILISTIC.method_label) == ("uncertainty_depth", "M4Depth+U_z")
    assert UncertaintyMode.RELATIVE.unit == RELATIVE.unit == "Δz, relative [–]"


def test_relative_depth_estimate_carries_the_relative_parallax_uncertainty_through_z_equals_a_over_rho_plus_c():
    # Delta z = Delta rho (1 - c / z) = 0.1 (1 + 0.5 / 3.5) = 0.8 / 7
    estimate = RELATIVE.depth_estimate(t(0.5), t(0.1), CAMERA)
    close(estimate.depth, 3.5)
    close(estimate.rel_uncertainty_depth, 0.8 / 7)
    close(estimate.uncertainty_depth, 0.4)
    close(estimate.accuracy_depth, 1 / (1 + 0.8 / 7))


def test_probabilistic_depth_estimate_scales_the_inverse_parallax_deviation_by_a():
    # sigma_z = a sigma_zeta = 2 x 0.05 = 0.1 m
    estimate = PROBABILISTIC.depth_estimate(t(0.5), t(0.05), CAMERA)
    close(estimate.depth, 3.5)
    close(estimate.uncertainty_depth, 0.1)
    close(estimate.rel_uncertainty_depth, 0.1 / 3.5)
    close(estimate.accuracy_depth, 1 / (1 + 0.1 / 3.5))


def test_the_geometry_entry_point_converts_as_the_mode_says():
    rotation = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    motion = (rotation, torch.tensor([[0.2, 0.1, 0.5]]), torch.tensor([[4.0, 4.0]]), torch.tensor([[2.0, 2.0]]))
    para, u = torch.rand(1, 1, 4, 4) + 0.5, torch.rand(1, 1, 4, 4) * 0.2
    relative = parallax_to_depth(para, u, *motion, mode="relative")
    probabilistic = parallax_to_depth(para, u, *motion, mode=UncertaintyMode.PROBABILISTIC)
    assert torch.equal(relative.depth, probabilistic.depth)
    assert not torch.equal(relative.uncertainty_depth, probabilistic.uncertainty_depth)
    with pytest.raises(ValueError, match=r"uncertainty_mode='laplace'; expected one of"):
        parallax_to_depth(para, u, *motion, mode="laplace")


def test_decoder_outputs_and_temporal_scaling_of_each_mode():
    # relative: the head's sigma_rho = 0.4 px on rho = 2 px is Delta rho = 0.2, which the conversion takes
    rel, conversion = RELATIVE.decoder_uncertainties(t(2.0), t(0.4))
    close(rel, 0.2)
    close(conversion, 0.2)
    # probabilistic: the head's sigma_zeta = 0.4 is the conversion input; sigma_zeta rho = 0.8 is relative
    rel, conversion = PROBABILISTIC.decoder_uncertainties(t(2.0), t(0.4))
    close(rel, 0.8)
    close(conversion, 0.4)
    assert RELATIVE.temporal_uncertainty_scale(0.25) == 1.0 and PROBABILISTIC.temporal_uncertainty_scale(0.25) == 0.25


def test_previous_depth_uncertainty_as_parallax_uncertainty():
    # z = 4 m, tz = 1 m, s = 6: rho = 6 / 3 = 2 px; z (1 + Delta z) = 5 m has rho' = 6 / 4 = 1.5 px
    previous = PreviousParallax(t(2.0), t(6.0), t(4.0), torch.ones(1, 1, 1, 1, dtype=torch.float64))
    prior = RELATIVE.previous_parallax(previous, t(0.25))
    close(prior.rel_uncertainty_parallax, 1 / 3)  # |rho / rho' - 1| = |2 / 1.5 - 1|
    close(prior.uncertainty_parallax, 2 / 3)
    close(prior.accuracy_parallax, 0.75)
    assert RELATIVE.recurrent_parallax_uncertainty(prior) is prior.rel_uncertainty_parallax
    prior = PROBABILISTIC.previous_parallax(previous, t(0.6))
    close(prior.uncertainty_parallax, 0.1)  # sigma_zeta = sigma_z / s = 0.6 / 6
    close(prior.rel_uncertainty_parallax, 0.2)  # sigma_zeta rho
    assert PROBABILISTIC.recurrent_parallax_uncertainty(prior) is prior.uncertainty_parallax


def test_previous_depth_to_parallax_builds_the_prior_of_the_mode():
    depth, u = torch.rand(1, 1, 4, 4) * 10 + 2, torch.rand(1, 1, 4, 4) * 0.3
    motion = (torch.tensor([[0.2, 0.1, 0.5]]), torch.tensor([[4.0, 4.0]]), torch.tensor([[2.0, 2.0]]))
    relative = previous_depth_to_parallax(depth, u, *motion, mode="relative")
    probabilistic = previous_depth_to_parallax(depth, u, *motion, mode="probabilistic")
    assert torch.equal(relative.parallax, probabilistic.parallax)
    assert not torch.equal(relative.rel_uncertainty_parallax, probabilistic.rel_uncertainty_parallax)


def test_probabilistic_error_model_is_laplace_on_depth():
    outputs = {
        "depth": t(10.0),
        "uncertainty_depth": t(2.0),
        "rel_uncertainty_para": t(0.3),
        "rel_uncertainty_depth": t(0.3),
    }
    model = DepthErrorModel.from_outputs(outputs, "probabilistic")
    close(model.scale, 2.0)
    close(model.offset, 0.0)
    close(model.standardized_error(t(13.0)), 1.5)
    lower, upper = model.interval(1 - math.exp(-1))  # half-width k = 1
    close(lower, 8.0)
    close(upper, 12.0)
    close(model.negative_log_likelihood(t(13.0)), math.log(2) + math.log(2) + 1.5)


def test_relative_error_model_is_laplace_on_parallax():
    # z_hat = 10 m, r = 0.1 and Delta z = r d_hat / z_hat = 0.08: d_hat = 8 m, offset c = 2 m
    outputs = {
        "depth": t(10.0),
        "rel_uncertainty_para": t(0.1),
        "rel_uncertainty_depth": t(0.08),
        "uncertainty_depth": t(0.8),
    }
    model = DepthErrorModel.from_outputs(outputs, "relative")
    close(model.scale, 0.1)
    close(model.offset, 2.0)
    close(model.standardized_error(t(6.0)), 10.0)  # (d_hat / d_gt - 1) / r = (8 / 4 - 1) / 0.1
    lower, upper = model.interval(1 - math.exp(-1))
    close(lower, 2 + 8 / 1.1)
    close(upper, 2 + 8 / 0.9)
    close(model.negative_log_likelihood(t(6.0)), math.log(2) + math.log(0.1) + 10 - math.log(8) + 2 * math.log(4))
    # the parallax interval reaching 0 has no upper depth bound
    assert math.isinf(model.scaled(20.0).interval(1 - math.exp(-1))[1].item())


# ------------------------------------------------------------------------ the mode comes from the loss
@pytest.mark.parametrize("loss, mode", [("urho", "relative"), ("uz", "probabilistic")])
def test_the_training_network_takes_the_loss_mode(tmp_path, loss, mode):
    cfg = compose_train(tmp_path, f"loss={loss}", *SMALL_NET)
    assert "uncertainty_mode" not in cfg.model.net
    module = build_module(cfg)
    assert module.net.uncertainty_mode == module.loss.uncertainty_mode == cfg.loss.uncertainty_mode == mode
    assert module.net.config.levels == 2


def test_a_model_mode_on_the_command_line_is_refused(tmp_path):
    with pytest.raises(ConfigCompositionException, match="model.net.uncertainty_mode") as error:
        compose_train(tmp_path, "loss=uz", "model.net.uncertainty_mode=relative")
    assert "not in struct" in str(error.value.__cause__)
    # added with +: built as told, then refused, naming the loss switch
    cfg = compose_train(tmp_path, "loss=uz", "+model.net.uncertainty_mode=relative", *SMALL_NET)
    with pytest.raises(
        InstantiationException,
        match=r"ProbabilisticDepthLoss trains the 'probabilistic' .* built in 'relative' mode.*loss=uz",
    ):
        build_module(cfg)
    agreeing = compose_train(tmp_path, "loss=uz", "+model.net.uncertainty_mode=probabilistic", *SMALL_NET)
    assert build_module(agreeing).net.uncertainty_mode == "probabilistic"


def test_the_network_is_built_as_before_from_the_same_seed(tmp_path):
    """The partial network is built first thing in the module: same initial weights as a network
    built directly after seeding."""
    cfg = compose_train(tmp_path, "loss=uz", *SMALL_NET)
    torch.manual_seed(5)
    module = build_module(cfg)
    torch.manual_seed(5)
    # zero_init_heads: the default run's recipe zeroes the heads' last convs (schedule/synthetic.yaml).
    direct = M4DepthU(levels=2, encoder_channels=[8, 8], uncertainty_mode="probabilistic", zero_init_heads=True)
    assert module.net.config == direct.config
    for (name, a), (_, b) in zip(module.net.state_dict().items(), direct.state_dict().items()):
        assert torch.equal(a, b), name


def test_a_python_pairing_of_different_modes_is_refused():
    def optimizer(params):
        return torch.optim.Adam(params)

    with pytest.raises(
        ValueError,
        match=r"RelativeParallaxLoss trains the 'relative' uncertainty mode but the network is built in "
        r"'probabilistic'",
    ):
        M4DepthULitModule(
            M4DepthU(levels=2, encoder_channels=[8, 8], uncertainty_mode="probabilistic"),
            RelativeParallaxLoss(),
            optimizer,
        )
    module = M4DepthULitModule(
        M4DepthU(levels=2, encoder_channels=[8, 8], uncertainty_mode="probabilistic"),
        ProbabilisticDepthLoss(),
        optimizer,
    )
    assert module.net.uncertainty_mode == "probabilistic"
