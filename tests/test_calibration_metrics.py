"""The error models, calibration metrics and post-hoc calibration maps, against closed forms and
scipy's Laplace distribution (an independent implementation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats

from m4depthu.calibration import CalibrationError, DepthErrorModel, UncertaintyCalibration, laplace_half_width
from m4depthu.calibration.fit import CURVE_LEVELS, fit_calibration, fit_log_scale
from m4depthu.geometry.parallax import parallax_to_depth, virtual_camera
from m4depthu.metrics import SparsificationAuSE
from m4depthu.metrics.calibration import CalibrationMetrics

N = 200_000


def _binomial_tolerance(p: float, n: int) -> float:
    return 4.0 * math.sqrt(p * (1 - p) / n)


def _uz_case(scale_true: float = 1.0, scale_claimed: float = 1.0, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    depth = 5.0 + 60.0 * torch.rand(1, 1, 400, 500, generator=gen, dtype=torch.float64)
    sigma = 0.2 + 2.0 * torch.rand(depth.shape, generator=gen, dtype=torch.float64)
    noise = torch.distributions.Laplace(0.0, 1.0).sample(depth.shape).double()
    gt = depth + scale_true * sigma * noise
    outputs = {"depth": depth.float(), "uncertainty_depth": (scale_claimed * sigma).float()}
    return outputs, gt.float(), (gt > 0.01) & (gt < 80)


def test_laplace_half_width_closed_form():
    assert laplace_half_width(0.5) == pytest.approx(math.log(2))
    assert laplace_half_width(0.95) == pytest.approx(-math.log(0.05))
    for p in (0.3, 0.68, 0.9):
        assert stats.laplace.interval(p)[1] == pytest.approx(laplace_half_width(p))
    with pytest.raises(ValueError, match="coverage"):
        laplace_half_width(1.0)


def test_uz_calibrated_sample_has_nominal_coverage_and_scipy_nll():
    torch.manual_seed(0)
    outputs, gt, valid = _uz_case()
    metric = CalibrationMetrics("probabilistic")
    metric.update(outputs, gt, valid)
    out = metric.compute()
    n = int(valid.sum())
    for p in (0.5, 0.68, 0.9, 0.95):
        assert out[f"Coverage{round(p * 100)}"].item() == pytest.approx(p, abs=_binomial_tolerance(p, n))
    assert out["MiscalibrationArea"].item() < 0.01
    m = valid
    nll = -stats.laplace.logpdf(
        gt[m].double().numpy(),
        loc=outputs["depth"][m].double().numpy(),
        scale=outputs["uncertainty_depth"][m].double().numpy(),
    ).mean()
    assert out["NLL"].item() == pytest.approx(nll, rel=1e-6)
    # intervals equal scipy's (clipped at 0 below)
    model = DepthErrorModel.from_outputs(outputs, "probabilistic")
    lower, upper = model.interval(0.9)
    lo, hi = stats.laplace.interval(0.9, loc=model.depth.numpy(), scale=model.scale.numpy())
    np.testing.assert_allclose(upper.numpy(), hi, rtol=1e-9)
    np.testing.assert_allclose(lower.numpy(), np.maximum(lo, 0), rtol=1e-9, atol=1e-12)
    width = (upper.clamp(1e-3, 80) - lower.clamp(1e-3, 80))[m].mean()
    assert out["Width90"].item() == pytest.approx(width.item(), rel=1e-9)


def test_overdispersed_uncertainty_has_the_closed_form_coverage():
    """Claimed sigma twice the true one: P(|e| <= 2 b k_p) = 1 - (1 - p)^2."""
    torch.manual_seed(1)
    outputs, gt, valid = _uz_case(scale_claimed=2.0)
    metric = CalibrationMetrics("probabilistic")
    metric.update(outputs, gt, valid)
    out = metric.compute()
    n = int(valid.sum())
    for p in (0.5, 0.68, 0.9, 0.95):
        expected = 1 - (1 - p) ** 2
        assert out[f"Coverage{round(p * 100)}"].item() == pytest.approx(expected, abs=_binomial_tolerance(expected, n))
    levels = np.array(CURVE_LEVELS)
    area = np.abs(1 - (1 - levels) ** 2 - levels).mean()
    assert out["MiscalibrationArea"].item() == pytest.approx(area, abs=0.005)
    curve = metric.calibration_curve()
    assert curve["nominal"][49] == 0.5 and curve["observed"][49] == pytest.approx(0.75, abs=0.01)


def _urho_case(seed: int = 0, r_scale: float = 1.0):
    """A camera moving forward and sideways; the parallax of each pixel drawn from the U_rho model."""
    gen = torch.Generator().manual_seed(seed)
    h, w = 96, 128
    rotation = torch.tensor([[0.999, 0.02, -0.03, 0.01]], dtype=torch.float64)
    rotation = rotation / rotation.norm()
    translation = torch.tensor([[0.3, -0.1, 1.5]], dtype=torch.float64)
    focal = torch.tensor([[64.0, 64.0]], dtype=torch.float64)
    principal = torch.tensor([[64.0, 48.0]], dtype=torch.float64)
    cam = virtual_camera(h, w, rotation, translation, focal, principal)
    depth_true_mean = 4.0 + 50.0 * torch.rand(1, 1, h, w, generator=gen, dtype=torch.float64)
    rho_hat = cam.s / (depth_true_mean * cam.z_v + cam.tz)
    r = (0.05 + 0.3 * torch.rand(1, 1, h, w, generator=gen, dtype=torch.float64)) * r_scale
    est = parallax_to_depth(rho_hat, r, rotation, translation, focal, principal, "relative", cam)
    outputs = {"depth": est.depth, "rel_uncertainty_depth": est.rel_uncertainty_depth, "rel_uncertainty_para": r}
    return outputs, cam, rho_hat, r, (rotation, translation, focal, principal)


def test_urho_error_model_recovers_the_parallax_error_and_maps_intervals_through_the_geometry():
    outputs, cam, rho_hat, r, motion = _urho_case()
    model = DepthErrorModel.from_outputs(outputs, "relative")
    laplace = torch.distributions.Laplace(0.0, 1.0)
    torch.manual_seed(3)
    noise = laplace.sample(rho_hat.shape).double().clamp(-0.9 / 0.35, 10)  # keep rho_gt > 0
    rho_gt = rho_hat * (1 + r * noise)
    depth_gt = (cam.s / rho_gt - cam.tz) / cam.z_v
    torch.testing.assert_close(model.standardized_error(depth_gt), noise, rtol=1e-7, atol=1e-7)
    # the 90 % interval is the depth of the parallax bounds rho_hat (1 -/+ k r)
    k = laplace_half_width(0.9)
    lower, upper = model.interval(0.9)
    for bound, rho in ((lower, rho_hat * (1 + k * r)), (upper, rho_hat * (1 - k * r))):
        expected = parallax_to_depth(rho, torch.zeros_like(r), *motion, "relative", cam).depth
        finite = torch.isfinite(bound) & (rho > 0)
        torch.testing.assert_close(bound[finite], expected[finite], rtol=1e-7, atol=1e-9)
    assert torch.isinf(upper[k * r >= 1]).all()


def test_urho_nll_is_the_depth_density_by_finite_differences():
    """-log p_z(g): the probability of a small depth interval around g under the parallax Laplace."""
    outputs, cam, rho_hat, r, _ = _urho_case(seed=2)
    model = DepthErrorModel.from_outputs(outputs, "relative")
    g = outputs["depth"] * 1.1
    h = 1e-4 * g
    to_rho = lambda z: cam.s / (z * cam.z_v + cam.tz)  # noqa: E731
    sigma = (r * rho_hat).numpy()
    cdf = lambda z: stats.laplace.cdf(to_rho(z).numpy(), loc=rho_hat.numpy(), scale=sigma)  # noqa: E731
    density = (cdf(g - h) - cdf(g + h)) / (2 * h.numpy())  # parallax decreases with depth
    np.testing.assert_allclose(model.negative_log_likelihood(g).numpy(), -np.log(density), rtol=1e-5)


def test_urho_sample_drawn_from_the_model_has_nominal_coverage():
    outputs, cam, rho_hat, r, _ = _urho_case(seed=4, r_scale=0.4)  # r <= 0.14: P(rho_gt <= 0) < 4e-4
    torch.manual_seed(5)
    metric = CalibrationMetrics("relative", max_depth=1e9)
    count = 0
    for _ in range(12):
        noise = torch.distributions.Laplace(0.0, 1.0).sample(rho_hat.shape).double()
        rho_gt = rho_hat * (1 + r * noise)
        depth_gt = (cam.s / rho_gt - cam.tz) / cam.z_v
        valid = (rho_gt > 0) & (depth_gt > 0)
        # a pixel with rho_gt <= 0 has no depth: it lies outside every interval of finite depth
        count += int(valid.sum())
        metric.update({k: v.float() for k, v in outputs.items()}, depth_gt.clamp(min=1e-3).float(), valid)
    out = metric.compute()
    for p in (0.5, 0.68, 0.9):
        assert out[f"Coverage{round(p * 100)}"].item() == pytest.approx(p, abs=_binomial_tolerance(p, count) + 1e-3)
    assert math.isfinite(out["NLL"].item())


def test_metric_rejects_bad_shapes():
    metric = CalibrationMetrics("probabilistic")
    depth = torch.ones(1, 1, 4, 4)
    with pytest.raises(ValueError, match="valid_mask"):
        metric.update({"depth": depth, "uncertainty_depth": depth}, depth, torch.ones(1, 1, 4, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="depth"):
        metric.update({"depth": torch.ones(1, 1, 4, 5), "uncertainty_depth": torch.ones(1, 1, 4, 5)}, depth, depth > 0)
    with pytest.raises(ValueError, match="uncertainty_mode"):
        CalibrationMetrics("gaussian")


def test_coverage_by_depth_splits_the_pixels_by_ground_truth():
    metric = CalibrationMetrics("probabilistic", depth_range_edges=(0, 10, 80))
    gt = torch.tensor([[[[2.0, 8.0, 30.0, 50.0]]]])
    depth = torch.tensor([[[[2.0, 20.0, 30.0, 50.0]]]])  # the 8 m pixel is far outside its interval
    metric.update({"depth": depth, "uncertainty_depth": torch.full_like(depth, 0.5)}, gt, gt > 0)
    rows = metric.coverage_by_depth()
    assert [r["num_pixels"] for r in rows] == [2, 2]
    assert rows[0]["Coverage50"] == 0.5 and rows[1]["Coverage50"] == 1.0


# --------------------------------------------------------------------------- post-hoc calibration
def test_single_scale_fit_recovers_the_overdispersion():
    """Beta = 0.05 makes the optimal sigma 20x the Laplace scale: the fit finds 1/20."""
    torch.manual_seed(6)
    abs_error = torch.distributions.Laplace(0.0, 1.0).sample((N,)).abs() / 20.0
    assert math.exp(fit_log_scale(abs_error)) == pytest.approx(1 / 20, rel=0.02)


def test_monotone_fit_recovers_two_groups_and_keeps_the_ranking():
    torch.manual_seed(7)
    n = N // 2
    u = torch.cat([0.01 + 0.09 * torch.rand(n), 1.0 + 9.0 * torch.rand(n)])  # small and large uncertainties
    true_factor = torch.cat([torch.full((n,), 0.05), torch.full((n,), 0.5)])
    abs_error = torch.distributions.Laplace(0.0, 1.0).sample((2 * n,)).abs() * true_factor
    cal = fit_calibration(u, abs_error, "probabilistic", "monotone", bins=4)
    m = cal.factor(u)
    assert float(m[:n].median()) == pytest.approx(0.05, rel=0.1)
    assert float(m[n:].median()) == pytest.approx(0.5, rel=0.1)
    u64 = u.double().unique()  # sorted, distinct
    assert (torch.diff(u64 * cal.factor(u64)) > 0).all()  # strictly increasing: the ranking is kept
    calibrated = u * m
    # the AuSE of any error against the calibrated (float32) uncertainty equals the raw one
    g = 10 + torch.rand(2 * n)
    e = g * (1 + abs_error)
    a_raw, a_cal = SparsificationAuSE(), SparsificationAuSE()
    shape = (1, 1, 1, 2 * n)
    a_raw.update(e.view(shape), g.view(shape), u.view(shape), torch.ones(shape, dtype=torch.bool))
    a_cal.update(e.view(shape), g.view(shape), calibrated.view(shape), torch.ones(shape, dtype=torch.bool))
    for key, value in a_raw.compute().items():  # float32 rounding may tie a few neighbours
        assert a_cal.compute()[key].item() == pytest.approx(value.item(), rel=1e-5), key


def test_calibration_applies_one_factor_to_every_uncertainty_output():
    outputs, *_ = _urho_case(seed=8)
    outputs = {k: v.float() for k, v in outputs.items()}
    outputs["uncertainty_depth"] = outputs["rel_uncertainty_depth"] * outputs["depth"]
    outputs["accuracy_depth"] = 1 / (1 + outputs["rel_uncertainty_depth"])
    cal = UncertaintyCalibration.single_scale("relative", 0.25)
    scaled = cal(outputs)
    for key in ("rel_uncertainty_depth", "rel_uncertainty_para", "uncertainty_depth"):
        torch.testing.assert_close(scaled[key], outputs[key] * 0.25)
    torch.testing.assert_close(scaled["accuracy_depth"], 1 / (1 + 0.25 * outputs["rel_uncertainty_depth"]))
    torch.testing.assert_close(scaled["depth"], outputs["depth"])
    # the error model of the calibrated outputs is the raw one with its scale multiplied
    raw = DepthErrorModel.from_outputs(outputs, "relative")
    cal_model = DepthErrorModel.from_outputs(scaled, "relative")
    torch.testing.assert_close(cal_model.scale, raw.scale * 0.25)
    torch.testing.assert_close(cal_model.offset, raw.offset, rtol=1e-5, atol=1e-4)


def test_calibration_map_round_trip_and_refusals():
    cal = UncertaintyCalibration(
        "probabilistic", [-1.0, 0.0, 2.0], [-2.0, -2.5, -3.0], "monotone", {"fitted_on": "val"}
    )
    again = UncertaintyCalibration.from_dict(cal.to_dict())
    u = torch.logspace(-3, 3, 50)
    torch.testing.assert_close(again.factor(u), cal.factor(u))
    assert again.info == {"fitted_on": "val"}
    # knots: exact values; beyond them: constant
    torch.testing.assert_close(
        cal.factor(torch.tensor([math.e**-1, 1.0, math.e**2, 1e-6, 1e6])),
        torch.exp(torch.tensor([-2.0, -2.5, -3.0, -2.0, -3.0])),
    )
    with pytest.raises(CalibrationError, match="increase"):
        UncertaintyCalibration("probabilistic", [0.0, 1.0], [0.0, -1.5])  # u' would decrease
    with pytest.raises(CalibrationError, match="strictly increasing"):
        UncertaintyCalibration("probabilistic", [1.0, 0.0], [0.0, 0.0])
    with pytest.raises(CalibrationError, match="lacks"):
        UncertaintyCalibration.from_dict({"uncertainty_mode": "relative"})
    with pytest.raises(CalibrationError, match="scale factor"):
        UncertaintyCalibration.single_scale("relative", 0.0)


# ------------------------------------------------------------------- network, checkpoint, protocol
def _frame(seed: int, size: int = 64):
    gen = torch.Generator().manual_seed(seed)
    return dict(
        image=torch.rand(1, 3, size, size, generator=gen),
        rotation=torch.tensor([[1.0, 0.0, 0.0, 0.0]]),
        translation=torch.tensor([[0.1, 0.0, 1.0]]),
        focal=torch.tensor([[32.0, 32.0]]),
        principal=torch.tensor([[32.0, 32.0]]),
    )


@pytest.mark.parametrize("mode", ["relative", "probabilistic"])
def test_network_step_applies_the_calibration_to_outputs_not_to_the_state(mode):
    from tests.helpers import tiny_net

    net = tiny_net(mode=mode)
    keys = ("image", "rotation", "translation", "focal", "principal")
    with torch.no_grad():
        first, state = net.step(*(_frame(0)[k] for k in keys), True, None)
        raw, raw_state = net.step(*(_frame(1)[k] for k in keys), False, state)
        net.set_uncertainty_calibration(UncertaintyCalibration.single_scale(mode, 0.5))
        cal, cal_state = net.step(*(_frame(1)[k] for k in keys), False, state)
    torch.testing.assert_close(cal["depth"], raw["depth"])
    torch.testing.assert_close(cal["uncertainty_depth"], raw["uncertainty_depth"] * 0.5)
    torch.testing.assert_close(cal["rel_uncertainty_para"], raw["rel_uncertainty_para"] * 0.5)
    for a, b in zip(cal_state, raw_state):
        torch.testing.assert_close(a.uncertainty, b.uncertainty)  # the recurrence keeps the raw uncertainty
    other = "probabilistic" if mode == "relative" else "relative"
    with pytest.raises(ValueError, match="cannot be applied"):
        net.set_uncertainty_calibration(UncertaintyCalibration.single_scale(other, 0.5))


def test_calibrated_checkpoint_copy_loads_with_its_calibration(tmp_path):
    from m4depthu.model.checkpoint import CheckpointError, load_network, save_network, write_calibrated_checkpoint
    from tests.helpers import tiny_net

    net = tiny_net(mode="probabilistic")
    source = tmp_path / "net.ckpt"
    save_network(net, source)
    before = source.read_bytes()
    cal = UncertaintyCalibration("probabilistic", [-1.0, 1.0], [-2.0, -1.0], "monotone", {"fitted_on": "val"})
    target = write_calibrated_checkpoint(source, tmp_path / "net.calibrated.ckpt", cal)
    assert source.read_bytes() == before  # the source is never modified
    stored = torch.load(target, weights_only=True)["m4depthu"]["uncertainty_calibration"]
    assert stored["log_factors"] == [-2.0, -1.0]
    loaded = load_network(target)
    assert loaded.uncertainty_calibration is not None and loaded.uncertainty_calibration.info == {"fitted_on": "val"}
    assert load_network(source).uncertainty_calibration is None
    with pytest.raises(CheckpointError, match="does not fit"):
        write_calibrated_checkpoint(source, tmp_path / "x.ckpt", UncertaintyCalibration.single_scale("relative", 2.0))
    with pytest.raises(CheckpointError, match="overwrite"):
        write_calibrated_checkpoint(source, source, cal)
    broken = torch.load(target, weights_only=True)
    broken["m4depthu"]["uncertainty_calibration"]["log_factors"] = [0.0, -5.0]
    torch.save(broken, tmp_path / "broken.ckpt")
    with pytest.raises(CheckpointError, match="broken.ckpt.*increase"):
        load_network(tmp_path / "broken.ckpt")


def test_protocol_pools_calibration_on_the_ause_pixels():
    from m4depthu.evaluation.protocol import EvaluationProtocol

    torch.manual_seed(9)
    protocol = EvaluationProtocol(uncertainty_mode="probabilistic", ause_stride=2)
    reference = CalibrationMetrics("probabilistic")
    for i in range(6):
        gt = 1 + 100 * torch.rand(1, 1, 16, 16)
        outputs = {
            "depth": gt * (1 + 0.1 * torch.randn(1, 1, 16, 16)),
            "uncertainty_depth": 2 * torch.rand(1, 1, 16, 16),
        }
        protocol.update(outputs["depth"], outputs["uncertainty_depth"], gt, new_traj=i == 0, outputs=outputs)
        if i % 2 == 0 and i != 0:  # the AuSE frames (i % stride == 0), new_traj frames skipped, half resolution
            half = {k: v[..., 1::2, 1::2] for k, v in outputs.items()}
            g = gt[..., 1::2, 1::2]
            reference.update(half, g, g < 80)
    out, expected = protocol.compute(), reference.compute()
    for key in ("NLL", "Coverage90", "MiscalibrationArea", "Width90", "CalibrationNumPixels"):
        assert out[key].item() == pytest.approx(expected[key].item(), rel=1e-12), key
    assert out["CalibrationNumPixels"].item() == out["AuSE_num_pixels"].item()
    with pytest.raises(ValueError, match="outputs"):
        protocol.update(gt, gt, gt, new_traj=False)
