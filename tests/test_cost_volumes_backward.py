"""The hand-written backwards of the SNCV and of the PSCV correlation equal autograd of the plain formulations."""

import pytest
import torch
import torch.nn.functional as F

from m4depthu.geometry.parallax import virtual_camera
from m4depthu.model import M4DepthU
from m4depthu.model.cost_volumes import (
    _group_mean_products,
    _GroupCorrelation,
    _sncv_pre_activation,
    parallax_sweeping_cost_volume,
    spatial_neighbourhood_cost_volume,
)
from m4depthu.model.fast_paths import fast_paths


def _autograd_sncv(features, groups, search_range):
    batch, _, height, width = features.shape
    pre = _sncv_pre_activation(features, groups, search_range)
    return F.leaky_relu(pre, 0.1).reshape(batch, -1, height, width)


@pytest.mark.parametrize(
    "shape,groups,search_range", [((2, 4, 7, 9), 2, 3), ((1, 6, 3, 12), 3, 3), ((1, 2, 5, 5), 1, 1)]
)
def test_sncv_backward_matches_autograd(shape, groups, search_range):
    torch.manual_seed(0)
    features = torch.randn(*shape, dtype=torch.float64, requires_grad=True)
    out = spatial_neighbourhood_cost_volume(features, groups, search_range)
    assert "_SNCVFunction" in type(out.grad_fn.next_functions[0][0]).__name__  # the hand-written backward is used
    reference = _autograd_sncv(features, groups, search_range)
    torch.testing.assert_close(out, reference, rtol=0, atol=0)
    upstream = torch.randn_like(out)
    (grad,) = torch.autograd.grad(out, features, upstream)
    (expected,) = torch.autograd.grad(reference, features, upstream)
    assert grad.abs().max() > 0
    torch.testing.assert_close(grad, expected, rtol=1e-12, atol=1e-12)
    # shape 3 x 12 with r = 3: offsets with |dy| = 3 have no valid window (all-zero maps)


@pytest.mark.slow
def test_sncv_gradcheck():
    torch.manual_seed(2)
    features = torch.randn(1, 2, 4, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f: spatial_neighbourhood_cost_volume(f, 2, 2), (features,))


def test_sncv_backward_float32_and_grad_disabled_path():
    torch.manual_seed(1)
    features = torch.randn(1, 16, 24, 20, requires_grad=True)
    out = spatial_neighbourhood_cost_volume(features, 4)
    upstream = torch.randn_like(out)
    (grad,) = torch.autograd.grad(out, features, upstream)
    (expected,) = torch.autograd.grad(_autograd_sncv(features, 4, 3), features, upstream)
    torch.testing.assert_close(grad, expected, rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        torch.testing.assert_close(spatial_neighbourhood_cost_volume(features, 4), out.detach(), rtol=0, atol=0)


@pytest.mark.parametrize("channels,groups", [(8, 2), (6, 1)])
def test_pscv_correlation_backward_matches_autograd(channels, groups):
    torch.manual_seed(3)
    current = torch.randn(2, channels, 5, 6, dtype=torch.float64, requires_grad=True)
    sampled = torch.randn(2, channels, 9, 5, 6, dtype=torch.float64, requires_grad=True)
    out = _GroupCorrelation.apply(current, sampled, groups)
    reference = _group_mean_products(current.unsqueeze(2), sampled, groups)
    assert out.shape == (2, groups, 9, 5, 6)
    torch.testing.assert_close(out, reference, rtol=0, atol=0)
    upstream = torch.randn_like(out)
    got = torch.autograd.grad(out, (current, sampled), upstream)
    expected = torch.autograd.grad(reference, (current, sampled), upstream)
    for g, e in zip(got, expected):
        assert g.abs().max() > 0
        torch.testing.assert_close(g, e, rtol=1e-12, atol=1e-12)
    assert torch.autograd.gradcheck(
        lambda a, b: _GroupCorrelation.apply(a, b, groups), (current[:1, :, :2, :3], sampled[:1, :, :, :2, :3])
    )


def test_pscv_uses_the_hand_written_backward_when_training():
    torch.manual_seed(4)
    net = M4DepthU(levels=2, encoder_channels=(8, 8))
    features = torch.randn(1, 8, 8, 8, requires_grad=True)
    previous = torch.randn(1, 8, 8, 8, requires_grad=True)
    prior = torch.full((1, 1, 8, 8), 2.0)
    rotation, translation = torch.tensor([[1.0, 0, 0, 0]]), torch.tensor([[0.1, 0.0, 0.5]])
    focal, principal = torch.tensor([[6.0, 6.0]]), torch.tensor([[4.0, 4.0]])
    camera = virtual_camera(8, 8, rotation, translation, focal, principal)
    outputs = {}
    for custom in (True, False):
        with fast_paths(pscv_custom_backward=custom):
            out = parallax_sweeping_cost_volume(features, previous, prior, camera, principal, net.groups[0])
        names = set()
        stack = [out.grad_fn]
        while stack:
            fn = stack.pop()
            if fn is not None:
                names.add(type(fn).__name__)
                stack += [f for f, _ in fn.next_functions]
        assert ("_GroupCorrelationBackward" in names) == custom
        outputs[custom] = (out, torch.autograd.grad(out.square().sum(), (features, previous)))
    torch.testing.assert_close(outputs[True][0], outputs[False][0], rtol=0, atol=0)
    for a, b in zip(outputs[True][1], outputs[False][1]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_dinl_backward_matches_autograd():
    import m4depthu.model.dinl as dinl

    torch.manual_seed(5)
    x = (torch.randn(2, 5, 6, 7, dtype=torch.float64) * 3 + 1).requires_grad_()
    upstream = torch.randn(2, 5, 6, 7, dtype=torch.float64)
    got = {}
    for custom in (True, False):
        with fast_paths(dinl_custom_backward=custom):
            out = dinl.domain_invariant_normalize(x)
            assert ("_DomainInvariantNormalizeBackward" in type(out.grad_fn).__name__) == custom
            got[custom] = (out.detach(), torch.autograd.grad(out, x, upstream)[0])
    torch.testing.assert_close(got[True][0], got[False][0], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(got[True][1], got[False][1], rtol=1e-10, atol=1e-12)
    assert torch.autograd.gradcheck(lambda t: dinl.domain_invariant_normalize(t), (x[:1, :3, :3, :4],))
    # the clamp: a pixel where every channel is 0 after centring gets no gradient through the norm
    flat = torch.zeros(1, 2, 2, 2, dtype=torch.float64)
    flat[0, 0, 0, 0], flat[0, 0, 1, 1] = 1.0, -1.0
    flat.requires_grad_()
    custom_grad = torch.autograd.grad(dinl.domain_invariant_normalize(flat).sum(), flat)[0]
    with fast_paths(dinl_custom_backward=False):
        plain_grad = torch.autograd.grad(dinl.domain_invariant_normalize(flat).sum(), flat)[0]
    torch.testing.assert_close(custom_grad, plain_grad, rtol=1e-10, atol=1e-12)


def test_sncv_backward_with_channels_last_features():
    torch.manual_seed(6)
    base = torch.randn(1, 4, 6, 7, dtype=torch.float64)
    grads = []
    for layout in (torch.contiguous_format, torch.channels_last):
        features = base.contiguous(memory_format=layout).requires_grad_()
        out = spatial_neighbourhood_cost_volume(features, 2, 2)
        grads.append(torch.autograd.grad(out, features, torch.ones_like(out))[0])
    assert grads[0].abs().max() > 0
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-12, atol=1e-12)
