"""Every geometry function against the TensorFlow reference's outputs (geometry_golden.npz)."""

import numpy as np
import pytest
import torch

from m4depthu import geometry as G
from m4depthu.model.cost_volumes import parallax_sweeping_cost_volume, spatial_neighbourhood_cost_volume
from m4depthu.model.dinl import domain_invariant_normalize
from m4depthu.model.feature_groups import normalize_feature_groups
from reference.golden import golden, nchw, to_nhwc

REL = dict(rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def g():
    return golden("geometry_golden")


@pytest.fixture(scope="module")
def motion(g):
    t = lambda k: torch.from_numpy(g[k]).float()  # noqa: E731
    return t("rot"), t("trans"), t("cam_f"), t("cam_c")


def test_rotation_matrix(g, motion):
    rot = G.quaternion_to_rotation_matrix(motion[0])
    np.testing.assert_allclose(rot.numpy(), g["rotmat"], **REL)


def test_geometry_takes_the_rotation_as_quaternion_or_matrix(g, motion):
    rot, trans, f, c = motion
    matrix = G.as_rotation_matrix(rot)
    torch.testing.assert_close(matrix, G.quaternion_to_rotation_matrix(rot), rtol=0, atol=0)
    assert G.as_rotation_matrix(matrix) is matrix
    depth = nchw(g["depth"])
    for a, b in zip(G.virtual_camera(6, 8, rot, trans, f, c), G.virtual_camera(6, 8, matrix, trans, f, c)):
        assert torch.equal(a, b)
    assert torch.equal(G.reprojection_flow(depth, rot, trans, f, c), G.reprojection_flow(depth, matrix, trans, f, c))
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\) quaternions.*got shape \(2, 3\)"):
        G.as_rotation_matrix(torch.zeros(2, 3))


def test_depth_to_parallax(g, motion):
    para = G.depth_to_parallax(nchw(g["depth"]), *motion)
    np.testing.assert_allclose(to_nhwc(para), g["d2p_para"], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "mode,prefix,unc_key", [("relative", "p2d_rel", "rel_u"), ("probabilistic", "p2d_inv", "sigma")]
)
def test_parallax_to_depth(g, motion, mode, prefix, unc_key):
    out = G.parallax_to_depth(nchw(g["d2p_para"]), nchw(g[unc_key]), *motion, mode=mode)
    for name in ("depth", "rel_uncertainty_depth", "uncertainty_depth", "accuracy_depth"):
        np.testing.assert_allclose(
            to_nhwc(getattr(out, name)), g[f"{prefix}_{name}"], rtol=2e-5, atol=1e-6, err_msg=name
        )


@pytest.mark.parametrize(
    "mode,prefix,unc_key", [("relative", "pd2p_rel", "rel_u"), ("probabilistic", "pd2p_prob", "sigma")]
)
def test_previous_depth_to_parallax(g, motion, mode, prefix, unc_key):
    rot, trans, f, c = motion
    out = G.previous_depth_to_parallax(nchw(g["depth"]), nchw(g[unc_key]), trans, f, c, mode=mode)
    pairs = {
        "para": out.parallax,
        "rel_uncertainty_para": out.rel_uncertainty_parallax,
        "uncertainty_para": out.uncertainty_parallax,
        "accuracy_para": out.accuracy_parallax,
    }
    for name, value in pairs.items():
        np.testing.assert_allclose(to_nhwc(value), g[f"{prefix}_{name}"], rtol=2e-5, atol=1e-7, err_msg=name)


def test_reproject(g, motion):
    out = G.reproject(nchw(g["fmap"]), nchw(g["depth"]), *motion)
    np.testing.assert_allclose(to_nhwc(out), g["reproject"], rtol=1e-5, atol=1e-5)


def test_dense_image_warp(g):
    out = G.dense_image_warp(nchw(g["fmap"]), nchw(g["flow"]))
    np.testing.assert_allclose(to_nhwc(out), g["warp"], rtol=1e-5, atol=1e-5)


def test_dense_image_warp_adds_flow_and_clamps():
    image = torch.arange(12.0).view(1, 1, 3, 4)
    flow = torch.zeros(1, 2, 3, 4)
    flow[:, 1] = 1.0  # dx = +1: sample the right neighbour
    out = G.dense_image_warp(image, flow)
    expected = torch.tensor([[1, 2, 3, 3], [5, 6, 7, 7], [9, 10, 11, 11]], dtype=torch.float32)
    torch.testing.assert_close(out[0, 0], expected)
    flow[:, 0], flow[:, 1] = 0.5, -10.0  # half a row down, far left -> clamped to column 0
    out = G.dense_image_warp(image, flow)
    torch.testing.assert_close(out[0, 0, :, 0], torch.tensor([2.0, 6.0, 8.0]))


def test_feature_group_normalisation(g):
    for key in ("cv_f1", "cv_f2"):
        out = normalize_feature_groups(nchw(g[key]), groups=2)
        np.testing.assert_allclose(to_nhwc(out), g[f"{key}_norm"], **REL)


def test_pscv(g, motion):
    rot, trans, f, c = motion
    f1, f2 = nchw(g["cv_f1_norm"]), nchw(g["cv_f2_norm"])
    cam = G.virtual_camera(6, 8, rot, trans, f, c)
    out = parallax_sweeping_cost_volume(f1, f2, nchw(g["pscv_para_prior"]), cam, c, groups=2)
    assert out.shape == (2, 18, 6, 8)
    np.testing.assert_allclose(to_nhwc(out), g["pscv"], atol=5e-4)


def test_sncv(g):
    out = spatial_neighbourhood_cost_volume(nchw(g["cv_f1_norm"]), groups=2)
    assert out.shape == (2, 98, 6, 8)
    np.testing.assert_allclose(to_nhwc(out), g["sncv"], atol=5e-4)


def test_dinl(g):
    out = domain_invariant_normalize(nchw(g["dinl_in"]))
    np.testing.assert_allclose(to_nhwc(out), g["dinl_out"], rtol=1e-5, atol=1e-6)


def test_legacy_bilinear_upsampling(g):
    out = G.upsample_legacy_bilinear(nchw(g["resize_in"]), (32, 32))
    np.testing.assert_allclose(to_nhwc(out), g["legacy_bilinear_up_16_to_32"], **REL)
    row = G.upsample_legacy_bilinear(torch.tensor([[[[0.0, 2.0, 4.0]]]]), (1, 6))
    torch.testing.assert_close(row.flatten(), torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0, 4.0]))


@pytest.mark.parametrize("shape", [(2, 7, 1, 1), (3, 4, 2, 3), (1, 1, 5, 8), (2, 3, 16, 16)])
def test_the_x2_legacy_upsampling_equals_the_indexed_formulation_bit_for_bit(shape):
    """The decoder's x2 case skips the index tensors; its values are those of the general path."""
    from m4depthu.geometry.resize import _upsample_legacy_indexed

    x = torch.randn(shape, generator=torch.Generator().manual_seed(0)) * 100
    size = (2 * shape[-2], 2 * shape[-1])
    assert torch.equal(G.upsample_legacy_bilinear(x, size), _upsample_legacy_indexed(x, size))
    # other factors take the general path (3 -> 5 is not x2)
    odd = G.upsample_legacy_bilinear(torch.tensor([[[[0.0, 2.0, 4.0]]]]), (1, 5))
    torch.testing.assert_close(odd.flatten(), torch.tensor([0.0, 1.2, 2.4, 3.6, 4.0]))


def test_tf2_resizes(g):
    x = nchw(g["resize_in"])
    np.testing.assert_allclose(to_nhwc(G.resize_bilinear(x, (4, 4))), g["tf2_bilinear_down_16_to_4"], **REL)
    np.testing.assert_allclose(to_nhwc(G.resize_nearest(x, (8, 8))), g["tf2_nearest_down_16_to_8"], **REL)


def test_sparse_downscale(g):
    values, mask = G.downscale_sparse(nchw(g["sparse_in"]), (4, 4))
    np.testing.assert_allclose(to_nhwc(values), g["sparse_down_16_to_4"], **REL)
    np.testing.assert_array_equal(to_nhwc(mask), g["sparse_down_mask"])


@pytest.mark.parametrize("size,expected", [(384, (0, 1)), (6, (0, 1)), (7, (1, 1)), (1, (1, 1))])
def test_tf_same_padding(size, expected):
    assert G.tf_same_padding_amounts(size, 3, 2) == expected


def test_quaternion_algebra_round_trip():
    torch.manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(64, 4, dtype=torch.float64), dim=-1)
    r = G.quaternion_to_rotation_matrix(q)
    torch.testing.assert_close(r @ r.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(64, 3, 3))
    back = G.rotation_matrix_to_quaternion(r)
    torch.testing.assert_close(back, torch.where(q[:, :1] < 0, -q, q))
    q2 = torch.nn.functional.normalize(torch.randn(64, 4, dtype=torch.float64), dim=-1)
    torch.testing.assert_close(
        G.quaternion_to_rotation_matrix(G.quaternion_multiply(q, q2)), r @ G.quaternion_to_rotation_matrix(q2)
    )
    v = torch.randn(64, 3, dtype=torch.float64)
    torch.testing.assert_close(G.quaternion_rotate(G.quaternion_conjugate(q), G.quaternion_rotate(q, v)), v)


def test_parallax_depth_round_trip():
    torch.manual_seed(1)
    depth = 2 + 40 * torch.rand(3, 1, 10, 12, dtype=torch.float64)
    rot = torch.nn.functional.normalize(torch.tensor([[1, 0.02, -0.01, 0.005]] * 3, dtype=torch.float64), dim=-1)
    trans = torch.tensor([[0.3, -0.1, 1.0], [0.0, 0.0, 2.0], [-1.0, 0.2, 0.1]], dtype=torch.float64)
    f = torch.tensor([[8.0, 8.0]] * 3, dtype=torch.float64)
    c = torch.tensor([[6.0, 5.0]] * 3, dtype=torch.float64)
    para = G.depth_to_parallax(depth, rot, trans, f, c)
    back = G.parallax_to_depth(para, torch.zeros_like(para), rot, trans, f, c).depth
    torch.testing.assert_close(back, depth)


def test_sampling_at_non_finite_positions_does_not_crash():
    image = torch.rand(1, 2, 5, 6)
    rows = torch.tensor([[[float("nan"), float("inf"), -float("inf"), 2.0]]])
    cols = torch.tensor([[[1.0, float("nan"), 3.0, float("inf")]]])
    out = G.bilinear_sample(image, rows, cols)
    assert out.shape == (1, 2, 1, 4) and torch.isfinite(out).all()
    torch.testing.assert_close(out[0, :, 0, 3], image[0, :, 2, 5])
