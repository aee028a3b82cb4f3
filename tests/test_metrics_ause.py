"""Pooled (paper) AuSE and Robust MVD AuSE: hand-made cases and naive re-computations."""

import math

import numpy as np
import pytest
import torch

from m4depthu.metrics import (
    RobustMVDAuSE,
    SparsificationAuSE,
    binned_sparsification_curve,
    pixel_errors,
    rmvd_sparsification,
)


def _random_set(n_img=3, h=24, w=30, seed=0):
    gen = torch.Generator().manual_seed(seed)
    g = 1.0 + 60.0 * torch.rand(n_img, 1, h, w, generator=gen)
    e = (g * torch.exp(0.3 * torch.randn(n_img, 1, h, w, generator=gen))).clamp(0.001, 80)
    u = torch.rand(n_img, 1, h, w, generator=gen)
    valid = torch.rand(n_img, 1, h, w, generator=gen) > 0.2
    return g, e, u, valid


# ---------------------------------------------------------------- naive reference (docs/metrics.md)
def _naive_curve(err_sorted: np.ndarray, sqrt_post: bool) -> np.ndarray:
    n = err_sorted.size
    nb, stop = 999, int(0.02 * 999)
    rem = n % nb
    bins = np.split(err_sorted[rem:].astype(np.float64), nb)
    means = np.array([b.mean() for b in bins])
    pts = [err_sorted.astype(np.float64).mean()]
    for j in range(nb - stop):
        v = means[j:].mean()
        pts.append(math.sqrt(v) if sqrt_post else v)
    return np.array(pts)


def _naive_ause(err: np.ndarray, u: np.ndarray, oracle_desc: bool, sqrt_post: bool) -> float:
    oracle = np.sort(err)[::-1] if oracle_desc else np.sort(err)
    by_unc = err[np.argsort(-u, kind="stable")]
    d = np.abs(_naive_curve(by_unc, sqrt_post) - _naive_curve(oracle, sqrt_post))
    return float(d.mean() * 980 / 999)


def test_pooled_ause_matches_naive_implementation():
    g, e, u, valid = _random_set()
    m = SparsificationAuSE()
    m.update(e[:2], g[:2], u[:2], valid[:2])
    m.update(e[2:], g[2:], u[2:], valid[2:])
    out = m.compute()
    n = int(valid.sum())
    assert out["AuSE_num_pixels"].item() == n and n % 999 != 0
    errs = {k: v[valid].numpy() for k, v in pixel_errors(g, e).items()}
    uu = u[valid].numpy()
    for name, desc, post in (("AbsRel", True, False), ("RMSE_log", True, True), ("Delta", False, False)):
        ref = _naive_ause(errs[name], uu, desc, post)
        assert out[f"AuSE_{name}"].item() == pytest.approx(ref, rel=1e-9, abs=1e-12), name
        assert ref > 1e-3


def test_perfect_uncertainty_gives_exactly_zero_and_random_is_larger():
    g, e, u, valid = _random_set(seed=1)
    errs = pixel_errors(g, e)
    perfect = {"AbsRel": errs["AbsRel"], "RMSE_log": errs["RMSE_log"], "Delta": 1 - errs["Delta"]}
    for name, unc in perfect.items():
        m = SparsificationAuSE()
        m.update(e, g, unc, valid)
        assert m.compute()[f"AuSE_{name}"].item() == 0.0, name
        r = SparsificationAuSE()
        r.update(e, g, u, valid)
        assert r.compute()[f"AuSE_{name}"].item() > 1e-3, name


def test_ause_needs_999_pixels():
    g, e, u, valid = _random_set(n_img=1, h=10, w=10)
    m = SparsificationAuSE()
    m.update(e, g, u, torch.ones_like(valid))  # 100 pixels
    out = m.compute()
    assert all(math.isnan(out[f"AuSE_{k}"].item()) for k in ("AbsRel", "RMSE_log", "Delta"))
    empty = SparsificationAuSE()
    with pytest.warns(UserWarning):  # torchmetrics: compute() before update()
        out = empty.compute()
    assert math.isnan(out["AuSE_AbsRel"].item()) and out["AuSE_num_pixels"].item() == 0
    ok = SparsificationAuSE()
    g2, e2, u2, _ = _random_set(n_img=1, h=37, w=27)  # 999 pixels, rem = 0
    ok.update(e2, g2, u2, torch.ones_like(u2, dtype=torch.bool))
    assert math.isfinite(ok.compute()["AuSE_AbsRel"].item())


def test_ties_use_accumulation_order():
    # all uncertainties equal: removal order = order of accumulation (stable sort)
    n = 2 * 999 + 5
    err = torch.linspace(0.0, 1.0, n)
    frac, curve = binned_sparsification_curve(err)  # ascending = "best first" order
    m = SparsificationAuSE()
    g = torch.full((1, 1, 1, n), 10.0)
    e = g * (1 + err.reshape(1, 1, 1, n))  # AbsRel = err (up to eps), increasing
    m.update(e, g, torch.ones_like(g), torch.ones_like(g, dtype=torch.bool))
    curves = m.sparsification_curves()["AbsRel"]
    torch.testing.assert_close(curves["uncertainty"], curve, rtol=1e-5, atol=1e-6)
    m2 = SparsificationAuSE()
    m2.update(e.flip(-1), g, torch.ones_like(g), torch.ones_like(g, dtype=torch.bool))
    # reversed accumulation order = oracle order -> zero error
    assert m2.compute()["AuSE_AbsRel"].item() == pytest.approx(0.0, abs=1e-12)
    assert m.compute()["AuSE_AbsRel"].item() > 0.1


def test_curve_layout_and_first_point():
    n = 5 * 999 + 7
    err = torch.rand(n, generator=torch.Generator().manual_seed(3))
    frac, curve = binned_sparsification_curve(err, post=torch.sqrt)
    assert frac.shape == curve.shape == (981,)
    assert frac[0].item() == 0.0 and frac[1].item() == pytest.approx(7 / n)
    assert frac[-1].item() == pytest.approx((7 + 979 * 5) / n)
    assert curve[0].item() == pytest.approx(err.double().mean().item())  # no sqrt on point 0
    assert curve[1].item() == pytest.approx(err[7:].double().mean().sqrt().item())
    _, c2 = binned_sparsification_curve(err, post=torch.sqrt, post_on_first_point=True)
    assert c2[0].item() == pytest.approx(math.sqrt(err.double().mean().item()))


def test_oracle_curves_monotone():
    g, e, u, valid = _random_set(seed=2)
    m = SparsificationAuSE()
    m.update(e, g, u, valid)
    c = m.sparsification_curves()
    assert (c["AbsRel"]["oracle"][1:].diff() <= 1e-12).all()
    assert (c["Delta"]["oracle"][1:].diff() >= -1e-12).all()
    assert c["Delta"]["oracle"][-1].item() == 1.0


def test_update_shape_error():
    m = SparsificationAuSE()
    x = torch.ones(1, 1, 4, 4)
    with pytest.raises(ValueError, match="valid_mask shape"):
        m.update(x, x, x, torch.ones(1, 1, 4, 3, dtype=torch.bool))


# ---------------------------------------------------------------- Robust MVD definition
def _naive_rmvd(gt: np.ndarray, pred: np.ndarray, unc: np.ndarray):
    """Literal pixel-by-pixel procedure of the benchmark (float64)."""
    mask = (gt > 0).astype(np.float64)
    rel = np.where(mask > 0, np.abs(pred - gt) / np.where(mask > 0, gt, 1), 0.0)

    def curve(u):
        m = mask.copy()
        order = np.flip(np.argsort(((u - u.min() + 1) * m).ravel(), kind="stable"))
        n = int(m.sum())
        steps = [int((n / 100) * i) for i in range(100)]
        base = (rel * mask).sum() / n
        xs, ys, removed = [], [], 0
        for idx in order:
            if removed >= n:
                break
            if removed in steps:
                cur = (rel.ravel() * m.ravel()).sum() / m.sum()
                if np.isfinite(cur / base):
                    xs.append(removed / n)
                    ys.append(cur / base)
            m.ravel()[idx] = 0
            removed += 1
        return np.interp(np.linspace(0, 0.99, 100), xs, ys)

    cp, co = curve(unc), curve(rel)
    return float(np.sum(cp - co) / 100), cp, co


def test_rmvd_matches_literal_procedure():
    gen = torch.Generator().manual_seed(4)
    gt = 1 + 50 * torch.rand(9, 11, generator=gen, dtype=torch.float64)
    gt[torch.rand(9, 11, generator=gen) < 0.3] = 0
    pred = gt * torch.exp(0.2 * torch.randn(9, 11, generator=gen, dtype=torch.float64)) + (gt == 0) * 5
    unc = torch.rand(9, 11, generator=gen, dtype=torch.float64)
    ause, cp, co = rmvd_sparsification(pred, gt, unc)
    ref, rcp, rco = _naive_rmvd(gt.numpy(), pred.numpy(), unc.numpy())
    np.testing.assert_allclose(cp, rcp, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(co, rco, rtol=1e-10, atol=1e-12)
    assert ause == pytest.approx(ref, rel=1e-9)
    assert cp[0] == pytest.approx(1.0) and ause > 0


def test_rmvd_metric_averages_images_and_differs_from_pooled():
    g, e, u, valid = _random_set(n_img=2, h=40, w=40, seed=5)
    gt = g * valid
    m = RobustMVDAuSE()
    m.update(e, gt, u)
    per = [rmvd_sparsification(e[b, 0], gt[b, 0], u[b, 0])[0] for b in range(2)]
    out = m.compute()
    assert out["RMVD_AuSE"].item() == pytest.approx(sum(per) / 2, rel=1e-12)
    assert out["RMVD_AuSE_images"].item() == 2
    pooled = SparsificationAuSE()
    pooled.update(e, g, u, valid)
    assert abs(pooled.compute()["AuSE_AbsRel"].item() - out["RMVD_AuSE"].item()) > 1e-3
    # perfect uncertainty -> 0; an image without valid pixel is skipped (NaN), not counted
    p = RobustMVDAuSE()
    rel = torch.where(gt > 0, (e - gt).abs() / gt.clamp_min(1e-9), 0)
    p.update(torch.cat([e, e[:1]]), torch.cat([gt, torch.zeros_like(gt[:1])]), torch.cat([rel, rel[:1]]))
    assert p.compute()["RMVD_AuSE"].item() == pytest.approx(0.0, abs=1e-12)
    assert p.compute()["RMVD_AuSE_images"].item() == 2
    curves = m.sparsification_curves()
    assert curves["uncertainty"].shape == (100,) and curves["uncertainty"][0].item() == pytest.approx(1.0)


def test_fast_cpu_order_equals_torch_stable_sort():
    from m4depthu.metrics.sparsification import descending_stable_order

    gen = torch.Generator().manual_seed(7)
    u = torch.randn(50_000, generator=gen)
    u[::7] = 0.25  # many ties
    u[1::11] = 0.0
    u[2::13] = -0.0  # equal to +0.0
    u[3::17] = float("inf")
    u[4::19] = -3.5
    ref = torch.sort(u, descending=True, stable=True).indices
    assert torch.equal(descending_stable_order(u), ref)
