"""Both losses and their gradients against the reference (model_golden_{relative,probabilistic})."""

import numpy as np
import pytest
import torch

from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss, level_weight
from m4depthu.model import M4DepthU
from m4depthu.model.reference_weights import load_reference_weights
from reference.golden import golden
from reference.inputs import golden_inputs, golden_weights

LOSSES = {"relative": RelativeParallaxLoss, "probabilistic": ProbabilisticDepthLoss}
# golden key -> parameter name (TF kernel layout (kh, kw, C_in, C_out) = ours.permute(2, 3, 1, 0))
GRADIENTS = {
    "grad_enc_s1_l1_kernel": "encoder.conv_s1.0.weight",
    "grad_l1_para_head_kernel": "levels.0.refiner.parallax_head.0.weight",
    "grad_l1_unc_head_kernel": "levels.0.refiner.uncertainty_head.0.weight",
    "grad_l6_para_head_kernel": "levels.5.refiner.parallax_head.0.weight",
    "grad_l6_unc_head_kernel": "levels.5.refiner.uncertainty_head.0.weight",
    "grad_l3_trunk0_bias": "levels.2.refiner.trunk.0.bias",
}

THROUGH_COST_VOLUMES = {"grad_enc_s1_l1_kernel", "grad_l3_trunk0_bias"}


@pytest.fixture(scope="module", params=["relative", "probabilistic"])
def run(request):
    mode = request.param
    model = M4DepthU(uncertainty_mode=mode)
    load_reference_weights(model, golden_weights())
    batch = golden_inputs()
    outputs = model(
        batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"]
    )
    losses = LOSSES[mode](beta=0.05)(outputs, batch)
    losses["loss"].backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters()}
    return mode, losses, grads


@pytest.mark.slow
def test_loss_values(run):
    mode, losses, _ = run
    ref = golden(f"model_golden_{mode}")
    for ours, key in (
        ("loss", "loss_total"),
        ("depth_loss", "loss_depth_term"),
        ("uncertainty_loss", "loss_uncert_term"),
    ):
        np.testing.assert_allclose(losses[ours].item(), ref[key], rtol=2e-4, err_msg=key)


def test_gradients_reach_the_right_layers(run):
    mode, _, grads = run
    ref = golden(f"model_golden_{mode}")
    for key, name in GRADIENTS.items():
        ours = grads[name]
        ours = ours.permute(2, 3, 1, 0).numpy() if ours.ndim == 4 else ours.numpy()
        theirs = ref[key]
        relative_norm = np.linalg.norm(ours - theirs) / np.linalg.norm(theirs)
        correlation = np.corrcoef(ours.ravel(), theirs.ravel())[0, 1]
        if key in THROUGH_COST_VOLUMES:
            # These gradients pass through the reference's float16 cost volumes; our own float16
            # emulation moves them by 8 % / 4 % (docs/fidelity.md), the reference is 10 % / 6 % away.
            assert relative_norm < 0.15 and correlation > 0.99, (key, relative_norm, correlation)
        else:
            assert relative_norm < 5e-3 and correlation > 0.99999, (key, relative_norm, correlation)


def test_level_weights_and_mode_checks():
    assert [level_weight(i) for i in range(6)] == pytest.approx([1.28, 0.64, 0.32, 0.16, 0.08, 0.04])
    with pytest.raises(ValueError, match="relative"):
        ProbabilisticDepthLoss(uncertainty_mode="relative")
    with pytest.raises(ValueError, match="beta"):
        RelativeParallaxLoss(beta=-1)


def test_stop_gradients_of_the_relative_loss():
    """The uncertainty term reaches only sigma: its gradient w.r.t. the parallax is zero."""
    para = torch.full((1, 1, 4, 4), 2.0, requires_grad=True)
    sigma = torch.full((1, 1, 4, 4), 0.5, requires_grad=True)
    loss = RelativeParallaxLoss(beta=0.05)
    frame = {"parallax": torch.full((1, 1, 8, 8), 6.0)}
    term = loss.uncertainty_term({"para": para, "uncertainty_para": sigma}, frame, (4, 4), (8, 8))
    term.backward()
    assert para.grad is None or torch.all(para.grad == 0)
    # |e| = |6 * 4/8 - 2| = 1: d/dsigma (1/sigma + 0.05 log sigma) / 16 pixels, summed back per pixel
    torch.testing.assert_close(sigma.grad, torch.full_like(sigma, (-1 / 0.25 + 0.05 / 0.5) / 16))
    torch.testing.assert_close(term, torch.tensor(1 / 0.5 + 0.05 * np.log(0.5), dtype=torch.float32))
