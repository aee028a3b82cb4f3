"""UncertaintyMode: one type for the two strategies, and the one loss/network pairing check."""

import json

import pytest
import torch

from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss
from m4depthu.model.network import M4DepthU
from m4depthu.uncertainty_mode import UncertaintyMode, check_pairing


def test_members_are_their_strings_and_carry_their_meaning():
    assert UncertaintyMode.RELATIVE == "relative" and json.dumps(UncertaintyMode.PROBABILISTIC) == '"probabilistic"'
    assert UncertaintyMode.parse("relative").evaluated_key == "rel_uncertainty_depth"
    assert UncertaintyMode.parse("probabilistic").evaluated_key == "uncertainty_depth"
    assert UncertaintyMode.RELATIVE.method_label == "M4Depth+U_rho" and UncertaintyMode.PROBABILISTIC.unit == "σ_z [m]"
    with pytest.raises(
        ValueError, match=r"uncertainty_mode='laplace'; expected one of \['relative', 'probabilistic'\]"
    ):
        UncertaintyMode.parse("laplace")


def test_losses_know_their_mode_and_the_pairing_is_checked_once():
    assert RelativeParallaxLoss().uncertainty_mode is UncertaintyMode.RELATIVE
    assert ProbabilisticDepthLoss().uncertainty_mode is UncertaintyMode.PROBABILISTIC
    assert check_pairing("probabilistic", UncertaintyMode.PROBABILISTIC) is UncertaintyMode.PROBABILISTIC
    with pytest.raises(
        ValueError, match=r"trains the 'relative' uncertainty mode but the network is built in 'probabilistic'"
    ):
        check_pairing(RelativeParallaxLoss().uncertainty_mode, "probabilistic")
    with pytest.raises(
        ValueError,
        match="RelativeParallaxLoss trains the 'relative' uncertainty mode, got uncertainty_mode='probabilistic'",
    ):
        RelativeParallaxLoss(uncertainty_mode="probabilistic")


def test_checkpoint_configs_keep_plain_strings(tmp_path):
    net = M4DepthU(levels=2, uncertainty_mode=UncertaintyMode.PROBABILISTIC)
    torch.save({"config": net.config.to_dict()}, tmp_path / "c.pt")
    loaded = torch.load(tmp_path / "c.pt", weights_only=True)["config"]["uncertainty_mode"]
    assert loaded == "probabilistic" and type(loaded) is str
