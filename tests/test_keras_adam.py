"""Keras' Adam (the reference's optimiser) against hand-computed steps and against torch's Adam."""

from __future__ import annotations

import math

import pytest
import torch

from m4depthu.training.keras_adam import KerasAdam
from m4depthu.training.run import build_module
from tests.helpers import compose_train


def keras_reference(weight: float, grads: list[float], lr=1e-4, b1=0.9, b2=0.999, eps=1e-7) -> list[float]:
    """Scalar Keras Adam written out step by step.

    The formula of docs/training.md, "Keras's Adam is the reference's optimiser".
    """
    m = v = 0.0
    out = []
    for t, g in enumerate(grads, start=1):
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        weight -= lr * math.sqrt(1 - b2**t) / (1 - b1**t) * m / (math.sqrt(v) + eps)
        out.append(weight)
    return out


def run(optimizer_cls, grads, **kwargs):
    w = torch.nn.Parameter(torch.tensor([1.0, -2.0], dtype=torch.float64))
    opt = optimizer_cls([w], **kwargs)
    trace = []
    for g in grads:
        w.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
        trace.append(w.detach().clone())
    return torch.stack(trace), opt


def test_update_equals_hand_computed_steps_including_tiny_gradients():
    grads = [[0.5, 1e-7], [-0.25, 2e-7], [0.125, -1e-7]]
    trace, _ = run(KerasAdam, grads, lr=1e-4, eps=1e-7)
    for i, start in enumerate([1.0, -2.0]):
        expected = keras_reference(start, [g[i] for g in grads])
        torch.testing.assert_close(trace[:, i], torch.tensor(expected, dtype=torch.float64), rtol=0, atol=1e-15)
    # Step 1 by hand for the ~1e-7 gradient: m = 1e-8, sqrt(v) = sqrt(1e-3) * 1e-7,
    # lr_t = 1e-4 * sqrt(1e-3) / 0.1, so the step is lr_t * 1e-8 / (3.162e-9 + 1e-7) = 3.07e-6;
    # torch's Adam(eps=1e-7) would take 1e-3 * 1e-8 / (1e-7 + 1e-7) = 5e-5, 16x more.
    step1 = 1e-4 * math.sqrt(1e-3) / 0.1 * 1e-8 / (math.sqrt(1e-3) * 1e-7 + 1e-7)
    assert trace[0, 1].item() == pytest.approx(-2.0 - step1, abs=1e-16)
    assert step1 == pytest.approx(3.0653e-6, rel=1e-4)


def test_differs_from_torch_adam_with_the_same_eps_and_equals_it_with_the_per_step_eps():
    grads = [[1e-7, 3.0], [2e-7, -1.0], [-1e-7, 0.5], [5e-8, 0.1]]
    keras, _ = run(KerasAdam, grads, eps=1e-7)
    torch_same_eps, _ = run(torch.optim.Adam, grads, lr=1e-4, eps=1e-7)
    # The tiny-gradient parameter moves several times further with torch's Adam ...
    ratio = (torch_same_eps[0, 0] - 1.0) / (keras[0, 0] - 1.0)
    assert ratio > 5.0
    # ... while a large gradient is hardly affected by where eps sits.
    torch.testing.assert_close(keras[:, 1], torch_same_eps[:, 1], rtol=0, atol=1e-9)
    # torch's Adam with eps_t = eps / sqrt(1 - b2^t), re-set each step, is the Keras update.
    w = torch.nn.Parameter(torch.tensor([1.0, -2.0], dtype=torch.float64))
    opt = torch.optim.Adam([w], lr=1e-4)
    for t, g in enumerate(grads, start=1):
        opt.param_groups[0]["eps"] = 1e-7 / math.sqrt(1 - 0.999**t)
        w.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
        torch.testing.assert_close(w.detach(), keras[t - 1], rtol=0, atol=1e-15)


def test_state_dict_round_trip_continues_identically():
    grads = [[0.3, -0.2], [0.1, 0.4], [-0.5, 0.05], [0.2, 0.2]]
    full, _ = run(KerasAdam, grads)
    w = torch.nn.Parameter(torch.tensor([1.0, -2.0], dtype=torch.float64))
    first = KerasAdam([w])
    for g in grads[:2]:
        w.grad = torch.tensor(g, dtype=torch.float64)
        first.step()
    saved = first.state_dict()
    assert int(saved["state"][0]["step"]) == 2
    second = KerasAdam([w])
    second.load_state_dict(saved)
    for g in grads[2:]:
        w.grad = torch.tensor(g, dtype=torch.float64)
        second.step()
    torch.testing.assert_close(w.detach(), full[-1], rtol=0, atol=0)


def test_parameters_with_different_step_counts_and_dtypes_each_follow_their_own_keras_steps():
    """The update is bucketed by (device, dtype, step count): a parameter that missed a step (no
    gradient) must keep its own bias correction, and float32 and float64 tensors their own dtype."""
    grads_a = [0.5, -0.25, 0.125, 1e-7]
    grads_b = [2e-7, None, -1e-7, 0.3]  # no gradient at step 2: its step count falls behind
    a = torch.nn.Parameter(torch.tensor([1.0], dtype=torch.float64))
    b = torch.nn.Parameter(torch.tensor([-2.0], dtype=torch.float64))
    c = torch.nn.Parameter(torch.tensor([0.5, 0.25], dtype=torch.float32))
    opt = KerasAdam([a, b, c], lr=1e-3)
    for ga, gb in zip(grads_a, grads_b):
        a.grad = torch.tensor([ga], dtype=torch.float64)
        b.grad = None if gb is None else torch.tensor([gb], dtype=torch.float64)
        c.grad = torch.tensor([ga, -ga], dtype=torch.float32)
        opt.step()
    assert int(opt.state[a]["step"]) == 4 and int(opt.state[b]["step"]) == 3
    assert a.item() == pytest.approx(keras_reference(1.0, grads_a, lr=1e-3)[-1], abs=1e-15)
    assert b.item() == pytest.approx(
        keras_reference(-2.0, [g for g in grads_b if g is not None], lr=1e-3)[-1], abs=1e-15
    )
    assert c.dtype == torch.float32
    expected_c = [keras_reference(0.5, grads_a, lr=1e-3)[-1], keras_reference(0.25, [-g for g in grads_a], lr=1e-3)[-1]]
    torch.testing.assert_close(c.detach(), torch.tensor(expected_c, dtype=torch.float32), rtol=1e-6, atol=1e-7)


def test_bad_hyperparameters_are_refused():
    w = torch.nn.Parameter(torch.zeros(1))
    with pytest.raises(ValueError, match="lr"):
        KerasAdam([w], lr=0.0)
    with pytest.raises(ValueError, match="betas"):
        KerasAdam([w], betas=(1.0, 0.999))
    with pytest.raises(ValueError, match="eps"):
        KerasAdam([w], eps=-1.0)


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ((), KerasAdam),
        (("experiment=paper_midair_urho",), KerasAdam),
        (("experiment=paper_midair_uz",), KerasAdam),
        (("model/optimizer=adam",), torch.optim.Adam),
    ],
)
@pytest.mark.slow
def test_configs_choose_the_optimizer(tmp_path, overrides, expected):
    cfg = compose_train(tmp_path, *overrides)
    module = build_module(cfg)
    configured = module.configure_optimizers()
    optimizer = configured["optimizer"] if isinstance(configured, dict) else configured
    assert type(optimizer) is expected
    group = optimizer.param_groups[0]
    assert group["eps"] == pytest.approx(1e-7) and tuple(group["betas"]) == (0.9, 0.999)
