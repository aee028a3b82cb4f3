"""The SNCV's hand-written backward equals autograd of the plain formulation."""

import pytest
import torch
import torch.nn.functional as F

from m4depthu.model.cost_volumes import _sncv_pre_activation, spatial_neighbourhood_cost_volume


def _autograd_sncv(features, groups, search_range):
    batch, _, height, width = features.shape
    pre = _sncv_pre_activation(features, groups, search_range)
    return F.leaky_relu(pre, 0.1).reshape(batch, -1, height, width)


@pytest.mark.parametrize("shape,groups,search_range", [((2, 4, 7, 9), 2, 3), ((1, 6, 3, 12), 3, 3), ((1, 2, 5, 5), 1, 1)])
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
