"""Hand-made cases for the per-image Eigen metrics (evaluation.md §2)."""

import math

import pytest
import torch

from m4depthu.metrics import EigenDepthMetrics, eigen_per_image


def _img(values, h=4, w=4):
    return torch.as_tensor(values, dtype=torch.float32).reshape(1, 1, h, w)


def test_per_image_average_differs_from_pixel_pooling():
    # image A: one valid pixel with AbsRel 1; image B: 16 exact pixels
    gt_a = torch.zeros(1, 1, 4, 4)
    gt_a[0, 0, 0, 0] = 10.0
    est_a = torch.full((1, 1, 4, 4), 20.0)
    gt_b = torch.full((1, 1, 4, 4), 5.0)
    est_b = gt_b.clone()
    m = EigenDepthMetrics()
    m.update(torch.cat([est_a, est_b]), torch.cat([gt_a, gt_b]))
    out = m.compute()
    assert out["AbsRel"].item() == pytest.approx(0.5, rel=1e-6)  # pooled would be 1/17
    assert out["RMSE"].item() == pytest.approx(5.0, rel=1e-6)  # (10 + 0) / 2
    assert out["Delta1"].item() == pytest.approx(0.5)


def test_known_values_single_image():
    gt = _img([2.0, 4.0, 0.0, 8.0], 1, 4)
    est = _img([2.0, 5.0, 123.0, 4.0], 1, 4)
    out_vals, n = eigen_per_image(est, gt)
    eps = 1e-6
    y = torch.tensor([2.0, 4.0, 8.0], dtype=torch.float64)
    e = torch.tensor([2.0, 5.0, 4.0], dtype=torch.float64)
    exp_absrel = ((y - e).abs() / (y + eps)).mean()
    exp_sqrel = ((y - e) ** 2 / (y + eps)).mean()
    exp_rmse = ((y - e) ** 2).mean().sqrt()
    exp_rmselog = ((torch.log(y + eps) - torch.log(e + eps)) ** 2).mean().sqrt()
    ratio = torch.maximum(y / e, e / y)
    exp = [exp_absrel, exp_sqrel, exp_rmse, exp_rmselog] + [(ratio < 1.25**k).double().mean() for k in (1, 2, 3)]
    torch.testing.assert_close(out_vals[0], torch.stack(exp), rtol=1e-12, atol=1e-12)
    assert n[0].tolist() == [3.0] * 7


def test_rmse_log_quirk_drops_gt_below_1m():
    # 8 pixels at gt 0.5 m with a large log error, 8 exact pixels at 10 m
    gt = torch.cat([torch.full((8,), 0.5), torch.full((8,), 10.0)]).reshape(1, 1, 4, 4)
    est = torch.cat([torch.full((8,), 5.0), torch.full((8,), 10.0)]).reshape(1, 1, 4, 4)
    ref = EigenDepthMetrics()
    ref.update(est, gt)
    out = ref.compute()
    assert out["RMSE_log"].item() == pytest.approx(0.0, abs=1e-6)
    assert out["AbsRel"].item() == pytest.approx(0.5 * 9.0, rel=1e-5)  # the 0.5 m pixels count
    fixed = EigenDepthMetrics(rmse_log_mask="valid")
    fixed.update(est, gt)
    expected = math.sqrt(0.5 * math.log(10.0) ** 2)
    assert fixed.compute()["RMSE_log"].item() == pytest.approx(expected, rel=1e-5)


def test_rmse_log_mask_threshold_is_just_above_1m():
    gt = _img([1.0, 1.00001, 3.0, 3.0], 1, 4)
    est = _img([2.0, 2.0, 3.0, 3.0], 1, 4)
    _, n = eigen_per_image(est, gt)
    assert n[0, 3].item() == 3  # gt = 1.0 m excluded, 1.00001 m kept
    assert n[0, 0].item() == 4


def test_empty_image_counts_as_zero():
    gt = torch.zeros(2, 1, 4, 4)
    gt[0] = 10.0
    est = torch.full((2, 1, 4, 4), 12.0)
    ref = EigenDepthMetrics()
    ref.update(est, gt)
    out = ref.compute()
    assert out["num_images"].item() == 2
    assert out["AbsRel"].item() == pytest.approx(0.1, rel=1e-5)  # (0.2 + 0) / 2
    assert out["Delta1"].item() == pytest.approx(0.5)
    skip = EigenDepthMetrics(empty_image="skip")
    skip.update(est, gt)
    out = skip.compute()
    assert out["AbsRel"].item() == pytest.approx(0.2, rel=1e-5)
    assert out["num_images"].item() == 1


def test_masked_pixels_with_zero_estimate_are_ignored():
    gt = _img([0.0, 4.0, 4.0, 4.0], 1, 4)
    est = _img([0.0, 4.0, 4.0, 4.0], 1, 4)  # y/e = 0/0 at the masked pixel
    vals, _ = eigen_per_image(est, gt)
    assert torch.isfinite(vals).all()
    assert vals[0, 4].item() == 1.0


def test_shape_mismatch_message():
    m = EigenDepthMetrics()
    with pytest.raises(ValueError, match=r"\(1, 1, 4, 4\)"):
        m.update(torch.ones(1, 1, 4, 4), torch.ones(1, 1, 4, 5))
    with pytest.raises(ValueError, match="rmse_log_mask"):
        EigenDepthMetrics(rmse_log_mask="bogus")
